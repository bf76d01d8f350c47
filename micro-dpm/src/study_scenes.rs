//! The study's scenes as TOML files (docs/model.md §4): in the pseudo-3D bed
//! every (N0, classes, criterion) start of `scenes/data/initial_psd.csv`,
//! the set-up screen's variants, the diameter series, the shifted-volume
//! series, the log-normal start and the aggregation runs; in the 3D bed
//! (1 mm, and its 2.5 mm variant) the N0 = 15000 starts and their
//! aggregation runs.
//! `micro-dpm scenes --out scenes` writes them; a test checks that the
//! committed files are what this module makes.

/// The study's table of initial class numbers (its columns: `n0`, `classes`,
/// `criterion` 1–4, `counts` class 1 first, `note` where the study's row is off).
pub const INITIAL_PSD_CSV: &str = include_str!("../../scenes/data/initial_psd.csv");

/// The four criteria: N_i ∝ i^(−k/3), k = 0..3 (docs/model.md §4).
pub const CRITERIA: [&str; 4] = [
    "equal-number",
    "equal-length",
    "equal-surface",
    "equal-volume",
];

pub use schemas::criteria::{criterion_counts, largest_remainder};

/// One row of the study's table.
#[derive(Debug, Clone, PartialEq)]
pub struct StudyRow {
    pub n0: u64,
    pub classes: usize,
    pub criterion: u32,
    pub counts: Vec<u64>,
    pub note: String,
}

/// The rows of [`INITIAL_PSD_CSV`].
pub fn study_rows() -> Vec<StudyRow> {
    INITIAL_PSD_CSV
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.splitn(5, ',').collect();
            StudyRow {
                n0: f[0].parse().expect("n0"),
                classes: f[1].parse().expect("classes"),
                criterion: f[2].parse().expect("criterion"),
                counts: f[3].split(';').map(|c| c.parse().expect("count")).collect(),
                note: f.get(4).unwrap_or(&"").trim().to_owned(),
            }
        })
        .collect()
}

struct Run<'a> {
    name: String,
    comment: String,
    counts: Vec<u64>,
    /// The criterion the counts follow exactly, written into the scene so
    /// that the parser checks them.
    criterion: Option<&'static str>,
    statistics_from_s: f64,
    aggregation_from_s: f64,
    end_s: f64,
    aggregation_probability: f64,
    contact: (&'a str, f64, f64, f64),
    bed: Geometry,
    /// `bed.drag`: the study's code used Beetstra's polydisperse drag (its
    /// chapter 3); `ergun-wen-yu` stays as a named variant.
    drag: &'static str,
    /// `contact.wall`: elastic, specular walls (the study's §3.1, the
    /// scenes') or the particle–particle parameters (its §3.4.1, the
    /// screen's variants).
    walls: &'static str,
    /// The TC model's contact duration `contact.tc_s`, with freezing (not
    /// in the study: they keep hard spheres out of an inelastic collapse):
    /// [`TC_S`] in the scenes, other values and 0 (no remedies, no
    /// freezing) in named variants.
    tc_s: f64,
    /// What the coupler feeds, where not the study's kernel (K0 times the
    /// shear kernel): a named variant of an aggregation run.
    feed: Feed,
    /// Added to the scenes' seed: another trajectory of the same scene
    /// (the DPM's seed-to-seed scatter).
    seed_offset: u64,
    /// `particles.smallest_diameter_m` in place of the bed's (the
    /// diameter series).
    d0_m: Option<String>,
    /// `bed.snapshot_every_s`: the aggregation runs, which users record
    /// and open in Foxglove, write [`SNAPSHOT_EVERY_S`]; the statistics
    /// runs (the catalogue's rows, never recorded) none.
    snapshot_every_s: f64,
}

/// The aggregation runs' particle snapshots, s: ten a simulated second,
/// enough for Foxglove to play the bed smoothly at 1×. Each is ~150 kB of
/// the recording (15000 points and the gas grid, compressed), ~46 MB over
/// a 30 s run; nine in 0.4 s of the N0 = 15000 bed changed its wall time
/// by less than the run-to-run noise.
const SNAPSHOT_EVERY_S: f64 = 0.1;

