//! Records build facts that only a build script can see (the target triple, the compiler) for `battle version`.

use std::process::Command;

fn main() {
    // Cargo always sets TARGET and RUSTC for build scripts.
    let target = std::env::var("TARGET").unwrap_or_else(|_| "unknown".to_owned());
    let rustc = std::env::var("RUSTC").unwrap_or_else(|_| "rustc".to_owned());
    let rustc_version = Command::new(rustc)
        .arg("--version")
        .output()
        .ok()
        .filter(|out| out.status.success())
        .and_then(|out| String::from_utf8(out.stdout).ok())
        .map(|v| v.trim().to_owned())
        .unwrap_or_else(|| "rustc (unknown version)".to_owned());
    println!("cargo:rustc-env=BATTLE_BUILD_TARGET={target}");
    println!("cargo:rustc-env=BATTLE_BUILD_COMMIT={}", git_commit());
    println!("cargo:rustc-env=BATTLE_BUILD_PROFILE={}", profile());
    println!("cargo:rustc-env=BATTLE_BUILD_RUSTC={rustc_version}");
    // A toolchain change rebuilds every unit anyway; a new commit or a change of the index
    // changes the recorded commit.
    println!("cargo:rerun-if-changed=build.rs");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    for f in [".git/HEAD", ".git/index", "crates", "xtask", "Cargo.toml"] {
        if root.join(f).exists() {
            println!("cargo:rerun-if-changed={}", root.join(f).display());
        }
    }
}

/// `git rev-parse HEAD`, with `-dirty` when tracked files differ from it; `unknown` without git.
fn git_commit() -> String {
    let run = |args: &[&str]| {
        Command::new("git")
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| String::from_utf8(o.stdout).ok())
    };
    let Some(head) = run(&["rev-parse", "HEAD"]) else {
        return "unknown".to_owned();
    };
    let dirty = run(&["status", "--porcelain", "--untracked-files=no"])
        .is_some_and(|s| !s.trim().is_empty());
    format!("{}{}", head.trim(), if dirty { "-dirty" } else { "" })
}

/// The Cargo profile: the directory under `target/` that OUT_DIR lies in (`release`,
/// `optimized`, `debug`, …).
fn profile() -> String {
    let out = std::env::var("OUT_DIR").unwrap_or_default();
    let parts: Vec<&str> = out.split(std::path::MAIN_SEPARATOR).collect();
    parts
        .iter()
        .position(|p| *p == "build")
        .and_then(|i| i.checked_sub(1))
        .map_or_else(
            || std::env::var("PROFILE").unwrap_or_else(|_| "unknown".to_owned()),
            |i| parts[i].to_owned(),
        )
}
