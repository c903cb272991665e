//! `battle config --print-defaults [--command C]`: every key of a command's config with its
//! default value, as the TOML a `--config` file takes.

use anyhow::{Context, Result, bail};
use serde::Serialize;

/// The commands whose configs can be printed.
pub const COMMANDS: [&str; 7] = [
    "attack",
    "pbrl",
    "train-victim",
    "expert",
    "robust-train",
    "dt-dataset",
    "train-dt",
];

/// The default config of `command` as TOML.
pub fn print_defaults(command: &str) -> Result<String> {
    fn toml_of<C: Serialize + Default>() -> Result<String> {
        toml::to_string(&C::default()).context("serializing the defaults")
    }
    match command {
        "attack" => toml_of::<crate::attack::AttackConfig>(),
        "pbrl" => toml_of::<crate::intention::PbrlConfig>(),
        "train-victim" => toml_of::<crate::train_victim::TrainVictimConfig>(),
        "expert" => toml_of::<crate::expert::ExpertConfig>(),
        "robust-train" => toml_of::<crate::robust::RobustConfig>(),
        "dt-dataset" => toml_of::<crate::dt_dataset::DtDatasetConfig>(),
        "train-dt" => toml_of::<crate::train_dt::TrainDtConfig>(),
        other => bail!(
            "no config for command `{other}` (commands with a config: {})",
            COMMANDS.join(", ")
        ),
    }
}

/// The default of `command`'s config key `key` (a top-level key), as TOML; `None` for a key
/// the config has no default for (an empty string or path counts as none).
pub fn default_of(command: &str, key: &str) -> Option<String> {
    let table: toml::Table = toml::from_str(&print_defaults(command).ok()?).ok()?;
    match table.get(key)? {
        toml::Value::String(s) if s.is_empty() => None,
        toml::Value::String(s) => Some(s.clone()),
        v => Some(v.to_string()),
    }
}

/// A shorthand flag's `--help` line: `text`, the config key it sets and that key's default.
pub fn flag_help(command: &str, key: &str, text: &str) -> String {
    match default_of(command, key) {
        Some(d) => format!("{text} [`{key}`; default: {d}]"),
        None => format!("{text} [`{key}`; no default: required]"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flag_help_names_the_key_and_its_default() {
        assert_eq!(
            flag_help("attack", "method", "The attack"),
            "The attack [`method`; default: battle]"
        );
        assert!(flag_help("attack", "victim", "V").ends_with("no default: required]"));
        assert!(flag_help("pbrl", "steps", "S").contains("default: 30000"));
    }

    #[test]
    fn every_command_prints_defaults_that_read_back() {
        for c in COMMANDS {
            let text = print_defaults(c).unwrap();
            let value: toml::Table = toml::from_str(&text).unwrap();
            assert!(!value.is_empty(), "{c}");
        }
        let attack: crate::attack::AttackConfig =
            toml::from_str(&print_defaults("attack").unwrap()).unwrap();
        assert_eq!(attack, crate::attack::AttackConfig::default());
        let err = print_defaults("render").unwrap_err().to_string();
        assert!(err.contains("no config for command `render`"), "{err}");
    }
}
