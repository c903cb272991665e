//! Property tests of every loader a user can feed a file to: configs (TOML), checkpoints
//! (safetensors + JSON) and labels files (JSONL). Arbitrary bytes and single-byte mutations,
//! insertions and truncations of valid files must either load or return an error — never panic.

use battle::CommonArgs;
use battle::attack::AttackConfig;
use proptest::prelude::*;
use std::path::Path;

/// A valid file mutated: `edits` of (position, kind, byte) applied in order.
fn mutate(valid: &[u8], edits: &[(usize, u8, u8)]) -> Vec<u8> {
    let mut b = valid.to_vec();
    for &(pos, kind, byte) in edits {
        if b.is_empty() {
            b.push(byte);
            continue;
        }
        let i = pos % b.len();
        match kind % 4 {
            0 => b[i] = byte,
            1 => b.insert(i, byte),
            2 => {
                b.remove(i);
            }
            _ => b.truncate(i),
        }
    }
    b
}

fn edits() -> impl Strategy<Value = Vec<(usize, u8, u8)>> {
    prop::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..8)
}

fn load_config(dir: &Path, bytes: &[u8]) -> bool {
    let path = dir.join("c.toml");
    std::fs::write(&path, bytes).unwrap();
    let mut args = CommonArgs::new(dir.join("run"));
    args.config = Some(path);
    battle::resolve_config::<AttackConfig>(&args).is_ok()
}

/// A small SAC agent's checkpoint directory (`agent.safetensors` + `agent.json`).
fn checkpoint() -> (tempfile::TempDir, Vec<u8>, Vec<u8>) {
    let dir = tempfile::tempdir().unwrap();
    let config = rl_core::SacConfig {
        hidden_dim: 8,
        hidden_depth: 1,
        ..rl_core::SacConfig::default()
    };
    let agent = rl_core::SacAgent::new(3, 1, config, 0).unwrap();
    rl_core::save_agent(&agent, dir.path(), "pendulum").unwrap();
    let tensors = std::fs::read(dir.path().join(rl_core::AGENT_TENSORS)).unwrap();
    let json = std::fs::read(dir.path().join(rl_core::AGENT_JSON)).unwrap();
    (dir, tensors, json)
}

const LABELS: &str = "{\"query_id\": 0, \"label\": 0}\n{\"query_id\": 1, \"label\": 1}\n\
                      {\"query_id\": 2, \"label\": \"equal\"}\n{\"query_id\": 3, \"label\": \"skip\"}\n";

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    #[test]
    fn configs_load_or_fail_cleanly(bytes in prop::collection::vec(any::<u8>(), 0..400), e in edits()) {
        let dir = tempfile::tempdir().unwrap();
        load_config(dir.path(), &bytes);
        let valid = battle::defaults::print_defaults("attack").unwrap();
        prop_assert!(load_config(dir.path(), valid.as_bytes()));
        load_config(dir.path(), &mutate(valid.as_bytes(), &e));
    }

    #[test]
    fn checkpoints_load_or_fail_cleanly(e in edits(), which in 0u8..3) {
        let (dir, tensors, json) = checkpoint();
        let (t, j) = match which {
            0 => (mutate(&tensors, &e), json.clone()),
            1 => (tensors.clone(), mutate(&json, &e)),
            _ => (mutate(&tensors, &e), mutate(&json, &e)),
        };
        std::fs::write(dir.path().join(rl_core::AGENT_TENSORS), &t).unwrap();
        std::fs::write(dir.path().join(rl_core::AGENT_JSON), &j).unwrap();
        let _ = rl_core::load_agent(dir.path(), 3, 1);
        let _ = autodiff::load_safetensors::<f32>(dir.path().join(rl_core::AGENT_TENSORS));
        let _ = autodiff::inspect(dir.path().join(rl_core::AGENT_TENSORS));
        let _ = battle::victim::load_sac_victim(dir.path(), 3, 1);
    }

    #[test]
    fn labels_files_load_or_fail_cleanly(bytes in prop::collection::vec(any::<u8>(), 0..300), e in edits()) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("labels.jsonl");
        std::fs::write(&path, &bytes).unwrap();
        let _ = pbrl::read_labels(&path);
        std::fs::write(&path, LABELS).unwrap();
        prop_assert_eq!(pbrl::read_labels(&path).unwrap().len(), 4);
        std::fs::write(&path, mutate(LABELS.as_bytes(), &e)).unwrap();
        let _ = pbrl::read_labels(&path);
    }
}
