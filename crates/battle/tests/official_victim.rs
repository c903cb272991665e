//! A victim exported from the official PyTorch code (pytorch_sac's actor `state_dict`, saved as
//! safetensors) loads and acts like the outputs recorded when the fixture was made
//! (`tests/fixtures/make_official_actor.py`, computed in double precision).

use adversary::{ActScratch, Victim};
use autodiff::Tape;
use battle::victim::{OFFICIAL_EXPORT_TASK, load_sac_victim};
use std::path::{Path, PathBuf};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn io() -> serde_json::Value {
    let text = std::fs::read_to_string(fixture("official_actor_io.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn rows(v: &serde_json::Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| {
            r.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect()
        })
        .collect()
}

#[test]
fn the_official_actor_acts_like_its_recorded_outputs() {
    let (victim, task) = load_sac_victim(&fixture("official_actor.safetensors"), 39, 4).unwrap();
    assert_eq!(task, OFFICIAL_EXPORT_TASK);
    let io = io();
    let (inputs, actions, log_stds) = (
        rows(&io["inputs"]),
        rows(&io["actions"]),
        rows(&io["log_std"]),
    );
    let mut scratch = ActScratch::default();
    for ((x, want_a), want_s) in inputs.iter().zip(&actions).zip(&log_stds) {
        let obs: Vec<f32> = x.iter().map(|&v| v as f32).collect();
        let mut a = [0.0f32; 4];
        victim.act(&obs, &mut a, &mut scratch);
        for (got, want) in a.iter().zip(want_a) {
            assert!(
                (f64::from(*got) - want).abs() < 1e-5,
                "action {got} vs {want}"
            );
        }
        let tape = Tape::<f32>::new();
        let (_, log_std) = victim.gaussian(&tape, tape.constant_slice(&obs, &[1, 39]));
        for (got, want) in log_std.data().iter().zip(want_s) {
            assert!(
                (f64::from(*got) - want).abs() < 1e-5,
                "log std {got} vs {want}"
            );
        }
    }
}

#[test]
fn an_export_of_other_spaces_or_layout_is_refused() {
    let path = fixture("official_actor.safetensors");
    let err = load_sac_victim(&path, 38, 4).unwrap_err().to_string();
    assert!(
        err.contains("`trunk.0.weight` has shape [32, 39], expected [_, 38]"),
        "{err}"
    );
    let err = load_sac_victim(&path, 39, 3).unwrap_err().to_string();
    assert!(
        err.contains("do not fit an actor from 39 observations to 2·3 outputs"),
        "{err}"
    );
    // A safetensors file of another layout (a train-victim checkpoint's tensors).
    let dir = tempfile::tempdir().unwrap();
    let agent = rl_core::SacAgent::new(39, 4, rl_core::SacConfig::default(), 0).unwrap();
    rl_core::save_agent(&agent, dir.path(), "drawer-open").unwrap();
    let ours = dir.path().join(rl_core::AGENT_TENSORS);
    let err = format!("{:#}", load_sac_victim(&ours, 39, 4).unwrap_err());
    assert!(err.contains("is not an official actor export"), "{err}");
    // A truncated export.
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() - 100]).unwrap();
    let err = format!("{:#}", load_sac_victim(&cut, 39, 4).unwrap_err());
    assert!(err.contains("cut.safetensors"), "{err}");
}
