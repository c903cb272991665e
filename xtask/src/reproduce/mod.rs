//! `cargo xtask reproduce`: the paper's Tables 6 and 7 and Figure 8 regenerated on our simulator.
//!
//! Builds `battle` once (with xtask's own cargo profile), runs every experiment of the profile
//! ([`profile`]; Table 7's robust trainings, attacks and scores in [`table7`]) as a `battle`
//! subprocess into
//! `results/<profile>/runs/<id>/` (N at a time with `--jobs N`, each with
//! `RAYON_NUM_THREADS = cores / N`), then writes `results/<profile>/REPORT.md`, `summary.json`
//! and `plots/*.png` from the runs' own files ([`report`]) and prints the main table.
//!
//! A run dir with a `summary.json` of the same command is finished and skipped on a re-run; an
//! interrupted one is resumed with `battle attack --resume DIR` if the binary has it, else
//! restarted in place. Logs go to `results/<profile>/logs/<id>.log`.

mod dt;
mod paper;
mod profile;
mod publish;
mod report;
mod runner;
mod slurm;
mod table7;

use anyhow::{Context, Result, bail};
use clap::Args;
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// Options of `cargo xtask reproduce`.
#[derive(Args, Debug)]
pub struct ReproduceArgs {
    /// `smoke` (CI plumbing check, minutes), `quick` (reduced budget, ≤ 30 min on 2 cores),
    /// `table6` (Table 6's two smallest cells at the paper's settings, cut in length; ≈ 24
    /// CPU-hours), `table7` (Table 7's reduced cell: robust agents fine-tuned from the faucet-open
    /// victim, each attacked afresh; ≈ 5 CPU-hours), `table7-smoke` (its CI plumbing check), `dt`
    /// (Decision-Transformer victims trained here from the locomotion experts, each attacked in
    /// a targeted scenario), `dt-smoke` (its CI plumbing check) or `paper` (the full grid at the
    /// paper's budgets, Table 7 and the DT attacks included).
    #[arg(long, default_value = "quick", value_parser = profile::PROFILES)]
    profile: String,
    /// Experiments run in parallel, as separate processes (default: one per core).
    #[arg(long)]
    jobs: Option<usize>,
    /// Threads per experiment (`RAYON_NUM_THREADS`; default: cores / jobs, at least 1).
    #[arg(long)]
    threads: Option<usize>,
    /// Run only experiments whose id matches (a substring, or a glob with `*`); ids are
    /// `TASK.SCENARIO.METHOD.fbN.epsE.sS`. The report still shows every finished run.
    #[arg(long, value_name = "PATTERN")]
    only: Option<String>,
    /// Output dir (default `results/<profile>` in the workspace).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Where the victims are: `DIR/<task>/` holds a checkpoint (`agent.json`) or a
    /// `train-victim` run dir (default `assets/victims` in the workspace: the from-scratch zoo;
    /// `assets/victims-cloned` holds the cloned one). Rows against the cloned victims (table6's
    /// robustness rows) attack `DIR-cloned/<task>/`, the dir beside it.
    #[arg(long, value_name = "DIR")]
    victims: Option<PathBuf>,
    /// Train each missing victim with `battle train-victim` at this many steps (tiny settings):
    /// throwaway victims for plumbing checks, marked as such in the report.
    #[arg(long, value_name = "STEPS")]
    train_missing_victims: Option<u64>,
    /// Use this `battle` binary instead of building one.
    #[arg(long, value_name = "PATH")]
    battle_bin: Option<PathBuf>,
    /// List the profile's experiments and exit.
    #[arg(long)]
    list: bool,
    /// Only rewrite the report from the runs already in the output dir.
    #[arg(long)]
    report_only: bool,
    /// After the report, copy its shareable part to DIR, ready to commit: REPORT.md,
    /// summary.json, FINDINGS.md, plots, and each run's summary, metrics, scalars and config
    /// (no checkpoints), with the workspace root dropped from paths and the home dir as `~`.
    #[arg(long, value_name = "DIR")]
    publish: Option<PathBuf>,
    #[command(flatten)]
    slurm: slurm::SlurmArgs,
}

