//! Build facts for `battle version`: the crate version, the target triple and the compiler (from build.rs).

/// The crate version, from Cargo.toml.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
/// The target triple this binary was compiled for.
pub const TARGET: &str = env!("BATTLE_BUILD_TARGET");
/// `rustc --version` of the compiler that built it.
pub const RUSTC: &str = env!("BATTLE_BUILD_RUSTC");

/// Whether this is an optimised build.
pub const fn is_release() -> bool {
    !cfg!(debug_assertions)
}

/// One line such as `battle 0.1.0 (target x86_64-unknown-linux-gnu, rustc 1.95.0 (...), release build)`.
pub fn version_line() -> String {
    let profile = if is_release() { "release" } else { "debug" };
    format!("battle {VERSION} (target {TARGET}, {RUSTC}, {profile} build)")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn version_line_names_version_target_and_compiler() {
        let line = version_line();
        assert!(
            line.starts_with(&format!("battle {VERSION} (target ")),
            "{line}"
        );
        assert!(line.contains(TARGET) && line.contains("rustc "), "{line}");
        assert!(!TARGET.is_empty() && TARGET != "unknown");
    }
}
