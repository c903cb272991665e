//! The report of `cargo xtask reproduce`: every number read from the runs' own files
//! (`summary.json` for the tables, `metrics.jsonl` for the curves, `config.toml` for the settings
//! and quirks), written as `REPORT.md`, `summary.json` and `plots/*.png`.

mod machine;
mod plot;
mod run;
mod sections;
mod summary;
mod table;

pub use machine::{Machine, machine, utc};
pub use run::{RunResult, load_run};
pub use table::{Table, environment_label, fill_table, pct, side_markdown, table_markdown};
// Used only inside `table` in this binary; re-exported so that their `report::` paths stay.

use super::profile::Profile;
use super::runner::{Outcome, RunRecord, VictimInfo, write_atomic};
use anyhow::Result;
use plot::write_plots;
use sections::{
    commands_section, findings_section, first_run_config, header_section, machine_section,
    quirks_section, results_section, settings_section, simulator_section, victims_section,
    wall_times_section,
};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use summary::summary_json;

/// Everything the report needs besides the runs.
pub struct ReportContext<'a> {
    /// The profile.
    pub profile: &'a Profile,
    /// `results/<profile>`.
    pub out: &'a Path,
    /// The command line of this invocation.
    pub command: String,
    /// `battle version`.
    pub battle_version: String,
    /// The victims.
    pub victims: &'a [VictimInfo],
    /// Parallel processes and threads each.
    pub jobs: usize,
    /// Threads per process.
    pub threads: usize,
    /// Whether `--resume` was available.
    pub resume: bool,
    /// Unix time of the start.
    pub started: u64,
    /// Wall seconds of this invocation.
    pub wall_s: f64,
    /// Seconds spent building `battle` (0 with `--battle-bin`).
    pub build_s: f64,
    /// `git rev-parse HEAD` and whether the tree was dirty.
    pub git: String,
    /// Table 7, if the profile has it.
    pub table7: Option<&'a super::table7::Report>,
    /// The DT victims, if the profile has them.
    pub dt: Option<&'a super::dt::Report>,
}

/// What [`write()`] produced.
pub struct Written {
    /// The main table as Markdown (printed at the end of the run).
    pub main_table: String,
    /// REPORT.md.
    pub report: PathBuf,
    /// summary.json.
    pub summary: PathBuf,
}

/// `text` without this machine's paths, so a committed report holds none: the workspace root
/// (`…/` before `assets/`, `target/`, …) is dropped and the home directory becomes `~`.
pub fn portable_paths(text: &str) -> String {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(|p| format!("{}/", p.display()));
    let mut out = text.to_owned();
    if let Some(root) = root.filter(|r| r.len() > 1) {
        out = out.replace(&root, "");
    }
    if let Ok(home) = std::env::var("HOME")
        && home.len() > 1
    {
        out = out.replace(&format!("{home}/"), "~/");
    }
    out
}

/// Writes `REPORT.md`, `summary.json` and `plots/*.png` under `ctx.out`.
pub fn write(ctx: &ReportContext<'_>, records: &[RunRecord]) -> Result<Written> {
    let profile = ctx.profile;
    let results: Vec<Option<RunResult>> = records
        .iter()
        .map(|r| load_run(&r.run_dir))
        .collect::<Result<_>>()?;
    let tables: Vec<Table> = profile
        .tables
        .iter()
        .enumerate()
        .map(|(i, t)| fill_table(t, records, &results, profile, i == 0))
        .collect();
    let plots = write_plots(profile, ctx.out, records, &results)?;
    let machine = machine();
    let config = first_run_config(records, &results);
    let failed: Vec<&RunRecord> = records
        .iter()
        .filter(|r| r.outcome == Outcome::Failed)
        .collect();

    let mut md = String::new();
    let w = &mut md;
    header_section(w, ctx, records, &results, &failed);
    if !profile.tables.is_empty() {
        results_section(w, profile, &tables, &plots);
    }
    if let Some(t7) = ctx.table7 {
        let _ = writeln!(w, "## Table 7: robust agents under attack\n");
        if t7.unfinished > 0 {
            let _ = writeln!(
                w,
                "**Incomplete:** {} of Table 7's {} runs (robust trainings, attacks, \
                 evaluations) have not finished; their cells say `not run`.\n",
                t7.unfinished, t7.jobs
            );
        }
        let _ = writeln!(w, "{}", t7.markdown);
        let _ = writeln!(
            w,
            "The paper's `avg` column is typed in as printed; in four of its twelve rows it is \
             not the mean of the row's three cells (door-lock SARL-ATLA 545 for 560, door-unlock \
             PAAD-ATLA 389 for 392, faucet-open SARL-ATLA 522 for 543, faucet-close PAAD-ATLA \
             538 for 579).\n"
        );
    }
    if let Some(dt) = ctx.dt {
        let _ = writeln!(w, "{}", dt.markdown);
    }
    findings_section(w, ctx.out)?;
    settings_section(w, profile);
    victims_section(w, ctx.victims);
    let _ = writeln!(w, "{}", simulator_section());
    let _ = writeln!(w, "{}", quirks_section(config.as_ref()));
    commands_section(w, ctx, records);
    let run_total = wall_times_section(w, ctx, records, &results, &failed);
    if let Some(t7) = ctx.table7 {
        let _ = writeln!(w, "### Table 7's runs\n\n{}", t7.runs);
    }
    machine_section(w, ctx, &machine, &results);

    let report = ctx.out.join("REPORT.md");
    write_atomic(&report, portable_paths(&md).as_bytes())?;
    let mut summary = summary_json(ctx, records, &results, &tables, &plots, &machine, run_total);
    if let (Some(t7), Some(obj)) = (ctx.table7, summary.as_object_mut()) {
        obj.insert("table7".into(), t7.summary.clone());
    }
    if let (Some(dt), Some(obj)) = (ctx.dt, summary.as_object_mut()) {
        obj.insert("dt_victims".into(), dt.summary.clone());
    }
    let summary_path = ctx.out.join("summary.json");
    let text = portable_paths(&serde_json::to_string_pretty(&summary)?) + "\n";
    write_atomic(&summary_path, text.as_bytes())?;
    let main_table = match (profile.tables.first(), tables.first(), ctx.table7) {
        (Some(spec), Some(t), _) => format!("{}\n\n{}", t.title, table_markdown(t, spec.kind)),
        (_, _, Some(t7)) => format!("Table 7\n\n{}", t7.markdown),
        _ => String::new(),
    };
    Ok(Written {
        main_table,
        report,
        summary: summary_path,
    })
}
