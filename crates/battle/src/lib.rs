//! BATTLE: behaviour-targeted adversarial attacks on deep-RL agents ([RAT], Bai et al., AAAI 2025),
//! composed from the workspace's crates, and the conventions of the `battle` command line.
//!
//! Every run-producing subcommand follows one shape, in 40 lines or fewer: flatten [`CommonArgs`]
//! (`--config FILE.toml`, repeated `--set KEY=VALUE`, `--seed N`, `--out RUN_DIR`, `--force`), call
//! [`start`] to resolve its typed config and open the [`RunDir`] (which writes `config.toml`), do the work,
//! write `summary.json` with [`RunDir::write_summary`] last, and print [`summary_line`] as the last line
//! of stdout. All run-dir files are written atomically.
//!
//! [`algorithm1`]: [RAT] Algorithm 1, BATTLE's hooks on `pbrl::Pebble` for any `adversary::Attack`.
//!
//! Commands: [`train_victim`] (a victim on the true reward) and [`pbrl`] (an intention policy from
//! preferences only, with the paper's Figure 9 drawn by [`plot`]); [`render`] draws an episode of
//! a manipulation task into an animated GIF (not a run-producing command: it writes only `--out`).
//! [`expert`] runs a manipulation task's scripted expert and reports its success rate.
//! [`dt_dataset`] rolls a SAC victim out into an offline dataset and [`train_dt`] trains a
//! Decision Transformer victim on it.
//!
//! ```
//! use serde::{Deserialize, Serialize};
//!
//! /// A command's config: `default` fills omitted keys, `deny_unknown_fields` rejects typos.
//! #[derive(Debug, Serialize, Deserialize)]
//! #[serde(default, deny_unknown_fields)]
//! struct DemoConfig {
//!     /// Seed; `--seed` overrides it.
//!     seed: u64,
//!     /// Learning rate.
//!     lr: f64,
//! }
//!
//! impl Default for DemoConfig {
//!     fn default() -> Self {
//!         Self { seed: 0, lr: 3e-4 }
//!     }
//! }
//!
//! # fn main() -> Result<(), battle::Error> {
//! let dir = tempfile::tempdir().unwrap();
//! let mut args = battle::CommonArgs::new(dir.path().join("run"));
//! args.set.push("lr=1e-3".to_owned());
//! args.seed = Some(7);
//!
//! let (config, run) = battle::start::<DemoConfig>(&args)?; // writes run/config.toml
//! assert_eq!((config.seed, config.lr), (7, 1e-3));
//! run.write_summary(&serde_json::json!({ "lr": config.lr }))?; // marks the run finished
//! let line = battle::summary_line("demo", &[("seed", &config.seed)], run.path());
//! assert!(line.starts_with("battle demo: seed=7 -> "));
//!
//! // A second run into the same finished dir is refused unless --force.
//! assert!(matches!(battle::start::<DemoConfig>(&args), Err(battle::Error::RunFinished { .. })));
//! # Ok(())
//! # }
//! ```
//!
//! [RAT]: https://arxiv.org/abs/2412.10713

#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

pub mod algorithm1;
pub mod attack;
mod config;
pub mod defaults;
pub mod dt_dataset;
pub mod dt_victim;
mod error;
pub mod eval;
pub mod expert;
pub mod inspect;
pub mod intention;
pub mod interrupt;
pub mod label;
pub mod metrics;
mod output;
pub mod plot;
pub mod provenance;
pub mod render;
pub mod resources;
pub mod robust;
mod run;
pub mod scripted_intention;
pub mod steer;
pub mod step_loop;
pub mod teacher_wait;
pub mod telemetry;
pub mod train_dt;
pub mod train_victim;
mod version;
pub mod victim;

pub use config::{Override, parse_value, resolve, resolve_config};
pub use error::{Error, Origin, Result};
pub use output::{emit_line, emit_to};
pub use run::{
    CONFIG_FILE, CommonArgs, LOCK_FILE, RunDir, SUMMARY_FILE, command_line, start, summary_line,
    write_atomic_in,
};
pub use version::{RUSTC, TARGET, VERSION, is_release, version_line};
