//! Two of the hostile user's cases that need a run: a scene name holding
//! markup and terminal escapes (the report escapes it, `coupler info`
//! shows control characters escaped), and a micro side started by hand
//! whose coupler never comes (it gives up after one 30 s deadline and says
//! so truthfully; it used to wait three times 30 s, saying "within 30 s").

use std::process::Command;
use std::time::{Duration, Instant};

mod common;
use common::{bin, live, repo, scratch};

#[test]
fn a_hostile_scene_name_is_shown_not_obeyed() {
    let dir = scratch("hostile-name");
    let text = std::fs::read_to_string(repo().join("scenes/quickstart.toml")).unwrap();
    let scene = dir.join("hostile.toml");
    std::fs::write(
        &scene,
        text.replace(
            "name = \"quickstart\"",
            "name = \"<script>alert(1)</script>\\u001b[31mred\"",
        ),
    )
    .unwrap();
    let out = dir.join("run");
    live(&scene, &out, &format!("hostile-{}", std::process::id()));
    let info = common::run_ok(
        Command::new(bin("coupler"))
            .arg("info")
            .arg(out.join("run.mcap")),
    );
    let stdout = String::from_utf8_lossy(&info.stdout);
    assert!(
        !stdout.contains('\u{1b}'),
        "a raw escape reached the terminal:\n{stdout:?}"
    );
    assert!(stdout.contains("\\u{1b}[31mred"), "{stdout}");
    let report = dir.join("report");
    common::run_ok(
        Command::new(bin("coupler"))
            .arg("report")
            .arg(out.join("run.mcap"))
            .arg("--out")
            .arg(&report),
    );
    let html = std::fs::read_to_string(report.join("index.html")).unwrap();
    assert!(
        !html.contains("<script>"),
        "markup went into the page unescaped"
    );
    assert!(html.contains("&lt;script&gt;alert(1)&lt;/script&gt;"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
#[ignore = "slow: ~30 s, waits out the 30 s deadline by design"]
fn a_micro_side_without_a_coupler_gives_up_after_one_deadline() {
    let started = Instant::now();
    let out = Command::new(bin("micro-dpm"))
        .arg("run")
        .arg(repo().join("scenes/quickstart.toml"))
        .arg("--run-id")
        .arg(format!("lonely-{}", std::process::id()))
        .output()
        .unwrap();
    let took = started.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("alone: {} after {took:?}: {err}", out.status);
    assert!(!out.status.success());
    assert!(err.contains("within 30 s"), "{err}");
    assert!(took < Duration::from_secs(40), "gave up after {took:?}");
}
