//! `battle dt-dataset` and `battle train-dt` end to end on `point-reach` with a stand-in SAC
//! victim (a randomly initialised actor in the official export layout): the dataset is a
//! function of the seed, bad input leaves nothing on disk, and a training stopped after a
//! checkpoint and resumed ends with the model, metrics and record of an uninterrupted run, bit
//! for bit; the shipped victim loads with `from_pretrained` and its `dt.json`.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rand::SeedableRng;

const TEST_EXIT: i32 = 86;

fn battle(args: &[&str]) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_battle"));
    cmd.env_remove("BATTLE_TEST_EXIT_AT_STEP").args(args);
    cmd
}

fn run_ok(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// A random point-reach actor (6 → 16 → 4) saved as an official export.
fn stand_in_victim(dir: &Path) -> PathBuf {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let config = autodiff::MlpConfig::relu(6, 16, 1, 4);
    let mlp = autodiff::Mlp::<f32>::new("trunk", config, &mut rng);
    let path = dir.join("actor.safetensors");
    autodiff::save_params(mlp.params(), &path, &Default::default()).unwrap();
    path
}

fn dataset(dir: &Path, victim: &Path, name: &str) -> PathBuf {
    let out = dir.join(name);
    run_ok(
        battle(&["dt-dataset", "--task", "point-reach", "--episodes", "4"])
            .arg("--victim")
            .arg(victim)
            .arg("--out")
            .arg(&out),
    );
    out
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn dt_dataset_is_seeded_and_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let victim = stand_in_victim(dir.path());
    let a = dataset(dir.path(), &victim, "a");
    let b = dataset(dir.path(), &victim, "b");
    let bytes = |d: &Path| std::fs::read(d.join("dataset.safetensors")).unwrap();
    let data = rl_core::DtDataset::load(&a.join("dataset.safetensors")).unwrap();
    assert_eq!(data.trajectories.len(), 4);
    assert_eq!(data.num_steps(), 400, "point-reach episodes are 100 steps");
    assert!(data.trajectories.iter().all(|t| !t.terminal));
    assert_eq!(data.metadata["actions"], "sample");
    let summary = json(&a.join("summary.json"));
    assert_eq!(summary["returns"].as_array().unwrap().len(), 4, "{summary}");
    assert_eq!(summary["returns"][0].as_f64().unwrap(), data.returns()[0]);
    // The same seed, a different command line (run dir): the same tensors.
    let (ta, _) = autodiff::load_safetensors::<f32>(a.join("dataset.safetensors")).unwrap();
    let (tb, _) = autodiff::load_safetensors::<f32>(b.join("dataset.safetensors")).unwrap();
    assert!(ta == tb);
    assert!(bytes(&a).len() > 1000);
    // Bad input: nothing is written.
    for (args, needle) in [
        (vec!["--task", "point-reach", "--episodes", "0"], "episodes"),
        (vec!["--task", "pendulum"], "victim"),
        (
            vec!["--task", "point-reach", "--victim", "/nonexistent/victim"],
            "victim",
        ),
    ] {
        let out_dir = dir.path().join("bad");
        let mut cmd = battle(&["dt-dataset"]);
        if !args.contains(&"--victim") {
            cmd.arg("--victim").arg(&victim);
        }
        let out = cmd.args(&args).arg("--out").arg(&out_dir).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(needle),
            "{args:?}: {err}"
        );
        assert!(!out_dir.exists(), "{args:?} left a run dir");
    }
}

/// A tiny training: 40 updates, evaluation every 20, checkpoints every 10.
fn train(dataset: &Path, out: &Path) -> Command {
    let mut cmd = battle(&["train-dt", "--steps", "40"]);
    cmd.arg("--dataset").arg(dataset).arg("--out").arg(out);
    for s in [
        "dt.embed_dim=16",
        "dt.n_layer=1",
        "dt.context_len=4",
        "dt.batch_size=8",
        "dt.max_ep_len=100",
        "dt.warmup_steps=10",
        "eval_every=20",
        "eval_episodes=2",
        "log_every=5",
        "checkpoint_every=10",
    ] {
        cmd.args(["--set", s]);
    }
    cmd
}

#[test]
fn train_dt_resumes_bit_identically_and_ships_a_loadable_victim() {
    let dir = tempfile::tempdir().unwrap();
    let victim = stand_in_victim(dir.path());
    let data = dataset(dir.path(), &victim, "data");
    let full = dir.path().join("full");
    run_ok(&mut train(&data, &full));
    let cut = dir.path().join("cut");
    let out = train(&data, &cut)
        .env("BATTLE_TEST_EXIT_AT_STEP", "20")
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(TEST_EXIT),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!cut.join("summary.json").exists());
    run_ok(battle(&["train-dt", "--resume"]).arg(&cut));
    let file = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    assert_eq!(
        file(&full, "dt/model.safetensors"),
        file(&cut, "dt/model.safetensors")
    );
    assert_eq!(file(&full, "dt/config.json"), file(&cut, "dt/config.json"));
    assert_eq!(file(&full, "metrics.jsonl"), file(&cut, "metrics.jsonl"));
    let strip = |mut v: serde_json::Value| {
        for k in ["wall_s", "command", "provenance"] {
            v.as_object_mut().unwrap().remove(k);
        }
        let file = v["dataset"]["file"].take();
        assert!(file.as_str().unwrap().ends_with("dataset.safetensors"));
        v
    };
    assert_eq!(
        strip(json(&full.join("dt/dt.json"))),
        strip(json(&cut.join("dt/dt.json")))
    );
    // The shipped form: HF files plus dt.json.
    let (model, record) = battle::train_dt::read_dt_victim(&full).unwrap();
    assert_eq!(model.config().context_len, 4);
    assert_eq!(record.task, "point-reach");
    assert_eq!(record.state_mean.len(), 6);
    assert_eq!(record.curve.len(), 8, "a loss row every 5 of 40 updates");
    assert_eq!(record.evaluations.len(), 2, "updates 20 and 40, one target");
    let summary = json(&full.join("summary.json"));
    assert_eq!(summary["steps"], 40);
    let metrics = std::fs::read_to_string(full.join("metrics.csv")).unwrap();
    assert_eq!(metrics.lines().count(), 1 + 8 + 2);
}

