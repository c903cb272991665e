//! `cargo xtask`: the project's developer commands (`bench`, `reproduce`).

mod alloc_counter;
mod bench;
mod reproduce;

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
    /// Regenerate the paper's results (Table 6, Figure 8) on our simulator: runs, REPORT.md, plots.
    Reproduce(Box<reproduce::ReproduceArgs>),
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Bench(args) => bench::run(&args),
        Command::Reproduce(args) => reproduce::run(&args),
    }
}
