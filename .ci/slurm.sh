#!/usr/bin/env bash
# A one-node Slurm on localhost for the workflow's SLURM test (tests/test_slurm.py).
#   .ci/slurm.sh start   install (Debian slurmctld slurmd munge slurm-client), configure, start
#   .ci/slurm.sh stop    stop the daemons this script started
# `start` never fails the CI: where the packages cannot be installed or the daemons do not
# come up it says so, and the test skips with that message.
set -uo pipefail
STATE=/tmp/vessel4d-slurm
mkdir -p "$STATE"

start() {
    if ! command -v slurmctld >/dev/null; then
        if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
                slurmctld slurmd munge slurm-client >/dev/null; }; then
            echo "slurm: could not install slurmctld slurmd munge slurm-client" | tee "$STATE/unavailable"
            return 0
        fi
    fi
    cpus=$(nproc)
    memory=$(awk '/MemTotal/ {print int($2 / 1024 * 0.8)}' /proc/meminfo)
    mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/munge
    cat > /etc/slurm/slurm.conf <<CONF
ClusterName=vessel4d-ci
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
NodeName=localhost CPUs=$cpus RealMemory=$memory State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
    if [ ! -s /etc/munge/munge.key ]; then
        dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key 2>/dev/null
    fi
    chown munge:munge /etc/munge/munge.key /run/munge /var/lib/munge /var/log/munge 2>/dev/null
    chmod 400 /etc/munge/munge.key
    runuser -u munge -- /usr/sbin/munged --force && touch "$STATE/munged"
    slurmctld && touch "$STATE/slurmctld"
    slurmd -N localhost && touch "$STATE/slurmd"
    for _ in $(seq 30); do
        if sinfo -h -o %t 2>/dev/null | grep -qE '^(idle|mix)'; then
            echo "slurm: one-node cluster up ($cpus CPUs, $memory MB)"
            rm -f "$STATE/unavailable"
            return 0
        fi
        scontrol update nodename=localhost state=resume >/dev/null 2>&1
        sleep 1
    done
    echo "slurm: the node did not become idle: $(sinfo 2>&1 | tail -n 2)" | tee "$STATE/unavailable"
}

stop() {
    for daemon in slurmd slurmctld; do
        if [ -f "$STATE/$daemon" ]; then
            pkill -x "$daemon"; rm -f "$STATE/$daemon"
        fi
    done
    if [ -f "$STATE/munged" ]; then
        pkill -x munged; rm -f "$STATE/munged"
    fi
}

case "${1:-}" in
    start) start ;;
    stop) stop ;;
    *) echo "usage: $0 start|stop" >&2; exit 2 ;;
esac
