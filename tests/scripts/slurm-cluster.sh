#!/usr/bin/env bash
# A real single-node Slurm cluster for tests/cluster.rs: munge, slurmctld and slurmd from the
# distribution's packages, configured for this machine in DIR (nothing outside DIR is changed
# but munge's default key, which the package creates).
#   tests/scripts/slurm-cluster.sh start DIR    # prints: export SLURM_CONF=DIR/slurm.conf
#   tests/scripts/slurm-cluster.sh stop DIR
set -euo pipefail
cmd=$1; dir=$(realpath -m "$2")
case "$cmd" in
start)
    mkdir -p "$dir"/{spool,state,log,munge}
    host=$(hostname -s)
    cpus=$(nproc)
    mem=$(awk '/MemTotal/ {print int($2 / 1024 * 0.8)}' /proc/meminfo)
    cat > "$dir/slurm.conf" <<CONF
ClusterName=latticedb-test
SlurmctldHost=$host
SlurmUser=$(id -un)
SlurmdUser=root
AuthType=auth/munge
CryptoType=crypto/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SwitchType=switch/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
ReturnToService=2
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmdSpoolDir=$dir/spool
StateSaveLocation=$dir/state
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
SlurmctldPort=16817
SlurmdPort=16818
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
MinJobAge=30
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=YES
CONF
    printf 'ConstrainCores=no\n' > "$dir/cgroup.conf"
    # munge: the key the package made, a socket of our own.
    munged --socket="$dir/munge/munge.socket.2" --pid-file="$dir/munge/munged.pid" \
        --log-file="$dir/log/munged.log" --seed-file="$dir/munge/seed" --force
    export SLURM_CONF="$dir/slurm.conf"
    # Slurm's munge plugin reads the socket path from the environment of the daemons only via
    # the default path, so link it there if no munged runs yet.
    if [ ! -S /run/munge/munge.socket.2 ]; then
        mkdir -p /run/munge
        ln -sf "$dir/munge/munge.socket.2" /run/munge/munge.socket.2
    fi
    slurmctld -f "$SLURM_CONF"
    slurmd -f "$SLURM_CONF"
    for _ in $(seq 1 100); do
        if sinfo -h -o '%T' 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
            echo "export SLURM_CONF=$SLURM_CONF"
            exit 0
        fi
        sleep 0.2
    done
    echo "slurm did not come up; logs in $dir/log" >&2
    sinfo >&2 || true
    tail -20 "$dir"/log/*.log >&2 || true
    exit 1
    ;;
stop)
    for pid in "$dir/slurmd.pid" "$dir/slurmctld.pid" "$dir/munge/munged.pid"; do
        [ -f "$pid" ] && kill "$(cat "$pid")" 2>/dev/null || true
    done
    if [ "$(readlink /run/munge/munge.socket.2 2>/dev/null)" = "$dir/munge/munge.socket.2" ]; then
        rm -f /run/munge/munge.socket.2
    fi
    ;;
*)
    echo "usage: $0 start|stop DIR" >&2
    exit 2
    ;;
esac
