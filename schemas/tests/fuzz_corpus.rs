//! The fuzzers' findings kept as tests that run in CI (the fuzzers need a
//! nightly toolchain and run by hand, see fuzz/): every corpus input and
//! every saved regression goes through the recording reader, `recover`'s
//! salvage and the scene parser, and must give an error or a value, never
//! a panic; then a bounded, seeded mutation run over a real recording
//! does the same, so that a reader change that panics on damaged bytes
//! fails here even without the fuzzer.

use std::path::{Path, PathBuf};

use schemas::reader::{Recording, salvage};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_owned()
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    v.sort();
    v
}

/// What the `recording_reader` target does with one input.
fn read_any(bytes: &[u8]) -> bool {
    let path = Path::new("fuzz.mcap");
    let ok = match Recording::from_bytes(path, bytes) {
        Ok(rec) => {
            let _ = rec.messages(schemas::topics::STATS);
            true
        }
        Err(_) => false,
    };
    // what `recover` reads back: the salvaged bytes must read too
    if let Ok((kept, _)) = salvage(bytes) {
        let _ = Recording::from_bytes(path, &kept);
    }
    ok
}

#[test]
fn every_saved_recording_input_is_an_error_or_a_recording() {
    let mut inputs = files(&repo().join("fuzz/corpus/recording_reader"));
    let regressions = files(&repo().join("schemas/tests/fuzz-regressions"));
    assert!(regressions.len() >= 2, "{regressions:?}");
    inputs.extend(regressions);
    assert!(
        inputs.len() > 100,
        "the corpus is missing: {} files",
        inputs.len()
    );
    for p in &inputs {
        let bytes = std::fs::read(p).unwrap();
        let r = std::panic::catch_unwind(|| read_any(&bytes));
        assert!(r.is_ok(), "{} panicked the reader", p.display());
    }
}

#[test]
fn every_saved_scene_input_is_an_error_or_a_scene() {
    let inputs = files(&repo().join("fuzz/corpus/scene_parser"));
    assert!(
        inputs.len() > 100,
        "the corpus is missing: {} files",
        inputs.len()
    );
    let mut scenes = 0;
    for p in &inputs {
        let bytes = std::fs::read(p).unwrap();
        let r = std::panic::catch_unwind(|| {
            std::str::from_utf8(&bytes)
                .ok()
                .map(|t| schemas::scene::Scene::from_toml("fuzz.toml", t).is_ok())
        });
        match r {
            Ok(Some(true)) => scenes += 1,
            Ok(_) => {}
            Err(_) => panic!("{} panicked the scene parser", p.display()),
        }
    }
    // the corpus holds valid scenes too, so the parser's accepting paths run
    assert!(scenes > 0);
}

/// xorshift64*: a fixed, dependency-free stream for the mutations.
struct Stream(u64);

impl Stream {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// 3000 damaged copies of a real recording (bytes flipped, runs zeroed or
/// set to 0xff, cut short, a stretch repeated): each an error or a
/// recording. The undamaged one reads, so the mutations start from a
/// valid file.
#[test]
fn damaged_recordings_are_errors_not_panics() {
    let inputs = files(&repo().join("fuzz/corpus/recording_reader"));
    let valid: Vec<Vec<u8>> = inputs
        .iter()
        .map(|p| std::fs::read(p).unwrap())
        .filter(|b| b.len() > 200 && read_any(b))
        .take(8)
        .collect();
    assert!(!valid.is_empty(), "no valid recording in the corpus");
    let mut s = Stream(0x9e37_79b9_7f4a_7c15);
    for round in 0..3000 {
        let mut b = valid[round % valid.len()].clone();
        match s.below(5) {
            0 => {
                for _ in 0..1 + s.below(8) {
                    let i = s.below(b.len());
                    b[i] ^= 1 << s.below(8);
                }
            }
            1 => {
                let i = s.below(b.len());
                let n = (1 + s.below(16)).min(b.len() - i);
                b[i..i + n].fill(0);
            }
            2 => {
                let i = s.below(b.len());
                let n = (1 + s.below(16)).min(b.len() - i);
                b[i..i + n].fill(0xff);
            }
            3 => b.truncate(s.below(b.len())),
            _ => {
                let i = s.below(b.len());
                let n = (1 + s.below(64)).min(b.len() - i);
                let stretch = b[i..i + n].to_vec();
                let at = s.below(b.len());
                b.splice(at..at, stretch);
            }
        }
        let r = std::panic::catch_unwind(|| read_any(&b));
        assert!(r.is_ok(), "mutation round {round} panicked the reader");
    }
}
