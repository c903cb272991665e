//! Helpers shared by xtask's integration tests.
#![allow(dead_code)]

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `battle` binary: the one this `cargo test` invocation built beside the test executable
/// (`cargo test --workspace` builds it for battle's CLI tests), else built here.
pub fn battle_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable");
    let profile_dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps/<test>");
    let bin = profile_dir.join(format!("battle{}", std::env::consts::EXE_SUFFIX));
    if !bin.is_file() {
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let status = Command::new(cargo)
            .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap())
            .args(["build", "--release", "-p", "battle", "--bin", "battle"])
            .status()
            .expect("running cargo build");
        assert!(status.success(), "building battle failed");
    }
    assert!(bin.is_file(), "no battle binary at {}", bin.display());
    bin
}

/// Runs `xtask ARGS`.
pub fn xtask(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(args)
        .output()
        .expect("running xtask")
}

/// Runs `xtask ARGS` and fails the test, showing its output, unless it succeeds.
pub fn xtask_ok(args: &[&str]) -> Output {
    let o = xtask(args);
    assert!(
        o.status.success(),
        "xtask {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// A JSON file's value.
pub fn read_json(path: &Path) -> Value {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("parsing {}: {e}", path.display()))
}

/// A temporary `out/` and `victims/` for one `cargo xtask reproduce` test.
pub struct ReproduceDirs {
    /// Removed with the value.
    pub tmp: tempfile::TempDir,
    /// `--out`.
    pub out: PathBuf,
    /// `--victims`.
    pub victims: PathBuf,
    /// `--battle-bin`.
    pub battle: PathBuf,
}

impl ReproduceDirs {
    /// New, empty dirs and the `battle` binary.
    pub fn new() -> Self {
        let tmp = tempfile::tempdir().unwrap();
        ReproduceDirs {
            out: tmp.path().join("out"),
            victims: tmp.path().join("victims"),
            battle: battle_bin(),
            tmp,
        }
    }

    /// `reproduce --profile PROFILE --out … --victims … --battle-bin … --jobs 2`.
    pub fn args(&self, profile: &str) -> Vec<String> {
        let path = |p: &Path| p.to_str().unwrap().to_owned();
        [
            "reproduce".into(),
            "--profile".into(),
            profile.to_owned(),
            "--out".into(),
            path(&self.out),
            "--victims".into(),
            path(&self.victims),
            "--battle-bin".into(),
            path(&self.battle),
            "--jobs".into(),
            "2".into(),
        ]
        .to_vec()
    }
}

/// `args` as `&str`s, for [`xtask`].
pub fn strs(args: &[String]) -> Vec<&str> {
    args.iter().map(String::as_str).collect()
}