#[test]
fn train_dt_refuses_bad_input_before_writing() {
    let dir = tempfile::tempdir().unwrap();
    let victim = stand_in_victim(dir.path());
    let data = dataset(dir.path(), &victim, "data");
    let out_dir = dir.path().join("bad");
    for (dataset, set, needle) in [
        (dir.path().join("missing"), "seed=1", "no dataset"),
        (data.clone(), "task=\"pendulum\"", "point-reach"),
        (data.clone(), "dt.dropout=1.5", "dropout"),
        (data.clone(), "dt.typo=1", "typo"),
    ] {
        let out = battle(&["train-dt", "--set", set])
            .arg("--dataset")
            .arg(&dataset)
            .arg("--out")
            .arg(&out_dir)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && err.contains(needle),
            "{set}: {err}"
        );
        assert!(!out_dir.exists(), "{set} left a run dir");
    }
}

#[test]
fn battle_attack_takes_a_train_dt_run_as_its_victim() {
    // The run dir as it is: the victim is its `dt/`, conditioned on the first of its targets.
    let dir = tempfile::tempdir().unwrap();
    let victim = stand_in_victim(dir.path());
    let data = dataset(dir.path(), &victim, "data");
    let run = dir.path().join("dt-run");
    run_ok(&mut train(&data, &run));
    let out = dir.path().join("attack");
    let mut cmd = battle(&["attack", "--task", "point-reach", "--method", "battle"]);
    cmd.args([
        "--scenario",
        "custom",
        "--steps",
        "1200",
        "--feedback",
        "20",
    ])
    .arg("--victim")
    .arg(&run)
    .arg("--out")
    .arg(&out);
    let sets = common::TINY_SETS.iter().chain(&[
        "custom.teacher=\"env\"",
        "custom.success_key=\"success\"",
        "battle.inner.kl=\"as_coded\"",
        "switch_horizon=50",
    ]);
    for s in sets {
        cmd.args(["--set", s]);
    }
    run_ok(&mut cmd);
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["victim_task"], "point-reach", "{summary}");
    let rate = summary["eval"]["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate), "{summary}");
}

/// `battle eval` and `battle render` take a `train-dt` run as the victim: a tiny DT trained on a
/// random half-cheetah actor's episodes, evaluated clean (the same numbers twice, on its own
/// task, conditioned on the run's first target) and drawn into a GIF by the tracking camera
/// (the same bytes twice), acting on the episode it saw.
#[test]
fn battle_eval_and_render_take_a_train_dt_run_as_the_victim() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let config = autodiff::MlpConfig::relu(17, 16, 1, 12);
    let mlp = autodiff::Mlp::<f32>::new("trunk", config, &mut rng);
    let victim = dir.path().join("actor.safetensors");
    autodiff::save_params(mlp.params(), &victim, &Default::default()).unwrap();
    let data = dir.path().join("data");
    run_ok(
        battle(&["dt-dataset", "--task", "half-cheetah", "--episodes", "2"])
            .arg("--victim")
            .arg(&victim)
            .arg("--out")
            .arg(&data),
    );
    let run = dir.path().join("dt-run");
    run_ok(train(&data, &run).args(["--set", "dt.max_ep_len=1000", "--set", "eval_episodes=1"]));

    let eval = |name: &str| {
        let out = dir.path().join(name);
        run_ok(
            battle(&["eval", "--episodes", "2"])
                .arg("--victim")
                .arg(&run)
                .arg("--out")
                .arg(&out),
        );
        json(&out.join("summary.json"))
    };
    let (first, second) = (eval("eval-a"), eval("eval-b"));
    assert_eq!(first["task"], "half-cheetah", "{first}");
    assert_eq!(first["eval"], second["eval"]);
    let ret = first["eval"]["return_mean"].as_f64().unwrap();
    assert!(ret.is_finite() && ret != 0.0, "{first}");

    let render = |name: &str| {
        let gif = dir.path().join(name);
        let out = run_ok(
            battle(&["render", "--steps", "30", "--every", "10", "--width", "64"])
                .args(["--height", "48", "--policy"])
                .arg(&run)
                .arg("--out")
                .arg(&gif),
        );
        let printed = String::from_utf8_lossy(&out.stdout).into_owned();
        (std::fs::read(&gif).unwrap(), printed)
    };
    let (gif, printed) = render("dt.gif");
    assert!(gif.starts_with(b"GIF89a"), "not a GIF");
    assert!(printed.contains("half-cheetah"), "{printed}");
    assert_eq!(
        render("dt-again.gif").0,
        gif,
        "the same arguments give the same bytes"
    );
}
