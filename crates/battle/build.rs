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
    println!("cargo:rustc-env=BATTLE_BUILD_RUSTC={rustc_version}");
    // A toolchain change rebuilds every unit anyway, so nothing else needs watching.
    println!("cargo:rerun-if-changed=build.rs");
}
