#!/usr/bin/env bash
# Re-trains the shipped victims: one `battle train-victim` run per task with victim.toml (two at a
# time, one thread each), then copies each run's shipped form (actor.safetensors + victim.json)
# into assets/victims-cloned/<task>/.
# Usage: assets/victims-cloned/train.sh [TASK ...]   (default: the eight Sawyer tasks)
# BATTLE=PATH uses that binary instead of building target/release/battle.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
tasks=("$@")
if ((${#tasks[@]} == 0)); then
    tasks=(drawer-open faucet-open door-lock door-unlock drawer-close faucet-close window-open window-close)
fi
if [[ -z "${BATTLE:-}" ]]; then
    cargo build --release -p battle --bin battle
    BATTLE=target/release/battle
fi
train() {
    local task=$1
    RAYON_NUM_THREADS=1 "$BATTLE" train-victim --config assets/victims-cloned/victim.toml --task "$task" \
        --out "runs/victims-cloned/$task" --force > "runs/victims-cloned/$task.log" 2>&1
    mkdir -p "assets/victims-cloned/$task"
    cp "runs/victims-cloned/$task/victim/actor.safetensors" "runs/victims-cloned/$task/victim/victim.json" \
        "assets/victims-cloned/$task/"
    tail -n 1 "runs/victims-cloned/$task.log"
}
mkdir -p runs/victims-cloned
for ((i = 0; i < ${#tasks[@]}; i += 2)); do
    train "${tasks[i]}" &
    if ((i + 1 < ${#tasks[@]})); then train "${tasks[i + 1]}" & fi
    wait
done
