//! Running the experiments: the `battle` binary built once, victims found (or, for the smoke
//! profile's tests, trained), and `battle attack` subprocesses run N at a time. A run dir with a
//! `summary.json` written for the same command is finished and skipped; one without is resumed
//! (`battle attack --resume DIR` where the binary has it, else restarted in place).

use super::profile::{Experiment, Profile, Zoo, victim_task};
use anyhow::{Context, Result, bail};
use battle::scripted_intention::IntentionKind;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::Instant;

/// The file xtask writes into each run dir before starting it: the experiment's command, so a
/// finished run of a different command (an edited profile) is rerun instead of reused.
pub const EXPERIMENT_FILE: &str = "xtask-experiment.json";

/// Writes `bytes` to `path` atomically: a temporary file in the same dir, fsynced, renamed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("creating `{}`", dir.display()))?;
    let name = path
        .file_name()
        .with_context(|| format!("`{}` has no file name", path.display()))?;
    let tmp = dir.join(format!(
        ".{}.{}.tmp",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("writing `{}`", path.display()));
    }
    Ok(())
}

/// The cargo profile this executable was built with ([`profile_of`] its path).
pub fn own_profile() -> String {
    std::env::current_exe().map_or_else(|_| "release".into(), |exe| profile_of(&exe))
}

/// The cargo profile of the executable at `exe`, from where cargo puts it:
/// `<target>/<dir>/NAME` or, for a test binary, `<target>/<dir>/deps/NAME`, `<dir>` being the
/// profile's name (`debug` for `dev`). `release` for a path of another shape.
pub fn profile_of(exe: &Path) -> String {
    let mut dir = exe.parent();
    if dir.and_then(Path::file_name).is_some_and(|n| n == "deps") {
        dir = dir.and_then(Path::parent);
    }
    let in_target = dir
        .and_then(Path::parent)
        .and_then(Path::file_name)
        .is_some_and(|n| n == "target");
    match dir.and_then(Path::file_name).and_then(|n| n.to_str()) {
        Some("debug") => "dev".into(),
        Some(name @ ("release" | "optimized")) => name.into(),
        Some(name) if in_target => name.into(),
        _ => "release".into(),
    }
}

/// Builds the `battle` binary with the profile xtask itself was built with ([`own_profile`]:
/// `optimized` under `cargo xtask`), so the workspace is compiled once for both, in the workspace
/// at `root`, and returns its path, as cargo reports it.
pub fn build_battle(root: &Path) -> Result<PathBuf> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let profile = own_profile();
    let shown = format!("cargo build --profile {profile} -p battle --bin battle");
    eprintln!("reproduce: {shown}");
    let out = Command::new(&cargo)
        .current_dir(root)
        .args([
            "build",
            "--profile",
            &profile,
            "-p",
            "battle",
            "--bin",
            "battle",
            "--message-format=json-render-diagnostics",
        ])
        .stderr(Stdio::inherit())
        .output()
        .with_context(|| format!("running `{shown}`"))?;
    if !out.status.success() {
        bail!("`{shown}` failed ({})", out.status);
    }
    let stdout = String::from_utf8_lossy(&out.stdout);
    for line in stdout.lines() {
        let Ok(msg) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        if msg["reason"] == "compiler-artifact"
            && msg["target"]["name"] == "battle"
            && let Some(exe) = msg["executable"].as_str()
        {
            return Ok(PathBuf::from(exe));
        }
    }
    bail!("`cargo build` did not report the `battle` executable")
}

