#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for the tests of the grid's job
# array (`aerocharge experiment paper --emit slurm`): Debian's slurm-wlm and
# munge, installed when missing, then munged, slurmctld and slurmd started
# with a minimal configuration (one node: this machine's CPUs and memory, one
# partition `debug`; no cgroups, no accounting database). Needs root.
#
#   scripts/slurm-local.sh start   # install if needed, start, wait for the node
#   scripts/slurm-local.sh stop    # stop the three daemons
#
# Prints the reason and exits 3 when it cannot run here (not root, no apt).
set -euo pipefail

action="${1:-start}"
if [ "$(id -u)" -ne 0 ]; then
    echo "slurm-local: needs root to install and start slurmctld/slurmd" >&2
    exit 3
fi

stop() {
    for d in slurmd slurmctld munged; do
        pkill -x "$d" 2>/dev/null || true
    done
}

if [ "$action" = stop ]; then
    stop
    exit 0
fi

if ! command -v slurmctld >/dev/null 2>&1 || ! command -v munged >/dev/null 2>&1; then
    if ! command -v apt-get >/dev/null 2>&1; then
        echo "slurm-local: no apt-get to install slurm-wlm and munge" >&2
        exit 3
    fi
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq slurm-wlm munge >/dev/null
fi

# never overwrite a configuration this script did not write (a real
# cluster's login or compute node)
marker="# written by AeroCharge scripts/slurm-local.sh"
if [ -e /etc/slurm/slurm.conf ] && ! grep -qF "$marker" /etc/slurm/slurm.conf; then
    echo "slurm-local: /etc/slurm/slurm.conf is not ours; leaving this machine's Slurm alone" >&2
    exit 3
fi

stop
host="$(hostname -s)"
cpus="$(nproc)"
mem_mb="$(awk '/MemTotal/ { print int($2 / 1024 * 0.9) }' /proc/meminfo)"
mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/munge
cat > /etc/slurm/slurm.conf <<CONF
${marker}
ClusterName=aerocharge
SlurmctldHost=${host}
SlurmUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
KillWait=30
MinJobAge=300
NodeName=${host} CPUs=${cpus} RealMemory=${mem_mb} State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
CONF

# munge: a key of this machine's own, if the package left none
if [ ! -s /etc/munge/munge.key ]; then
    dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key 2>/dev/null
fi
chown -R munge:munge /etc/munge /run/munge /var/lib/munge /var/log/munge 2>/dev/null || true
chmod 0400 /etc/munge/munge.key
if id munge >/dev/null 2>&1; then
    su -s /bin/sh munge -c "munged"
else
    munged --force
fi

slurmctld
slurmd

# the node up and idle
for _ in $(seq 1 60); do
    if sinfo -h -N -o '%T' 2>/dev/null | grep -Eq '^(idle|mixed|allocated)'; then
        echo "slurm-local: node ${host} up (${cpus} CPUs, ${mem_mb} MB)"
        exit 0
    fi
    sleep 1
done
echo "slurm-local: the node did not come up; slurmctld and slurmd logs follow" >&2
tail -n 20 /var/log/slurm/slurmctld.log /var/log/slurm/slurmd.log >&2 || true
exit 1
