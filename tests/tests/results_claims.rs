//! What docs/results says of its committed tables, held against the tables:
//! a table made again (or edited) that no longer shows what the text says
//! fails here, naming the claim. The figures are the text's, to the digit it
//! prints them with.

use std::collections::BTreeMap;

mod common;
use common::repo;

/// A CSV line's cells: commas inside double quotes do not split (the
/// scripts quote labels that hold one); no cell here holds a quote.
fn cells(line: &str) -> Vec<String> {
    let mut out = vec![String::new()];
    let mut quoted = false;
    for ch in line.chars() {
        match ch {
            '"' => quoted = !quoted,
            ',' if !quoted => out.push(String::new()),
            c => out.last_mut().unwrap().push(c),
        }
    }
    out
}

/// The rows of a `coupler table` CSV, each a column → value map.
fn table(path: &str) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(repo().join(path)).unwrap();
    let mut lines = text.lines();
    let header = cells(lines.next().unwrap());
    lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let cells = cells(l);
            assert_eq!(cells.len(), header.len(), "{path}: {l}");
            header
                .iter()
                .zip(cells)
                .map(|(h, c)| (h.to_string(), c.to_string()))
                .collect()
        })
        .collect()
}

fn num(row: &BTreeMap<String, String>, key: &str) -> f64 {
    row[key]
        .parse()
        .unwrap_or_else(|_| panic!("{key} = {:?}", row[key]))
}

/// `lo..=hi` printed with `digits` decimals, as the text prints it.
fn printed_range(values: impl Iterator<Item = f64>, digits: usize) -> (String, String) {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    (format!("{lo:.digits$}"), format!("{hi:.digits$}"))
}

const CATALOGUE: &str = "docs/results/study/catalogue/eta-table.csv";
const MAIN: [&str; 4] = [
    "equal-length",
    "equal-number",
    "equal-surface",
    "equal-volume",
];

/// docs/results/study/README.md, "The catalogue": 29 rows; η rises with
/// the number of classes for every criterion at both N0, from 134–144 1/s
/// at I = 5 to 175–237 at I = 15 (N0 = 5000) and from 222–267 to 374–576
/// (N0 = 10000); the shifted-volume series goes from 143.7 to 200.9 1/s as
/// the solids go from 7.9 to 18.3 cm³.
#[test]
fn the_catalogue_shows_eta_rising_with_the_classes() {
    let rows = table(CATALOGUE);
    assert_eq!(rows.len(), 29);
    let eta = |n0: &str, classes: &str, crit: &str| {
        let r = rows
            .iter()
            .find(|r| r["n0"] == n0 && r["classes"] == classes && r["criterion"] == crit)
            .unwrap_or_else(|| panic!("no row N0 = {n0}, I = {classes}, {crit}"));
        num(r, "eta_ml_per_s")
    };
    for n0 in ["5000", "10000"] {
        for crit in MAIN {
            let (a, b, c) = (eta(n0, "5", crit), eta(n0, "10", crit), eta(n0, "15", crit));
            assert!(
                a < b && b < c,
                "N0 = {n0}, {crit}: η {a:.1}, {b:.1}, {c:.1} at I = 5, 10, 15"
            );
        }
    }
    for (n0, classes, lo, hi) in [
        ("5000", "5", "134", "144"),
        ("5000", "15", "175", "237"),
        ("10000", "5", "222", "267"),
        ("10000", "15", "374", "576"),
    ] {
        let printed = printed_range(MAIN.iter().map(|c| eta(n0, classes, c)), 0);
        assert_eq!(printed, (lo.into(), hi.into()), "N0 = {n0}, I = {classes}");
    }
    let shifted: Vec<&BTreeMap<String, String>> = rows
        .iter()
        .filter(|r| r["criterion"].starts_with("equal-number-shift"))
        .collect();
    assert_eq!(shifted.len(), 5);
    let first = shifted
        .iter()
        .find(|r| r["criterion"] == "equal-number-shift0")
        .unwrap();
    let last = shifted
        .iter()
        .find(|r| r["criterion"] == "equal-number-shift4")
        .unwrap();
    assert_eq!(format!("{:.1}", num(first, "eta_ml_per_s")), "143.7");
    assert_eq!(format!("{:.1}", num(last, "eta_ml_per_s")), "200.9");
    assert_eq!(
        format!("{:.1}", 1e6 * num(first, "solids_volume_m3")),
        "7.9"
    );
    assert_eq!(
        format!("{:.1}", 1e6 * num(last, "solids_volume_m3")),
        "18.3"
    );
}

/// The same text on the intervals: the batch-means 95 % intervals are
/// ±2.4–15 % of η and 43–640 times the Poisson intervals; least squares
/// lies 0.5–23 % below the ML η, most for equal volume and equal surface.
#[test]
fn the_catalogue_intervals_are_what_the_text_says() {
    let rows = table(CATALOGUE);
    let half = |r: &BTreeMap<String, String>, lo: &str, hi: &str| 0.5 * (num(r, hi) - num(r, lo));
    let relative = rows
        .iter()
        .map(|r| 100.0 * half(r, "eta_batch_lo", "eta_batch_hi") / num(r, "eta_ml_per_s"));
    let (lo, hi) = printed_range(relative, 1);
    assert_eq!(
        (
            lo.as_str(),
            format!("{:.0}", hi.parse::<f64>().unwrap()).as_str()
        ),
        ("2.4", "15")
    );
    let over_poisson: Vec<f64> = rows
        .iter()
        .map(|r| half(r, "eta_batch_lo", "eta_batch_hi") / half(r, "eta_ml_lo", "eta_ml_hi"))
        .collect();
    // "43–640": the least to the unit, the most to two figures
    let (lo, hi) = printed_range(over_poisson.iter().copied(), 0);
    assert_eq!(
        (
            lo.as_str(),
            (hi.parse::<f64>().unwrap() / 10.0).round() * 10.0
        ),
        ("43", 640.0)
    );
    let ls_below = |r: &BTreeMap<String, String>| {
        100.0 * (1.0 - num(r, "eta_ls_per_s") / num(r, "eta_ml_per_s"))
    };
    let (lo, hi) = printed_range(rows.iter().map(ls_below), 1);
    assert_eq!(
        (
            lo.as_str(),
            format!("{:.0}", hi.parse::<f64>().unwrap()).as_str()
        ),
        ("0.5", "23")
    );
    // most for equal volume and equal surface: at every N0 and I their
    // least squares lies further below than equal number's and length's
    for n0 in ["5000", "10000"] {
        for classes in ["5", "10", "15"] {
            let of = |crit: &str| {
                ls_below(
                    rows.iter()
                        .find(|r| {
                            r["n0"] == n0 && r["classes"] == classes && r["criterion"] == crit
                        })
                        .unwrap(),
                )
            };
            let (surface, volume) = (of("equal-surface"), of("equal-volume"));
            let (number, length) = (of("equal-number"), of("equal-length"));
            assert!(
                surface.min(volume) > number.max(length),
                "N0 = {n0}, I = {classes}: LS below ML by {volume:.1} % (volume), {surface:.1} % (surface), {length:.1} % (length), {number:.1} % (number)"
            );
        }
    }
}