/// The scenes' seed.
const SEED: u64 = 20261212;

/// The coupler's feed of an aggregation run.
#[derive(Clone, Copy, PartialEq)]
enum Feed {
    /// The study's: K0 times the shear kernel (the scene says nothing).
    Study,
    /// `coupler.k0_size = "power-law"`: the efficiency by merged size.
    SizeLaw,
    /// `coupler.k0_size = "auto"`: the efficiency chosen each window by
    /// AICc (one K0, by merged size, or per class pair) with the shear
    /// kernel (an automatic collision shape feeds one efficiency for every
    /// pair, which the per-pair efficiency would not be).
    Auto,
}

/// The scenes' TC contact duration, s.
const TC_S: f64 = 1.0e-5;

/// The study's drag.
const BEETSTRA: &str = "beetstra";

/// Which of the study's beds a scene runs in.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Geometry {
    /// 10 × 1 × 30 cm, gas in 2D on 20 × 60 cells of 5 mm, d0 = 1 mm.
    Pseudo3d,
    /// The study's §5.4 bed as its text gives it: 10 × 5 × 60 cm (width ×
    /// depth × height), d0 = 1 mm; gas in 3D on 10 × 5 × 60 cells of 1 cm
    /// (the study gives no grid: ten smallest diameters, the grid of the
    /// 2.5 mm variant, so that the two differ in the particles only).
    Bed3d,
    /// The §5.4 bed with d0 = 2.5 mm, a variant (`-d2.5mm`): the diameter
    /// the solids volumes of the study's 3D table fit (3.68e-4 m³ for N0 =
    /// 15000, I = 5, equal number), which no line of its text gives. At
    /// 2.4 m/s it is barely above minimum fluidization.
    Bed3dVolumes,
    /// The parameter appendix's 3D bed, a variant: 10 × 10 × 30 cm, gas on
    /// 15 × 15 × 45 cells of 6.7 mm, d0 = 1.8 mm (its volumes do not match
    /// the 3D table).
    Bed3dAppendix,
}

impl Geometry {
    /// The `model`, `smallest_diameter_m` and the `[bed]` geometry lines.
    fn tables(self) -> (&'static str, &'static str, &'static str) {
        match self {
            Geometry::Pseudo3d => (
                "pseudo3d-bed",
                "1.0e-3",
                "width_m = 0.10\nheight_m = 0.30\ndepth_m = 0.01\ncells_x = 20\ncells_z = 60",
            ),
            Geometry::Bed3d => (
                "bed3d",
                "1.0e-3",
                "width_m = 0.10\nheight_m = 0.60\ndepth_m = 0.05\ncells_x = 10\ncells_y = 5\ncells_z = 60",
            ),
            Geometry::Bed3dVolumes => (
                "bed3d",
                "2.5e-3",
                "width_m = 0.10\nheight_m = 0.60\ndepth_m = 0.05\ncells_x = 10\ncells_y = 5\ncells_z = 60",
            ),
            Geometry::Bed3dAppendix => (
                "bed3d",
                "1.8e-3",
                "width_m = 0.10\nheight_m = 0.30\ndepth_m = 0.10\ncells_x = 15\ncells_y = 15\ncells_z = 45",
            ),
        }
    }
}

