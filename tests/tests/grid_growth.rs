//! The quickstart scene over many seeds completes every time: its uniform
//! grid grows when volume nears its end (here made far too short, 24
//! cells, so that every seed needs it), and a grown run replays bit for
//! bit. With the shipped 64 cells and no growth, 9 of 60 seeds failed
//! ("volume has left the grid past cell 64"; measured when growth came
//! in, commit 38a9f2e, as README says).

use schemas::messages::PsdSnapshot;
use schemas::reader::Recording;
use schemas::topics::PSD;

mod common;
use common::{repo, scratch};

#[test]
fn quickstart_completes_over_seeds_on_a_grid_that_grows() {
    let dir = scratch("grid-growth");
    let text = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    for seed in 0..12u64 {
        let scene = dir.join(format!("s{seed}.toml"));
        std::fs::write(
            &scene,
            text.replace("seed = 20261212", &format!("seed = {}", 5_000 + seed))
                .replace("cells = 64", "cells = 24"),
        )
        .unwrap();
        let out = dir.join(format!("r{seed}"));
        common::live(&scene, &out, &format!("grow-{}-{seed}", std::process::id()));
        let mcap = out.join("run.mcap");
        let psd: Vec<PsdSnapshot> = Recording::open(&mcap).unwrap().payloads(PSD).unwrap();
        let last = psd.last().unwrap();
        assert!(
            last.numbers.len() > 24,
            "seed {seed}: the grid did not grow ({})",
            last.solver.method
        );
        assert!(
            last.solver
                .method
                .contains(&format!("x{}", last.numbers.len())),
            "{}",
            last.solver.method
        );
        // volume kept: what left the grid stays far below the failure limit
        assert!(
            last.volume_lost_m3 < 1e-4 * last.mu1_m3,
            "seed {seed}: lost {}",
            last.volume_lost_m3
        );
        if seed < 3 {
            common::assert_replays_bit_for_bit(&mcap);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
