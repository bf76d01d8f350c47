//! Names the build: the git commit the binaries were built from (with
//! `-modified` when tracked files differed from it), or `unknown` outside
//! a git checkout. Read as `schemas::VERSION`.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

fn main() {
    let commit = git(&["rev-parse", "--short=12", "HEAD"]).unwrap_or_else(|| "unknown".into());
    let modified =
        git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    println!(
        "cargo:rustc-env=FBAGG_COMMIT={commit}{}",
        if modified { "-modified" } else { "" }
    );
    // again when HEAD moves (a commit, a checkout), when the index does
    // (an add), and when any crate's sources change, so that an edited
    // tree is never named as its commit
    for crate_dir in [
        "src",
        "../micro-dpm/src",
        "../macro-pbe/src",
        "../coupler/src",
    ] {
        println!("cargo:rerun-if-changed={crate_dir}");
    }
    if let Some(dir) = git(&["rev-parse", "--git-dir"]) {
        println!("cargo:rerun-if-changed={dir}/index");
        println!("cargo:rerun-if-changed={dir}/HEAD");
        if let Some(r) = git(&["symbolic-ref", "-q", "HEAD"]) {
            println!("cargo:rerun-if-changed={dir}/{r}");
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
