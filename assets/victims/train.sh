#!/usr/bin/env bash
# Trains the from-scratch victims: one `battle train-victim` run per task with victim.toml, then
# copies each finished run's shipped form (actor.safetensors + victim.json) into
# assets/victims/<task>/, and the full SAC agent (agent.json + agent.safetensors: actor, critics,
# temperature, optimiser state; what `battle robust-train`'s `init` fine-tunes) into its agent/.
#
# Here (two at a time, one thread each, at nice 19): assets/victims/train.sh [TASK ...]
#   (default: the eight Sawyer tasks, Table 6's first). Detached with setsid, the runs still get
#   an equal share beside other sessions' work (autogroup): see docs/reproduce.md.
# On Slurm (one array task per victim; see docs/cluster.md), from the workspace root:
#   sbatch --array=0-7 --chdir="$PWD" [--partition …] assets/victims/train.sbatch [TASK ...]
#
# A run dir that holds an unfinished run (RUNS/victims/<task>/ without summary.json) is resumed
# from its last checkpoint (`--resume`, bit-identical to an uninterrupted run); a finished one is
# only copied. Interrupt it at any time and start it again.
#
# RUNS=DIR puts the run dirs there (default ~/runs); BATTLE=PATH uses that binary instead of
# building target/release/battle (a copy is run, so rebuilding meanwhile is safe); CONFIG=FILE
# trains every task with another config (default: assets/victims/locomotion.toml for
# half-cheetah and walker2d, assets/victims/victim.toml for the others); ASSETS=DIR copies the
# victims there (default assets/victims).
set -euo pipefail
cd "${SLURM_SUBMIT_DIR:-$(dirname "${BASH_SOURCE[0]}")/../..}"
tasks=("$@")
if ((${#tasks[@]} == 0)); then
    tasks=(drawer-open faucet-open door-lock door-unlock drawer-close faucet-close window-open window-close)
fi
runs=${RUNS:-$HOME/runs}/victims
assets=${ASSETS:-assets/victims}
mkdir -p "$runs"

# Sets `cmd` to the `battle train-victim` command of task $1 (a resume if its run was started).
command_of() {
    local task=$1 dir=$runs/$1 config=${CONFIG:-assets/victims/victim.toml}
    if [[ -z ${CONFIG:-} && ($task == half-cheetah || $task == walker2d) ]]; then
        config=assets/victims/locomotion.toml
    fi
    if [[ -f $dir/checkpoint/train-victim.json ]]; then
        cmd=("$BATTLE" train-victim --resume "$dir")
    else
        cmd=("$BATTLE" train-victim --config "$config" --task "$task" --out "$dir" --force)
    fi
}

# Copies task $1's finished victim into $assets/$1/ and prints its summary line.
ship() {
    local task=$1 dir=$runs/$1
    mkdir -p "$assets/$task/agent"
    cp "$dir/victim/actor.safetensors" "$dir/victim/victim.json" "$assets/$task/"
    cp "$dir/victim/agent.json" "$dir/victim/agent.safetensors" "$assets/$task/agent/"
    tail -n 1 "$dir.log"
}

if [[ -n ${SLURM_ARRAY_TASK_ID:-} ]]; then
    # One Slurm array task: the victim of tasks[SLURM_ARRAY_TASK_ID], in the foreground. Slurm's
    # pre-timeout SIGUSR1 (train.sbatch's --signal=B:USR1@…) comes to this shell: it is passed
    # on, battle checkpoints and exits with status 75, and the task requeues itself. A SIGTERM
    # (preemption, requeue) reaches battle directly.
    task=${tasks[SLURM_ARRAY_TASK_ID]:?"no task at index $SLURM_ARRAY_TASK_ID of ${tasks[*]}"}
    BATTLE=${BATTLE:-target/release/battle}
    if [[ ! -f $runs/$task/summary.json ]]; then
        command_of "$task"
        echo "task ${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID} (restart ${SLURM_RESTART_COUNT:-0}): ${cmd[*]}"
        timed_out=0
        trap 'timed_out=1; kill -USR1 "$pid" 2>/dev/null' USR1
        trap ':' TERM
        RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1} "${cmd[@]}" >>"$runs/$task.log" 2>&1 &
        pid=$!
        while :; do
            status=0
            wait "$pid" || status=$?
            kill -0 "$pid" 2>/dev/null || break
        done
        if ((status == 75 && timed_out == 1)); then
            echo "$task: checkpointed before the time limit: requeueing"
            scontrol requeue "${SLURM_ARRAY_JOB_ID}_${SLURM_ARRAY_TASK_ID}" && exit 0
            echo "$task: scontrol requeue failed: resubmit to continue it"
            exit 75
        fi
        if ((status != 0)); then
            echo "$task: battle exited with status $status (log: $runs/$task.log)"
            exit "$status"
        fi
    fi
    ship "$task"
    exit 0
fi

if [[ -z "${BATTLE:-}" ]]; then
    cargo build --release -p battle --bin battle
    BATTLE=target/release/battle
fi
cp "$BATTLE" "$runs/battle.bin.$$"
BATTLE=$runs/battle.bin.$$
trap 'rm -f "$BATTLE"' EXIT
train() {
    local task=$1
    if [[ ! -f $runs/$task/summary.json ]]; then
        local cmd
        command_of "$task"
        RAYON_NUM_THREADS=1 nice -n 19 "${cmd[@]}" >>"$runs/$task.log" 2>&1
    fi
    ship "$task"
}
for ((i = 0; i < ${#tasks[@]}; i += 2)); do
    train "${tasks[i]}" &
    if ((i + 1 < ${#tasks[@]})); then train "${tasks[i + 1]}" & fi
    wait
done
