//! `battle config --print-defaults [--command C]`: every key of a command's config with its
//! default value, as the TOML a `--config` file takes.

use anyhow::{Context, Result, bail};
use serde::Serialize;

/// The commands whose configs can be printed.
pub const COMMANDS: [&str; 4] = ["attack", "pbrl", "train-victim", "expert"];

/// The default config of `command` as TOML.
pub fn print_defaults(command: &str) -> Result<String> {
    fn toml_of<C: Serialize + Default>() -> Result<String> {
        toml::to_string(&C::default()).context("serializing the defaults")
    }
    match command {
        "attack" => toml_of::<crate::attack::AttackConfig>(),
        "pbrl" => toml_of::<crate::pbrl::PbrlConfig>(),
        "train-victim" => toml_of::<crate::train_victim::TrainVictimConfig>(),
        "expert" => toml_of::<crate::expert::ExpertConfig>(),
        other => bail!(
            "no config for command `{other}` (commands with a config: {})",
            COMMANDS.join(", ")
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