/// A contact parameter set: where it comes from, e, μ_f, β0.
type ContactSet = (&'static str, f64, f64, f64);

const TEXT_CONTACT: ContactSet = ("the study's text", 0.97, 0.3, 0.1);
const TABLE_CONTACT: ContactSet = (
    "the study's parameter table (e, friction; its spring constant 5e5 N/m is for a soft-sphere model and unused here; β0 from the text)",
    0.98,
    0.09,
    0.1,
);

/// The study scenes' walls: elastic, specular (the study's own model states
/// it twice, §3.1 and §3.3.1; the set-up screen measured the other reading,
/// the particle parameters of §3.4.1's quoted passage, within a few per cent
/// of it with the table's contact, so its tables do not choose: the text
/// does). docs/results/study, "The set-up screen".
const DEFAULT_WALLS: &str = "elastic";

/// The study scenes' contact set: the study's parameter table, which its
/// tables fit (scale and N0 slope) where §3.4.1's does not.
const DEFAULT_CONTACT: ContactSet = TABLE_CONTACT;

/// The set-up screen's four set-ups of a start, each named in full so that
/// the screen stays what it measured whatever the scenes' default: (name
/// suffix, what it is, `contact.wall`, contact parameters).
const SCREEN_SETUPS: [(&str, &str, &str, ContactSet); 4] = [
    (
        "particle-walls-text-contact",
        "walls with the particle parameters and the contact parameters of the study's §3.4.1 (the scenes' set-up before the screen)",
        "particle",
        TEXT_CONTACT,
    ),
    (
        "elastic-walls-text-contact",
        "elastic, specular walls (the study's §3.1) and the contact parameters of its §3.4.1",
        "elastic",
        TEXT_CONTACT,
    ),
    (
        "particle-walls-table-contact",
        "walls with the particle parameters (the study's §3.4.1) and the contact parameters of its table",
        "particle",
        TABLE_CONTACT,
    ),
    (
        "elastic-walls-table-contact",
        "elastic, specular walls (the study's §3.1) and the contact parameters of its table (the study scenes' set-up)",
        "elastic",
        TABLE_CONTACT,
    ),
];

fn render(r: &Run) -> String {
    let counts = r
        .counts
        .iter()
        .map(|c| c.to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let (model, d0, geometry) = r.bed.tables();
    let d0 = r.d0_m.as_deref().unwrap_or(d0);
    format!(
        "# {comment}
# Generated by `micro-dpm scenes --out scenes` (micro-dpm/src/study_scenes.rs);
# bed, gas and particles: the study's parameter table (docs/model.md §4).

[scene]
name = \"{name}\"
model = \"{model}\"
seed = {seed}

[time]
end_s = {end:?}
window_s = 1.0
statistics_from_s = {stats:?}
aggregation_from_s = {agg:?}

[particles]
smallest_diameter_m = {d0}
density_kg_m3 = 2500.0
initial_counts = [{counts}]{criterion}

[bed]
{geometry}
inflow_m_s = 2.4
flow_step_s = 1.0e-4
drag = \"{drag}\"
gas_viscosity_pa_s = 1.82e-5
gas_density_kg_m3 = 1.21
aggregation_probability = {p:?}{snapshots}

# contact: {cname}
[contact]
restitution = {e:?}
friction = {mu:?}
tangential_restitution = {b0:?}{walls}
{remedies}

[macro]
method = \"exact-discrete\"
{coupler}",
        comment = r.comment,
        coupler = match r.feed {
            Feed::Study => "",
            Feed::SizeLaw => {
                "
# the coupler feeds an efficiency falling with the merged volume, K0 (v/V0)^-α,
# α fitted each window (not in the study: docs/model.md §2.5)
[coupler]
k0_size = \"power-law\"
"
            }
            Feed::Auto => {
                "
# the coupler chooses the efficiency it feeds with the shear kernel each window
# by AICc: one K0, K0 by merged size, or per class pair (not in the study:
# docs/model.md §2.7)
[coupler]
k0_size = \"auto\"
"
            }
        },
        seed = SEED + r.seed_offset,
        name = r.name,
        criterion = r
            .criterion
            .map_or(String::new(), |c| format!("\ncriterion = \"{c}\"")),
        end = r.end_s,
        stats = r.statistics_from_s,
        agg = r.aggregation_from_s,
        p = r.aggregation_probability,
        snapshots = if r.snapshot_every_s > 0.0 {
            format!(
                "\n# particle snapshots for Foxglove (~150 kB each in the recording)\nsnapshot_every_s = {:?}",
                r.snapshot_every_s
            )
        } else {
            String::new()
        },
        drag = r.drag,
        cname = r.contact.0,
        e = r.contact.1,
        mu = r.contact.2,
        b0 = r.contact.3,
        walls = if r.walls == "particle" {
            "\n# walls: the particle parameters (the study's §3.4.1, a passage it quotes from the earlier study)\nwall = \"particle\"".to_owned()
        } else {
            format!(
                "\n# walls: {} (the study's §3.1 and §3.3.1)\nwall = \"{}\"",
                r.walls, r.walls
            )
        },
        remedies = if r.tc_s == TC_S {
            "# the TC model keeps dense, dissipative regions from an inelastic collapse;
# freezing keeps a jammed packing from colliding without end in one step
tc_s = 1.0e-5
freeze_after_collisions = 50"
                .to_owned()
        } else if r.tc_s > 0.0 {
            format!(
                "# the TC model with a contact duration of {:.0e} s in place of the scenes' 1e-5 s;
# freezing as in the scenes
tc_s = {:.1e}
freeze_after_collisions = 50",
                r.tc_s, r.tc_s
            )
        } else {
            "# no TC model and no freezing (neither is in the study)
tc_s = 0.0
freeze_after_collisions = 0"
                .to_owned()
        },
    )
}

/// A collision-statistics run of the study's protocol (statistics over
/// 5–15 s, no aggregation) with the study scenes' settings: the contact
/// parameters of the study's table, Beetstra's drag, elastic walls, the TC
/// model at [`TC_S`]. Variants change fields of it.
fn statistics_run(
    name: String,
    comment: String,
    counts: Vec<u64>,
    criterion: Option<&'static str>,
    bed: Geometry,
) -> Run<'static> {
    Run {
        name,
        comment,
        counts,
        criterion,
        statistics_from_s: 5.0,
        aggregation_from_s: 15.0,
        end_s: 15.0,
        aggregation_probability: 0.0,
        contact: DEFAULT_CONTACT,
        bed,
        drag: BEETSTRA,
        walls: DEFAULT_WALLS,
        tc_s: TC_S,
        feed: Feed::Study,
        seed_offset: 0,
        d0_m: None,
        snapshot_every_s: 0.0,
    }
}

/// The base scene of the drag and remedy variants: N0 = 15000, 10 classes,
/// equal number, pseudo-3D, on the set-up those runs were made with
/// (walls with the particle parameters, the contact of the study's
/// §3.4.1: the screen's `-particle-walls-text-contact`), so that each
/// differs from that row in the one thing `what` says.
fn base_variant(suffix: &str, what: &str) -> Run<'static> {
    Run {
        walls: "particle",
        contact: TEXT_CONTACT,
        ..statistics_run(
            format!("pseudo3d-n15000-i10-equal-number-{suffix}"),
            format!(
                "Collision statistics, pseudo-3D bed, N0 = 15000, 10 classes, equal number, walls with the particle parameters and the contact of the study's §3.4.1 (as pseudo3d-n15000-i10-equal-number-particle-walls-text-contact), {what}."
            ),
            criterion_counts(15000, 10, 0),
            Some("equal-number"),
            Geometry::Pseudo3d,
        )
    }
}