/// The workspace root (the parent of xtask's manifest dir).
fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives in the workspace")
        .to_path_buf()
}

/// Whether `id` matches `pattern`: a substring, or a glob where `*` matches any run of characters.
fn matches(pattern: &str, id: &str) -> bool {
    if !pattern.contains('*') {
        return id.contains(pattern);
    }
    let parts: Vec<&str> = pattern.split('*').collect();
    let (first, last) = (parts[0], parts[parts.len() - 1]);
    if !id.starts_with(first) || id.len() < first.len() + last.len() || !id.ends_with(last) {
        return false;
    }
    let mut rest = &id[first.len()..id.len() - last.len()];
    for part in &parts[1..parts.len() - 1] {
        match rest.find(part) {
            Some(i) => rest = &rest[i + part.len()..],
            None => return false,
        }
    }
    true
}

fn git_description(root: &Path) -> String {
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .current_dir(root)
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
    };
    match git(&["rev-parse", "HEAD"]) {
        Some(head) => {
            let dirty = git(&["status", "--porcelain", "--untracked-files=no"])
                .is_some_and(|s| !s.is_empty());
            format!(
                "git {head}{}",
                if dirty {
                    " (with uncommitted changes)"
                } else {
                    ""
                }
            )
        }
        None => "unknown (no git)".into(),
    }
}

/// Seconds since the Unix epoch.
fn unix_now() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
}

/// The experiments and Table-7 jobs `--only` selects (all without it), as masks over `all` and
/// `t7`.
fn select(
    all: &[profile::Experiment],
    t7: &[table7::T7Job],
    dt: &[dt::DtJob],
    only: Option<&str>,
    profile: &str,
) -> Result<(Vec<bool>, Vec<bool>, Vec<bool>)> {
    let pick = |id: &str| only.is_none_or(|p| matches(p, id));
    let selected: Vec<bool> = all.iter().map(|e| pick(&e.id)).collect();
    let t7_selected: Vec<bool> = t7.iter().map(|j| pick(table7::id(j))).collect();
    let dt_picked: Vec<bool> = dt.iter().map(|j| pick(dt::id(j))).collect();
    if !selected
        .iter()
        .chain(&t7_selected)
        .chain(&dt_picked)
        .any(|s| *s)
    {
        bail!(
            "`--only {}` matches none of the {} experiments of `{profile}` (see --list)",
            only.unwrap_or(""),
            all.len() + t7.len() + dt.len(),
        );
    }
    Ok((selected, t7_selected, dt_picked))
}

/// The experiments of `all` that `selected` marks.
fn chosen(all: &[profile::Experiment], selected: &[bool]) -> Vec<profile::Experiment> {
    all.iter()
        .zip(selected)
        .filter(|(_, s)| **s)
        .map(|(e, _)| e.clone())
        .collect()
}

/// The `battle` binary (`--battle-bin`, else built here) and the seconds its build took.
fn battle_binary(args: &ReproduceArgs, root: &Path) -> Result<(PathBuf, f64)> {
    match &args.battle_bin {
        Some(p) => Ok((p.clone(), 0.0)),
        None => {
            let t = Instant::now();
            let bin = runner::build_battle(root)?;
            Ok((bin, t.elapsed().as_secs_f64()))
        }
    }
}

/// `--slurm`: the selected experiments submitted as a job array (no report: `--report-only`
/// writes it when the tasks are done). Paths must be absolute: the tasks run elsewhere, and
/// `--status`/`--report-only` must name the runs with the same arguments.
/// The chosen experiments, Table-7 jobs and DT jobs.
type Chosen = (Vec<profile::Experiment>, Vec<table7::T7Job>, Vec<dt::DtJob>);

