#!/usr/bin/env bash
# A real one-node Slurm on this machine, for CI and for trying the README's array job:
# Debian's slurm-wlm and munge, a munge key, a one-node slurm.conf (no cgroups:
# proctrack/linuxproc, task/none), munged, slurmctld and slurmd — all as root, with
# every file under one directory.
#
#   scripts/local-slurm.sh start [DIR]   install if missing, configure, start; prints the
#                                        `export SLURM_CONF=…` line client commands need
#   scripts/local-slurm.sh stop [DIR]    stop the daemons
#
# DIR defaults to /tmp/histnav-slurm. Needs root (the daemons run as root).
set -euo pipefail
cmd=${1:-start}
dir=${2:-/tmp/histnav-slurm}
conf=$dir/slurm.conf

stop() {
    for p in slurmd slurmctld munged; do
        [ -f "$dir/$p.pid" ] && kill "$(cat "$dir/$p.pid")" 2>/dev/null || true
        rm -f "$dir/$p.pid"
    done
}

case $cmd in
stop)
    stop
    exit 0
    ;;
start) ;;
*)
    echo "usage: $0 start|stop [DIR]" >&2
    exit 2
    ;;
esac

if [ "$(id -u)" != 0 ]; then
    echo "local-slurm.sh: needs root (slurmd runs jobs as their user)" >&2
    exit 2
fi
if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
fi
stop
mkdir -p "$dir"/state "$dir"/spool "$dir"/munge
host=$(hostname -s)
cpus=$(nproc)

# Ports of our own: the first free pair from 16817 on (Slurm's defaults, 6817/6818, may
# belong to another Slurm on the machine).
port_free() {
    if command -v ss >/dev/null; then
        ! ss -Hltn "sport = :$1" | grep -q .
    else
        ! grep -qi ":$(printf %04X "$1") " /proc/net/tcp /proc/net/tcp6 2>/dev/null
    fi
}
ctld_port=
for p in $(seq 16817 2 17015); do
    if port_free "$p" && port_free $((p + 1)); then ctld_port=$p; break; fi
done
[ -n "$ctld_port" ] || { echo "local-slurm.sh: no free pair of ports in 16817–17016" >&2; exit 1; }
slurmd_port=$((ctld_port + 1))

# munge: a key of our own and a socket of our own, so nothing else on the machine is touched.
key=$dir/munge/munge.key
[ -s "$key" ] || dd if=/dev/urandom of="$key" bs=1024 count=1 status=none
chmod 0400 "$key"
socket=$dir/munge/munge.socket
munged --force --key-file="$key" --socket="$socket" --pid-file="$dir/munged.pid" \
    --log-file="$dir/munged.log" --seed-file="$dir/munge/seed"

cat >"$conf" <<CONF
ClusterName=histnav
SlurmctldHost=$host
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
AuthType=auth/munge
AuthInfo=socket=$socket
CredType=cred/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
ReturnToService=2
MpiDefault=none
JobRequeue=1
NodeName=$host CPUs=$cpus State=UNKNOWN
PartitionName=local Nodes=$host Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF=$conf
slurmctld -f "$conf"
slurmd -f "$conf"
# Ready when the node takes jobs.
for _ in $(seq 60); do
    if sinfo -h -o %t 2>/dev/null | grep -Eq '^(idle|mix|alloc)'; then
        echo "export SLURM_CONF=$conf"
        exit 0
    fi
    sleep 1
done
echo "local-slurm.sh: the node did not come up; logs: $dir/slurmctld.log $dir/slurmd.log" >&2
sinfo >&2 || true
tail -n 20 "$dir/slurmctld.log" "$dir/slurmd.log" >&2 || true
exit 1
