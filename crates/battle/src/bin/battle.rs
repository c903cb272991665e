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
    }
    Ok(())
}