/// Every scene file: (file name, text).
pub fn scene_files() -> Vec<(String, String)> {
    let mut runs = Vec::new();
    for row in study_rows() {
        let criterion = CRITERIA[(row.criterion - 1) as usize];
        let generated = criterion_counts(row.n0, row.classes, row.criterion - 1);
        let (counts, origin) = if row.note.is_empty() {
            (row.counts.clone(), "the study's table".to_owned())
        } else {
            (
                generated,
                format!(
                    "N_i ∝ i^(-{}/3) by largest remainder: the study's row is off ({})",
                    row.criterion - 1,
                    row.note
                ),
            )
        };
        let follows = counts == criterion_counts(row.n0, row.classes, row.criterion - 1);
        runs.push(statistics_run(
            format!("pseudo3d-n{}-i{}-{criterion}", row.n0, row.classes),
            format!(
                "Collision statistics, pseudo-3D bed: N0 = {}, {} classes, {} (criterion {}); counts from {origin}.",
                row.n0,
                row.classes,
                criterion.replace('-', " "),
                row.criterion
            ),
            counts,
            follows.then_some(criterion),
            Geometry::Pseudo3d,
        ));
    }
    // the set-up screen (docs/results/study/setup-screen): the study's two
    // wall statements × its two contact sets, on the corners N0 = 5000 and
    // 15000 × equal number and equal volume at 10 classes, each set-up
    // named in full (one of them is the scenes' default: the same bed as
    // the catalogue's row but for its name and comment)
    for n0 in [5000u64, 15000] {
        for criterion in ["equal-number", "equal-volume"] {
            // the catalogue row's start (the study's own rounding), so that
            // only the walls and the contact differ
            let base = format!("pseudo3d-n{n0}-i10-{criterion}");
            let (counts, follows) = runs
                .iter()
                .find(|r| r.name == base)
                .map(|r| (r.counts.clone(), r.criterion))
                .expect("the catalogue's row of every screen corner");
            for (suffix, what, walls, contact) in SCREEN_SETUPS {
                runs.push(Run {
                    walls,
                    contact,
                    ..statistics_run(
                        format!("{base}-{suffix}"),
                        format!(
                            "Set-up screen, pseudo-3D bed: N0 = {n0}, 10 classes, {}, with {what}.",
                            criterion.replace('-', " ")
                        ),
                        counts.clone(),
                        follows,
                        Geometry::Pseudo3d,
                    )
                });
            }
        }
    }
    // the drag the scenes used before (Ergun below ε = 0.8, Wen & Yu above)
    runs.push(Run {
        drag: "ergun-wen-yu",
        ..base_variant(
            "ergun",
            "with the Ergun / Wen–Yu drag in place of the study's Beetstra drag",
        )
    });
    // the scene without the collapse remedies, against the base scene
    runs.push(Run {
        tc_s: 0.0,
        ..base_variant(
            "no-remedies",
            "without the TC model and freezing (neither is in the study)",
        )
    });
    // does η move with the remedy's parameter? a decade either side
    runs.push(Run {
        tc_s: 1.0e-4,
        ..base_variant(
            "tc1e-4",
            "with the TC model's contact duration ten times the scenes' (1e-4 s)",
        )
    });
    runs.push(Run {
        tc_s: 1.0e-6,
        ..base_variant(
            "tc1e-6",
            "with the TC model's contact duration a tenth of the scenes' (1e-6 s)",
        )
    });
    // shifted-volume series: classes s+1..s+5, equal number, N0 = 5000
    for shift in 0..5usize {
        let mut counts = vec![0u64; shift];
        counts.extend(criterion_counts(5000, 5, 0));
        runs.push(statistics_run(
            format!("pseudo3d-n5000-i5-equal-number-shift{shift}"),
            format!(
                "Shifted-volume series: N0 = 5000 in 5 classes of equal number, volumes {}V0..{}V0 (the total particle volume grows with the shift).",
                shift + 1,
                shift + 5
            ),
            counts,
            None,
            Geometry::Pseudo3d,
        ));
    }
    // the diameter series (the study's Table 5.7, as its §5.3 says: "the
    // same initial particle size distribution for all cases, but we
    // increase the particle diameter"): N0 = 10000, 5 classes, equal
    // volume, d0 = 1.2 … 2.0 mm (1.0 mm is the catalogue's own row)
    let base = runs
        .iter()
        .find(|r| r.name == "pseudo3d-n10000-i5-equal-volume")
        .map(|r| (r.counts.clone(), r.criterion))
        .expect("the catalogue's row of the diameter series");
    for d0_mm in ["1.2", "1.4", "1.6", "1.8", "2.0"] {
        runs.push(Run {
            d0_m: Some(format!("{d0_mm}e-3")),
            ..statistics_run(
                format!("pseudo3d-n10000-i5-equal-volume-d{d0_mm}mm"),
                format!(
                    "Diameter series (the study's Table 5.7, as its §5.3 runs it): pseudo-3D bed, N0 = 10000, 5 classes, equal volume, smallest diameter {d0_mm} mm (the series' 1.0 mm row is pseudo3d-n10000-i5-equal-volume)."
                ),
                base.0.clone(),
                base.1,
                Geometry::Pseudo3d,
            )
        });
    }
    // the log-normal start over 14 classes
    runs.push(statistics_run(
        "pseudo3d-n15000-i14-lognormal".into(),
        "Log-normal start over 14 classes: N_i ∝ exp(−(ln i − ln 4)²/(2·0.5²))/i, N0 = 15000 (the study gives no parameters; median class 4, σ = 0.5 chosen here).".into(),
        lognormal_counts(15000, 14, 4.0, 0.5),
        None,
        Geometry::Pseudo3d,
    ));
    // aggregation runs: from 3 s to 30 s, p = 0.001
    for (criterion, k) in [("equal-number", 0), ("equal-volume", 3)] {
        runs.push(aggregation_run(Geometry::Pseudo3d, criterion, k));
    }
    // the equal-number run with the efficiency by merged size fed
    runs.push(Run {
        name: "pseudo3d-aggregation-n15000-i10-equal-number-size-law".into(),
        comment: "Aggregation run: N0 = 15000, 10 classes, equal number, as pseudo3d-aggregation-n15000-i10-equal-number, with the efficiency by merged size fed to the PBE (coupler.k0_size = \"power-law\"); p = 0.001 from 3 s to 30 s (docs/model.md §2.5).".into(),
        feed: Feed::SizeLaw,
        ..aggregation_run(Geometry::Pseudo3d, "equal-number", 0)
    });
    // the efficiency chosen online by AICc: both aggregation runs, and the
    // equal-number one with two more seeds (the DPM's seed-to-seed scatter)
    for (criterion, k, seeds) in [("equal-number", 0, 3), ("equal-volume", 3, 1)] {
        for seed_offset in 0..seeds {
            let suffix = if seed_offset == 0 {
                String::new()
            } else {
                format!("-seed{}", seed_offset + 1)
            };
            let base = aggregation_run(Geometry::Pseudo3d, criterion, k);
            runs.push(Run {
                name: format!("{}-auto{suffix}", base.name),
                comment: format!(
                    "Aggregation run: N0 = 15000, 10 classes, {}, as {}{}, with the efficiency the coupler feeds chosen each window by AICc (coupler.k0_size = \"auto\"); p = 0.001 from 3 s to 30 s (docs/model.md §2.5, §2.7).",
                    criterion.replace('-', " "),
                    base.name,
                    if seed_offset == 0 {
                        String::new()
                    } else {
                        format!(", seed {} (scene.seed + {seed_offset})", seed_offset + 1)
                    }
                ),
                feed: Feed::Auto,
                seed_offset,
                ..base
            });
        }
    }
    // and from the log-normal start
    runs.push(Run {
        name: "pseudo3d-aggregation-n15000-i14-lognormal".into(),
        comment: "Aggregation run: N0 = 15000, the log-normal start over 14 classes (median class 4, σ = 0.5, as pseudo3d-n15000-i14-lognormal); random coalescence with p = 0.001 from 3 s to 30 s (docs/model.md §2.5).".into(),
        counts: lognormal_counts(15000, 14, 4.0, 0.5),
        criterion: None,
        ..aggregation_run(Geometry::Pseudo3d, "equal-number", 0)
    });
    // the 3D bed (§5.4, as its text gives it: 1 mm): N0 = 15000, the four
    // criteria, the three class counts; the aggregation runs with equal
    // number and equal volume; the same with 2.5 mm (the diameter its 3D
    // table's volumes fit) as the variant `-d2.5mm`, and the appendix bed
    for (bed, suffix, what) in [
        (
            Geometry::Bed3d,
            "",
            "the study's §5.4 bed as its text gives it, 10 × 5 × 60 cm, d0 = 1 mm, gas in 3D",
        ),
        (
            Geometry::Bed3dVolumes,
            "-d2.5mm",
            "the study's §5.4 bed with d0 = 2.5 mm, the diameter its 3D table's volumes fit (a variant), gas in 3D",
        ),
    ] {
        for (k, criterion) in CRITERIA.iter().copied().enumerate() {
            let k = k as u32;
            for classes in [5, 10, 15] {
                runs.push(statistics_run(
                    format!("bed3d-n15000-i{classes}-{criterion}{suffix}"),
                    format!(
                        "Collision statistics, 3D bed ({what}): N0 = 15000, {classes} classes, {} (criterion {}).",
                        criterion.replace('-', " "),
                        k + 1
                    ),
                    criterion_counts(15000, classes, k),
                    Some(criterion),
                    bed,
                ));
            }
            if matches!(criterion, "equal-number" | "equal-volume") {
                let mut run = aggregation_run(bed, criterion, k);
                run.name.push_str(suffix);
                runs.push(run);
            }
        }
    }
    runs.push(statistics_run(
        "bed3d-appendix-n15000-i10-equal-number".into(),
        "Collision statistics, the parameter appendix's 3D bed (10 × 10 × 30 cm, d0 = 1.8 mm; a variant: its volumes do not match the study's 3D table): N0 = 15000, 10 classes, equal number.".into(),
        criterion_counts(15000, 10, 0),
        Some("equal-number"),
        Geometry::Bed3dAppendix,
    ));
    runs.iter()
        .map(|r| (format!("{}.toml", r.name), render(r)))
        .collect()
}

