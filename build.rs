//! Records the git commit the binary is built from, so every stored run
//! names the code that made it (`DUSTCAKE_CODE_VERSION`).

use std::process::Command;

fn main() {
    let git = |args: &[&str]| {
        Command::new("git")
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let commit = git(&["rev-parse", "--short=12", "HEAD"]).unwrap_or_else(|| "unknown".to_string());
    // Only tracked files count: untracked scratch files do not change the build.
    let dirty = git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    let version = format!(
        "{} ({}{})",
        std::env::var("CARGO_PKG_VERSION").unwrap_or_default(),
        commit,
        if dirty { ", modified" } else { "" }
    );
    println!("cargo:rustc-env=DUSTCAKE_CODE_VERSION={version}");
    println!("cargo:rerun-if-changed=.git/HEAD");
    println!("cargo:rerun-if-changed=.git/index");
    println!("cargo:rerun-if-changed=.git/refs");
}
