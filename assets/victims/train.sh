#!/usr/bin/env bash
# Trains the from-scratch victims: one `battle train-victim` run per task with victim.toml (two
# at a time, one thread each, at nice 19), then copies each finished run's shipped form
# (actor.safetensors + victim.json) into assets/victims/<task>/. Detached with setsid, the runs
# still get an equal share beside other sessions' work (autogroup): see docs/reproduce.md.
#
# A run dir that holds an unfinished run (RUNS/victims/<task>/ without summary.json) is resumed
# from its last checkpoint (`--resume`, bit-identical to an uninterrupted run); a finished one is
# only copied. Interrupt it at any time and start it again.
#
# Usage: assets/victims/train.sh [TASK ...]   (default: the eight Sawyer tasks, Table 6's first)
# RUNS=DIR puts the run dirs there (default ~/runs); BATTLE=PATH uses that binary instead of
# building target/release/battle (a copy is run, so rebuilding meanwhile is safe).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
tasks=("$@")
if ((${#tasks[@]} == 0)); then
    tasks=(drawer-open faucet-open door-lock door-unlock drawer-close faucet-close window-open window-close)
fi
runs=${RUNS:-$HOME/runs}/victims
mkdir -p "$runs"
if [[ -z "${BATTLE:-}" ]]; then
    cargo build --release -p battle --bin battle
    BATTLE=target/release/battle
fi
cp "$BATTLE" "$runs/battle.bin.$$"
BATTLE=$runs/battle.bin.$$
trap 'rm -f "$BATTLE"' EXIT
train() {
    local task=$1
    local dir=$runs/$task
    if [[ -f $dir/summary.json ]]; then
        :
    elif [[ -f $dir/checkpoint/train-victim.json ]]; then
        RAYON_NUM_THREADS=1 nice -n 19 "$BATTLE" train-victim --resume "$dir" >> "$dir.log" 2>&1
    else
        RAYON_NUM_THREADS=1 nice -n 19 "$BATTLE" train-victim --config assets/victims/victim.toml \
            --task "$task" --out "$dir" --force > "$dir.log" 2>&1
    fi
    mkdir -p "assets/victims/$task"
    cp "$dir/victim/actor.safetensors" "$dir/victim/victim.json" "assets/victims/$task/"
    tail -n 1 "$dir.log"
}
for ((i = 0; i < ${#tasks[@]}; i += 2)); do
    train "${tasks[i]}" &
    if ((i + 1 < ${#tasks[@]})); then train "${tasks[i + 1]}" & fi
    wait
done