/// The Slurm manifest of the chosen jobs, in stage order.
fn manifest_lines(
    profile: &profile::Profile,
    (experiments, t7, dt_jobs): &Chosen,
    out: &Path,
    victims: &Path,
) -> Vec<slurm::ManifestLine> {
    let mut lines = slurm::manifest(&runner::attack_jobs(profile, experiments, victims), out);
    if let Some(spec) = &profile.dt {
        let bound: Vec<dt::Bound<'_>> = dt::bind(spec, victims)
            .into_iter()
            .filter(|b| dt_jobs.contains(&b.job))
            .collect();
        lines.extend(slurm::manifest(&bound, out));
    }
    if let Some(spec) = &profile.robust {
        let bound: Vec<table7::Bound<'_>> = table7::bind(profile, spec, victims)
            .into_iter()
            .filter(|b| t7.iter().any(|j| table7::id(j) == runner::Job::id(b)))
            .collect();
        lines.extend(slurm::manifest(&bound, out));
    }
    slurm::join_manifests(lines)
}

fn submit_to_slurm(
    args: &ReproduceArgs,
    profile: &profile::Profile,
    chosen: Chosen,
    (out, victims_dir, root): (&Path, &Path, &Path),
) -> Result<()> {
    let (experiments, t7, _) = &chosen;
    for (flag, path) in [("--out", out), ("--victims", victims_dir)] {
        if !path.is_absolute() {
            bail!(
                "--slurm needs an absolute {flag} (the tasks run on other nodes, and --status and \
                 --report-only must name the same runs): `{}`",
                path.display()
            );
        }
    }
    let (battle, _) = battle_binary(args, root)?;
    let battle = std::fs::canonicalize(&battle)
        .with_context(|| format!("the battle binary `{}`", battle.display()))?;
    runner::battle_version(&battle)?;
    if !runner::resume_supported(&battle)? {
        bail!(
            "`{}` has no `attack --resume`: Slurm tasks need it",
            battle.display()
        );
    }
    let t7_tasks = match &profile.robust {
        Some(spec) if !t7.is_empty() => table7::victim_tasks(spec),
        _ => Vec::new(),
    };
    runner::prepare_victims(
        &battle,
        victims_dir,
        experiments,
        &t7_tasks,
        args.train_missing_victims,
    )?;
    if let Some(spec) = profile.robust.as_ref().filter(|s| s.fine_tune) {
        table7::check_initial_agents(spec, victims_dir, t7, &vec![true; t7.len()])?;
    }
    let threads = args
        .threads
        .or(args.slurm.cpus_per_task)
        .unwrap_or(1)
        .max(1);
    let sub = slurm::Submission {
        profile,
        lines: manifest_lines(profile, &chosen, out, victims_dir),
        out: out.to_path_buf(),
        victims: victims_dir.to_path_buf(),
        battle,
        threads,
        root: root.to_path_buf(),
        command: invocation(),
    };
    slurm::submit(&sub, &args.slurm)
}

