//! `cargo xtask reproduce --slurm` against a real Slurm (CI starts a single-node one with
//! `.ci/slurm.sh`, `MaxArraySize=4`, so the smoke profile's eight runs go out as two arrays): the
//! profile run as job arrays reports the numbers of the same profile run locally with the same
//! thread count, and a task interrupted after its first checkpoint — requeued (`scontrol
//! requeue`), or sent the pre-timeout SIGUSR1 — resumes from its checkpoint and ends identical.
//!
//! Without a Slurm (`sinfo` fails) the tests say so and pass, unless `BATTLE_REQUIRE_SLURM=1`
//! (set by `.ci/run`), where they fail.

mod common;

use common::{battle_bin, read_json, xtask_ok};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// One test at a time: both share the node's two CPUs.
static SERIAL: Mutex<()> = Mutex::new(());

/// The longest an array may take here (the smoke profile's tasks take about 20 s each).
const LIMIT: Duration = Duration::from_secs(20 * 60);

fn slurm_available() -> bool {
    let ok = Command::new("sinfo")
        .arg("-h")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        let msg = "no Slurm here (`sinfo` fails); start one with `source .ci/slurm.sh up DIR`";
        assert!(
            std::env::var("BATTLE_REQUIRE_SLURM").as_deref() != Ok("1"),
            "{msg} (BATTLE_REQUIRE_SLURM=1: the Slurm tests must run)"
        );
        eprintln!("skipped: {msg}");
    }
    ok
}

fn run(cmd: &mut Command) -> String {
    let o = cmd.output().expect("running a Slurm command");
    assert!(
        o.status.success(),
        "{cmd:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The common arguments of a `reproduce` invocation of the smoke profile into `out`.
fn reproduce<'a>(out: &'a str, victims: &'a str, battle: &'a str) -> Vec<&'a str> {
    reproduce_profile("smoke", out, victims, battle)
}

/// The common arguments of a `reproduce` invocation of `profile` into `out`.
fn reproduce_profile<'a>(
    profile: &'a str,
    out: &'a str,
    victims: &'a str,
    battle: &'a str,
) -> Vec<&'a str> {
    vec![
        "reproduce",
        "--profile",
        profile,
        "--out",
        out,
        "--victims",
        victims,
        "--battle-bin",
        battle,
        "--threads",
        "1",
    ]
}

/// The job ids `out`'s submissions recorded.
fn job_ids(out: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(out.join("slurm/jobs.jsonl")).expect("jobs.jsonl");
    text.lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["job_id"]
                .as_str()
                .unwrap()
                .to_owned()
        })
        .collect()
}

