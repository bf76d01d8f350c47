//! `micro-dpm scenes --list`: every scene file of the repository listed
//! and parsing; a broken one named, with exit status 2.

use std::process::Command;

mod common;
use common::{bin, repo, scratch};

#[test]
fn the_repository_scenes_are_listed_and_a_broken_one_is_named() {
    let out = Command::new(bin("micro-dpm"))
        .args(["scenes", "--list"])
        .arg(repo().join("scenes"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let files = std::fs::read_dir(repo().join("scenes"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "toml")
        })
        .count();
    assert!(files > 10);
    assert!(text.contains(&format!("{files} scene files in")), "{text}");
    assert!(!text.contains("does not parse"), "{text}");
    // the columns line up whatever the names: the model column starts at
    // one offset on every line
    let starts: std::collections::BTreeSet<usize> = text
        .lines()
        .filter(|l| l.contains(".toml "))
        .map(|l| {
            let after = l.find(".toml ").unwrap() + ".toml".len();
            after + l[after..].len() - l[after..].trim_start().len()
        })
        .collect();
    assert_eq!(
        starts.len(),
        1,
        "the model column moves: {starts:?}\n{text}"
    );
    let well_mixed = text
        .lines()
        .find(|l| l.starts_with("well-mixed.toml"))
        .unwrap();
    assert!(
        well_mixed.contains("well-mixed") && well_mixed.contains("15000"),
        "{well_mixed}"
    );

    let dir = scratch("scene-list");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(repo().join("scenes/quickstart.toml"), dir.join("a.toml")).unwrap();
    std::fs::write(dir.join("b.toml"), "[scene]\nname = 1\n").unwrap();
    let out = Command::new(bin("micro-dpm"))
        .args(["scenes", "--list"])
        .arg(&dir)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(2), "{text}");
    assert!(
        text.lines()
            .any(|l| l.starts_with("b.toml") && l.contains("does not parse")),
        "{text}"
    );
    assert!(
        text.lines()
            .any(|l| l.starts_with("a.toml") && l.contains("well-mixed")),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `micro-dpm scenes` alone writes nothing unasked: it needs --out or --list.
#[test]
fn scenes_without_out_or_list_writes_nothing() {
    let dir = scratch("scenes-unasked");
    std::fs::create_dir_all(&dir).unwrap();
    let out = Command::new(bin("micro-dpm"))
        .arg("scenes")
        .current_dir(&dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--out"));
    assert_eq!(
        std::fs::read_dir(&dir).unwrap().count(),
        0,
        "it wrote files"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