/// The markdown table under `heading` in docs/results/README.md: each
/// cell `η [lo, hi]` (a criterion's row, a column per I = 5, 10, 15) is the
/// CSV row's ML η to the printed decimal and its batch-means interval to
/// the unit. Returns the cells checked.
fn check_markdown_table(heading: &str, csv: &str, n0: &str) -> usize {
    let text = std::fs::read_to_string(repo().join("docs/results/README.md")).unwrap();
    let at = text
        .find(heading)
        .unwrap_or_else(|| panic!("no section {heading:?}"));
    let rows = table(csv);
    let mut checked = 0;
    for line in text[at..]
        .lines()
        .skip_while(|l| !l.starts_with("| equal"))
        .take_while(|l| l.starts_with('|'))
    {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let criterion = cells[1].replace(' ', "-");
        for (cell, classes) in cells[2..5].iter().zip(["5", "10", "15"]) {
            let Some((eta, interval)) = cell.split_once(" [") else {
                continue; // "packed", "not run": said in the text
            };
            let (lo, hi) = interval.trim_end_matches(']').split_once(", ").unwrap();
            let row = rows
                .iter()
                .find(|r| r["n0"] == n0 && r["classes"] == classes && r["criterion"] == criterion)
                .unwrap_or_else(|| panic!("{csv}: no row for {criterion}, I = {classes}"));
            let decimals = eta.split_once('.').map_or(0, |(_, d)| d.len());
            let what = format!("{heading}: {criterion}, I = {classes}");
            assert_eq!(
                format!("{:.decimals$}", num(row, "eta_ml_per_s")),
                eta,
                "{what}"
            );
            assert_eq!(format!("{:.0}", num(row, "eta_batch_lo")), lo, "{what}");
            assert_eq!(format!("{:.0}", num(row, "eta_batch_hi")), hi, "{what}");
            checked += 1;
        }
    }
    checked
}

/// docs/results/README.md's η tables of the pseudo-3D bed at N0 = 15000 and
/// the 3D bed are their CSVs' rows.
#[test]
fn the_results_tables_are_their_csv_rows() {
    assert_eq!(
        check_markdown_table(
            "## η table, pseudo-3D bed, N0 = 15000",
            "docs/results/n15000/eta-table.csv",
            "15000"
        ),
        10
    );
    assert_eq!(
        check_markdown_table(
            "## η table, 3D bed (gas in 3D, N0 = 15000)",
            "docs/results/bed3d/eta-table.csv",
            "15000"
        ),
        6
    );
}

/// docs/results/study/README.md, "Where PBE and DPM part": the table of the
/// three kernels against the DPM is what `scripts/size-efficiency.py` makes
/// of the committed equal-number recording, row by row, and its α and
/// interval are the script's to the printed digit.
#[test]
fn the_size_efficiency_table_is_the_scripts_reading_of_the_recording() {
    let (made, section) =
        script_against_readme("aggregation-p3d-equal-number", "## Where PBE and DPM part");
    let fit = made
        .lines()
        .find(|l| l.starts_with("E(v) ="))
        .expect("the fit line");
    // "… (v/V0)^-1.628, alpha 95 % [1.570, 1.686] …" printed as
    // "α = 1.63, 95 % [1.57, 1.69]"
    let number = |s: &str| -> f64 {
        s.trim()
            .parse()
            .unwrap_or_else(|_| panic!("{s:?} in {fit}"))
    };
    let alpha = number(fit.split_once("^-").unwrap().1.split(',').next().unwrap());
    let (lo, hi) = fit
        .split_once('[')
        .unwrap()
        .1
        .split_once(']')
        .unwrap()
        .0
        .split_once(',')
        .unwrap();
    let (lo, hi) = (number(lo), number(hi));
    let claim = format!("**α = {alpha:.2}, 95 % [{lo:.2}, {hi:.2}]**");
    assert!(section.contains(&claim), "{claim} from: {fit}");
    // and `coupler report`'s own fit (golden section, not the script's
    // grid) says the same to the printed digit
    let out = common::scratch("results-claims-size-law");
    common::run_ok(
        std::process::Command::new(common::bin("coupler"))
            .arg("report")
            .arg(repo().join("docs/results/study/aggregation-p3d-equal-number"))
            .arg("--out")
            .arg(&out),
    );
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    let reported =
        format!("<sup>−α</sup>, α = {alpha:.2}, 95 % [{lo:.2}, {hi:.2}] over 4052 merges");
    assert!(html.contains(&reported), "the report lacks {reported:?}");
    assert!(out.join("efficiency.svg").exists());
}

/// docs/results/study/README.md from `anchor` on.
fn study_text_from(anchor: &str) -> String {
    let text = std::fs::read_to_string(repo().join("docs/results/study/README.md")).unwrap();
    let at = text.find(anchor).unwrap_or_else(|| panic!("no {anchor:?}"));
    text[at..].to_owned()
}

/// The first markdown table in `text` whose header starts with `header`:
/// its lines, header and rule included.
fn markdown_table(text: &str, header: &str) -> Vec<String> {
    text.lines()
        .skip_while(|l| !l.starts_with(header))
        .take_while(|l| l.starts_with('|'))
        .map(str::to_owned)
        .collect()
}

