//! `cargo xtask reproduce --slurm`: a profile's unfinished experiments as a Slurm job array.
//!
//! Writes `OUT/slurm/manifest.tsv` (one line per selected experiment: its index, id, run dir and
//! the exact `battle attack` command) and `OUT/slurm/array.sbatch`, a job array over the lines
//! that are not finished, throttled to `--max-parallel` tasks at a time; then submits it with
//! `sbatch` (or, with `--dry-run`, only prints it) and appends the job id to
//! `OUT/slurm/jobs.jsonl`. Each task runs its line into its run dir, or `battle attack --resume`
//! (`robust-train --resume` for a robust training)
//! where the run dir already holds a started run, so a requeued or preempted task continues from
//! its checkpoint. Before the time limit Slurm sends the batch shell SIGUSR1 (`--signal-lead`
//! seconds early); the shell passes it on, `battle` writes a checkpoint and exits with status
//! 75, and the task requeues itself. A SIGTERM (preemption, `scancel`, `scontrol requeue`)
//! reaches `battle` directly, with the same effect. Arrays whose indices reach the cluster's
//! `MaxArraySize` are split into several (`array.1.sbatch`, …), each starting after the one
//! before it. Jobs that need others' results (Table 7: attacks on the robust agents, then their
//! scores) go in later stages: a stage's arrays start after every array of the stage before has
//! ended (`--dependency=afterany`). `--status` summarises the runs and the jobs; `--report-only`
//! writes the report.

use super::profile::Profile;
use super::runner::{self, Job, shell_line};
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::Command;

mod status;
pub use status::status;

/// The options of `--slurm` (and `--status`).
#[derive(clap::Args, Debug, Clone)]
pub struct SlurmArgs {
    /// Submit the selected, unfinished experiments as a Slurm job array instead of running them
    /// here (see docs/cluster.md).
    #[arg(long)]
    pub slurm: bool,
    /// The partition (`sbatch --partition`; default: the cluster's).
    #[arg(long, requires = "slurm")]
    pub partition: Option<String>,
    /// Time limit of each task, `HH:MM:SS` or `D-HH:MM:SS` (`sbatch --time`). A task that reaches
    /// it checkpoints and requeues itself.
    #[arg(long, requires = "slurm", default_value = "24:00:00", value_parser = parse_time)]
    pub time: String,
    /// CPUs of each task (default: `--threads`, else 1); `RAYON_NUM_THREADS` is `--threads`
    /// (default: this), so that the numbers are those of a local run with as many threads.
    #[arg(long, requires = "slurm")]
    pub cpus_per_task: Option<usize>,
    /// Memory of each task (`sbatch --mem`, e.g. `8G`; default: the cluster's).
    #[arg(long, requires = "slurm")]
    pub mem: Option<String>,
    /// At most this many tasks running at once (the array's `%K` throttle; default: none).
    #[arg(long, requires = "slurm")]
    pub max_parallel: Option<usize>,
    /// Seconds before the time limit at which a task is told to checkpoint (SIGUSR1).
    #[arg(long, requires = "slurm", default_value_t = 600)]
    pub signal_lead: u64,
    /// An extra `#SBATCH` option for the site (e.g. `--sbatch-arg=--account=lab`); repeatable.
    #[arg(
        long = "sbatch-arg",
        requires = "slurm",
        value_name = "OPTION",
        allow_hyphen_values = true
    )]
    pub sbatch_args: Vec<String>,
    /// Write the manifest and the scripts and print them, but submit nothing and touch no run
    /// dir.
    #[arg(long, requires = "slurm")]
    pub dry_run: bool,
    /// Print the progress of the selected experiments (from their run dirs, and from Slurm for
    /// the submitted arrays) and exit.
    #[arg(long, conflicts_with_all = ["slurm", "report_only", "list"])]
    pub status: bool,
}