/// This invocation as `cargo xtask reproduce …`.
fn invocation() -> String {
    std::iter::once("cargo xtask reproduce".to_owned())
        .chain(std::env::args().skip(2))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Runs `cargo xtask reproduce`.
/// The profile's experiments, Table-7 jobs and DT jobs, and which of them `--only` selects (a DT
/// job also when a selected experiment attacks its DT).
struct Selection {
    all: Vec<profile::Experiment>,
    selected: Vec<bool>,
    t7: Vec<table7::T7Job>,
    t7_selected: Vec<bool>,
    dt: Vec<dt::DtJob>,
    dt_selected: Vec<bool>,
}

impl Selection {
    fn new(profile: &profile::Profile, only: Option<&str>) -> Result<Self> {
        let all = profile.experiments();
        let t7 = profile
            .robust
            .as_ref()
            .map(table7::jobs)
            .unwrap_or_default();
        let dt = profile.dt.as_ref().map(dt::jobs).unwrap_or_default();
        let (selected, t7_selected, dt_picked) = select(&all, &t7, &dt, only, profile.name)?;
        let dt_selected = match &profile.dt {
            Some(spec) => dt::needed(spec, &all, &selected, &dt_picked),
            None => Vec::new(),
        };
        Ok(Selection {
            all,
            selected,
            t7,
            t7_selected,
            dt,
            dt_selected,
        })
    }

    fn chosen(&self) -> Chosen {
        (self.experiments(), self.t7_jobs(), self.dt_jobs())
    }

    fn dt_jobs(&self) -> Vec<dt::DtJob> {
        self.dt
            .iter()
            .zip(&self.dt_selected)
            .filter(|(_, s)| **s)
            .map(|(j, _)| j.clone())
            .collect()
    }

    fn experiments(&self) -> Vec<profile::Experiment> {
        chosen(&self.all, &self.selected)
    }

    fn t7_jobs(&self) -> Vec<table7::T7Job> {
        self.t7
            .iter()
            .zip(&self.t7_selected)
            .filter(|(_, s)| **s)
            .map(|(j, _)| j.clone())
            .collect()
    }

    fn any_t7(&self) -> bool {
        self.t7_selected.iter().any(|s| *s)
    }
}

/// The victims the run needs, prepared (see [`runner::prepare_victims`]); with `--report-only`,
/// those of every run that are still there, described.
fn local_victims(
    args: &ReproduceArgs,
    profile: &profile::Profile,
    sel: &Selection,
    battle: &Path,
    victims_dir: &Path,
) -> Result<Vec<runner::VictimInfo>> {
    let t7_tasks = |sel: bool| match &profile.robust {
        Some(spec) if sel => table7::victim_tasks(spec),
        _ => Vec::new(),
    };
    if args.report_only {
        // A missing victim is no reason to refuse a report of finished runs.
        return runner::prepare_victims(battle, victims_dir, &sel.all, &t7_tasks(true), None)
            .or_else(|_| runner::prepare_victims(battle, victims_dir, &[], &[], None));
    }
    let v = runner::prepare_victims(
        battle,
        victims_dir,
        &sel.experiments(),
        &t7_tasks(sel.any_t7()),
        args.train_missing_victims,
    )?;
    if let Some(spec) = profile.robust.as_ref().filter(|s| s.fine_tune) {
        table7::check_initial_agents(spec, victims_dir, &sel.t7, &sel.t7_selected)?;
    }
    Ok(v)
}

/// Table 7's part of the report, from the runs under `out`.
fn table7_report<E: runner::Job>(
    profile: &profile::Profile,
    out: &Path,
    records: &[runner::RunRecord<E>],
) -> Option<table7::Report> {
    let spec = profile.robust.as_ref()?;
    let tables = table7::tables(spec, &out.join("runs"));
    Some(table7::Report {
        markdown: table7::markdown(spec, &tables),
        runs: table7::runs_markdown(records),
        summary: table7::summary(spec, &tables),
        unfinished: table7::unfinished(records),
        jobs: records.len(),
    })
}

/// The ids of the failed runs.
fn failed_ids<E: runner::Job>(records: &[runner::RunRecord<E>]) -> Vec<String> {
    records
        .iter()
        .filter(|r| r.outcome == runner::Outcome::Failed)
        .map(|r| r.experiment.id().to_owned())
        .collect()
}

pub fn run(args: &ReproduceArgs) -> Result<()> {
    let t0 = Instant::now();
    let started = unix_now();
    let root = workspace_root();
    let profile = profile::profile(&args.profile)
        .with_context(|| format!("unknown profile `{}`", args.profile))?;
    let sel = Selection::new(&profile, args.only.as_deref())?;
    if args.list {
        for e in sel.experiments() {
            println!("{}", e.id);
        }
        for j in sel.t7_jobs() {
            println!("{}", table7::id(&j));
        }
        for j in sel.dt_jobs() {
            println!("{}", dt::id(&j));
        }
        return Ok(());
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| root.join("results").join(profile.name));
    let victims_dir = args
        .victims
        .clone()
        .unwrap_or_else(|| root.join("assets").join("victims"));
    if let Some(dest) = &args.publish {
        publish::check(&out, dest)?;
    }
    if args.slurm.status {
        return slurm::status(
            &manifest_lines(&profile, &sel.chosen(), &out, &victims_dir),
            &out,
        );
    }
    if args.slurm.slurm {
        let dirs = (out.as_path(), victims_dir.as_path(), root.as_path());
        return submit_to_slurm(args, &profile, sel.chosen(), dirs);
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let jobs = args.jobs.unwrap_or(cores).max(1);
    let threads = args.threads.unwrap_or((cores / jobs).max(1)).max(1);
    let (battle, build_s) = battle_binary(args, &root)?;
    let battle_version = runner::battle_version(&battle)?;
    let resume = runner::resume_supported(&battle)?;
    std::fs::create_dir_all(&out).with_context(|| format!("creating `{}`", out.display()))?;
    let victims = local_victims(args, &profile, &sel, &battle, &victims_dir)?;
    let opts = runner::RunOptions {
        battle: &battle,
        victims: &victims_dir,
        out: &out,
        jobs,
        threads,
        resume,
    };
    // `--report-only` runs nothing.
    let (none, none7) = (vec![false; sel.all.len()], vec![false; sel.t7.len()]);
    let (run_these, run7) = if args.report_only {
        (&none, &none7)
    } else {
        (&sel.selected, &sel.t7_selected)
    };
    // The DT victims first: the attacks on them need their `train-dt` runs.
    let none_dt = vec![false; sel.dt.len()];
    let dt_records = match &profile.dt {
        Some(spec) => {
            let run_dt = if args.report_only {
                &none_dt
            } else {
                &sel.dt_selected
            };
            dt::run(spec, run_dt, &opts)
        }
        None => Vec::new(),
    };
    let records = runner::run_all(&profile, &sel.all, run_these, &opts);
    let mut dt_failed = failed_ids(&dt_records);
    if let Some(spec) = profile.dt.as_ref().filter(|_| !args.report_only) {
        dt_failed.extend(dt::render_gifs(spec, &records, &victims_dir, &battle));
    }
    let dt_report = profile
        .dt
        .as_ref()
        .map(|spec| dt::report(spec, &out.join("runs"), &victims_dir, &records));
    let t7_records = match &profile.robust {
        Some(spec) => table7::run(&profile, spec, run7, &opts),
        None => Vec::new(),
    };
    let t7_report = table7_report(&profile, &out, &t7_records);
    let ctx = report::ReportContext {
        profile: &profile,
        out: &out,
        command: invocation(),
        battle_version,
        victims: &victims,
        jobs,
        threads,
        resume,
        started,
        wall_s: t0.elapsed().as_secs_f64(),
        build_s,
        git: git_description(&root),
        table7: t7_report.as_ref(),
        dt: dt_report.as_ref(),
    };
    let written = report::write(&ctx, &records)?;
    println!("{}", written.main_table);
    println!(
        "reproduce: report {} and {} ({:.0} s)",
        written.report.display(),
        written.summary.display(),
        t0.elapsed().as_secs_f64()
    );
    if let Some(dest) = &args.publish {
        let home = std::env::var_os("HOME").map(PathBuf::from);
        let portable = publish::Portable::new(&root, home.as_deref());
        let n = publish::publish(&out, dest, &portable)?;
        println!("reproduce: published {n} files to {}", dest.display());
    }
    let mut failed: Vec<String> = records
        .iter()
        .filter(|r| r.outcome == runner::Outcome::Failed)
        .map(|r| r.experiment.id.clone())
        .collect();
    failed.extend(failed_ids(&t7_records));
    failed.extend(dt_failed);
    if !failed.is_empty() {
        bail!(
            "{} experiment(s) failed: {} (logs in {})",
            failed.len(),
            failed.join(", "),
            out.join("logs").display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::matches;

    #[test]
    fn only_patterns_are_substrings_or_globs() {
        let id = "drawer-open.manipulation.battle.fb3000.eps0.1.s0";
        assert!(matches("drawer-open", id));
        assert!(matches("*.battle.*", id));
        assert!(matches("drawer*s0", id));
        assert!(!matches("faucet", id));
        assert!(!matches("*.sa-rl.*", id));
        assert!(matches("*", id));
    }
}