/// What `scripts/<name> args…` prints; it must succeed.
fn script(name: &str, args: &[&std::ffi::OsStr]) -> String {
    let out = std::process::Command::new("python3")
        .arg(repo().join("scripts").join(name))
        .args(args)
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "scripts/{name} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `scripts/size-efficiency.py` of the committed recording in
/// docs/results/study/`run`, and the README's text from `anchor` on,
/// whose first kernel table must be the script's, row by row.
fn script_against_readme(run: &str, anchor: &str) -> (String, String) {
    let made = script(
        "size-efficiency.py",
        &[
            repo().join("docs/results/study").join(run).as_os_str(),
            "--at".as_ref(),
            "10,20,30".as_ref(),
        ],
    );
    let section = study_text_from(anchor);
    let table = |t: &str| -> Vec<String> {
        markdown_table(t, "| t | kernel")
            .iter()
            .map(|l| l.replace('−', "-"))
            .collect()
    };
    let printed = table(&section);
    assert_eq!(printed.len(), 14, "{run}: header, rule and 12 rows");
    assert_eq!(
        table(&made),
        printed,
        "{run}: the README's table against the script's"
    );
    (made, section)
}

/// The equal-volume run's table in the same section is the script's too,
/// and its α the one the text gives.
#[test]
fn the_equal_volume_size_efficiency_table_is_the_scripts() {
    let (made, section) = script_against_readme(
        "aggregation-p3d-equal-volume",
        "Equal volume (`scripts/size-efficiency.py",
    );
    assert!(made.contains("alpha 95 % [1.150, 1.231]"), "{made}");
    assert!(section.contains("α = 1.19 [1.15,\n1.23]"));
}

/// A printed row's cells 2–4 (`| label | least squares (rel. error) | ML
/// [batch means] | collisions |`) against its CSV row, to the printed digit.
fn assert_eta_cells(
    cells: &[String],
    row: &BTreeMap<String, String>,
    collisions: bool,
    label: &str,
) {
    assert_eq!(
        cells[2],
        format!(
            "{:.2} 1/s ({:.3})",
            num(row, "eta_ls_per_s"),
            num(row, "eta_ls_rel_err")
        ),
        "{label}"
    );
    assert_eq!(
        cells[3],
        format!(
            "{:.2} [{:.2}, {:.2}]",
            num(row, "eta_ml_per_s"),
            num(row, "eta_batch_lo"),
            num(row, "eta_batch_hi")
        ),
        "{label}"
    );
    if collisions {
        assert_eq!(cells[4].replace(' ', ""), row["collisions"], "{label}");
    }
}

/// docs/results/study/README.md, "The log-normal start": its table's two
/// rows are the CSV rows (least squares and its relative error, the ML η
/// and its batch-means interval, the collisions, the solids volume, the
/// mean height, to the printed digit), and the log-normal η is 29 % below
/// the equal-number one, outside both batch-means intervals.
#[test]
fn the_lognormal_row_is_its_csv_row() {
    let section = &study_text_from("## The log-normal start");
    let line_of = |label: &str| -> Vec<String> {
        section
            .lines()
            .find(|l| l.starts_with(&format!("| {label}")))
            .unwrap_or_else(|| panic!("no row {label:?}"))
            .split('|')
            .map(|c| c.trim().to_string())
            .collect()
    };
    let lognormal = &table("docs/results/study/lognormal/eta-table.csv")[0];
    let equal = table("docs/results/study/walls-and-remedies/eta-table.csv")
        .into_iter()
        .find(|r| r["scene"] == "pseudo3d-n15000-i10-equal-number-particle-walls-text-contact")
        .expect("the base row");
    for (label, row, collisions) in [
        ("log-normal", lognormal, true),
        ("equal number", &equal, false),
    ] {
        let cells = line_of(label);
        assert_eta_cells(&cells, row, collisions, label);
        assert_eq!(
            cells[5],
            format!("{:.3e} m³", num(row, "solids_volume_m3")),
            "{label}"
        );
        assert_eq!(
            cells[6],
            format!("{:.2} cm", 100.0 * num(row, "mean_bed_height_m")),
            "{label}"
        );
    }
    let (a, b) = (num(lognormal, "eta_ml_per_s"), num(&equal, "eta_ml_per_s"));
    assert_eq!(format!("{:.0}", 100.0 * (1.0 - a / b)), "29");
    assert!(section.contains("29 % lower, outside both intervals"));
    assert!(num(lognormal, "eta_batch_hi") < num(&equal, "eta_batch_lo"));
    assert!(b > num(lognormal, "eta_batch_hi"));
}

/// docs/results/study/README.md, "The efficiency by merged size, fed
/// through the live loop": the two committed equal-number recordings share
/// their micro side window by window (the script exits non-zero where they
/// do not), and the side-by-side table is the script's, row by row.
#[test]
fn the_size_law_run_table_is_the_scripts() {
    let study = repo().join("docs/results/study");
    let made = script(
        "aggregation-tables.py",
        &[
            study
                .join("aggregation-p3d-equal-number-size-law")
                .as_os_str(),
            "--against".as_ref(),
            study.join("aggregation-p3d-equal-number").as_os_str(),
        ],
    );
    assert!(
        made.starts_with(
            "the micro side is the same in both: 27 windows (of 27), 625941825 collisions, 4052 merges"
        ),
        "{made}"
    );
    let section = study_text_from("## The efficiency by merged size, fed through the live loop");
    let printed = markdown_table(&section, "| t | α fed");
    assert_eq!(printed.len(), 5, "header, rule and three rows");
    assert_eq!(markdown_table(&made, "| t | α fed"), printed);
}

/// The log-normal aggregation run's kernel table is the script's too, and
/// its α the one the text gives.
#[test]
fn the_lognormal_size_efficiency_table_is_the_scripts() {
    let (made, section) = script_against_readme(
        "aggregation-p3d-lognormal",
        "## Aggregation through the live loop, log-normal start",
    );
    assert!(made.contains("alpha 95 % [1.384, 1.546]"), "{made}");
    assert!(section.contains("**α = 1.46 [1.38, 1.55]**"));
}

/// The README's section from `anchor` on prints the rows of `csv` (least
/// squares, ML η and batch means, the collisions) in its first table, one
/// printed row per CSV row, and counts them in words ("Ten rows", "One row").
fn check_rows_section(anchor: &str, csv: &str) {
    let section = study_text_from(anchor);
    let rows = table(csv);
    let printed = &markdown_table(&section, "| scene |")[2..];
    assert_eq!(
        printed.len(),
        rows.len(),
        "{csv}: one printed row per CSV row"
    );
    let words = [
        "One", "Two", "Three", "Four", "Five", "Six", "Seven", "Eight", "Nine", "Ten", "Eleven",
        "Twelve",
    ];
    // "One row", "Two rows", …
    assert!(
        section.contains(&format!("{} row", words[rows.len() - 1])),
        "the text counts {} rows of {csv}",
        rows.len()
    );
    for (line, row) in printed.iter().zip(&rows) {
        let cells: Vec<String> = line.split('|').map(|c| c.trim().to_string()).collect();
        assert_eta_cells(&cells, row, true, &row["scene"]);
    }
}

/// docs/results/study/README.md, "The catalogue, N0 = 15000": each row
/// printed is its CSV row, and the text counts the rows the CSV has.
#[test]
fn the_n15000_catalogue_rows_are_their_csv_rows() {
    check_rows_section(
        "## The catalogue, N0 = 15000",
        "docs/results/study/catalogue-n15000/eta-table.csv",
    );
}

/// docs/results/study/README.md, "The 3D catalogue": the same for its rows.
#[test]
fn the_3d_catalogue_rows_are_their_csv_rows() {
    check_rows_section(
        "## The 3D catalogue",
        "docs/results/study/catalogue-3d/eta-table.csv",
    );
}

/// docs/results/study/README.md, "The catalogues together": the joined
/// table the figures are drawn from (`scripts/catalogue-panel`) holds every
/// row of the three catalogues (pseudo-3D N0 = 5000 and 10000, N0 = 15000,
/// the 3D bed), as they are, and nothing else: a row landed in one of them
/// and not joined again fails here.
#[test]
fn the_panel_is_the_three_catalogues() {
    let key = |rows: Vec<BTreeMap<String, String>>| -> BTreeMap<String, BTreeMap<String, String>> {
        rows.into_iter().map(|r| (r["scene"].clone(), r)).collect()
    };
    let mut all = BTreeMap::new();
    let mut n = 0;
    for csv in [
        CATALOGUE,
        "docs/results/study/catalogue-n15000/eta-table.csv",
        "docs/results/study/catalogue-3d/eta-table.csv",
    ] {
        let rows = key(table(csv));
        n += rows.len();
        all.extend(rows);
    }
    assert_eq!(all.len(), n, "a scene in two catalogues");
    let panel = key(table("docs/results/study/catalogue-panel/eta-table.csv"));
    assert_eq!(
        panel.keys().collect::<Vec<_>>(),
        all.keys().collect::<Vec<_>>(),
        "the panel's scenes are the catalogues' (run scripts/catalogue-panel again)"
    );
    for (scene, row) in &all {
        assert_eq!(
            &panel[scene], row,
            "{scene}: the panel's row is not the catalogue's"
        );
    }
    let section = study_text_from("## The catalogues together");
    assert!(
        section.contains(&format!("{} rows", panel.len())),
        "the text counts the panel's {} rows",
        panel.len()
    );
}

/// docs/results/study/README.md, the 3D aggregation runs: each run's table
/// of DPM against PBE at 10, 20 and 30 s is what
/// `scripts/aggregation-tables.py` reads from its committed recording.
#[test]
fn the_3d_moment_tables_are_the_scripts() {
    for (run, anchor) in [
        (
            "aggregation-3d-equal-number",
            "**At 30 s**: 27 windows, 7.25",
        ),
        (
            "aggregation-3d-equal-volume",
            "**At 30 s**: 27 windows, 1.38",
        ),
    ] {
        let made = script(
            "aggregation-tables.py",
            &[
                repo().join("docs/results/study").join(run).as_os_str(),
                "--at".as_ref(),
                "10,20,30".as_ref(),
            ],
        );
        let table = |t: &str| -> Vec<String> {
            markdown_table(t, "| t | μ0")
                .iter()
                .map(|l| l.replace('−', "-"))
                .collect()
        };
        let printed = table(&study_text_from(anchor));
        assert_eq!(printed.len(), 5, "{run}: header, rule and 3 rows");
        assert_eq!(
            table(&made),
            printed,
            "{run}: the README's table against the script's"
        );
    }
}

/// docs/results/study/README.md, "The set-up screen": the base set-up's
/// ratios to the study, their median, its N0 exponents and criterion
/// order; the new rows' η, ratio, change against the base row and their
/// kinetic columns, as its table prints them.
#[test]
fn the_set_up_screen_says_what_its_rows_give() {
    // the scenes' set-up before the screen, the one the others are set
    // beside
    const BASE: &str = "-particle-walls-text-contact";
    let text = study_text_from("## The set-up screen");
    let rows = table("docs/results/study/setup-screen/eta-table.csv");
    let study = {
        let t = std::fs::read_to_string(repo().join("scenes/data/study_eta_pseudo3d.csv")).unwrap();
        let mut m = BTreeMap::new();
        for l in t.lines().filter(|l| !l.starts_with('#')).skip(1) {
            let f: Vec<&str> = l.split(',').collect();
            m.insert(
                format!("{}-{}-{}", f[1], f[2], f[3]),
                f[4].parse::<f64>().unwrap(),
            );
        }
        m
    };
    let ls = |scene: &str| -> f64 {
        let r = rows
            .iter()
            .find(|r| r["scene"] == scene)
            .unwrap_or_else(|| panic!("{scene} is not in the screen's table"));
        num(r, "eta_ls_per_s")
    };
    let corners = [
        (5000, "equal-number"),
        (5000, "equal-volume"),
        (15000, "equal-number"),
        (15000, "equal-volume"),
    ];
    let ratios: Vec<f64> = corners
        .iter()
        .map(|(n0, c)| {
            ls(&format!("pseudo3d-n{n0}-i10-{c}{BASE}")) / study[&format!("{n0}-10-{c}")]
        })
        .collect();
    let printed = format!(
        "{:.2}, {:.2}, {:.2} and {:.2} times the study's",
        ratios[0], ratios[1], ratios[2], ratios[3]
    );
    assert!(text.contains(&printed), "{printed}");
    let mut sorted = ratios.clone();
    sorted.sort_by(f64::total_cmp);
    let median = format!("median {:.2}", (sorted[1] + sorted[2]) / 2.0);
    assert!(text.contains(&median), "{median}");
    let exponent = |eta: &dyn Fn(u32) -> f64| (eta(15000) / eta(5000)).ln() / 3f64.ln();
    for c in ["equal-number", "equal-volume"] {
        let ours = exponent(&|n0| ls(&format!("pseudo3d-n{n0}-i10-{c}{BASE}")));
        let theirs = exponent(&|n0| study[&format!("{n0}-10-{c}")]);
        for a in [ours, theirs] {
            let p = format!("N0^{a:.2}");
            assert!(text.contains(&p), "{c}: {p}");
        }
    }
    for n0 in [5000, 15000] {
        assert!(
            ls(&format!("pseudo3d-n{n0}-i10-equal-volume{BASE}"))
                < ls(&format!("pseudo3d-n{n0}-i10-equal-number{BASE}")),
            "equal volume below equal number at N0 = {n0}"
        );
    }
    // every new row (those with the kinetic columns) has its line in the
    // table, beside its corner's base row and the study's value
    let mut new_rows = 0;
    for r in rows.iter().filter(|r| !r["verdict"].is_empty()) {
        let scene = &r["scene"];
        let (corner, suffix) = ["equal-number", "equal-volume"]
            .iter()
            .find_map(|c| scene.split_once(&format!("-{c}-")).map(|(_, s)| (*c, s)))
            .unwrap_or_else(|| panic!("{scene}: not a screen variant"));
        let label = match suffix {
            "particle-walls-table-contact" => "particle walls, table contact",
            "elastic-walls-text-contact" => "elastic walls, text contact",
            "elastic-walls-table-contact" => "elastic walls, table contact",
            other => panic!("{scene}: unknown variant {other}"),
        };
        let n0 = &r["n0"];
        let base = ls(&format!("pseudo3d-n{n0}-i10-{corner}{BASE}"));
        let eta = num(r, "eta_ls_per_s");
        let line = format!(
            "| {n0}, {} | {label} | {eta:.2} ({:.3}) | {:.2} [{:.2}, {:.2}] | {:.2} | {} % | {:.2e} | {:.3} | {:.1} % | {:.2} | {} |",
            corner.trim_start_matches("equal-"),
            num(r, "eta_ls_rel_err"),
            num(r, "eta_ml_per_s"),
            num(r, "eta_ml_lo"),
            num(r, "eta_ml_hi"),
            eta / study[&format!("{n0}-10-{corner}")],
            format!("{:.1}", 100.0 * (eta / base - 1.0)).replace('-', "−"),
            num(r, "granular_temperature_m2_s2"),
            num(r, "solids_fraction"),
            100.0 * num(r, "jammed_fraction"),
            num(r, "counted_over_enskog"),
            r["verdict"]
        );
        assert!(text.contains(&line), "{line}");
        new_rows += 1;
    }
    assert!(new_rows >= 6, "{new_rows} new rows");
    // the per-set-up table is scripts/study-compare's summary, every set-up
    // with its four corners
    let summary = table("docs/results/study/setup-screen/screen-summary.csv");
    assert_eq!(summary.len(), 4, "a summary row per set-up");
    for r in &summary {
        let f = |k: &str| format!("{:.2}", num(r, k));
        let line = format!(
            " | {} | {} | {} | {} | {} | {}–{} | {} ({}) | {} ({}) | {}, {} |",
            f("ratio_n5000_equal-number"),
            f("ratio_n5000_equal-volume"),
            f("ratio_n15000_equal-number"),
            f("ratio_n15000_equal-volume"),
            f("ratio_median"),
            f("ratio_min"),
            f("ratio_max"),
            f("n0_exponent_equal_number"),
            f("n0_exponent_equal_number_study"),
            f("n0_exponent_equal_volume"),
            f("n0_exponent_equal_volume_study"),
            r["volume_above_number_n5000"],
            r["volume_above_number_n15000"],
        );
        assert!(
            text.lines()
                .any(|l| l.starts_with(&format!("| {}", r["label"])) && l.ends_with(&line)),
            "{}{line}",
            r["label"]
        );
    }
    // the criterion order at N0 = 5000 with either contact set (prose: its
    // line breaks read as spaces)
    let prose = text.split_whitespace().collect::<Vec<_>>().join(" ");
    for (contact, suffix) in [("table", "-particle-walls-table-contact"), ("text", BASE)] {
        let said = format!(
            "{:.2} against {:.2} with the {contact}'s",
            ls(&format!("pseudo3d-n5000-i10-equal-volume{suffix}")),
            ls(&format!("pseudo3d-n5000-i10-equal-number{suffix}"))
        );
        assert!(prose.contains(&said), "{said}");
    }
}

/// docs/results/study/README.md, "The pseudo-3D catalogue on the study's
/// set-up": each folder's comparison.csv is its eta-table.csv set beside
/// the study's tables (every catalogue row of the table there, its ratio
/// the two least-squares η), and the text's line of ratios is the
/// comparison's (scripts/study-compare catalogue's own summary line).
#[test]
fn the_catalogue_comparisons_are_their_tables_beside_the_studys() {
    let text = study_text_from("## The pseudo-3D catalogue on the study's set-up");
    let prose = text.split_whitespace().collect::<Vec<_>>().join(" ");
    let study: BTreeMap<String, f64> = {
        let t = std::fs::read_to_string(repo().join("scenes/data/study_eta_pseudo3d.csv")).unwrap();
        t.lines()
            .filter(|l| !l.starts_with('#'))
            .skip(1)
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                (
                    format!("pseudo3d-n{}-i{}-{}", f[1], f[2], f[3]),
                    f[4].parse::<f64>().unwrap(),
                )
            })
            .collect()
    };
    for dir in ["pseudo3d", "catalogue-panel"] {
        let rows = table(&format!("docs/results/study/{dir}/eta-table.csv"));
        let compared = table(&format!("docs/results/study/{dir}/comparison.csv"));
        let catalogue: Vec<_> = rows
            .iter()
            .filter(|r| study.contains_key(&r["scene"]))
            .collect();
        assert_eq!(
            compared.len(),
            catalogue.len(),
            "{dir}: a comparison row per catalogue row (run scripts/study-compare catalogue)"
        );
        let mut ratios = Vec::new();
        for c in &compared {
            let r = catalogue
                .iter()
                .find(|r| r["scene"] == c["scene"])
                .unwrap_or_else(|| panic!("{dir}: {} is not in its table", c["scene"]));
            let ratio = num(r, "eta_ls_per_s") / study[&c["scene"]];
            assert!(
                (num(c, "ratio") - ratio).abs() < 5e-4,
                "{dir}: {}: {} against {ratio}",
                c["scene"],
                c["ratio"]
            );
            ratios.push(num(c, "ratio"));
        }
        ratios.sort_by(f64::total_cmp);
        let n = ratios.len();
        let median = if n % 2 == 1 {
            ratios[n / 2]
        } else {
            (ratios[n / 2 - 1] + ratios[n / 2]) / 2.0
        };
        let within = ratios
            .iter()
            .filter(|&&x| (1.0 / 1.3..=1.3).contains(&x))
            .count();
        let line = format!(
            "ratio to the study: median {median:.2}, range {:.2}–{:.2}; {within} of {n} rows within a factor 1.3",
            ratios[0],
            ratios[n - 1]
        );
        assert!(prose.contains(&line), "{dir}: {line}");
    }
}