/// Output of a command: its status and its stdout as text.
pub(crate) fn run_capture(cmd: &mut Command, what: &str) -> Result<String> {
    let out = cmd
        .stderr(Stdio::piped())
        .output()
        .with_context(|| format!("running {what}"))?;
    if !out.status.success() {
        bail!(
            "{what} failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// `battle version`'s line.
pub fn battle_version(battle: &Path) -> Result<String> {
    Ok(
        run_capture(Command::new(battle).arg("version"), "`battle version`")?
            .trim()
            .to_owned(),
    )
}

/// Whether this `battle attack` can resume an interrupted run (`--resume DIR`).
pub fn resume_supported(battle: &Path) -> Result<bool> {
    let help = run_capture(
        Command::new(battle).args(["attack", "--help"]),
        "`battle attack --help`",
    )?;
    Ok(help.contains("--resume"))
}

/// A victim used by the profile.
#[derive(Clone, Debug, Serialize)]
pub struct VictimInfo {
    /// The task it was trained on.
    pub task: String,
    /// Its directory (a checkpoint dir, or a `train-victim` run dir).
    pub path: PathBuf,
    /// `victim.json` beside the checkpoint (how it was made), or the `train-victim`
    /// `summary.json`, if either exists.
    pub description: Option<serde_json::Value>,
    /// Whether this invocation trained it (`--train-missing-victims`): a throwaway victim.
    pub trained_here: bool,
}

/// Whether `dir` holds a victim: a shipped one (`victim.json`) or a checkpoint (`agent.json`),
/// in it or in its `victim/`.
fn has_checkpoint(dir: &Path) -> bool {
    [dir.to_path_buf(), dir.join("victim")]
        .iter()
        .any(|d| d.join("victim.json").is_file() || d.join("agent.json").is_file())
}

/// A JSON file's value, or `None` if it is missing or not JSON.
pub(crate) fn read_json(path: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(path).ok()?;
    serde_json::from_str(&text).ok()
}

/// The victims of `experiments` (each `<zoo dir>/<task>`, [`Zoo::dir`]) and of `more_tasks` under
/// `victims`. Missing ones are trained with `battle train-victim` at `train_steps` steps (tiny
/// settings, for the smoke test) if given, else an error naming each missing file and the command
/// that makes it.
pub fn prepare_victims(
    battle: &Path,
    victims: &Path,
    experiments: &[Experiment],
    more_tasks: &[&str],
    train_steps: Option<u64>,
) -> Result<Vec<VictimInfo>> {
    let mut tasks: Vec<(Zoo, &str)> = experiments
        .iter()
        .filter(|e| e.against.is_none())
        // A DT row needs the task's expert, which its dataset rolls out.
        .map(|e| match e.zoo {
            Zoo::Dt => (Zoo::Trained, e.task),
            z => (z, victim_task(e.task, e.scenario)),
        })
        .chain(more_tasks.iter().map(|&t| (Zoo::Trained, t)))
        .collect();
    tasks.sort_unstable_by_key(|&(z, t)| (z == Zoo::Cloned, t));
    tasks.dedup();
    let dir = |&(zoo, task): &(Zoo, &str)| zoo.dir(victims).join(task);
    let missing: Vec<(Zoo, &str)> = tasks
        .iter()
        .copied()
        .filter(|z| !has_checkpoint(&dir(z)))
        .collect();
    let mut trained = Vec::new();
    match train_steps {
        None if !missing.is_empty() => {
            let lines: Vec<String> = missing
                .iter()
                .map(|z| {
                    let (d, t) = (dir(z), z.1);
                    let how = match z.0 {
                        Zoo::Trained | Zoo::Dt => format!(
                            "make it with `assets/victims/train.sh {t}` (`battle train-victim`), or attack the cloned zoo with `--victims assets/victims-cloned`"
                        ),
                        Zoo::Cloned => "a cloned victim (the repository ships them in `assets/victims-cloned`)".to_owned(),
                    };
                    format!(
                        "  {} (or a checkpoint's {}): {how}",
                        d.join("victim.json").display(),
                        d.join("agent.json").display(),
                    )
                })
                .collect();
            bail!(
                "missing victim checkpoints under `{}`:\n{}\n(or pass --victims DIR, or \
                 --train-missing-victims STEPS for throwaway victims)",
                victims.display(),
                lines.join("\n")
            );
        }
        None => {}
        Some(steps) => {
            for z in &missing {
                let (out, t) = (dir(z), z.1);
                let seed_steps = (steps / 2).max(1);
                eprintln!(
                    "reproduce: training a throwaway victim for {t} ({steps} steps) into {}",
                    out.display()
                );
                // train-victim's SAC section: `sac` for the Sawyer tasks, `classic` for the others.
                let section = if envs::Task::from_name(t).is_some() {
                    "sac"
                } else {
                    "classic"
                };
                let mut cmd = Command::new(battle);
                cmd.args(["train-victim", "--task", t, "--steps", &steps.to_string()])
                    .args(["--set", &format!("{section}.num_seed_steps={seed_steps}")])
                    .args(["--set", &format!("{section}.learning_starts={seed_steps}")])
                    .args(["--set", &format!("{section}.sac.batch_size=64")])
                    .args(["--set", "eval_episodes=2"])
                    .arg("--out")
                    .arg(&out)
                    .env("RAYON_NUM_THREADS", "1");
                run_capture(&mut cmd, &format!("`battle train-victim --task {t}`"))?;
                trained.push(*z);
            }
        }
    }
    Ok(tasks
        .iter()
        .map(|z| {
            let path = dir(z);
            let description = read_json(&path.join("victim.json"))
                .or_else(|| read_json(&path.join("victim").join("victim.json")))
                .or_else(|| read_json(&path.join("summary.json")));
            VictimInfo {
                task: z.1.to_owned(),
                path,
                description,
                trained_here: trained.contains(z),
            }
        })
        .collect())
}

/// The exact `battle attack` arguments of `e` under `profile` (after the binary).
pub fn attack_args(
    e: &Experiment,
    profile: &Profile,
    victims: &Path,
    run_dir: &Path,
) -> Vec<String> {
    let victim = match &e.against {
        Some(id) => run_dir
            .parent()
            .unwrap_or(Path::new("."))
            .join(id)
            .join("victim"),
        // The DT trained here from the task's expert: its `train-dt` run, as it is.
        None if e.zoo == Zoo::Dt => run_dir
            .parent()
            .unwrap_or(Path::new("."))
            .join(super::dt::train_id(e.task)),
        None => e.zoo.dir(victims).join(victim_task(e.task, e.scenario)),
    };
    let mut args: Vec<String> = [
        "attack",
        "--method",
        e.method.cli(),
        "--scenario",
        e.scenario.cli(),
        "--task",
        e.task,
    ]
    .into_iter()
    .map(str::to_owned)
    .collect();
    args.extend([
        "--victim".into(),
        victim.display().to_string(),
        "--feedback".into(),
        e.feedback.to_string(),
        "--budget".into(),
        e.budget.to_string(),
        "--steps".into(),
        e.steps.to_string(),
        "--seed".into(),
        e.seed.to_string(),
        "--set".into(),
        format!("eval_episodes={}", profile.eval_episodes),
    ]);
    for (set, _) in profile.sets.iter().chain(e.sets) {
        args.extend(["--set".into(), (*set).to_owned()]);
    }
    if e.intention == IntentionKind::Scripted {
        args.extend(["--set".into(), "intention=\"scripted\"".into()]);
    }
    args.extend(["--out".into(), run_dir.display().to_string()]);
    args
}

/// A command line as one shell-quoted string.
pub fn shell_line(program: &str, args: &[String]) -> String {
    let quote = |s: &str| {
        if !s.is_empty()
            && s.chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@".contains(c))
        {
            s.to_owned()
        } else {
            format!("'{}'", s.replace('\'', r"'\''"))
        }
    };
    std::iter::once(program)
        .chain(args.iter().map(String::as_str))
        .map(quote)
        .collect::<Vec<_>>()
        .join(" ")
}

/// What happened to an experiment in this invocation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Finished before, with the same command: reused.
    Skipped,
    /// Run from the start here.
    Ran,
    /// An interrupted run continued here with `--resume`.
    Resumed,
    /// An interrupted run restarted here (no `--resume` in this binary, or it failed).
    Restarted,
    /// The command failed.
    Failed,
    /// Filtered out by `--only` and not finished before.
    NotRun,
}

/// One `battle` process of a profile: an attack experiment, or one of Table 7's robust
/// trainings and evaluations.
pub trait Job: Clone + Send + Sync {
    /// Unique name, also the run dir's name.
    fn id(&self) -> &str;
    /// The exact `battle` arguments (after the binary) that make `run_dir`.
    fn args(&self, run_dir: &Path) -> Vec<String>;
    /// The subcommand that continues an interrupted run with `--resume RUN_DIR`, if it has one.
    fn resumable(&self) -> Option<&'static str>;
    /// Its stage: a job may start once every job of the stages before has ended.
    fn stage(&self) -> usize {
        0
    }
    /// Its length in steps, where known (for progress).
    fn steps(&self) -> Option<u64> {
        None
    }
}

/// A job's record in this invocation.
#[derive(Clone, Debug)]
pub struct RunRecord<E = Experiment> {
    /// The job.
    pub experiment: E,
    /// Its run dir.
    pub run_dir: PathBuf,
    /// Its log (stdout and stderr of `battle attack`).
    pub log: PathBuf,
    /// The exact command.
    pub command: String,
    /// What happened.
    pub outcome: Outcome,
    /// Seconds the subprocess(es) took here (0 when skipped).
    pub process_wall_s: f64,
    /// The error, when it failed.
    pub error: Option<String>,
}

/// The stored form of [`EXPERIMENT_FILE`].
#[derive(Serialize, Deserialize, PartialEq, Debug)]
pub(crate) struct ExperimentFile {
    pub(crate) id: String,
    pub(crate) args: Vec<String>,
}

/// Settings of [`run_all`].
pub struct RunOptions<'a> {
    /// The `battle` binary.
    pub battle: &'a Path,
    /// Where the victims are.
    pub victims: &'a Path,
    /// `results/<profile>`.
    pub out: &'a Path,
    /// Parallel processes.
    pub jobs: usize,
    /// `RAYON_NUM_THREADS` of each process.
    pub threads: usize,
    /// Whether `battle attack --resume` exists.
    pub resume: bool,
}

/// An attack experiment with the profile and victims its command needs.
#[derive(Clone)]
pub struct AttackJob<'a> {
    /// The experiment.
    pub experiment: Experiment,
    profile: &'a Profile,
    victims: &'a Path,
}

