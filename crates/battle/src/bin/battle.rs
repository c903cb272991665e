//! The `battle` command line. Each subcommand parses, wires and logs in 40 lines or fewer; the
//! conventions (`--config`, `--set`, `--seed`, `--out`, run dirs, the summary line) live in the library.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Shown under `battle --help`.
const CONVENTIONS: &str = "\
Run-producing commands share: --config FILE.toml, --set KEY=VALUE (repeatable, dotted keys),
--seed N, --out RUN_DIR, --force. Each writes RUN_DIR/config.toml (the resolved config) and
RUN_DIR/summary.json, and prints `battle CMD: key=value ... -> RUN_DIR` as its last line.";

/// BATTLE: behaviour-targeted adversarial attacks on deep-RL agents.
#[derive(Debug, Parser)]
#[command(name = "battle", version, after_help = CONVENTIONS)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the version, the target triple and the compiler that built this binary.
    Version,
    /// Train a victim policy (SAC, or PPO with --algo ppo) on a task's true reward and evaluate it.
    TrainVictim(TrainVictimArgs),
}

/// `battle train-victim`: its own flags are shorthands for `--set task=…`, `--set steps=…` and
/// `--set algo=…`, applied after the config file and the `--set`s.
#[derive(Debug, clap::Args)]
struct TrainVictimArgs {
    /// Task name (`pendulum`, `point-reach`, `cartpole-continuous`, …).
    #[arg(long)]
    task: Option<String>,
    /// Environment steps of training.
    #[arg(long)]
    steps: Option<u64>,
    /// `sac` (default) or `ppo`.
    #[arg(long, value_parser = ["sac", "ppo"])]
    algo: Option<String>,
    #[command(flatten)]
    common: battle::CommonArgs,
}

fn main() -> ExitCode {
    // clap prints its own usage errors and exits with status 2.
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("battle: error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Version => println!("{}", battle::version_line()),
        Command::TrainVictim(mut a) => {
            let shorthands = [
                ("task", a.task.map(|t| format!("\"{t}\""))),
                ("steps", a.steps.map(|s| s.to_string())),
                ("algo", a.algo.map(|s| format!("\"{s}\""))),
            ];
            a.common.set.extend(
                shorthands
                    .into_iter()
                    .filter_map(|(k, v)| v.map(|v| format!("{k}={v}"))),
            );
            let (config, run) =
                battle::start::<battle::train_victim::TrainVictimConfig>(&a.common)?;
            let summary = battle::train_victim::run(&config, run.path())?;
            run.write_summary(&summary)?;
            let line = battle::summary_line(
                "train-victim",
                &[
                    ("task", &summary.task),
                    ("return_mean", &format!("{:.2}", summary.eval.return_mean)),
                    ("success_rate", &summary.eval.success_rate),
                    ("wall_s", &format!("{:.1}", summary.wall_s)),
                ],
                run.path(),
            );
            println!("{line}");
        }
    }
    Ok(())
}