/// docs/results/study/README.md, "The collision kernel's shape, in
/// hindsight": each row is its committed report's "collision kernel by
/// AICc" (the power law's b and interval, the shear's deviance over the
/// power law's, the best model), and kinetic theory's shape fits worst of
/// the three in every run, as the text says.
#[test]
fn the_kernel_shape_table_is_the_reports_rows() {
    let text = study_text_from("## The collision kernel's shape, in hindsight");
    // the number after `key` in `s`
    let after = |s: &str, key: &str| -> f64 {
        let rest = s
            .split(key)
            .nth(1)
            .unwrap_or_else(|| panic!("no {key} in {s}"));
        rest.trim_start()
            .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-'))
            .next()
            .unwrap()
            .parse()
            .unwrap_or_else(|e| panic!("{key} in {s}: {e}"))
    };
    for (dir, label) in [
        ("aggregation-p3d-equal-number", "pseudo-3D, equal number"),
        ("aggregation-p3d-equal-volume", "pseudo-3D, equal volume"),
        ("aggregation-p3d-lognormal", "pseudo-3D, log-normal"),
        ("aggregation-3d-equal-volume", "3D (2.5 mm), equal volume"),
        ("aggregation-3d-equal-number", "3D (2.5 mm), equal number"),
    ] {
        let html =
            std::fs::read_to_string(repo().join(format!("docs/results/study/{dir}/index.html")))
                .unwrap();
        // "power: a_per_s = …, b = 2.3099 [2.3094, 2.3105], ΔAICc 0.0,
        // deviance 453795; shear: …; kinetic: …; over 657 class pairs (…"
        let row = html
            .split("collision kernel by AICc</th><td>")
            .nth(1)
            .and_then(|r| r.split(" over ").next())
            .unwrap_or_else(|| panic!("{dir}: no kernel row in its report"));
        let model = |name: &str| -> &str {
            row.split(';')
                .map(str::trim)
                .find(|m| m.starts_with(&format!("{name}:")))
                .unwrap_or_else(|| panic!("{dir}: no {name} in {row}"))
        };
        let power = model("power");
        let b = after(power, "b = ");
        let interval = power.split("b = ").nth(1).unwrap();
        let (lo, hi) = (after(interval, "["), after(interval, ", "));
        let ratio = after(model("shear"), "deviance") / after(power, "deviance");
        let best = row.split(':').next().unwrap().trim();
        let line = format!("| {label} | b = {b:.2} [{lo:.2}, {hi:.2}] | {ratio:.1} | {best} |");
        assert!(text.contains(&line), "{dir}: {line}");
        let aicc = |name: &str| after(model(name), "ΔAICc");
        assert!(
            aicc("kinetic") > aicc("shear") && aicc("kinetic") > aicc("power"),
            "{dir}: kinetic not the worst"
        );
        // the efficiency's row: "merged-size: e = …, α = 1.628 [1.569,
        // 1.687], ΔAICc 0.0, deviance 1277; constant: …; over 565 class pairs"
        let eff = html
            .split("efficiency by AICc</th><td>")
            .nth(1)
            .unwrap_or_else(|| panic!("{dir}: no efficiency row in its report"));
        let pairs = after(eff, " over ");
        let eff = eff.split(" over ").next().unwrap();
        let of = |name: &str| -> &str {
            eff.split(';')
                .map(str::trim)
                .find(|m| m.starts_with(&format!("{name}:")))
                .unwrap_or_else(|| panic!("{dir}: no {name} in {eff}"))
        };
        let sized = of("merged-size");
        let alpha = sized.split("α = ").nth(1).unwrap();
        let line = format!(
            "| {label} | α = {:.2} [{:.2}, {:.2}] | {:.2} | {:.1} |",
            after(sized, "α = "),
            after(alpha, "["),
            after(alpha, ", "),
            after(sized, "deviance") / pairs,
            after(of("constant"), "deviance") / after(sized, "deviance")
        );
        assert!(text.contains(&line), "{dir}: {line}");
        assert!(eff.starts_with("merged-size:"), "{dir}: {eff}");
    }
}

