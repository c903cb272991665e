#!/bin/bash
# The victim zoo on Slurm: one array task per victim (train.sh's task list, or the tasks given
# after the script), each resumable and requeued before its time limit. From the workspace root:
#   cargo build --release -p battle --bin battle
#   sbatch --array=0-7 --chdir="$PWD" [--partition …] [--account …] assets/victims/train.sbatch
# Environment as for train.sh (RUNS, BATTLE, CONFIG, ASSETS); see docs/cluster.md.
#SBATCH --job-name=battle-victims
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --time=24:00:00
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --signal=B:USR1@600
#SBATCH --output=slurm-victims-%A_%a.out
exec bash "${SLURM_SUBMIT_DIR:?run it with sbatch}/assets/victims/train.sh" "$@"