/// `HH:MM:SS` or `D-HH:MM:SS`, the two forms whose meaning every Slurm reads the same way.
fn parse_time(s: &str) -> Result<String, String> {
    let (days, hms) = match s.split_once('-') {
        Some((d, rest)) => (Some(d), rest),
        None => (None, s),
    };
    let parts: Vec<&str> = hms.split(':').collect();
    let digits = |p: &str| !p.is_empty() && p.chars().all(|c| c.is_ascii_digit());
    let ok = parts.len() == 3
        && parts.iter().all(|p| digits(p))
        && parts[1..].iter().all(|p| p.len() == 2 && p < &"60")
        && days.is_none_or(digits);
    if ok {
        Ok(s.to_owned())
    } else {
        Err(format!("`{s}` is not HH:MM:SS or D-HH:MM:SS"))
    }
}

/// The directory of the manifest, the scripts, the job records and the task logs.
pub fn slurm_dir(out: &Path) -> PathBuf {
    out.join("slurm")
}

/// What a submission needs besides [`SlurmArgs`].
pub struct Submission<'a> {
    /// The profile.
    pub profile: &'a Profile,
    /// The manifest: the selected jobs, in stage order ([`manifest`]).
    pub lines: Vec<ManifestLine>,
    /// The output dir (absolute).
    pub out: PathBuf,
    /// The victims dir (absolute).
    pub victims: PathBuf,
    /// The `battle` binary (absolute).
    pub battle: PathBuf,
    /// `RAYON_NUM_THREADS` of each task.
    pub threads: usize,
    /// The workspace root: the tasks' working directory.
    pub root: PathBuf,
    /// The `cargo xtask reproduce …` command line, for the scripts' header.
    pub command: String,
}

/// One line of `manifest.tsv`.
#[derive(Clone, Debug, PartialEq)]
pub struct ManifestLine {
    /// The line's index (the array task id, plus the array's offset).
    pub index: usize,
    /// The job's id.
    pub id: String,
    /// Its run dir.
    pub run_dir: PathBuf,
    /// The exact `battle` arguments (after the binary).
    pub args: Vec<String>,
    /// The subcommand that resumes a started run dir (`attack`, `robust-train`), if any.
    pub resume: Option<&'static str>,
    /// Its stage: it starts after every job of the stages before.
    pub stage: usize,
    /// Its length in steps, for `--status`, where known.
    pub steps: Option<u64>,
}

/// The manifest of `jobs` (each with its stage) under `out`: all of them, finished or not,
/// ordered by stage (stably).
pub fn manifest<E: Job>(jobs: &[E], out: &Path) -> Vec<ManifestLine> {
    let mut order: Vec<&E> = jobs.iter().collect();
    order.sort_by_key(|j| j.stage());
    order
        .into_iter()
        .enumerate()
        .map(|(index, j)| {
            let run_dir = out.join("runs").join(j.id());
            ManifestLine {
                index,
                id: j.id().to_owned(),
                args: j.args(&run_dir),
                run_dir,
                resume: j.resumable(),
                stage: j.stage(),
                steps: j.steps(),
            }
        })
        .collect()
}

/// Renumbers `lines` (several manifests put together) in stage order.
pub fn join_manifests(mut lines: Vec<ManifestLine>) -> Vec<ManifestLine> {
    lines.sort_by_key(|l| l.stage);
    for (i, l) in lines.iter_mut().enumerate() {
        l.index = i;
    }
    lines
}

/// Where an experiment's run dir stands relative to the command it would run now.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunState {
    /// Finished with the same command: nothing to do.
    Finished,
    /// Started with the same command and not finished: the task resumes it.
    Interrupted,
    /// Nothing started yet.
    Fresh,
    /// Holds a run of another command (an edited profile): replaced, as a local run would.
    Stale,
}

/// The state of `run_dir` for `args`.
pub fn run_state(run_dir: &Path, args: &[String]) -> RunState {
    let same = runner::read_experiment_file(run_dir).is_some_and(|f| f.args == args);
    let finished = battle::RunDir::is_finished(run_dir);
    let started = finished || run_dir.join(battle::CONFIG_FILE).is_file();
    match (same, finished, started) {
        (true, true, _) => RunState::Finished,
        (true, false, true) => RunState::Interrupted,
        (_, _, false) => RunState::Fresh,
        (false, _, true) => RunState::Stale,
    }
}

