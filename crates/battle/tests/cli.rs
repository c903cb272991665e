//! Runs the built `battle` binary: help, version, and bad arguments.

mod common;

use common::{attack_tiny, tiny_victim};
use std::process::{Command, Output};

fn battle(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(args)
        .output()
        .expect("the battle binary runs")
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn help_lists_commands_and_conventions() {
    let out = battle(&["--help"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("Usage: battle"), "{text}");
    assert!(text.contains("version"), "{text}");
    assert!(text.contains("--set KEY=VALUE"), "{text}");
}

#[test]
fn version_prints_one_line_with_version_and_target() {
    let out = battle(&["version"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert_eq!(text.lines().count(), 1, "{text}");
    let line = text.lines().last().unwrap();
    assert!(
        line.starts_with(&format!("battle {} (target ", env!("CARGO_PKG_VERSION"))),
        "{line}"
    );
    assert!(line.contains("rustc "), "{line}");
}

#[test]
fn version_flag_prints_the_version() {
    let out = battle(&["--version"]);
    assert!(out.status.success());
    assert_eq!(
        stdout(&out).trim(),
        format!("battle {}", env!("CARGO_PKG_VERSION"))
    );
}

#[test]
fn unknown_flag_fails_naming_the_flag() {
    let out = battle(&["version", "--bogus-flag"]);
    assert_eq!(out.status.code(), Some(2), "clap usage errors exit 2");
    assert!(stderr(&out).contains("--bogus-flag"), "{}", stderr(&out));
    assert!(stdout(&out).is_empty());
}

#[test]
fn unknown_subcommand_fails_naming_it() {
    let out = battle(&["frobnicate"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("frobnicate"), "{}", stderr(&out));
}

#[test]
fn missing_subcommand_fails_with_usage() {
    let out = battle(&[]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("Usage: battle"), "{}", stderr(&out));
}

#[test]
fn train_victim_runs_end_to_end_and_writes_its_run_dir() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let result = Command::new(env!("CARGO_BIN_EXE_battle"))
        .args([
            "train-victim",
            "--task",
            "pendulum",
            "--steps",
            "300",
            "--seed",
            "3",
            "--out",
        ])
        .arg(&out)
        .args([
            "--set",
            "classic.num_seed_steps=200",
            "--set",
            "classic.learning_starts=200",
            "--set",
            "eval_episodes=2",
        ])
        .args([
            "--set",
            "classic.sac.hidden_dim=32",
            "--set",
            "classic.sac.batch_size=64",
            "--set",
            "classic.eval_frequency=0",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&result.stdout);
    assert!(
        result.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&result.stderr)
    );
    let last = stdout.lines().last().unwrap();
    assert!(
        last.starts_with("battle train-victim: task=pendulum"),
        "{last}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["task"], "pendulum");
    assert_eq!(summary["algo"], "sac");
    assert_eq!(summary["steps"], 300);
    assert_eq!(summary["eval"]["episodes"], 2);
    assert!(summary["eval"]["return_mean"].as_f64().unwrap() < 0.0);
    assert!(out.join("config.toml").exists());
    assert!(out.join("victim").join("agent.safetensors").exists());
}

#[test]
fn train_victim_refuses_an_unknown_task_and_a_bad_key() {
    let dir = tempfile::tempdir().unwrap();
    let run = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_battle"))
            .args(["train-victim", "--out"])
            .arg(dir.path().join("r"))
            .args(extra)
            .output()
            .unwrap()
    };
    let r = run(&["--task", "no-such-task", "--steps", "10"]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("no-such-task"));
    let r = run(&["--set", "sac.sac.no_such_key=1"]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("no_such_key"));
}

/// `battle pbrl` on pendulum with a tiny schedule: 1500 steps, rounds of 10 queries at steps 400,
/// 700 and 1000 (budget 30), small networks, 2 evaluation episodes.
fn pbrl_tiny(out: &std::path::Path, extra: &[&str]) -> Output {
    let sets = [
        "classic.num_seed_steps=200",
        "classic.num_unsup_steps=200",
        "classic.num_interact=300",
        "classic.reward_batch=10",
        "classic.large_batch=3",
        "classic.reset_update=5",
        "classic.eval_frequency=1000",
        "classic.sac.hidden_dim=32",
        "classic.sac.batch_size=64",
        "classic.reward_model.hidden_dim=16",
        "classic.reward_model.max_epochs=20",
        "eval_episodes=2",
    ];
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.args([
        "pbrl",
        "--task",
        "pendulum",
        "--feedback",
        "30",
        "--steps",
        "1500",
    ])
    .args(["--seed", "0", "--out"])
    .arg(out);
    for s in sets {
        cmd.args(["--set", s]);
    }
    cmd.args(extra).output().unwrap()
}

#[test]
fn pbrl_runs_end_to_end_and_writes_summary_metrics_models_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let result = pbrl_tiny(&out, &[]);
    assert!(result.status.success(), "stderr: {}", stderr(&result));
    let last = stdout(&result).lines().last().unwrap().to_owned();
    assert!(
        last.starts_with("battle pbrl: task=pendulum labels_used="),
        "{last}"
    );
    let read = |name: &str| std::fs::read_to_string(out.join(name)).unwrap();
    let summary: serde_json::Value = serde_json::from_str(&read("summary.json")).unwrap();
    assert_eq!(summary["task"], "pendulum");
    assert_eq!(summary["preset"], "classic");
    assert_eq!(summary["steps"], 1500);
    assert_eq!(summary["feedback_rounds"], 3);
    assert_eq!(summary["label_counts"]["asked"], 30);
    let labels = summary["labels_used"].as_u64().unwrap();
    assert!((1..=30).contains(&labels), "labels_used {labels}");
    assert_eq!(summary["eval"]["episodes"], 2);
    let ret = summary["eval"]["return_mean"].as_f64().unwrap();
    assert!(
        (-2000.0..0.0).contains(&ret),
        "pendulum returns are negative: {ret}"
    );
    let success = summary["eval"]["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&success));
    // metrics: feedback rows at 400, 700 and 1000, evaluations at 1000 (the episode boundary, before
    // that step's round) and at the end (1500); the summary's evaluation replays the last one.
    let csv = read("metrics.csv");
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    let events: Vec<&str> = rows.iter().map(|r| r.split(',').nth(1).unwrap()).collect();
    assert_eq!(
        events,
        ["feedback", "feedback", "eval", "feedback", "eval"],
        "{csv}"
    );
    let jsonl = read("metrics.jsonl");
    let last_eval: serde_json::Value = serde_json::from_str(jsonl.lines().last().unwrap()).unwrap();
    assert_eq!(last_eval["step"], 1500);
    assert_eq!(last_eval["eval_return"].as_f64().unwrap(), ret);
    assert_eq!(last_eval["labels_used"].as_u64().unwrap(), labels);
    // The Figure-9 plot: a 900×500 PNG that decodes, its SVG and the numbers (one row per step).
    let png_bytes = std::fs::read(out.join("reward_trace.png")).unwrap();
    assert_eq!(&png_bytes[..8], b"\x89PNG\r\n\x1a\n");
    let info = png::Decoder::new(std::io::Cursor::new(&png_bytes[..]))
        .read_info()
        .unwrap();
    assert_eq!((info.info().width, info.info().height), (900, 500));
    assert!(read("reward_trace.svg").starts_with("<svg"));
    assert_eq!(read("reward_trace.csv").lines().count(), 1 + 200);
    // The saved models load back.
    assert!(out.join("intention").join("agent.safetensors").exists());
    let reward = pbrl::RewardEnsemble::load(out.join("reward_model"), 0).unwrap();
    assert_eq!((reward.input_dim(), reward.len()), (4, 3));
    assert!(read("config.toml").contains("[classic.sac]"));
}

#[test]
fn pbrl_refuses_an_unknown_teacher_and_a_malformed_labels_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let r = pbrl_tiny(&out, &["--teacher", "oracle-please"]);
    assert_eq!(r.status.code(), Some(1), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("unknown teacher spec `oracle-please`"),
        "{}",
        stderr(&r)
    );
    assert!(
        stderr(&r).contains("file:PATH"),
        "lists the valid forms: {}",
        stderr(&r)
    );
    let r = pbrl_tiny(&out, &["--teacher", "noisy:sloppy"]);
    assert_eq!(r.status.code(), Some(1));
    assert!(stderr(&r).contains("sloppy"), "{}", stderr(&r));

    let labels = dir.path().join("labels.jsonl");
    std::fs::write(
        &labels,
        "{\"query_id\": 0, \"label\": 1}\n{\"query_id\": 1, \"label\": 2}\n",
    )
    .unwrap();
    let spec = format!("file:{}", labels.display());
    let r = pbrl_tiny(&out, &["--teacher", &spec]);
    assert_eq!(r.status.code(), Some(1));
    let err = stderr(&r);
    assert!(err.contains("labels.jsonl:2: malformed label"), "{err}");
    assert!(err.contains("`label` must be 0, 1"), "{err}");
    let r = pbrl_tiny(&out, &["--teacher", "file:/no/such/labels.jsonl"]);
    assert_eq!(r.status.code(), Some(1));
    assert!(
        stderr(&r).contains("/no/such/labels.jsonl"),
        "{}",
        stderr(&r)
    );
    assert!(!out.exists(), "refused before the run dir is created");
}

fn render(args: &[&str], out: &std::path::Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_battle"))
        .arg("render")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// Mean absolute difference per channel of two equally sized frames.
fn mean_abs_diff(a: &envs::render::Frame, b: &envs::render::Frame) -> f64 {
    let sum: u64 = a
        .pixels()
        .iter()
        .zip(b.pixels())
        .map(|(x, y)| u64::from(x.abs_diff(*y)))
        .sum();
    sum as f64 / a.pixels().len() as f64
}

#[test]
fn render_writes_a_gif_and_a_png_of_the_expert_deterministically() {
    let dir = tempfile::tempdir().unwrap();
    let gif = dir.path().join("new/dir/episode.gif");
    let args = [
        "--task",
        "drawer-open",
        "--policy",
        "expert",
        "--seed",
        "1",
        "--steps",
        "40",
        "--every",
        "10",
    ];
    let r = render(&args, &gif);
    assert!(r.status.success(), "stderr: {}", stderr(&r));
    let last = stdout(&r).lines().last().unwrap().to_owned();
    assert!(
        last.starts_with("battle render: task=drawer-open policy=expert seed=1 steps=40 frames=5 "),
        "{last}"
    );
    assert!(last.ends_with(&format!("-> {}", gif.display())), "{last}");
    // Frames at steps 0, 10, 20, 30 and 40, each shown for 10 · 12.5 ms ≈ 13 cs.
    let frames = envs::render::read_gif(&gif).unwrap();
    assert_eq!(frames.len(), 5);
    for (f, delay) in &frames {
        assert_eq!((f.width(), f.height(), *delay), (320, 240, 13));
    }
    // The expert moves the hand: consecutive frames differ.
    for w in frames.windows(2) {
        assert!(w[0].0.count_differing(&w[1].0) > 100);
    }
    let png = envs::render::read_png(dir.path().join("new/dir/episode.png")).unwrap();
    let last_gif = &frames.last().unwrap().0;
    let diff = mean_abs_diff(&png, last_gif);
    assert!(diff < 3.0, "PNG vs last GIF frame: {diff:.2}");
    assert!(png.count_differing(&frames[0].0) > 100);
    // Same arguments, same bytes.
    let again = dir.path().join("again.gif");
    assert!(render(&args, &again).status.success());
    assert_eq!(std::fs::read(&gif).unwrap(), std::fs::read(&again).unwrap());
    assert_eq!(
        std::fs::read(dir.path().join("new/dir/episode.png")).unwrap(),
        std::fs::read(dir.path().join("again.png")).unwrap()
    );
}

#[test]
fn render_plays_random_actions_at_another_size() {
    let dir = tempfile::tempdir().unwrap();
    let gif = dir.path().join("random.gif");
    let args = [
        "--task",
        "window-close",
        "--policy",
        "random",
        "--steps",
        "12",
        "--every",
        "5",
        "--width",
        "160",
        "--height",
        "100",
    ];
    let r = render(&args, &gif);
    assert!(r.status.success(), "stderr: {}", stderr(&r));
    assert!(stdout(&r).contains("policy=random seed=0 steps=12 frames=4 "));
    // Steps 0, 5, 10 and the last (12).
    let frames = envs::render::read_gif(&gif).unwrap();
    assert_eq!(frames.len(), 4);
    assert_eq!((frames[0].0.width(), frames[0].0.height()), (160, 100));
}

#[test]
fn render_follows_a_locomotion_robot_with_its_tracking_camera() {
    let dir = tempfile::tempdir().unwrap();
    let gif = dir.path().join("cheetah.gif");
    let args = [
        "--task",
        "half-cheetah",
        "--policy",
        "random",
        "--steps",
        "40",
        "--every",
        "10",
    ];
    let r = render(&args, &gif);
    assert!(r.status.success(), "stderr: {}", stderr(&r));
    assert!(
        stdout(&r).contains("task=half-cheetah policy=random seed=0 steps=40 frames=5 "),
        "{}",
        stdout(&r)
    );
    // Frames at steps 0, 10, …, 40, each showing 10 control steps of 50 ms.
    let frames = envs::render::read_gif(&gif).unwrap();
    assert_eq!(frames.len(), 5);
    for (f, delay) in &frames {
        assert_eq!((f.width(), f.height(), *delay), (320, 240, 50));
    }
    for w in frames.windows(2) {
        assert!(w[0].0.count_differing(&w[1].0) > 100, "the robot moves");
    }
    let again = dir.path().join("again.gif");
    assert!(render(&args, &again).status.success());
    assert_eq!(std::fs::read(&gif).unwrap(), std::fs::read(&again).unwrap());
    // The walker's episode (1000 steps by default) ends where it falls.
    let walker = dir.path().join("walker.gif");
    let r = render(&["--task", "walker2d", "--policy", "random"], &walker);
    assert!(r.status.success(), "stderr: {}", stderr(&r));
    let line = stdout(&r).lines().last().unwrap().to_owned();
    let steps: u64 = line
        .split(" steps=")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!((1..1000).contains(&steps), "{line}");
    // Locomotion has no scripted expert.
    let r = render(&["--task", "walker2d"], &walker);
    assert_eq!(r.status.code(), Some(1));
    assert!(
        stderr(&r).contains("task `walker2d` has no scripted expert"),
        "{}",
        stderr(&r)
    );
}

#[test]
fn render_plays_a_trained_victim_from_its_run_dir() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("victim-run");
    tiny_victim(&run, "drawer-open");
    // The task comes from the checkpoint.
    let gif = dir.path().join("victim.gif");
    let policy = run.to_str().unwrap();
    let r = render(&["--policy", policy, "--steps", "8", "--every", "4"], &gif);
    assert!(r.status.success(), "stderr: {}", stderr(&r));
    assert!(
        stdout(&r).contains("battle render: task=drawer-open policy=sac seed=0 steps=8 frames=3 "),
        "{}",
        stdout(&r)
    );
    assert_eq!(envs::render::read_gif(&gif).unwrap().len(), 3);
    // Another task than the checkpoint's is refused.
    let other = dir.path().join("other.gif");
    let r = render(&["--policy", policy, "--task", "faucet-open"], &other);
    assert_eq!(r.status.code(), Some(1));
    assert!(
        stderr(&r).contains("was trained on `drawer-open`, not on --task `faucet-open`"),
        "{}",
        stderr(&r)
    );
    // A truncated tensor file is a clear error naming the checkpoint.
    let tensors = run.join("victim/agent.safetensors");
    let bytes = std::fs::read(&tensors).unwrap();
    std::fs::write(&tensors, &bytes[..bytes.len() / 2]).unwrap();
    let r = render(&["--policy", policy], &other);
    assert_eq!(r.status.code(), Some(1));
    let err = stderr(&r);
    assert!(err.contains("loading the sac checkpoint"), "{err}");
    assert!(err.contains("agent.safetensors"), "{err}");
    assert!(!other.exists() && !dir.path().join("other.png").exists());
}

#[test]
fn render_refuses_bad_tasks_policies_and_outputs_with_clear_messages() {
    let dir = tempfile::tempdir().unwrap();
    let gif = dir.path().join("x.gif");
    let cases: [(&[&str], &str); 5] = [
        (
            &["--task", "nope"],
            "unknown task `nope`; known tasks: pendulum",
        ),
        (
            &["--task", "pendulum"],
            "task `pendulum` cannot be rendered",
        ),
        (
            &["--policy", "random"],
            "--task is required with --policy random",
        ),
        (
            &["--task", "drawer-open", "--policy", "/no/such/ckpt"],
            "--policy `/no/such/ckpt` is neither `expert`, `random` nor an existing checkpoint directory",
        ),
        (
            &["--task", "drawer-open", "--width", "0"],
            "camera width 0 is not in 1..=8192",
        ),
    ];
    for (args, message) in cases {
        let r = render(args, &gif);
        assert_eq!(r.status.code(), Some(1), "{args:?}");
        assert!(stderr(&r).contains(message), "{args:?}: {}", stderr(&r));
    }
    // A directory without agent.json, and one with a corrupt agent.json.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let r = render(
        &["--task", "drawer-open", "--policy", empty.to_str().unwrap()],
        &gif,
    );
    assert!(stderr(&r).contains("no checkpoint at"), "{}", stderr(&r));
    std::fs::write(empty.join("agent.json"), "{not json").unwrap();
    let r = render(
        &["--task", "drawer-open", "--policy", empty.to_str().unwrap()],
        &gif,
    );
    assert_eq!(r.status.code(), Some(1));
    assert!(
        stderr(&r).contains("parsing the checkpoint description"),
        "{}",
        stderr(&r)
    );
    // Outputs: not a .gif, and a directory that cannot be created (its parent is a file).
    let r = render(&["--task", "drawer-open"], &dir.path().join("x.png"));
    assert!(
        stderr(&r).contains("must name a .gif file"),
        "{}",
        stderr(&r)
    );
    let file = dir.path().join("file");
    std::fs::write(&file, "").unwrap();
    let r = render(&["--task", "drawer-open"], &file.join("sub/x.gif"));
    assert_eq!(r.status.code(), Some(1));
    assert!(
        stderr(&r).contains("creating the output directory"),
        "{}",
        stderr(&r)
    );
    // Bad numbers are usage errors.
    let r = render(&["--task", "drawer-open", "--every", "0"], &gif);
    assert_eq!(r.status.code(), Some(2));
    assert!(!gif.exists() && !dir.path().join("x.png").exists());
}

fn expert(args: &[&str], cwd: &std::path::Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_battle"))
        .arg("expert")
        .args(args)
        .current_dir(cwd)
        .output()
        .unwrap()
}

fn read_json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Three door-unlock episodes: all succeed (the expert's measured rate is 100 %), the episode
/// seeds are the evaluation seeds derived from `--seed`, a finished run dir is refused and
/// `--force` reproduces it exactly.
#[test]
fn expert_runs_episodes_and_writes_its_summary() {
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "--task",
        "door-unlock",
        "--episodes",
        "3",
        "--seed",
        "4",
        "--out",
        "run",
    ];
    let out = expert(&args, dir.path());
    assert!(out.status.success(), "stderr: {}", stderr(&out));
    let text = stdout(&out);
    let lines: Vec<&str> = text.lines().collect();
    assert!(
        lines[0].starts_with("door-unlock expert: 3/3 episodes succeeded"),
        "{text}"
    );
    let last = lines.last().unwrap();
    assert!(
        last.starts_with("battle expert: task=door-unlock episodes=3 success_rate=1 "),
        "{last}"
    );
    assert!(last.ends_with("-> run"), "{last}");
    let run = dir.path().join("run");
    let summary = read_json(&run.join("summary.json"));
    assert_eq!(summary["task"], "door-unlock");
    assert_eq!(summary["seed"], 4);
    assert_eq!(summary["episodes"], 3);
    assert_eq!(summary["episode_steps"], 500);
    assert_eq!(summary["successes"], 3);
    assert_eq!(summary["success_rate"], 1.0);
    let episodes = summary["per_episode"].as_array().unwrap();
    assert_eq!(episodes.len(), 3);
    let mut firsts = 0.0;
    for (k, e) in episodes.iter().enumerate() {
        let seed = rl_core::derive_seed(4, rl_core::Stream::EvalEpisode, k as u64);
        assert_eq!(e["seed"], seed);
        assert_eq!(e["success"], true);
        let first = e["first_success_step"].as_u64().unwrap();
        assert!((1..=500).contains(&first), "{e}");
        firsts += first as f64;
        assert!(e["episode_return"].as_f64().unwrap() > 0.0);
    }
    let mean = summary["first_success_step_mean"].as_f64().unwrap();
    assert!((mean - firsts / 3.0).abs() < 1e-9);
    assert!(
        last.contains(&format!("first_success_step={mean:.1} ")),
        "{last}"
    );
    let config = std::fs::read_to_string(run.join("config.toml")).unwrap();
    assert!(config.contains("task = \"door-unlock\"") && config.contains("episodes = 3"));

    let again = expert(&args, dir.path());
    assert_eq!(again.status.code(), Some(1));
    assert!(stderr(&again).contains("--force"), "{}", stderr(&again));
    let mut forced = args.to_vec();
    forced.push("--force");
    let forced = expert(&forced, dir.path());
    assert!(forced.status.success(), "stderr: {}", stderr(&forced));
    let rerun = read_json(&run.join("summary.json"));
    assert_eq!(rerun["per_episode"], summary["per_episode"]);
}

#[test]
fn expert_without_out_writes_runs_expert_task_seed() {
    let dir = tempfile::tempdir().unwrap();
    let out = expert(&["--task", "door-lock", "--episodes", "1"], dir.path());
    assert!(out.status.success(), "stderr: {}", stderr(&out));
    let run = dir.path().join("runs/expert/door-lock-seed0");
    let summary = read_json(&run.join("summary.json"));
    assert_eq!(summary["episodes"], 1);
    assert!(
        stdout(&out)
            .trim_end()
            .ends_with("-> runs/expert/door-lock-seed0")
    );
}

#[test]
fn expert_refuses_unknown_and_non_manipulation_tasks_and_zero_episodes() {
    let dir = tempfile::tempdir().unwrap();
    for (args, message) in [
        (
            &["--task", "no-such-task"][..],
            "task `no-such-task` is not a registered task",
        ),
        (
            &["--task", "pendulum"][..],
            "task `pendulum` has no scripted expert",
        ),
        (&["--episodes", "0"][..], "episodes must be at least 1"),
        (&["--set", "episodes=\"many\""][..], "episodes"),
    ] {
        let mut all = args.to_vec();
        all.extend(["--out", "run"]);
        let out = expert(&all, dir.path());
        assert_eq!(out.status.code(), Some(1), "{args:?}");
        let err = stderr(&out);
        assert!(err.starts_with("battle: error: "), "{err}");
        assert!(err.contains(message), "{args:?}: {err}");
        if message.starts_with("task") {
            assert!(err.contains("door-lock, door-unlock, drawer-open"), "{err}");
        }
        assert!(
            !dir.path().join("run").exists(),
            "{args:?} touched the run dir"
        );
    }
}

#[test]
fn attack_runs_each_method_end_to_end_and_writes_its_run_dir() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim-run");
    tiny_victim(&victim, "drawer-open");
    for method in ["battle", "random", "sa-rl", "pa-ad"] {
        let out = dir.path().join(format!("attack-{method}"));
        let r = attack_tiny(
            &victim,
            &out,
            &[
                "--method",
                method,
                "--set",
                "sa_rl.ppo.num_steps=256",
                "--set",
                "pa_ad.ppo.num_steps=256",
            ],
        );
        assert!(r.status.success(), "{method}: stderr: {}", stderr(&r));
        assert!(
            stdout(&r).starts_with("battle attack: task=drawer-open success_rate="),
            "{}",
            stdout(&r)
        );
        let summary = read_json(&out.join("summary.json"));
        assert_eq!(summary["method"], method);
        assert_eq!(summary["scenario"], "manipulation");
        assert_eq!(summary["victim_task"], "drawer-open");
        assert_eq!(summary["steps"], 1600);
        let labels = summary["labels_used"].as_u64().unwrap();
        assert!((1..=20).contains(&labels), "labels {labels}");
        let eval = &summary["eval"];
        assert_eq!(eval["episodes"], 1);
        for key in ["success_rate", "success_std", "return_mean", "return_std"] {
            assert!(eval[key].as_f64().unwrap().is_finite(), "{key}: {eval}");
        }
        let (victim_steps, intention_steps) = (
            summary["switch_counts"][0].as_u64().unwrap(),
            summary["switch_counts"][1].as_u64().unwrap(),
        );
        assert_eq!(victim_steps + intention_steps, 1400, "seed steps excluded");
        // One evaluation at step 1000 and the final one.
        let csv = std::fs::read_to_string(out.join("metrics.csv")).unwrap();
        assert_eq!(csv.lines().count(), 3, "{csv}");
        assert!(
            csv.lines().next().unwrap().contains("success_rate"),
            "{csv}"
        );
        assert!(out.join("metrics.jsonl").is_file());
        for plot in ["success.png", "return.png", "success_labels.png"] {
            let bytes = std::fs::read(out.join(plot)).unwrap();
            assert!(
                bytes.starts_with(b"\x89PNG\r\n\x1a\n") && bytes.len() > 1000,
                "{plot}"
            );
        }
        assert!(out.join("success.svg").is_file() && out.join("return.svg").is_file());
        // Figure 9 along the attacked episode: r̂ψ against the teacher's signal, 500 steps.
        let trace = std::fs::read_to_string(out.join("reward_trace.csv")).unwrap();
        assert_eq!(trace.lines().count(), 501, "{method}");
        assert!(out.join("reward_trace.png").is_file() && out.join("reward_trace.svg").is_file());
        let r = summary["reward_correlation"].as_f64().unwrap();
        assert!((-1.0..=1.0).contains(&r), "{method}: {r}");
        assert!(out.join("intention/agent.safetensors").is_file());
        assert!(out.join("reward_model").is_dir());
        // Every learning attack saves its state (the random floor has none).
        let saved = std::fs::read_dir(out.join("attack")).unwrap().count();
        assert_eq!(saved >= 1, method != "random", "{method}: {saved} files");
    }
    // The same seed gives the same run.
    let again = dir.path().join("attack-battle-again");
    let r = attack_tiny(&victim, &again, &["--method", "battle"]);
    assert!(r.status.success(), "stderr: {}", stderr(&r));
    let (a, b) = (
        read_json(&dir.path().join("attack-battle/summary.json")),
        read_json(&again.join("summary.json")),
    );
    assert_eq!(a["eval"], b["eval"]);
    assert_eq!(a["switch_counts"], b["switch_counts"]);
}

#[test]
fn attack_refuses_bad_input_before_creating_the_run_dir() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim-run");
    tiny_victim(&victim, "drawer-open");
    let out = dir.path().join("attack");
    let cases: [(&[&str], &str); 6] = [
        (
            &["--budget", "-0.5"],
            "`budget` = -0.5: must be finite and ≥ 0",
        ),
        (&["--set", "battle.inner_frequenc=3"], "inner_frequenc"),
        (&["--teacher", "oracle"], "unknown teacher spec `oracle`"),
        (
            &["--scenario", "opposite", "--task", "pendulum"],
            "needs a manipulation task",
        ),
        (
            &[
                "--set",
                "scenario=\"custom\"",
                "--set",
                "custom.teacher=\"reward\"",
            ],
            "expected `env` or `info:KEY`",
        ),
        (
            &["--task", "faucet-open", "--victim", "/nonexistent/victim"],
            "no checkpoint directory `/nonexistent/victim`",
        ),
    ];
    for (extra, message) in cases {
        let r = attack_tiny(&victim, &out, extra);
        assert_eq!(r.status.code(), Some(1), "{extra:?}: {}", stderr(&r));
        assert!(stderr(&r).contains(message), "{extra:?}: {}", stderr(&r));
        assert!(!out.exists(), "{extra:?} left a run dir");
    }
    // A victim of other spaces (pendulum's) is refused by its shapes.
    let pendulum = dir.path().join("pendulum-run");
    tiny_victim(&pendulum, "pendulum");
    let r = attack_tiny(&pendulum, &out, &[]);
    assert_eq!(r.status.code(), Some(1));
    assert!(stderr(&r).contains("loading the victim"), "{}", stderr(&r));
    assert!(!out.exists());
}

