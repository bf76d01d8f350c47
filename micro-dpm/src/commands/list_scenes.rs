//! `micro-dpm scenes --list`: the scene files of a folder, one line each,
//! with what each sets (model, particles, times) and the first line of
//! its own comment; a file that does not parse is listed with its error.

use std::path::Path;

use anyhow::{Context, Result};
use schemas::scene::Scene;

/// Characters of the comment shown.
const WHAT: usize = 72;

/// One scene file's line (its name padded to `width` columns), or its
/// error.
pub fn line(file: &str, text: &str, width: usize) -> std::result::Result<String, String> {
    let s = Scene::from_toml(file, text).map_err(|e| e.to_string())?;
    let n0: u64 = s.particles.initial_counts.iter().sum();
    let aggregates = if s.time.aggregation_from_s < s.time.end_s {
        format!("from {} s", s.time.aggregation_from_s)
    } else {
        "no".into()
    };
    let what = text
        .lines()
        .take_while(|l| l.starts_with('#'))
        .map(|l| l.trim_start_matches('#').trim())
        .next()
        .unwrap_or("");
    // one line a scene: the comment cut at a word, with an ellipsis
    let what = if what.chars().count() > WHAT {
        let cut: String = what.chars().take(WHAT).collect();
        let cut = cut
            .rsplit_once(' ')
            .map_or(cut.as_str(), |(a, _)| a)
            .to_owned();
        format!("{cut} …")
    } else {
        what.to_owned()
    };
    Ok(format!(
        "{file:<width$} {:<13} {n0:>6} {:>3} {:>7} {:<10} {what}",
        s.scene.model.name(),
        s.particles.initial_counts.len(),
        s.time.end_s,
        aggregates
    ))
}

/// Prints the folder's scenes; returns how many did not parse.
pub fn list(dir: &Path) -> Result<usize> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .with_context(|| format!("reading the scene folder {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    let names: Vec<String> = files
        .iter()
        .map(|p| {
            p.file_name()
                .map(|n| schemas::terminal::shown(&n.to_string_lossy()))
                .unwrap_or_default()
        })
        .collect();
    // the file column as wide as the longest name: the columns after it
    // line up whatever the names
    let width = names
        .iter()
        .map(|n| n.chars().count())
        .max()
        .unwrap_or(0)
        .max(4);
    println!(
        "{:<width$} {:<13} {:>6} {:>3} {:>7} {:<10} what",
        "file", "model", "N0", "I", "end (s)", "aggregates"
    );
    let mut bad = 0;
    for (p, name) in files.iter().zip(&names) {
        let text =
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
        match line(name, &text, width) {
            Ok(l) => println!("{l}"),
            Err(e) => {
                bad += 1;
                println!("{name:<width$} does not parse: {e}");
            }
        }
    }
    println!(
        "{} scene files in {}",
        files.len(),
        schemas::terminal::shown_path(dir)
    );
    Ok(bad)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_says_what_the_scene_sets_and_its_first_comment() {
        let text = schemas::scene::QUICKSTART;
        let l = line("quickstart.toml", text, 48).unwrap();
        let cols: Vec<&str> = l.split_whitespace().collect();
        assert_eq!(&cols[..3], ["quickstart.toml", "well-mixed", "2000"], "{l}");
        assert!(l.contains("from 1 s"), "{l}");
        let first = text.lines().next().unwrap().trim_start_matches('#').trim();
        assert!(first.chars().count() <= WHAT && l.ends_with(first), "{l}");
        let long = format!("# {}\n{text}", "word ".repeat(30));
        let l = line("long.toml", &long, 48).unwrap();
        assert!(
            l.ends_with("word …") && l.chars().count() < 100 + WHAT,
            "{l}"
        );
        let e = line("bad.toml", "[scene]\nnam = 1\n", 48).unwrap_err();
        assert!(e.contains("bad.toml"), "{e}");
    }
}