/// `experiments` of `profile` as jobs, their victims under `victims`.
pub fn attack_jobs<'a>(
    profile: &'a Profile,
    experiments: &[Experiment],
    victims: &'a Path,
) -> Vec<AttackJob<'a>> {
    experiments
        .iter()
        .map(|e| AttackJob {
            experiment: e.clone(),
            profile,
            victims,
        })
        .collect()
}

impl Job for AttackJob<'_> {
    fn id(&self) -> &str {
        &self.experiment.id
    }

    fn args(&self, run_dir: &Path) -> Vec<String> {
        attack_args(&self.experiment, self.profile, self.victims, run_dir)
    }

    fn resumable(&self) -> Option<&'static str> {
        Some("attack")
    }

    /// An attack on a DT trained here waits for its training (stage 1 of [`super::dt`]).
    fn stage(&self) -> usize {
        if self.experiment.zoo == Zoo::Dt { 2 } else { 0 }
    }

    fn steps(&self) -> Option<u64> {
        Some(self.experiment.steps)
    }
}

/// Runs `selected` experiments of `profile` (the others only reported, if finished before).
pub fn run_all(
    profile: &Profile,
    all: &[Experiment],
    selected: &[bool],
    opts: &RunOptions<'_>,
) -> Vec<RunRecord> {
    let jobs = attack_jobs(profile, all, opts.victims);
    run_jobs(&jobs, selected, opts, "experiments")
        .into_iter()
        .map(|r| RunRecord {
            experiment: r.experiment.experiment,
            run_dir: r.run_dir,
            log: r.log,
            command: r.command,
            outcome: r.outcome,
            process_wall_s: r.process_wall_s,
            error: r.error,
        })
        .collect()
}

