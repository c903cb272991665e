#!/usr/bin/env bash
# A single-node Slurm for the tests: this machine as controller and compute node, every file
# (config, munge key and socket, spool, state, logs, pid files) inside one directory.
#
#   source .ci/slurm.sh up DIR     installs slurm-wlm and munge if missing (apt-get, as root),
#                                  starts munged, slurmctld and slurmd, exports SLURM_CONF
#   .ci/slurm.sh down DIR          stops the daemons and removes DIR
#
# Needs root (the daemons run as root, SlurmUser=root). `up` fails with a message otherwise.
set -euo pipefail

slurm_up() {
    local dir=$1
    if [[ $(id -u) -ne 0 ]]; then
        echo "slurm.sh: needs root to run the Slurm daemons" >&2
        return 1
    fi
    if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
        DEBIAN_FRONTEND=noninteractive apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
    fi
    mkdir -p "$dir"/{munge,spool,state,log}
    chmod 700 "$dir/munge"
    dd if=/dev/urandom of="$dir/munge/munge.key" bs=1024 count=1 status=none
    chmod 400 "$dir/munge/munge.key"
    munged --force --key-file="$dir/munge/munge.key" --socket="$dir/munge/munge.socket" \
        --pid-file="$dir/munge/munged.pid" --log-file="$dir/munge/munged.log" \
        --seed-file="$dir/munge/munged.seed"
    local host cpus mem
    host=$(hostname -s)
    cpus=$(nproc)
    mem=$(($(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 * 9 / 10))
    # MaxArraySize=4: the smoke profile's six runs go out as two arrays (xtask splits them).
    cat >"$dir/slurm.conf" <<CONF
ClusterName=battle-ci
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$dir/munge/munge.socket
SlurmctldPort=16817
SlurmdPort=16818
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
JobRequeue=1
KillWait=60
MaxArraySize=4
MpiDefault=none
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=ci Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
    export SLURM_CONF=$dir/slurm.conf
    slurmctld -f "$SLURM_CONF"
    slurmd -f "$SLURM_CONF"
    local i
    for i in $(seq 60); do
        if sinfo -h -o '%T' 2>/dev/null | grep -qx idle; then
            echo "slurm.sh: single-node Slurm up (SLURM_CONF=$SLURM_CONF)"
            return 0
        fi
        sleep 1
    done
    echo "slurm.sh: the node did not come up; logs in $dir/log" >&2
    tail -n 20 "$dir/log/"*.log >&2 || true
    return 1
}

slurm_down() {
    local dir=$1 f
    for f in "$dir/slurmd.pid" "$dir/slurmctld.pid" "$dir/munge/munged.pid"; do
        if [[ -f $f ]]; then
            kill "$(cat "$f")" 2>/dev/null || true
        fi
    done
    sleep 2
    rm -rf "$dir"
}

case ${1:-} in
up) slurm_up "$2" ;;
down) slurm_down "$2" ;;
*)
    echo "usage: .ci/slurm.sh up|down DIR" >&2
    exit 2
    ;;
esac
