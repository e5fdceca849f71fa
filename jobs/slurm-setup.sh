#!/bin/bash
# A one-node Slurm cluster on this machine, for `make test-slurm` (tests/test_slurm.py).
#   sudo jobs/slurm-setup.sh          idempotent: run it as often as you like
# Installs Debian's slurm-wlm and munge if missing, creates the munge key once, writes
# /etc/slurm/slurm.conf for this host (one node with all its CPUs, one partition), starts
# munged, slurmctld and slurmd if they are not running, and waits until the node is idle.
# State lives under /var/spool/slurmctld and /var/spool/slurmd, logs under /var/log/slurm.
# Nothing else is touched. A slurm.conf not written by this script is left alone: the script
# then only checks that the cluster it describes answers.
#
# SLURM_CRED_EXPIRE (default 20 s): the job credential lifetime, which is also how long Slurm
# holds a requeued job before it may start again (AuthInfo=cred_expire; Slurm's default is
# 120 s, what production clusters use). Shorter here so the requeue tests take seconds, not
# minutes; never force a held job's start (scontrol update StartTime=now): that revokes the
# credential and the job fails to launch.
set -euo pipefail

CONF=/etc/slurm/slurm.conf
MARK="# written by filsed_mpi jobs/slurm-setup.sh"
LOGDIR=/var/log/slurm
CRED_EXPIRE=${SLURM_CRED_EXPIRE:-20}
WAIT=${SLURM_SETUP_WAIT:-60}
node=$(hostname -s)
# GNU nproc obeys OMP_NUM_THREADS, which the Makefile sets to 1: count without it
cpus=$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc)

say() { echo "slurm-setup: $*"; }

dump_logs() {
    for log in "$LOGDIR"/slurmctld.log "$LOGDIR"/slurmd.log /var/log/munge/munged.log; do
        [ -f "$log" ] && { echo "----- tail $log"; tail -n 40 "$log"; }
    done
    sinfo -N -l 2>&1 || true
}

if [ "$(id -u)" != 0 ]; then
    echo "slurm-setup: must run as root (it installs packages and starts daemons)" >&2
    exit 2
fi

# 1. packages
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null \
        || ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
    if apt-cache policy slurm-wlm munge 2>/dev/null | grep -q 'Candidate: (none)' \
            || ! apt-cache show slurm-wlm munge >/dev/null 2>&1; then
        say "apt-get update (no candidate for slurm-wlm or munge yet)"
        apt-get update -qq
    fi
    say "installing slurm-wlm munge"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        slurm-wlm munge >/dev/null
fi

# 2. munge: one key, created once, readable by munge only
if [ ! -s /etc/munge/munge.key ]; then
    say "creating /etc/munge/munge.key"
    install -d -o munge -g munge -m 0700 /etc/munge
    if command -v mungekey >/dev/null; then
        mungekey --create --keyfile=/etc/munge/munge.key
    else
        dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
    fi
fi
chown munge:munge /etc/munge/munge.key
chmod 0400 /etc/munge/munge.key
install -d -o munge -g munge -m 0755 /run/munge
install -d -o munge -g munge -m 0700 /var/lib/munge /var/log/munge
if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
    say "starting munged"
    runuser -u munge -- /usr/sbin/munged
    for _ in $(seq 50); do
        munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && break
        sleep 0.1
    done
    munge -n | unmunge >/dev/null || { echo "slurm-setup: munged does not answer" >&2; dump_logs; exit 1; }
fi

# 3. slurm.conf for this host
ours=1
if [ -f "$CONF" ] && ! head -n 1 "$CONF" | grep -qF "$MARK"; then
    ours=0
    say "$CONF was not written by this script: using the cluster it describes"
fi
changed=0
if [ "$ours" = 1 ]; then
    install -d -m 0755 /etc/slurm "$LOGDIR" /var/spool/slurmctld /var/spool/slurmd
    new=$(mktemp)
    cat > "$new" <<EOF
$MARK: a one-node test cluster.
ClusterName=filsed
SlurmctldHost=$node(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
# job credential lifetime = how long a requeued job is held before it may start again
AuthInfo=cred_expire=$CRED_EXPIRE
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
# look at pending jobs every few seconds, so a requeued job starts soon after its hold
SchedulerParameters=sched_interval=5,bf_interval=5
ReturnToService=2
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
MinJobAge=30
KillWait=30
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=$LOGDIR/slurmctld.log
SlurmdLogFile=$LOGDIR/slurmd.log
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
    if ! cmp -s "$new" "$CONF"; then
        say "writing $CONF"
        install -m 0644 "$new" "$CONF"
        changed=1
    fi
    rm -f "$new"
fi

# 4. daemons (this machine has no systemd: start them directly)
running() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }
if [ "$ours" = 1 ] && [ "$changed" = 1 ]; then
    for pidfile in /run/slurmd.pid /run/slurmctld.pid; do
        if running "$pidfile"; then
            say "restarting $(basename "$pidfile" .pid) for the new slurm.conf"
            pid=$(cat "$pidfile"); kill "$pid"
            for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        fi
    done
fi
if [ "$ours" = 1 ]; then
    running /run/slurmctld.pid || { say "starting slurmctld"; /usr/sbin/slurmctld; }
    running /run/slurmd.pid || { say "starting slurmd"; /usr/sbin/slurmd; }
fi

# 5. wait until the node is idle (a node left down by a crash comes back: ReturnToService=2)
start=$SECONDS
while :; do
    state=$(sinfo -h -N -n "$node" -o %T 2>/dev/null | head -n 1 || true)
    case "$state" in
        idle|mixed|allocated) break ;;
        down*|drain*)
            [ "$ours" = 1 ] && scontrol update NodeName="$node" State=RESUME 2>/dev/null || true ;;
    esac
    if [ $((SECONDS - start)) -ge "$WAIT" ]; then
        echo "slurm-setup: node $node not idle after $WAIT s (state: ${state:-no answer})" >&2
        dump_logs >&2
        exit 1
    fi
    sleep 1
done
say "node $node $state, $(sinfo -h -n "$node" -o %c) CPUs, up in $((SECONDS - start)) s"