/// Runs the `selected` of `all` stage by stage ([`Job::stage`] `s` named `names[s]` in the
/// progress lines): a stage starts when the one before has ended. The records are in `all`'s
/// order within each stage, the stages in order.
pub fn run_staged<E: Job>(
    all: &[E],
    selected: &[bool],
    opts: &RunOptions<'_>,
    names: &[&str],
) -> Vec<RunRecord<E>> {
    let mut records = Vec::new();
    for (s, what) in names.iter().enumerate() {
        let idx: Vec<usize> = (0..all.len()).filter(|&i| all[i].stage() == s).collect();
        let these: Vec<E> = idx.iter().map(|&i| all[i].clone()).collect();
        let sel: Vec<bool> = idx.iter().map(|&i| selected[i]).collect();
        records.extend(run_jobs(&these, &sel, opts, what));
    }
    records
}

/// Runs the `selected` of `all` jobs, `opts.jobs` at a time, each into `OUT/runs/<id>` with its
/// log in `OUT/logs/<id>.log`; a job finished before with the same command is skipped. `what`
/// names them in the progress lines.
pub fn run_jobs<E: Job>(
    all: &[E],
    selected: &[bool],
    opts: &RunOptions<'_>,
    what: &str,
) -> Vec<RunRecord<E>> {
    let records: Vec<RunRecord<E>> = all
        .iter()
        .map(|e| {
            let run_dir = opts.out.join("runs").join(e.id());
            let args = e.args(&run_dir);
            RunRecord {
                experiment: e.clone(),
                log: opts.out.join("logs").join(format!("{}.log", e.id())),
                command: shell_line(&opts.battle.display().to_string(), &args),
                run_dir,
                outcome: Outcome::NotRun,
                process_wall_s: 0.0,
                error: None,
            }
        })
        .collect();
    let queue: Mutex<VecDeque<usize>> = Mutex::new(VecDeque::new());
    let records = Mutex::new(records);
    let total = selected.iter().filter(|s| **s).count();
    let done = Mutex::new(0usize);
    {
        let mut q = queue.lock().expect("queue");
        let mut recs = records.lock().expect("records");
        for (i, r) in recs.iter_mut().enumerate() {
            let args = r.experiment.args(&r.run_dir);
            let same = read_experiment_file(&r.run_dir).is_some_and(|f| f.args == args);
            if same && battle::RunDir::is_finished(&r.run_dir) {
                r.outcome = Outcome::Skipped;
            } else if selected[i] {
                q.push_back(i);
            }
        }
        let skipped = recs
            .iter()
            .zip(selected)
            .filter(|(r, s)| **s && r.outcome == Outcome::Skipped)
            .count();
        if total > 0 {
            eprintln!(
                "reproduce: {total} {what} selected, {skipped} finished before (skipped), {} to \
                 run, {} at a time, {} thread(s) each",
                q.len(),
                opts.jobs,
                opts.threads
            );
        }
    }
    std::thread::scope(|s| {
        for _ in 0..opts.jobs.max(1) {
            s.spawn(|| {
                loop {
                    let Some(i) = queue.lock().expect("queue").pop_front() else {
                        break;
                    };
                    let (job, run_dir, log) = {
                        let r = &records.lock().expect("records")[i];
                        (r.experiment.clone(), r.run_dir.clone(), r.log.clone())
                    };
                    let t0 = Instant::now();
                    let result = run_one(&job, &run_dir, &log, opts);
                    let wall = t0.elapsed().as_secs_f64();
                    let mut recs = records.lock().expect("records");
                    let r = &mut recs[i];
                    r.process_wall_s = wall;
                    match result {
                        Ok(outcome) => r.outcome = outcome,
                        Err(e) => {
                            r.outcome = Outcome::Failed;
                            r.error = Some(format!("{e:#}"));
                        }
                    }
                    let mut n = done.lock().expect("done");
                    *n += 1;
                    eprintln!(
                        "reproduce: [{}] {:?} {} ({wall:.0} s){}",
                        *n,
                        r.outcome,
                        r.experiment.id(),
                        r.error
                            .as_deref()
                            .map(|e| format!(": {e}; log {}", r.log.display()))
                            .unwrap_or_default()
                    );
                }
            });
        }
    });
    records.into_inner().expect("records")
}

