//! Every binary names its build (version and git commit), and a recording
//! names the build that wrote it.

mod common;

use std::process::Command;

use common::{bin, run_ok, scratch};

/// `<name> 0.1.0 (commit <12 hex>[-modified])` → the part after the name.
fn version(name: &str) -> String {
    let out = run_ok(Command::new(bin(name)).arg("--version"));
    let text = String::from_utf8_lossy(&out.stdout).trim().to_owned();
    let rest = text
        .strip_prefix(&format!("{name} "))
        .unwrap_or_else(|| panic!("{text}"));
    let commit = rest
        .split("(commit ")
        .nth(1)
        .and_then(|c| c.strip_suffix(')'))
        .unwrap_or_else(|| panic!("no commit in {text:?}"));
    let hash = commit.trim_end_matches("-modified");
    // "unknown" only for a build outside a git checkout, which the test
    // is told of (FBAGG_TARBALL_BUILD=1); in a checkout the hash is one
    // of its commits
    if std::env::var_os("FBAGG_TARBALL_BUILD").is_some() {
        assert_eq!(hash, "unknown", "{text}");
    } else {
        assert!(
            hash.len() == 12 && hash.chars().all(|c| c.is_ascii_hexdigit()),
            "{text}: no commit (a build outside git? set FBAGG_TARBALL_BUILD=1)"
        );
        let known = Command::new("git")
            .args(["cat-file", "-e", &format!("{hash}^{{commit}}")])
            .current_dir(common::repo())
            .status()
            .unwrap_or_else(|e| {
                panic!("git: {e} (a build outside git? set FBAGG_TARBALL_BUILD=1)")
            });
        assert!(
            known.success(),
            "{text}: {hash} is no commit of this checkout"
        );
    }
    rest.to_owned()
}

#[test]
fn binaries_and_recordings_name_their_build() {
    let v = version("coupler");
    assert_eq!(version("micro-dpm"), v);
    assert_eq!(version("macro-pbe"), v);
    let dir = scratch("version");
    let out = dir.join("run");
    run_ok(
        Command::new(bin("coupler"))
            .args(["live", "--quiet", "--out"])
            .arg(&out),
    );
    let rec = schemas::reader::Recording::open(&out).unwrap();
    assert_eq!(rec.metadata["run"]["coupler_version"], v);
    for p in ["micro-dpm", "macro-pbe"] {
        assert_eq!(rec.metadata["summary"][&format!("{p}_version")], v, "{p}");
    }
}