/// Waits until no task of `out`'s arrays is pending or running.
fn wait_for_arrays(out: &Path) {
    let ids = job_ids(out).join(",");
    let t0 = Instant::now();
    loop {
        let queued = run(Command::new("squeue").args(["-h", "-r", "-j", &ids, "-o", "%i %T"]));
        if queued.trim().is_empty() {
            return;
        }
        assert!(
            t0.elapsed() < LIMIT,
            "arrays {ids} still queued after {LIMIT:?}:\n{queued}"
        );
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// Lets the requeued `task` start again soon and waits until `finished()`. A requeued job waits
/// two minutes before it may start again, so once it has been pending for 2 s its start time is
/// set to now. Not sooner: slurmd revokes the old instance's job credential at the requeue with a
/// one-second resolution, and refuses ("Job credential revoked") a batch job launched within the
/// same second, failing it. Fails with `diagnosis()` if the task leaves the queue unfinished, or
/// after [`LIMIT`].
fn restart_until(task: &str, finished: &dyn Fn() -> bool, diagnosis: &dyn Fn() -> String) {
    let t0 = Instant::now();
    // squeue may briefly list no task of a requeued array: only a long absence is an end.
    let mut absent_since: Option<Instant> = None;
    let mut pending_since: Option<Instant> = None;
    while !finished() {
        let state = run(Command::new("squeue").args(["-h", "-j", task, "-o", "%T"]));
        match state.trim() {
            "" => {
                pending_since = None;
                let since = *absent_since.get_or_insert_with(Instant::now);
                assert!(
                    since.elapsed() < Duration::from_secs(60) || finished(),
                    "{task} left the queue unfinished\n{}",
                    diagnosis()
                );
            }
            "PENDING" => {
                absent_since = None;
                let since = *pending_since.get_or_insert_with(Instant::now);
                if since.elapsed() >= Duration::from_secs(2) {
                    // "Job is no longer pending execution" when it started in between: harmless.
                    let _ = Command::new("scontrol")
                        .args(["update", &format!("JobId={task}"), "StartTime=now"])
                        .stderr(std::process::Stdio::null())
                        .status();
                }
            }
            _ => {
                absent_since = None;
                pending_since = None;
            }
        }
        assert!(
            t0.elapsed() < LIMIT,
            "{task} unfinished after {LIMIT:?}\n{}",
            diagnosis()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// What Slurm and the task's logs say, for a failure message.
fn diagnosis(out: &Path, task: &str, run_dir: &Path) -> String {
    let job = Command::new("scontrol")
        .args(["show", "job", task])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
        .unwrap_or_default();
    let read = |p: PathBuf| {
        std::fs::read_to_string(&p).unwrap_or_else(|e| format!("{}: {e}", p.display()))
    };
    let id = run_dir.file_name().unwrap().to_string_lossy().into_owned();
    format!(
        "scontrol show job {task}:\n{job}\n{task}.out:\n{}\nbattle log:\n{}",
        read(out.join(format!("slurm/logs/{task}.out"))),
        read(out.join("logs").join(format!("{id}.log")))
    )
}

/// The cluster's `MaxArraySize`.
fn max_array_size() -> usize {
    run(Command::new("scontrol").args(["show", "config"]))
        .lines()
        .find_map(|l| {
            let (k, v) = l.split_once('=')?;
            (k.trim() == "MaxArraySize").then(|| v.trim().parse().ok())?
        })
        .expect("MaxArraySize in `scontrol show config`")
}

/// The two reports agree on every number: the tables, and each run's evaluations, labels and
/// metrics rows (byte for byte).
fn assert_same_numbers(local: &Path, slurm: &Path) {
    let (a, b) = (
        read_json(&local.join("summary.json")),
        read_json(&slurm.join("summary.json")),
    );
    assert_eq!(a["tables"], b["tables"], "the report tables differ");
    let ids: Vec<&str> = a["experiments"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["outcome"] != "not_run")
        .map(|e| e["id"].as_str().unwrap())
        .collect();
    assert!(!ids.is_empty());
    for id in ids {
        let (ra, rb) = (local.join("runs").join(id), slurm.join("runs").join(id));
        let (sa, sb) = (
            read_json(&ra.join("summary.json")),
            read_json(&rb.join("summary.json")),
        );
        for key in ["eval", "intention_eval", "labels_used", "steps"] {
            assert_eq!(sa[key], sb[key], "{id}: `{key}` differs");
        }
        let read = |dir: &Path, file: &str| std::fs::read_to_string(dir.join(file)).unwrap();
        assert_eq!(
            read(&ra, "metrics.jsonl"),
            read(&rb, "metrics.jsonl"),
            "{id}: metrics.jsonl differs"
        );
        // The telemetry rows, but for when they were written and how fast it went.
        let rows = |dir: &Path| -> Vec<serde_json::Value> {
            read(dir, "scalars.jsonl")
                .lines()
                .map(|l| {
                    let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                    let row = v.as_object_mut().unwrap();
                    row.retain(|k, _| !battle::telemetry::is_wall_clock(k));
                    v
                })
                .collect()
        };
        assert_eq!(rows(&ra), rows(&rb), "{id}: scalars.jsonl differs");
    }
}

struct Dirs {
    _tmp: tempfile::TempDir,
    root: PathBuf,
    battle: String,
}

impl Dirs {
    fn new() -> Self {
        let tmp = tempfile::tempdir().unwrap();
        Dirs {
            root: tmp.path().to_path_buf(),
            _tmp: tmp,
            battle: battle_bin().to_str().unwrap().to_owned(),
        }
    }

    fn path(&self, name: &str) -> String {
        self.root.join(name).to_str().unwrap().to_owned()
    }
}

/// The local reference run of `profile` into `d`'s `local/`, throwaway victims into `victims/`.
fn local_run(d: &Dirs, profile: &str) {
    let (local, victims) = (d.path("local"), d.path("victims"));
    let mut args = reproduce_profile(profile, &local, &victims, &d.battle);
    args.extend(["--jobs", "2", "--train-missing-victims", "600"]);
    xtask_ok(&args);
}

#[test]
fn the_smoke_profile_as_slurm_arrays_reports_the_numbers_of_a_local_run() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    if !slurm_available() {
        return;
    }
    let d = Dirs::new();
    let (local, slurm, victims) = (d.path("local"), d.path("slurm"), d.path("victims"));
    local_run(&d, "smoke");

    let mut args = reproduce(&slurm, &victims, &d.battle);
    args.extend(["--slurm", "--max-parallel", "2", "--time", "00:30:00"]);
    let mut dry = args.clone();
    dry.push("--dry-run");
    let o = xtask_ok(&dry);
    let printed = String::from_utf8_lossy(&o.stdout);
    assert!(printed.contains("#SBATCH --array=") && printed.contains("nothing submitted"));
    assert!(!Path::new(&slurm).join("slurm/jobs.jsonl").exists());
    assert!(
        !Path::new(&slurm).join("runs").exists(),
        "a dry run touches no run dir"
    );

    let o = xtask_ok(&args);
    let arrays = 8usize.div_ceil(max_array_size());
    assert_eq!(
        job_ids(Path::new(&slurm)).len(),
        arrays,
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    wait_for_arrays(Path::new(&slurm));

    let mut status = reproduce(&slurm, &victims, &d.battle);
    status.push("--status");
    let o = xtask_ok(&status);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("8 finished, 0 started, 0 not started"),
        "{text}"
    );
    // Submitting again finds nothing to do.
    let o = xtask_ok(&args);
    assert!(String::from_utf8_lossy(&o.stderr).contains("nothing to submit"));
    assert_eq!(job_ids(Path::new(&slurm)).len(), arrays);

    let mut report = reproduce(&slurm, &victims, &d.battle);
    report.push("--report-only");
    xtask_ok(&report);
    assert_same_numbers(Path::new(&local), Path::new(&slurm));
}

/// Table 7's three stages as staged arrays (the attacks' arrays wait for the robust trainings',
/// the scores' for the attacks'): the same table as a local run, every cell from runs that found
/// the runs they needed.
#[test]
fn table7_as_staged_slurm_arrays_reports_the_numbers_of_a_local_run() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    if !slurm_available() {
        return;
    }
    let d = Dirs::new();
    let (local, slurm, victims) = (d.path("local"), d.path("slurm"), d.path("victims"));
    local_run(&d, "table7-smoke");

    let mut args = reproduce_profile("table7-smoke", &slurm, &victims, &d.battle);
    let mut report = args.clone();
    args.extend(["--slurm", "--max-parallel", "2", "--time", "00:30:00"]);
    xtask_ok(&args);
    let arrays = job_ids(Path::new(&slurm));
    // Manifest lines 0–6 (robust trainings, the non-robust victim's attacks and clean score),
    // 7–21 (attacks on the robust agents, the scores that need no more), 22–30 (the robust
    // agents' scores under attack): each stage's own arrays, split where a task id would reach
    // MaxArraySize (line i goes to the array of i / MaxArraySize).
    let m = max_array_size();
    let arrays_of = |lines: std::ops::Range<usize>| {
        let mut blocks: Vec<usize> = lines.map(|i| i / m).collect();
        blocks.dedup();
        blocks.len()
    };
    assert_eq!(
        arrays.len(),
        arrays_of(0..7) + arrays_of(7..22) + arrays_of(22..31),
        "one stage's arrays never hold another stage's tasks"
    );
    // The last array (a score stage's) waits for the ones before it.
    let last = run(Command::new("scontrol").args(["show", "job", arrays.last().unwrap()]));
    assert!(last.contains("Dependency=afterany:"), "{last}");
    wait_for_arrays(Path::new(&slurm));
    report.push("--report-only");
    xtask_ok(&report);
    let (a, b) = (
        read_json(&Path::new(&local).join("summary.json")),
        read_json(&Path::new(&slurm).join("summary.json")),
    );
    assert!(a["table7"]["tasks"][0]["rows"][0]["attacks"]["battle"]["return_mean"].is_f64());
    assert_eq!(a["table7"], b["table7"], "the Table-7 cells differ\n{last}");
}

/// How a running task is interrupted after its first checkpoint.
#[derive(Clone, Copy, Debug)]
enum Interrupt {
    /// `scontrol requeue`: Slurm's SIGTERM reaches `battle`, and Slurm requeues the task.
    Requeue,
    /// SIGUSR1 to the batch shell only (`scancel --batch`), as Slurm's pre-timeout `--signal=B:`
    /// sends it: the shell passes it on and the task requeues itself.
    TimeLimitSignal,
}

/// One experiment as a one-task array, interrupted after its first checkpoint, started again
/// and compared with the same experiment run locally.
fn interrupted_task_resumes_and_ends_identical(how: Interrupt) {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    if !slurm_available() {
        return;
    }
    let d = Dirs::new();
    let (local, slurm, victims) = (d.path("local"), d.path("slurm"), d.path("victims"));
    let only = "drawer-open.manipulation.battle";
    let mut args = reproduce(&local, &victims, &d.battle);
    args.extend(["--only", only, "--train-missing-victims", "600"]);
    xtask_ok(&args);

    let mut args = reproduce(&slurm, &victims, &d.battle);
    args.extend(["--only", only, "--slurm", "--time", "00:30:00"]);
    xtask_ok(&args);
    let job = &job_ids(Path::new(&slurm))[0];
    let task = format!("{job}_0");
    let run_dir = std::fs::read_dir(Path::new(&slurm).join("runs"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    // The first checkpoint (smoke: every 1000 of 2000 steps), while the task still runs.
    let t0 = Instant::now();
    while !run_dir.join("checkpoint.safetensors").is_file() {
        assert!(
            !run_dir.join("summary.json").exists(),
            "the run finished before its checkpoint was seen"
        );
        assert!(t0.elapsed() < LIMIT, "no checkpoint after {LIMIT:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
    match how {
        Interrupt::Requeue => run(Command::new("scontrol").args(["requeue", &task])),
        Interrupt::TimeLimitSignal => {
            run(Command::new("scancel").args(["--batch", "--signal=USR1", &task]))
        }
    };
    let summary = run_dir.join("summary.json");
    restart_until(&task, &|| summary.is_file(), &|| {
        diagnosis(Path::new(&slurm), &task, &run_dir)
    });
    wait_for_arrays(Path::new(&slurm));

    let id = run_dir.file_name().unwrap().to_str().unwrap();
    let log =
        std::fs::read_to_string(Path::new(&slurm).join("logs").join(format!("{id}.log"))).unwrap();
    let signal = match how {
        Interrupt::Requeue => "SIGTERM",
        Interrupt::TimeLimitSignal => "SIGUSR1",
    };
    assert!(
        log.contains(&format!("stopped by {signal} at step")),
        "{how:?}: {log}"
    );
    assert!(log.contains("resuming from step"), "{how:?}: {log}");
    assert!(log.contains("attack --resume"), "{how:?}: {log}");
    let out =
        std::fs::read_to_string(Path::new(&slurm).join(format!("slurm/logs/{task}.out"))).unwrap();
    assert!(out.contains("(restart 1)"), "{how:?}: {out}");
    if let Interrupt::TimeLimitSignal = how {
        assert!(
            out.contains("checkpointed before the time limit: requeueing"),
            "{out}"
        );
    }

    let mut report = reproduce(&slurm, &victims, &d.battle);
    report.extend(["--only", only, "--report-only"]);
    xtask_ok(&report);
    assert_same_numbers(Path::new(&local), Path::new(&slurm));
}

#[test]
fn a_task_requeued_after_its_first_checkpoint_resumes_and_ends_identical() {
    interrupted_task_resumes_and_ends_identical(Interrupt::Requeue);
}

#[test]
fn a_task_signalled_before_its_time_limit_requeues_itself_and_ends_identical() {
    interrupted_task_resumes_and_ends_identical(Interrupt::TimeLimitSignal);
}

/// A tiny `train-victim` config for `assets/victims/train.sh` (`CONFIG=`).
const TINY_VICTIM: &str = "steps = 4000
seed = 0
eval_episodes = 2
select_every = 1000
select_episodes = 2
checkpoint_every = 500

[sac]
num_seed_steps = 500
learning_starts = 500
eval_frequency = 0

[sac.sac]
hidden_dim = 32
batch_size = 64
";

/// `assets/victims/train.sh`'s environment for a run into `dir`.
fn zoo_env(cmd: &mut Command, dir: &Path, battle: &str) {
    cmd.env("RUNS", dir.join("runs"))
        .env("ASSETS", dir.join("assets"))
        .env("BATTLE", battle)
        .env("CONFIG", dir.parent().unwrap().join("tiny.toml"));
}

/// The victim zoo as a Slurm array (`assets/victims/train.sbatch`, one task per victim, one of
/// them requeued after its first checkpoint) ships the victims `train.sh` trains here, byte for
/// byte.
#[test]
fn the_victim_zoo_as_a_slurm_array_ships_the_victims_train_sh_ships_here() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    if !slurm_available() {
        return;
    }
    let d = Dirs::new();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    std::fs::write(d.root.join("tiny.toml"), TINY_VICTIM).unwrap();
    let tasks = ["drawer-open", "faucet-open"];
    let (local, slurm) = (d.root.join("local"), d.root.join("slurm"));
    let mut here = Command::new("bash");
    here.current_dir(root)
        .arg("assets/victims/train.sh")
        .args(tasks);
    zoo_env(&mut here, &local, &d.battle);
    run(&mut here);

    let mut sbatch = Command::new("sbatch");
    sbatch
        .current_dir(root)
        .arg("--parsable")
        .arg("--array=0-1")
        .arg(format!("--output={}/%A_%a.out", d.root.display()))
        .arg("assets/victims/train.sbatch")
        .args(tasks);
    zoo_env(&mut sbatch, &slurm, &d.battle);
    let job = run(&mut sbatch).trim().to_owned();
    // Task 1 requeued after its first checkpoint (if it is still running then).
    let state = slurm.join("runs/victims/faucet-open/checkpoint/train-victim.json");
    let t0 = Instant::now();
    while !state.is_file() {
        assert!(t0.elapsed() < LIMIT, "no checkpoint after {LIMIT:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
    let task = format!("{job}_1");
    let requeued = Command::new("scontrol")
        .args(["requeue", &task])
        .status()
        .unwrap()
        .success();
    if requeued {
        let out_file = d.root.join(format!("{job}_1.out"));
        let restarted_and_ended = || {
            std::fs::read_to_string(&out_file).is_ok_and(|o| o.contains("(restart 1)"))
                && run(Command::new("squeue").args(["-h", "-j", &task, "-o", "%T"]))
                    .trim()
                    .is_empty()
        };
        restart_until(&task, &restarted_and_ended, &|| {
            std::fs::read_to_string(&out_file).unwrap_or_default()
        });
    }
    let t2 = Instant::now();
    loop {
        let queued = run(Command::new("squeue").args(["-h", "-r", "-j", &job, "-o", "%i"]));
        if queued.trim().is_empty() {
            break;
        }
        assert!(t2.elapsed() < LIMIT, "array {job} still queued:\n{queued}");
        std::thread::sleep(Duration::from_millis(500));
    }
    let out = std::fs::read_to_string(d.root.join(format!("{job}_1.out"))).unwrap();
    if requeued {
        assert!(out.contains("(restart 1)"), "{out}");
        let log = std::fs::read_to_string(slurm.join("runs/victims/faucet-open.log")).unwrap();
        assert!(log.contains("stopped by SIGTERM at step"), "{log}");
        assert!(log.contains("resuming from step"), "{log}");
    }
    for t in tasks {
        let actor =
            |dir: &Path| std::fs::read(dir.join("assets").join(t).join("actor.safetensors"));
        assert!(
            actor(&local).unwrap() == actor(&slurm).unwrap(),
            "{t}: actor.safetensors differs between train.sh here and the Slurm array"
        );
        let (a, b) = (
            read_json(&local.join("assets").join(t).join("victim.json")),
            read_json(&slurm.join("assets").join(t).join("victim.json")),
        );
        for key in ["eval", "steps", "updates", "selection", "selected_step"] {
            assert_eq!(a[key], b[key], "{t}: victim.json `{key}` differs");
        }
    }
}
