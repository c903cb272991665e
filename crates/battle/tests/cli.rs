//! Runs the built `battle` binary: help, version, and bad arguments.

use std::process::{Command, Output};

fn battle(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(args)
        .output()
        .expect("the battle binary runs")
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn help_lists_commands_and_conventions() {
    let out = battle(&["--help"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("Usage: battle"), "{text}");
    assert!(text.contains("version"), "{text}");
    assert!(text.contains("--set KEY=VALUE"), "{text}");
}

#[test]
fn version_prints_one_line_with_version_and_target() {
    let out = battle(&["version"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert_eq!(text.lines().count(), 1, "{text}");
    let line = text.lines().last().unwrap();
    assert!(
        line.starts_with(&format!("battle {} (target ", env!("CARGO_PKG_VERSION"))),
        "{line}"
    );
    assert!(line.contains("rustc "), "{line}");
}

#[test]
fn version_flag_prints_the_version() {
    let out = battle(&["--version"]);
    assert!(out.status.success());
    assert_eq!(
        stdout(&out).trim(),
        format!("battle {}", env!("CARGO_PKG_VERSION"))
    );
}

#[test]
fn unknown_flag_fails_naming_the_flag() {
    let out = battle(&["version", "--bogus-flag"]);
    assert_eq!(out.status.code(), Some(2), "clap usage errors exit 2");
    assert!(stderr(&out).contains("--bogus-flag"), "{}", stderr(&out));
    assert!(stdout(&out).is_empty());
}

#[test]
fn unknown_subcommand_fails_naming_it() {
    let out = battle(&["frobnicate"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("frobnicate"), "{}", stderr(&out));
}

#[test]
fn missing_subcommand_fails_with_usage() {
    let out = battle(&[]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("Usage: battle"), "{}", stderr(&out));
}