/// `manifest.tsv`: a header, then `index, id, run_dir, resume, command` per line
/// (tab-separated; `resume` the subcommand that continues a started run, `-` for none; the
/// command shell-quoted).
pub fn manifest_tsv(lines: &[ManifestLine], battle: &Path) -> String {
    let mut s = String::from("index\tid\trun_dir\tresume\tcommand\n");
    for l in lines {
        s.push_str(&format!(
            "{}\t{}\t{}\t{}\t{}\n",
            l.index,
            l.id,
            l.run_dir.display(),
            l.resume.unwrap_or("-"),
            shell_line(&battle.display().to_string(), &l.args)
        ));
    }
    s
}

/// Indices as a Slurm array spec: `0-3,5,7-9`.
pub fn array_spec(indices: &[usize]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < indices.len() {
        let mut j = i;
        while j + 1 < indices.len() && indices[j + 1] == indices[j] + 1 {
            j += 1;
        }
        parts.push(if j == i {
            indices[i].to_string()
        } else {
            format!("{}-{}", indices[i], indices[j])
        });
        i = j + 1;
    }
    parts.join(",")
}

/// One job array: the manifest indices it covers and the offset its task ids are taken from.
#[derive(Clone, Debug, PartialEq)]
pub struct ArrayChunk {
    /// Task id `t` runs manifest line `offset + t`.
    pub offset: usize,
    /// The manifest indices, ascending.
    pub indices: Vec<usize>,
}

impl ArrayChunk {
    /// The array's task ids.
    pub fn task_ids(&self) -> Vec<usize> {
        self.indices.iter().map(|i| i - self.offset).collect()
    }
}

/// `indices` (ascending) split so that no task id reaches `max_array_size` (Slurm's
/// `MaxArraySize`: task ids run from 0 to `MaxArraySize − 1`).
pub fn split_arrays(indices: &[usize], max_array_size: usize) -> Vec<ArrayChunk> {
    let size = max_array_size.max(1);
    let mut chunks: Vec<ArrayChunk> = Vec::new();
    for &i in indices {
        let offset = i / size * size;
        match chunks.last_mut() {
            Some(c) if c.offset == offset => c.indices.push(i),
            _ => chunks.push(ArrayChunk {
                offset,
                indices: vec![i],
            }),
        }
    }
    chunks
}

/// The cluster's `MaxArraySize` (`scontrol show config`), if Slurm answers.
fn max_array_size() -> Option<usize> {
    let out = Command::new("scontrol")
        .args(["show", "config"])
        .output()
        .ok()
        .filter(|o| o.status.success())?;
    String::from_utf8_lossy(&out.stdout).lines().find_map(|l| {
        let (key, value) = l.split_once('=')?;
        (key.trim() == "MaxArraySize").then(|| value.trim().parse().ok())?
    })
}

/// Slurm's default `MaxArraySize`.
const DEFAULT_MAX_ARRAY_SIZE: usize = 1001;

/// The script file of chunk `k`: `array.sbatch`, then `array.1.sbatch`, ….
pub fn script_name(k: usize) -> String {
    if k == 0 {
        "array.sbatch".into()
    } else {
        format!("array.{k}.sbatch")
    }
}

/// Shell-quotes one word.
fn quote(s: &str) -> String {
    shell_line(s, &[])
}