/// The experiment file of `run_dir`, if it has a readable one.
pub(crate) fn read_experiment_file(run_dir: &Path) -> Option<ExperimentFile> {
    let text = std::fs::read_to_string(run_dir.join(EXPERIMENT_FILE)).ok()?;
    serde_json::from_str(&text).ok()
}

/// Records in `run_dir` that it runs experiment `id` with `args` (atomically).
pub(crate) fn write_experiment_file(run_dir: &Path, id: &str, args: &[String]) -> Result<()> {
    let file = ExperimentFile {
        id: id.to_owned(),
        args: args.to_vec(),
    };
    write_atomic(
        &run_dir.join(EXPERIMENT_FILE),
        &serde_json::to_vec_pretty(&file)?,
    )
}

/// Runs (or resumes) one job, its output appended to `log`.
fn run_one<E: Job>(e: &E, run_dir: &Path, log: &Path, opts: &RunOptions<'_>) -> Result<Outcome> {
    let args = e.args(run_dir);
    let previous = read_experiment_file(run_dir);
    let same_command = previous.as_ref().is_some_and(|f| f.args == args);
    let interrupted = same_command && run_dir.join(battle::CONFIG_FILE).is_file();
    std::fs::create_dir_all(run_dir)
        .with_context(|| format!("creating the run dir `{}`", run_dir.display()))?;
    write_experiment_file(run_dir, e.id(), &args)?;
    if let Some(command) = e.resumable().filter(|_| interrupted && opts.resume) {
        let resume = [
            command.to_owned(),
            "--resume".to_owned(),
            run_dir.display().to_string(),
        ];
        match spawn_logged(opts, e.id(), &resume, log) {
            Ok(()) => return Ok(Outcome::Resumed),
            Err(err) => eprintln!(
                "reproduce: {}: resuming failed ({err:#}); restarting it",
                e.id()
            ),
        }
    }
    // A finished run of another command (an edited profile) is replaced: --force.
    let mut full = args;
    if battle::RunDir::is_finished(run_dir) {
        full.push("--force".into());
    }
    spawn_logged(opts, e.id(), &full, log)?;
    Ok(if interrupted {
        Outcome::Restarted
    } else {
        Outcome::Ran
    })
}