/// docs/results/study/README.md, the pseudo-3D catalogue on the study's
/// set-up: what the text says of its N0 = 5000 rows, from comparison.csv.
#[test]
fn the_n5000_catalogue_reading_is_its_rows() {
    let text = study_text_from("## The pseudo-3D catalogue on the study's set-up");
    let prose = text.split_whitespace().collect::<Vec<_>>().join(" ");
    let rows: Vec<_> = table("docs/results/study/pseudo3d/comparison.csv")
        .into_iter()
        .filter(|r| r["n0"] == "5000")
        .collect();
    assert!(!rows.is_empty());
    let (mut lo, mut hi) = (f64::MAX, 0f64);
    for r in &rows {
        let ratio = num(r, "ratio");
        match r["criterion"].as_str() {
            "equal-number" | "equal-length" => {
                assert!((ratio - 1.0).abs() < 0.10, "{}: {ratio}", r["scene"])
            }
            _ => {
                lo = lo.min(ratio);
                hi = hi.max(ratio);
            }
        }
        assert_eq!(r["verdict"], "physical", "{}", r["scene"]);
    }
    let said = format!("({lo:.2}–{hi:.2} of the study's)");
    assert!(prose.contains(&said), "{said}");
}

/// docs/results/study/README.md: what the text says of the first N0 =
/// 10000 rows (I = 5, equal number and length), from comparison.csv: each
/// row's ratio to the study, its verdict, and the equal-number η from
/// N0 = 5000 to 10000 beside the study's.
#[test]
fn the_n10000_catalogue_reading_is_its_rows() {
    let text = study_text_from("## The pseudo-3D catalogue on the study's set-up");
    let prose = text.split_whitespace().collect::<Vec<_>>().join(" ");
    let rows = table("docs/results/study/pseudo3d/comparison.csv");
    let row = |scene: &str| {
        rows.iter()
            .find(|r| r["scene"] == scene)
            .unwrap_or_else(|| panic!("{scene} not in comparison.csv"))
    };
    let (number, length) = (
        row("pseudo3d-n10000-i5-equal-number"),
        row("pseudo3d-n10000-i5-equal-length"),
    );
    let said = format!(
        "equal number {:.2} and equal length {:.2} of the study's, both physical",
        num(number, "ratio"),
        num(length, "ratio")
    );
    assert!(prose.contains(&said), "{said}");
    assert!(number["verdict"] == "physical" && length["verdict"] == "physical");
    let (surface, volume) = (
        row("pseudo3d-n10000-i5-equal-surface"),
        row("pseudo3d-n10000-i5-equal-volume"),
    );
    let said = format!(
        "Equal surface {:.2} and equal volume {:.2} of the study's, both physical",
        num(surface, "ratio"),
        num(volume, "ratio")
    );
    assert!(prose.contains(&said), "{said}");
    assert!(surface["verdict"] == "physical" && volume["verdict"] == "physical");
    let block = [number, length, surface, volume];
    let (lo, hi) = printed_range(block.iter().map(|r| num(r, "eta_ls_per_s")), 0);
    let (slo, shi) = printed_range(block.iter().map(|r| num(r, "eta_study_per_s")), 0);
    let said = format!(
        "the block's η spans {lo}–{hi} 1/s from equal volume to equal number where the study's rises {slo} → {shi} from equal number to equal volume"
    );
    assert!(prose.contains(&said), "{said}");
    let (n10, l10) = (
        row("pseudo3d-n10000-i10-equal-number"),
        row("pseudo3d-n10000-i10-equal-length"),
    );
    let said = format!(
        "{:.2} and {:.2} of the study's, both off-theory by the kinetic test",
        num(n10, "ratio"),
        num(l10, "ratio")
    );
    assert!(prose.contains(&said), "{said}");
    assert!(n10["verdict"] == "off-theory" && l10["verdict"] == "off-theory");
    let said = format!(
        "their η {:.0} and {:.0} 1/s where the study's rises {:.0} → {:.0}",
        num(n10, "eta_ls_per_s"),
        num(l10, "eta_ls_per_s"),
        num(n10, "eta_study_per_s"),
        num(l10, "eta_study_per_s")
    );
    assert!(prose.contains(&said), "{said}");
    let (s10, v10) = (
        row("pseudo3d-n10000-i10-equal-surface"),
        row("pseudo3d-n10000-i10-equal-volume"),
    );
    let said = format!(
        "equal surface {:.2} and equal volume {:.2} of the study's, both physical",
        num(s10, "ratio"),
        num(v10, "ratio")
    );
    assert!(prose.contains(&said), "{said}");
    assert!(s10["verdict"] == "physical" && v10["verdict"] == "physical");
    // "volume < surface < number < length"
    let eta = |r: &BTreeMap<String, String>| num(r, "eta_ls_per_s");
    assert!(eta(v10) < eta(s10) && eta(s10) < eta(n10) && eta(n10) < eta(l10));
    // the spans' ends are the criteria the text names
    assert!(
        block
            .iter()
            .all(|r| eta(volume) <= eta(r) && eta(r) <= eta(number))
    );
    let before = row("pseudo3d-n5000-i5-equal-number");
    let said = format!(
        "(η {:.0} → {:.0} 1/s against its {:.0} → {:.0})",
        num(before, "eta_ls_per_s"),
        num(number, "eta_ls_per_s"),
        num(before, "eta_study_per_s"),
        num(number, "eta_study_per_s")
    );
    assert!(prose.contains(&said), "{said}");
    // the I = 15 block: its ratios, η beside the study's, verdicts, order
    let i15 = ["number", "length", "surface", "volume"]
        .map(|c| row(&format!("pseudo3d-n10000-i15-equal-{c}")));
    let [n15, l15, s15, v15] = i15;
    for said in [
        format!(
            "equal number {:.2} and equal length {:.2} of the study's, both off-theory by the kinetic test: η {:.0} and {:.0} 1/s where the study's is {:.0} and {:.0}",
            num(n15, "ratio"),
            num(l15, "ratio"),
            eta(n15),
            eta(l15),
            num(n15, "eta_study_per_s"),
            num(l15, "eta_study_per_s")
        ),
        format!(
            "Equal surface {:.2} and equal volume {:.2} of the study's, off-theory too (η {:.0} and {:.0} 1/s against {:.0} and {:.0})",
            num(s15, "ratio"),
            num(v15, "ratio"),
            eta(s15),
            eta(v15),
            num(s15, "eta_study_per_s"),
            num(v15, "eta_study_per_s")
        ),
    ] {
        assert!(prose.contains(&said), "{said}");
    }
    assert!(i15.iter().all(|r| r["verdict"] == "off-theory"));
    // "volume < number < surface < length", 2 of 6 pairs as the study's
    assert!(eta(v15) < eta(n15) && eta(n15) < eta(s15) && eta(s15) < eta(l15));
    let agree = (0..4)
        .flat_map(|i| (i + 1..4).map(move |j| (i, j)))
        .filter(|&(i, j)| {
            (eta(i15[i]) < eta(i15[j]))
                == (num(i15[i], "eta_study_per_s") < num(i15[j], "eta_study_per_s"))
        })
        .count();
    assert_eq!(agree, 2);
    assert!(prose.contains("length, agrees with the study's in 2 of 6 pairs"));
}

