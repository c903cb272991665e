//! `cargo xtask`: the project's developer commands (`bench`; `reproduce` comes later).

mod alloc_counter;
mod bench;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[global_allocator]
static GLOBAL: alloc_counter::CountingAlloc = alloc_counter::CountingAlloc;

#[derive(Parser)]
#[command(name = "xtask", about = "Developer commands of the battle workspace")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the benchmarks: prints a table, optionally writes JSON records.
    Bench(bench::BenchArgs),
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Bench(args) => bench::run(&args),
    }
}