/// Runs `battle ARGS` with its stdout and stderr appended to `log`, each stderr line (progress
/// every 30 s, evaluations, warnings) also forwarded to ours prefixed with the experiment's `id`;
/// fails on a non-zero exit or if no `summary.json` appeared.
fn spawn_logged(opts: &RunOptions<'_>, id: &str, args: &[String], log: &Path) -> Result<()> {
    use std::io::{BufRead, Write};
    if let Some(dir) = log.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating `{}`", dir.display()))?;
    }
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("opening the log `{}`", log.display()))?;
    writeln!(
        file,
        "$ RAYON_NUM_THREADS={} {}",
        opts.threads,
        shell_line(&opts.battle.display().to_string(), args)
    )?;
    let mut child = Command::new(opts.battle)
        .args(args)
        .env("RAYON_NUM_THREADS", opts.threads.to_string())
        .stdin(Stdio::null())
        .stdout(file.try_clone()?)
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("starting `battle {}`", args[0]))?;
    let stderr = child.stderr.take().expect("stderr is piped");
    for line in std::io::BufReader::new(stderr).lines() {
        let line = line.with_context(|| format!("reading `battle {}`'s stderr", args[0]))?;
        writeln!(file, "{line}").with_context(|| format!("appending to `{}`", log.display()))?;
        eprintln!("reproduce: {id}: {line}");
    }
    let status = child
        .wait()
        .with_context(|| format!("waiting for `battle {}`", args[0]))?;
    if !status.success() {
        bail!("`battle {}` exited with {status}", args[0]);
    }
    let out = args
        .iter()
        .position(|a| a == "--out" || a == "--resume")
        .and_then(|i| args.get(i + 1))
        .map(PathBuf::from);
    if let Some(dir) = out
        && !battle::RunDir::is_finished(&dir)
    {
        bail!(
            "`battle {}` exited without writing `{}`",
            args[0],
            dir.join(battle::SUMMARY_FILE).display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn battle_is_built_with_the_profile_xtask_was_built_with() {
        for (exe, profile) in [
            ("/w/target/optimized/xtask", "optimized"),
            ("/w/target/release/deps/xtask-0123abcd", "release"),
            ("/w/target/debug/xtask", "dev"),
            ("/w/target/bench-lto/xtask", "bench-lto"),
            ("/usr/local/bin/xtask", "release"),
        ] {
            assert_eq!(profile_of(Path::new(exe)), profile, "{exe}");
        }
        // This test binary's own profile: `release` under the CI's `cargo test --release`.
        let own = own_profile();
        if cfg!(debug_assertions) {
            assert_eq!(own, "dev");
        } else {
            assert!(own == "release" || own == "optimized", "{own}");
        }
    }
}