/// An aggregation run of N0 = 15000 in 10 classes: random coalescence with
/// p = 0.001 from 3 s to 30 s (docs/model.md §2.5).
fn aggregation_run(bed: Geometry, criterion: &'static str, k: u32) -> Run<'static> {
    let (prefix, label, note) = match bed {
        Geometry::Pseudo3d => ("pseudo3d", "", ""),
        Geometry::Bed3d => (
            "bed3d",
            ", 3D bed (the study's §5.4 bed as its text gives it, d0 = 1 mm, gas in 3D)",
            " (the study ends one 3D run at 22 s)",
        ),
        Geometry::Bed3dAppendix => ("bed3d", ", the parameter appendix's 3D bed (a variant)", ""),
        Geometry::Bed3dVolumes => (
            "bed3d",
            ", 3D bed (the study's §5.4 bed with d0 = 2.5 mm, a variant, gas in 3D)",
            " (the study ends one 3D run at 22 s)",
        ),
    };
    Run {
        statistics_from_s: 3.0,
        aggregation_from_s: 3.0,
        end_s: 30.0,
        aggregation_probability: 0.001,
        snapshot_every_s: SNAPSHOT_EVERY_S,
        ..statistics_run(
            format!("{prefix}-aggregation-n15000-i10-{criterion}"),
            format!(
                "Aggregation run{label}: N0 = 15000, 10 classes, {}; random coalescence with p = 0.001 from 3 s to 30 s{note} (docs/model.md §2.5).",
                criterion.replace('-', " ")
            ),
            criterion_counts(15000, 10, k),
            Some(criterion),
            bed,
        )
    }
}

/// A discretised log-normal number distribution over classes 1..=classes.
pub fn lognormal_counts(n0: u64, classes: usize, median: f64, sigma: f64) -> Vec<u64> {
    let w: Vec<f64> = (1..=classes)
        .map(|i| {
            let x = (i as f64).ln() - median.ln();
            (-x * x / (2.0 * sigma * sigma)).exp() / i as f64
        })
        .collect();
    largest_remainder(n0, &w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn largest_remainder_reproduces_the_studys_clean_rows() {
        let mut same = 0;
        for row in study_rows().iter().filter(|r| r.note.is_empty()) {
            let c = criterion_counts(row.n0, row.classes, row.criterion - 1);
            assert_eq!(c.iter().sum::<u64>(), row.n0);
            let off: u64 = c.iter().zip(&row.counts).map(|(a, b)| a.abs_diff(*b)).sum();
            // the study rounds its own way: at most one particle per class apart
            assert!(off <= row.classes as u64, "{row:?} vs {c:?}");
            if off == 0 {
                same += 1;
            }
        }
        assert!(same >= 10, "{same}");
    }

    #[test]
    fn the_flagged_row_is_replaced() {
        let c = criterion_counts(10000, 5, 2);
        assert_eq!(c.iter().sum::<u64>(), 10000);
        assert!((1390..=1396).contains(&c[3]), "{c:?}");
    }
}