/// The well-mixed policies table (docs/results/policies) is its
/// `policies.json`: each run's row prints its events in millions and CPU
/// time to two decimals, its L1 distances to three and μ0, μ2 at 30 s as
/// the text rounds them; the bursts row stands for its three runs.
#[test]
fn the_policies_table_is_its_json() {
    let text = std::fs::read_to_string(repo().join("docs/results/policies/README.md")).unwrap();
    let json =
        std::fs::read_to_string(repo().join("docs/results/policies/well-mixed/policies.json"))
            .unwrap();
    let rows: Vec<serde_json::Value> = serde_json::from_str(&json).unwrap();
    assert_eq!(rows.len(), 8);
    let line = |start: &str| -> String {
        text.lines()
            .find(|l| l.starts_with(start))
            .unwrap_or_else(|| panic!("no table row {start:?}"))
            .to_string()
    };
    let pct = |x: f64, d: usize| format!("{:+.d$} %", 100.0 * x).replace('-', "−");
    for r in &rows {
        let label = r["label"].as_str().unwrap();
        let row = if label.starts_with("bursts") {
            line("| bursts ±20, ±10, ±5 %")
        } else {
            line(&format!("| {label} |"))
        };
        let events = format!("{:.2}", r["micro_events"].as_f64().unwrap() / 1e6);
        let l1: Vec<String> = r["errors"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| format!("{:.3}", e["l1_over_poisson"].as_f64().unwrap()))
            .collect();
        let last = r["errors"].as_array().unwrap().last().unwrap();
        let mu0 = pct(last["rel_diff_mu0"].as_f64().unwrap(), 2);
        let mu2 = pct(last["rel_diff_mu2"].as_f64().unwrap(), 1);
        assert!(
            row.contains(&format!("| {events} |")),
            "{label}: events {events} in {row}"
        );
        assert!(
            row.contains(&mu0) && row.contains(&mu2),
            "{label}: {mu0}, {mu2} in {row}"
        );
        let cpu = r["micro_cpu_s"].as_f64().unwrap();
        assert!(row.contains(&l1.join(", ")), "{label}: {l1:?} in {row}");
        if label.starts_with("bursts") {
            // the three bursts runs: one row, their CPU times as a range
            let (lo, hi) = printed_range(
                rows.iter()
                    .filter(|r| r["label"].as_str().unwrap().starts_with("bursts"))
                    .map(|r| r["micro_cpu_s"].as_f64().unwrap()),
                2,
            );
            assert!(
                row.contains(&format!("| {lo}–{hi} |")),
                "{label}: CPU {lo}–{hi} in {row}"
            );
        } else {
            assert!(
                row.contains(&format!("| {cpu:.2} |")),
                "{label}: CPU {cpu:.2} in {row}"
            );
        }
    }
}

