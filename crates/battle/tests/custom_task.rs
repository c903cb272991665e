//! The extension example (`crates/battle/examples/custom_task.rs`) end to end: a task defined
//! outside the workspace's crates and added with `envs::register`, a SAC victim trained on it
//! and BATTLE and the random floor run against it, all through `battle`'s library API.

#[allow(dead_code)]
#[path = "../examples/custom_task.rs"]
mod example;

#[test]
fn a_registered_task_gets_a_victim_and_is_attacked_through_the_library() {
    let dir = tempfile::tempdir().unwrap();
    let o = example::run(dir.path(), 20_000, 3_000, 100, 0.3).unwrap();
    eprintln!("{o:?}");
    // Seed 0: the victim learns its own task (the corridor's goal is observed and near).
    assert!(o.victim_success >= 0.9, "{o:?}");
    for rate in [o.attacked_target_success, o.random_target_success] {
        assert!((0.0..=1.0).contains(&rate), "{o:?}");
    }
    for run in ["victim", "battle", "random"] {
        assert!(dir.path().join(run).join("summary.json").is_file(), "{run}");
    }
    // The run dirs name the registered task, and its registration is refused a second time.
    let config = std::fs::read_to_string(dir.path().join("battle/config.toml")).unwrap();
    assert!(config.contains("task = \"corridor\""), "{config}");
    let again = envs::register("corridor", |_: &envs::EnvOptions| unreachable!());
    assert!(
        again
            .unwrap_err()
            .to_string()
            .contains("already registered")
    );
}
