//! PEBBLE presets of `battle pbrl`: the RAT intention policy's settings for the Sawyer tasks
//! (docs/algorithm.md §2–4, §8; [`pbrl::PebbleConfig::default`]) and pendulum-sized settings for the
//! classic tasks (the ones `crates/pbrl/tests/pebble_pendulum.rs` checks).
//!
//! Each preset is a config section whose omitted keys take the *preset's* values (not
//! `PebbleConfig::default()`'s): `--set classic.segment=25` changes one key of the classic preset
//! and keeps the others.

use pbrl::PebbleConfig;
use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize};

/// Which preset section a run uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PebblePreset {
    /// `metaworld` for the Sawyer (Meta-World) tasks, `classic` for the others.
    #[default]
    Auto,
    /// The `classic` section.
    Classic,
    /// The `metaworld` section.
    Metaworld,
}

impl PebblePreset {
    /// The concrete preset for `task` (`Auto` resolved).
    pub fn for_task(self, task: &str) -> PebblePreset {
        match self {
            PebblePreset::Auto if envs::Task::from_name(task).is_some() => PebblePreset::Metaworld,
            PebblePreset::Auto => PebblePreset::Classic,
            other => other,
        }
    }

    /// `classic`, `metaworld` or `auto`.
    pub fn name(self) -> &'static str {
        match self {
            PebblePreset::Auto => "auto",
            PebblePreset::Classic => "classic",
            PebblePreset::Metaworld => "metaworld",
        }
    }
}

/// Pendulum-sized PEBBLE: SAC 2×128 (batch 128, the intention's learning rates), a reward
/// ensemble of 3 × (3×64), 1000 seed steps, 2000 unsupervised steps, a round of 100 disagreement
/// queries every 2000 steps, evaluation every 5000 steps.
pub fn classic_preset() -> PebbleConfig {
    PebbleConfig::pendulum()
}

/// The RAT intention policy on the Sawyer tasks: [`PebbleConfig::default`] (1000 seed steps, 9000
/// unsupervised steps, 128 queries every 5000 steps, SAC 3×256 batch 512, ensemble 3 × (3×256)).
pub fn metaworld_preset() -> PebbleConfig {
    PebbleConfig::default()
}

/// The `classic` section: a [`PebbleConfig`] whose omitted keys come from [`classic_preset`].
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(transparent)]
pub struct ClassicPebble(pub PebbleConfig);

impl Default for ClassicPebble {
    fn default() -> Self {
        ClassicPebble(classic_preset())
    }
}

impl<'de> Deserialize<'de> for ClassicPebble {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        overlay(classic_preset(), d).map(ClassicPebble)
    }
}

/// The `metaworld` section: a [`PebbleConfig`] whose omitted keys come from [`metaworld_preset`].
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(transparent)]
pub struct MetaworldPebble(pub PebbleConfig);

impl Default for MetaworldPebble {
    fn default() -> Self {
        MetaworldPebble(metaworld_preset())
    }
}

impl<'de> Deserialize<'de> for MetaworldPebble {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        overlay(metaworld_preset(), d).map(MetaworldPebble)
    }
}

/// Deserialises a table and lays it over `base`: given keys replace the base's, nested tables
/// merge key by key, and unknown keys or wrong types are errors in serde's usual words.
pub(crate) fn overlay<'de, T, D>(base: T, d: D) -> Result<T, D::Error>
where
    T: Serialize + serde::de::DeserializeOwned,
    D: Deserializer<'de>,
{
    let given = toml::Table::deserialize(d)?;
    let mut merged = match toml::Value::try_from(&base).map_err(D::Error::custom)? {
        toml::Value::Table(t) => t,
        other => {
            return Err(D::Error::custom(format!(
                "a preset serialises to a {}, not a table",
                other.type_str()
            )));
        }
    };
    merge(&mut merged, given);
    toml::Value::Table(merged)
        .try_into()
        .map_err(|e: toml::de::Error| D::Error::custom(e.message().trim()))
}

/// Lays `over` onto `base`, recursing into tables both have.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Default, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Sections {
        classic: ClassicPebble,
        metaworld: MetaworldPebble,
    }

    #[test]
    fn omitted_keys_keep_the_preset_values() {
        let s: Sections =
            toml::from_str("[classic]\nsegment = 25\n[classic.sac]\nhidden_dim = 64\n").unwrap();
        let mut expected = classic_preset();
        expected.segment = 25;
        expected.sac.hidden_dim = 64;
        assert_eq!(s.classic.0, expected);
        assert_eq!(s.classic.0.sac.batch_size, 128, "kept from the preset");
        assert_eq!(s.metaworld.0, metaworld_preset());
        // A full round trip through TOML changes nothing.
        let text = toml::to_string_pretty(&s).unwrap();
        let back: Sections = toml::from_str(&text).unwrap();
        assert_eq!((back.classic, back.metaworld), (s.classic, s.metaworld));
    }

    #[test]
    fn unknown_keys_and_wrong_types_are_refused() {
        let err = toml::from_str::<Sections>("[classic]\nsegmnt = 25\n").unwrap_err();
        assert!(err.message().starts_with("unknown field `segmnt`"), "{err}");
        let err =
            toml::from_str::<Sections>("[metaworld.sac]\nbatch_size = \"big\"\n").unwrap_err();
        assert!(err.message().contains("expected usize"), "{err}");
    }

    #[test]
    fn auto_picks_metaworld_for_sawyer_tasks_only() {
        assert_eq!(
            PebblePreset::Auto.for_task("drawer-open"),
            PebblePreset::Metaworld
        );
        assert_eq!(
            PebblePreset::Auto.for_task("pendulum"),
            PebblePreset::Classic
        );
        assert_eq!(
            PebblePreset::Classic.for_task("door-lock"),
            PebblePreset::Classic
        );
    }
}