/// docs/results/kernels: each run's row of the distance table prints its
/// feeds' L1 distances at 10, 20 and 30 s from `refeed.json` (two
/// decimals), and its row at 30 s μ0, μ2, class 1 and class 10; the text's
/// per-pair figures at 30 s are the table's.
#[test]
fn the_kernel_tables_are_their_refeeds() {
    let text = std::fs::read_to_string(repo().join("docs/results/kernels/README.md")).unwrap();
    let runs = [
        ("p3d-equal-number", "pseudo-3D, equal number"),
        ("p3d-equal-volume", "pseudo-3D, equal volume"),
        ("p3d-lognormal", "pseudo-3D, log-normal"),
        ("3d-equal-number", "3D (2.5 mm), equal number"),
        ("3d-equal-volume", "3D (2.5 mm), equal volume"),
    ];
    let feeds = [
        "shear:constant",
        "shear:power-law",
        "shear:per-pair",
        "shear:auto",
        "auto:constant",
    ];
    let prose = text.split_whitespace().collect::<Vec<_>>().join(" ");
    let mut per_pair_30 = Vec::new();
    for (dir, name) in runs {
        let json =
            std::fs::read_to_string(repo().join(format!("docs/results/kernels/{dir}/refeed.json")))
                .unwrap();
        let all: serde_json::Value = serde_json::from_str(&json).unwrap();
        let rows = all["feeds"].as_array().unwrap();
        let at = |feed: &str, t: f64| -> serde_json::Value {
            let r = rows.iter().find(|r| r["feed"] == feed).unwrap();
            r["windows"]
                .as_array()
                .unwrap()
                .iter()
                .find(|p| p["t_s"].as_f64().unwrap() == t)
                .unwrap()
                .clone()
        };
        let f = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap();
        let cells: Vec<String> = feeds
            .iter()
            .map(|feed| {
                [10.0, 20.0, 30.0]
                    .map(|t| format!("{:.2}", f(&at(feed, t), "l1_over_poisson")))
                    .join(", ")
            })
            .collect();
        let row = format!("| {name} | {} |", cells.join(" | "));
        assert!(text.contains(&row), "{row}");
        let pct = |x: f64, d: usize| format!("{:+.d$} %", 100.0 * x).replace('-', "−");
        let end: Vec<serde_json::Value> = feeds[..3].iter().map(|feed| at(feed, 30.0)).collect();
        let list = |k: &str, show: &dyn Fn(f64) -> String| {
            end.iter()
                .map(|p| show(f(p, k)))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let whole = |x: f64| format!("{x:.0}");
        let row = format!(
            "| {name} | {} | {} | {:.0}; {} | {:.0}; {} |",
            list("rel_diff_mu0", &|x| pct(x, 2)),
            list("rel_diff_mu2", &|x| pct(x, 1)),
            f(&end[0], "class1_dpm"),
            list("class1_pbe", &whole),
            f(&end[0], "class10_dpm"),
            list("class10_pbe", &whole)
        );
        assert!(text.contains(&row), "{row}");
        per_pair_30.push(f(&end[2], "l1_over_poisson"));
    }
    // "within 1.5 Poisson units per class … in four of the five beds"
    assert_eq!(
        per_pair_30.iter().filter(|&&x| x <= 1.5).count(),
        4,
        "{per_pair_30:?}"
    );
    assert!(prose.contains("in four of the five beds (1.40, 0.94, 0.37, 1.25)"));
}

/// ln η = c + a ln N0 + b ln I by least squares over (N0, I, η): (a, b),
/// as `scripts/study-compare`'s fit over rows where both N0 and I vary.
fn power_fit(points: &[(f64, f64, f64)]) -> (f64, f64) {
    // normal equations of the three columns 1, ln N0, ln I
    let mut m = [[0.0f64; 4]; 3];
    for &(n0, classes, eta) in points {
        let x = [1.0, n0.ln(), classes.ln(), eta.ln()];
        for (row, xr) in m.iter_mut().zip(x) {
            for (cell, xc) in row.iter_mut().zip(x) {
                *cell += xr * xc;
            }
        }
    }
    // Gauss–Jordan on the augmented rows
    for p in 0..3 {
        let pivot = m[p];
        for (r, row) in m.iter_mut().enumerate() {
            if r != p {
                let f = row[p] / pivot[p];
                for (cell, pc) in row.iter_mut().zip(pivot) {
                    *cell -= f * pc;
                }
            }
        }
    }
    (m[1][3] / m[1][1], m[2][3] / m[2][2])
}

/// docs/results/study/README.md, "What still disagrees": the N0
/// exponents of η, of η at kinetic theory's rate (η over counted/Enskog)
/// and of the study's, each over the criteria; the range of the
/// counted/Enskog ratio; and the spreads across the criteria of the
/// blocks that are whole: all from comparison.csv and eta-table.csv.
#[test]
fn what_still_disagrees_is_its_rows() {
    let text = study_text_from("### What still disagrees");
    let prose = text.split_whitespace().collect::<Vec<_>>().join(" ");
    let rows = table("docs/results/study/pseudo3d/comparison.csv");
    let etas = table("docs/results/study/pseudo3d/eta-table.csv");
    let mut ratio_range = (f64::INFINITY, 0f64);
    for r in &rows {
        let e = etas
            .iter()
            .find(|e| e["scene"] == r["scene"])
            .unwrap_or_else(|| panic!("{} not in eta-table.csv", r["scene"]));
        let ratio = num(e, "counted_over_enskog");
        let kinetic = num(r, "eta_ls_per_s") / ratio;
        assert!(
            // comparison.csv's η is rounded to 0.01 1/s
            (num(r, "eta_kinetic_per_s") - kinetic).abs() < 2e-4 * kinetic,
            "{}: {} against {kinetic}",
            r["scene"],
            r["eta_kinetic_per_s"]
        );
        ratio_range = (ratio_range.0.min(ratio), ratio_range.1.max(ratio));
    }
    let exponents = |key: &str| {
        printed_range(
            MAIN.iter().map(|c| {
                let pts: Vec<(f64, f64, f64)> = rows
                    .iter()
                    .filter(|r| r["criterion"] == *c)
                    .map(|r| (num(r, "n0"), num(r, "classes"), num(r, key)))
                    .collect();
                power_fit(&pts).0
            }),
            2,
        )
    };
    let (a_lo, a_hi) = exponents("eta_ls_per_s");
    let (s_lo, s_hi) = exponents("eta_study_per_s");
    let (k_lo, k_hi) = exponents("eta_kinetic_per_s");
    for said in [
        format!("the project's a = {a_lo}–{a_hi} against the study's {s_lo}–{s_hi}"),
        format!("the same beds give a = {k_lo}–{k_hi}"),
        format!(
            "counted/Enskog {:.2} in the smallest beds, N0 = 5000, I = 5, to {:.2} in the largest so far",
            ratio_range.0, ratio_range.1
        ),
    ] {
        assert!(prose.contains(&said), "{said}");
    }
    // the spreads of the whole blocks
    let mut blocks: BTreeMap<(String, String), Vec<&BTreeMap<String, String>>> = BTreeMap::new();
    for r in &rows {
        blocks
            .entry((r["n0"].clone(), r["classes"].clone()))
            .or_default()
            .push(r);
    }
    let whole: Vec<_> = blocks.values().filter(|b| b.len() == 4).collect();
    assert!(whole.len() >= 5, "{} whole blocks", whole.len());
    let spreads = |key: &str| {
        printed_range(
            whole.iter().map(|b| {
                let v: Vec<f64> = b.iter().map(|r| num(r, key)).collect();
                v.iter().cloned().fold(0.0, f64::max) / v.iter().cloned().fold(f64::MAX, f64::min)
            }),
            2,
        )
    };
    let (e_lo, e_hi) = spreads("eta_ls_per_s");
    let (k_lo, k_hi) = spreads("eta_kinetic_per_s");
    let (s_lo, s_hi) = spreads("eta_study_per_s");
    for said in [
        format!("η spreads by a factor {e_lo}–{e_hi} (max/min over the four criteria)"),
        format!("the study's spreads by {s_lo}–{s_hi} the other way"),
        format!("flat across the criteria ({k_lo}–{k_hi})"),
    ] {
        assert!(prose.contains(&said), "{said}");
    }
    // the study's rises from equal number to equal volume in every block
    for b in &whole {
        let study = |c: &str| {
            num(
                b.iter().find(|r| r["criterion"] == c).unwrap(),
                "eta_study_per_s",
            )
        };
        assert!(study("equal-number") < study("equal-volume"));
    }
}