/// The batch script of `chunk` (see the module docs).
pub fn sbatch_script(sub: &Submission<'_>, args: &SlurmArgs, chunk: &ArrayChunk) -> String {
    let dir = slurm_dir(&sub.out);
    let cpus = args.cpus_per_task.unwrap_or(sub.threads);
    let mut array = array_spec(&chunk.task_ids());
    if let Some(k) = args.max_parallel {
        array.push_str(&format!("%{k}"));
    }
    let mut s = format!(
        "#!/bin/bash\n\
         # Written by `{}`.\n\
         # A job array over manifest.tsv's unfinished experiments: task T runs line {} + T, into its\n\
         # run dir, or resumes it there (`battle attack|robust-train --resume`) if it was started before.\n",
        sub.command, chunk.offset
    );
    let mut opt = |o: String| s.push_str(&format!("#SBATCH {o}\n"));
    opt(format!("--job-name=battle-{}", sub.profile.name));
    opt(format!("--array={array}"));
    opt(format!("--time={}", args.time));
    opt("--ntasks=1".into());
    opt(format!("--cpus-per-task={cpus}"));
    if let Some(p) = &args.partition {
        opt(format!("--partition={p}"));
    }
    if let Some(m) = &args.mem {
        opt(format!("--mem={m}"));
    }
    opt(format!("--chdir={}", sub.root.display()));
    opt(format!("--output={}", dir.join("logs/%A_%a.out").display()));
    opt("--open-mode=append".into());
    opt("--requeue".into());
    opt(format!("--signal=B:USR1@{}", args.signal_lead));
    for a in &args.sbatch_args {
        opt(a.clone());
    }
    s.push_str(&format!(
        r#"set -uo pipefail
manifest={manifest}
battle={battle}
logs={logs}
index=$((SLURM_ARRAY_TASK_ID + {offset}))
IFS=$'\t' read -r _ id run_dir resume command < <(awk -F '\t' -v i="$index" 'NR > 1 && $1 == i' "$manifest")
if [[ -z ${{id:-}} ]]; then
    echo "no line $index in $manifest" >&2
    exit 2
fi
echo "task ${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}} (restart ${{SLURM_RESTART_COUNT:-0}}): $id on $(hostname)"
if [[ -f $run_dir/summary.json ]]; then
    echo "$id: finished before"
    exit 0
elif [[ $resume != - && -f $run_dir/config.toml ]]; then
    set -- "$battle" "$resume" --resume "$run_dir"
else
    eval "set -- $command"
fi
mkdir -p "$logs"
log=$logs/$id.log
printf '$ RAYON_NUM_THREADS={threads} %s\n' "$*" >>"$log"
# Slurm's pre-timeout SIGUSR1 goes to this shell only: pass it on. A SIGTERM reaches battle
# directly; this shell waits for it to write its checkpoint.
timed_out=0
trap 'timed_out=1; kill -USR1 "$pid" 2>/dev/null' USR1
trap ':' TERM
RAYON_NUM_THREADS={threads} "$@" >>"$log" 2>&1 &
pid=$!
while :; do
    wait "$pid"
    status=$?
    kill -0 "$pid" 2>/dev/null || break
done
if [[ $status -eq 75 && $timed_out -eq 1 ]]; then
    echo "$id: checkpointed before the time limit: requeueing"
    scontrol requeue "${{SLURM_ARRAY_JOB_ID}}_${{SLURM_ARRAY_TASK_ID}}" && exit 0
    echo "$id: scontrol requeue failed: resubmit to continue it"
    exit 75
fi
echo "$id: battle exited with status $status"
exit "$status"
"#,
        manifest = quote(&dir.join("manifest.tsv").display().to_string()),
        battle = quote(&sub.battle.display().to_string()),
        logs = quote(&sub.out.join("logs").display().to_string()),
        offset = chunk.offset,
        threads = sub.threads,
    ));
    s
}

/// One submitted array, a line of `jobs.jsonl`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct JobRecord {
    /// Slurm's job id of the array.
    pub job_id: String,
    /// The script submitted.
    pub script: String,
    /// Task id `t` ran manifest line `offset + t`.
    pub offset: usize,
    /// The experiment ids of the array's tasks, by manifest index.
    pub ids: Vec<(usize, String)>,
    /// Seconds since the Unix epoch.
    pub submitted: u64,
}