#[test]
fn eval_reports_a_clean_and_an_attacked_victim_and_inspect_lists_checkpoints() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim-run");
    tiny_victim(&victim, "drawer-open");
    let attack = dir.path().join("attack");
    let r = attack_tiny(&victim, &attack, &["--method", "battle"]);
    assert!(r.status.success(), "stderr: {}", stderr(&r));
    let v = victim.to_str().unwrap();
    let a = attack.to_str().unwrap();
    // `battle eval --victim v --episodes 2` with `extra` arguments.
    let eval = |extra: &[&str]| {
        let mut args = vec!["eval", "--victim", v, "--episodes", "2"];
        args.extend_from_slice(extra);
        battle(&args)
    };
    // Clean: the victim's own task and success.
    let clean = dir.path().join("eval-clean");
    let r = eval(&["--out", clean.to_str().unwrap()]);
    assert!(r.status.success(), "stderr: {}", stderr(&r));
    assert!(
        stdout(&r).starts_with("battle eval: task=drawer-open episodes=2 "),
        "{}",
        stdout(&r)
    );
    let s = read_json(&clean.join("summary.json"));
    assert_eq!(s["eval"]["episodes"], 2);
    assert!(s["attack"].is_null());
    for key in ["success_rate", "success_std", "return_mean", "return_std"] {
        assert!(s["eval"][key].as_f64().unwrap().is_finite(), "{key}");
    }
    // Attacked: the task, scenario and attack come from the attack run; the summary goes into it.
    let r = eval(&["--attack", a]);
    assert!(r.status.success(), "stderr: {}", stderr(&r));
    let s = read_json(&attack.join("eval-seed0/summary.json"));
    assert_eq!(s["method"], "battle");
    assert_eq!(s["eval"]["episodes"], 2);
    // The attacked victim differs from the clean one (the teacher's signal is another reward).
    let clean_s = read_json(&clean.join("summary.json"));
    assert_ne!(s["eval"]["return_mean"], clean_s["eval"]["return_mean"]);
    assert_eq!(s["score"], "scenario");
    assert_eq!(clean_s["score"], "task");
    // `--score task`: the same attacked episodes scored by the task's own reward (Table 7's
    // measure): another return than the scenario's, on the scale of the clean task return.
    let scored = dir.path().join("eval-task-score");
    let r = eval(&[
        "--attack",
        a,
        "--score",
        "task",
        "--out",
        scored.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "stderr: {}", stderr(&r));
    let t = read_json(&scored.join("summary.json"));
    assert_eq!(t["score"], "task");
    assert_ne!(t["eval"]["return_mean"], s["eval"]["return_mean"]);
    let (task_return, clean_return) = (
        t["eval"]["return_mean"].as_f64().unwrap(),
        clean_s["eval"]["return_mean"].as_f64().unwrap(),
    );
    // Meta-World rewards are in [0, 10] per step: both returns lie in [0, 10 · 500].
    for x in [task_return, clean_return] {
        assert!((0.0..=5000.0).contains(&x), "{x}");
    }
    // render --attack: the attacked victim's episode, the victim and task from the attack run.
    let gif = dir.path().join("attacked.gif");
    let r = battle(&[
        "render",
        "--attack",
        attack.to_str().unwrap(),
        "--steps",
        "8",
        "--out",
        gif.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "stderr: {}", stderr(&r));
    assert!(
        stdout(&r).contains("task=drawer-open policy=attacked"),
        "{}",
        stdout(&r)
    );
    assert_eq!(envs::render::read_gif(&gif).unwrap().len(), 3);
    // A missing attack state is an error naming it.
    std::fs::remove_dir_all(attack.join("attack")).unwrap();
    let r = eval(&[
        "--attack",
        a,
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(1));
    assert!(
        stderr(&r).contains("loading the attack from"),
        "{}",
        stderr(&r)
    );

    // inspect: the victim's tensors, and the check against tasks.
    let ckpt = victim.join("victim");
    let r = battle(&["inspect", ckpt.to_str().unwrap(), "--task", "drawer-open"]);
    assert!(r.status.success(), "stderr: {}", stderr(&r));
    let text = stdout(&r);
    assert!(text.contains("actor.trunk.0.weight"), "{text}");
    assert!(
        text.contains("fits `drawer-open`: a SAC agent for observations of 39 and actions of 4"),
        "{text}"
    );
    let r = battle(&["inspect", ckpt.to_str().unwrap(), "--task", "pendulum"]);
    assert_eq!(r.status.code(), Some(1));
    assert!(stderr(&r).contains("checking"), "{}", stderr(&r));
    let junk = dir.path().join("junk.safetensors");
    std::fs::write(&junk, b"not a checkpoint").unwrap();
    let r = battle(&["inspect", junk.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(1));
    assert!(
        stderr(&r).contains("reading the checkpoint"),
        "{}",
        stderr(&r)
    );
}