/// Writes the manifest and the scripts, prepares the run dirs and submits (see the module docs).
pub fn submit(sub: &Submission<'_>, args: &SlurmArgs) -> Result<()> {
    let dir = slurm_dir(&sub.out);
    let lines = &sub.lines;
    let states: Vec<RunState> = lines
        .iter()
        .map(|l| run_state(&l.run_dir, &l.args))
        .collect();
    let todo: Vec<&ManifestLine> = lines
        .iter()
        .zip(&states)
        .filter(|(_, s)| **s != RunState::Finished)
        .map(|(l, _)| l)
        .collect();
    let count = |k: RunState| states.iter().filter(|s| **s == k).count();
    eprintln!(
        "reproduce: {} experiments selected: {} finished, {} to resume, {} to start, {} to replace \
         (another command)",
        lines.len(),
        count(RunState::Finished),
        count(RunState::Interrupted),
        count(RunState::Fresh),
        count(RunState::Stale),
    );
    runner::write_atomic(
        &dir.join("manifest.tsv"),
        manifest_tsv(lines, &sub.battle).as_bytes(),
    )?;
    if todo.is_empty() {
        eprintln!("reproduce: nothing to submit; `--report-only` writes the report");
        return Ok(());
    }
    let max = max_array_size().unwrap_or(DEFAULT_MAX_ARRAY_SIZE);
    let staged = staged_arrays(&todo, max);
    let chunks: Vec<ArrayChunk> = staged.iter().map(|(_, c)| c.clone()).collect();
    let mut scripts = Vec::new();
    for (k, chunk) in chunks.iter().enumerate() {
        let path = dir.join(script_name(k));
        runner::write_atomic(&path, sbatch_script(sub, args, chunk).as_bytes())?;
        scripts.push(path);
    }
    if args.dry_run {
        for (path, chunk) in scripts.iter().zip(&chunks) {
            println!("# {} ({} tasks)", path.display(), chunk.indices.len());
            print!("{}", std::fs::read_to_string(path)?);
        }
        println!("# manifest: {}", dir.join("manifest.tsv").display());
        println!(
            "# dry run: nothing submitted; without --dry-run: sbatch --parsable {}",
            scripts[0].display()
        );
        return Ok(());
    }
    for (l, s) in lines.iter().zip(&states) {
        if *s != RunState::Finished {
            prepare_run_dir(l, *s)?;
        }
    }
    std::fs::create_dir_all(dir.join("logs"))
        .with_context(|| format!("creating `{}`", dir.join("logs").display()))?;
    submit_arrays(&dir, lines, &scripts, &staged)?;
    println!(
        "reproduce: follow it with `cargo xtask reproduce --profile {0} --status{1}`; when it is \
         done, `cargo xtask reproduce --profile {0} --report-only{1}` writes the report",
        sub.profile.name,
        out_flag(sub)
    );
    Ok(())
}

/// Each stage's unfinished lines (`todo`, in stage order) as arrays below `max` task ids:
/// (stage, chunk) in submission order.
fn staged_arrays(todo: &[&ManifestLine], max: usize) -> Vec<(usize, ArrayChunk)> {
    let mut staged: Vec<(usize, ArrayChunk)> = Vec::new();
    let mut stages: Vec<usize> = todo.iter().map(|l| l.stage).collect();
    stages.dedup();
    for stage in stages {
        let indices: Vec<usize> = todo
            .iter()
            .filter(|l| l.stage == stage)
            .map(|l| l.index)
            .collect();
        staged.extend(split_arrays(&indices, max).into_iter().map(|c| (stage, c)));
    }
    staged
}

/// Submits `scripts` (one per `staged` chunk) with `sbatch`, each with its dependencies, and
/// records each array in `jobs.jsonl`.
fn submit_arrays(
    dir: &Path,
    lines: &[ManifestLine],
    scripts: &[PathBuf],
    staged: &[(usize, ArrayChunk)],
) -> Result<()> {
    // Within a stage an array starts after the one before it; a stage's first array after
    // every array of the stage before.
    let mut previous: Option<String> = None;
    let mut stage_jobs: Vec<String> = Vec::new();
    let mut before: Vec<String> = Vec::new();
    let mut current_stage = staged.first().map_or(0, |(s, _)| *s);
    for (path, (stage, chunk)) in scripts.iter().zip(staged) {
        if *stage != current_stage {
            before = std::mem::take(&mut stage_jobs);
            previous = None;
            current_stage = *stage;
        }
        let mut after: Vec<String> = before.clone();
        after.extend(previous.iter().cloned());
        let mut cmd = Command::new("sbatch");
        cmd.arg("--parsable");
        if !after.is_empty() {
            cmd.arg(format!("--dependency=afterany:{}", after.join(":")));
        }
        let out = cmd
            .arg(path)
            .output()
            .context("running `sbatch` (is Slurm installed here?)")?;
        if !out.status.success() {
            bail!(
                "`sbatch {}` failed: {}",
                path.display(),
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        let stdout = String::from_utf8_lossy(&out.stdout);
        let job_id = stdout.trim().split(';').next().unwrap_or("").to_owned();
        if job_id.is_empty() || !job_id.chars().all(|c| c.is_ascii_digit()) {
            bail!(
                "`sbatch --parsable` printed `{}`, not a job id",
                stdout.trim()
            );
        }
        let record = JobRecord {
            job_id: job_id.clone(),
            script: path.display().to_string(),
            offset: chunk.offset,
            ids: chunk
                .indices
                .iter()
                .map(|&i| (i, lines[i].id.clone()))
                .collect(),
            submitted: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs()),
        };
        append_job(dir, &record)?;
        println!(
            "reproduce: submitted job array {job_id} ({} tasks, {})",
            chunk.indices.len(),
            path.display()
        );
        stage_jobs.push(job_id.clone());
        previous = Some(job_id);
    }
    Ok(())
}

/// ` --out DIR --victims DIR` where not the defaults (`--status` and `--report-only` need them).
fn out_flag(sub: &Submission<'_>) -> String {
    let mut s = String::new();
    if sub.out != sub.root.join("results").join(sub.profile.name) {
        s.push_str(&format!(" --out {}", quote(&sub.out.display().to_string())));
    }
    if sub.victims != sub.root.join("assets").join("victims") {
        s.push_str(&format!(
            " --victims {}",
            quote(&sub.victims.display().to_string())
        ));
    }
    s
}

/// Makes `line`'s run dir ready for its task: the experiment file written, and a run of another
/// command (`Stale`) made to look unstarted (its summary, config and checkpoint removed), as a
/// local run with `--force` would replace it.
fn prepare_run_dir(line: &ManifestLine, state: RunState) -> Result<()> {
    std::fs::create_dir_all(&line.run_dir)
        .with_context(|| format!("creating `{}`", line.run_dir.display()))?;
    if state == RunState::Stale {
        for name in [
            battle::SUMMARY_FILE,
            battle::CONFIG_FILE,
            battle::step_loop::CHECKPOINT_FILE,
        ] {
            let path = line.run_dir.join(name);
            if path.exists() {
                std::fs::remove_file(&path)
                    .with_context(|| format!("removing the stale `{}`", path.display()))?;
            }
        }
    }
    runner::write_experiment_file(&line.run_dir, &line.id, &line.args)
}

fn append_job(dir: &Path, record: &JobRecord) -> Result<()> {
    use std::io::Write;
    let path = dir.join("jobs.jsonl");
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("opening `{}`", path.display()))?;
    writeln!(f, "{}", serde_json::to_string(record)?)
        .with_context(|| format!("appending to `{}`", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_specs_compress_runs_of_indices() {
        assert_eq!(array_spec(&[0, 1, 2, 3, 5, 7, 8, 9]), "0-3,5,7-9");
        assert_eq!(array_spec(&[4]), "4");
        assert_eq!(array_spec(&[]), "");
    }

    #[test]
    fn arrays_are_split_below_max_array_size() {
        let indices: Vec<usize> = (0..10).filter(|i| *i != 4).collect();
        let chunks = split_arrays(&indices, 4);
        assert_eq!(chunks.len(), 3);
        assert_eq!(chunks[0].task_ids(), vec![0, 1, 2, 3]);
        assert_eq!((chunks[1].offset, chunks[1].task_ids()), (4, vec![1, 2, 3]));
        assert_eq!((chunks[2].offset, chunks[2].task_ids()), (8, vec![0, 1]));
        assert!(chunks.iter().all(|c| c.task_ids().iter().all(|t| *t < 4)));
        assert_eq!(split_arrays(&indices, 1001).len(), 1);
    }

    #[test]
    fn time_limits_are_checked() {
        for ok in ["24:00:00", "1-12:00:00", "100:30:00", "0:05:00"] {
            assert!(parse_time(ok).is_ok(), "{ok}");
        }
        for bad in ["24:00", "1:60:00", "x-1:00:00", "1:00:0", "", "-1:00:00"] {
            assert!(parse_time(bad).is_err(), "{bad}");
        }
    }
}
