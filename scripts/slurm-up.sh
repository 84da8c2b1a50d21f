#!/usr/bin/env bash
# Start a private one-node SLURM cluster (munged + slurmctld + slurmd) whose
# files all live under STATE_DIR.  Usage:
#   eval "$(scripts/slurm-up.sh /tmp/slurm-state)"    # sets SLURM_CONF
#   sbatch --wrap 'echo hi'; squeue; sinfo
#   scripts/slurm-down.sh /tmp/slurm-state
# Only the `export ...` lines go to stdout; progress/errors go to stderr.
# Must run as root (SlurmUser=SlurmdUser=root).  No cgroups, no accounting.
# Optional env:
#   SLURM_UP_CTLD_PORT   slurmctld port (default 6817)
#   SLURM_UP_SLURMD_PORT slurmd port    (default 6818)
#   SLURM_UP_TIMEOUT     seconds to wait for the node to become idle (default 30)
set -euo pipefail
PATH=$PATH:/usr/sbin:/sbin

if [ $# -ne 1 ]; then
    echo "usage: $0 STATE_DIR" >&2
    exit 2
fi
mkdir -p "$1"
D=$(cd "$1" && pwd)
HOST=$(hostname -s)
NCPU=$(nproc)
CTLD_PORT=${SLURM_UP_CTLD_PORT:-6817}
SLURMD_PORT=${SLURM_UP_SLURMD_PORT:-6818}
TIMEOUT=${SLURM_UP_TIMEOUT:-30}

KEY=$D/munge/munge.key
SOCK=$D/munge/munge.socket
MUNGE_PID=$D/munge/munged.pid
CONF=$D/slurm/slurm.conf
CTLD_PID=$D/slurm/run/slurmctld.pid
SLURMD_PID=$D/slurm/run/slurmd.pid
CTLD_LOG=$D/slurm/log/slurmctld.log
SLURMD_LOG=$D/slurm/log/slurmd.log

alive() { [ -f "$1" ] && kill -0 "$(cat "$1" 2>/dev/null)" 2>/dev/null; }

cleanup() {  # stop whatever this script started (by pid file)
    local pf pid i
    for pf in "$SLURMD_PID" "$CTLD_PID" "$MUNGE_PID"; do
        alive "$pf" || continue
        pid=$(cat "$pf"); kill -TERM "$pid" 2>/dev/null || true
        for i in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -KILL "$pid" 2>/dev/null || true
        rm -f "$pf"
    done
}
STARTED=0
die() {
    echo "slurm-up: ERROR: $*" >&2
    [ "$STARTED" = 1 ] && { echo "slurm-up: stopping the daemons started so far" >&2; cleanup; }
    exit 1
}
show_logs() {
    local f
    for f in "$@"; do
        [ -f "$f" ] || continue
        echo "--- last lines of $f" >&2; tail -n 12 "$f" >&2 || true
    done
}
port_busy() { (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null; }

[ "$(id -u)" = 0 ] || die "must run as root (SlurmUser/SlurmdUser=root)"
for b in munged slurmctld slurmd sinfo; do
    command -v "$b" >/dev/null 2>&1 || die "$b not found in PATH"
done
for pf in "$MUNGE_PID" "$CTLD_PID" "$SLURMD_PID"; do
    alive "$pf" && die "$(basename "$pf" .pid) already running for $D (pid $(cat "$pf")); run slurm-down.sh $D first"
done
for p in "$CTLD_PORT" "$SLURMD_PORT"; do
    port_busy "$p" && die "TCP port $p on 127.0.0.1 is already in use (another slurm cluster?); set SLURM_UP_CTLD_PORT/SLURM_UP_SLURMD_PORT"
done

# munged refuses group/world-writable dirs and needs o+x on the socket's dir.
chmod 0755 "$D"
mkdir -p "$D/munge" "$D/slurm/state" "$D/slurm/spool" "$D/slurm/log" "$D/slurm/run"
chmod 0755 "$D/munge"

# ---- munge ----
if [ ! -s "$KEY" ]; then
    if command -v mungekey >/dev/null 2>&1; then
        mungekey --create --keyfile="$KEY"
    else
        dd if=/dev/urandom of="$KEY" bs=1 count=1024 status=none
    fi
fi
chmod 0400 "$KEY"
rm -f "$SOCK" "$SOCK.lock"
STARTED=1
munged --key-file="$KEY" --socket="$SOCK" --pid-file="$MUNGE_PID" \
       --log-file="$D/munge/munged.log" --seed-file="$D/munge/munged.seed" \
    || { show_logs "$D/munge/munged.log"; die "munged failed to start"; }
for _ in $(seq 50); do [ -S "$SOCK" ] && break; sleep 0.1; done
[ -S "$SOCK" ] || { show_logs "$D/munge/munged.log"; die "munge socket $SOCK did not appear"; }

# ---- slurm.conf ----
cat > "$CONF" <<CONF
ClusterName=local
SlurmctldHost=$HOST(127.0.0.1)
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$SOCK
CredType=cred/munge
StateSaveLocation=$D/slurm/state
SlurmdSpoolDir=$D/slurm/spool
SlurmctldPidFile=$CTLD_PID
SlurmdPidFile=$SLURMD_PID
SlurmctldLogFile=$CTLD_LOG
SlurmdLogFile=$SLURMD_LOG
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SwitchType=switch/none
MailProg=/bin/true
PlugStackConfig=$D/slurm/plugstack.conf
ReturnToService=2
MinJobAge=300
KillWait=5
InactiveLimit=0
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$NCPU RealMemory=1000 State=UNKNOWN
PartitionName=debug Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF
: > "$D/slurm/plugstack.conf"   # don't pick up /etc/slurm/plugstack.conf.d
export SLURM_CONF=$CONF

# -c: start with a clean job state (fresh cluster every time)
slurmctld -f "$CONF" -c -i || { show_logs "$CTLD_LOG"; die "slurmctld failed to start"; }
slurmd -f "$CONF" || { show_logs "$SLURMD_LOG"; die "slurmd failed to start"; }

start=$(date +%s)
state=""
while :; do
    state=$(timeout 5 sinfo -h -N -n "$HOST" -o '%T' 2>/dev/null | head -n1 || true)
    [ "$state" = idle ] && break
    el=$(( $(date +%s) - start ))
    if [ "$el" -ge 2 ]; then   # pid files appear right after daemonizing
        for pf in "$MUNGE_PID" "$CTLD_PID" "$SLURMD_PID"; do
            alive "$pf" || { show_logs "$CTLD_LOG" "$SLURMD_LOG" "$D/munge/munged.log";
                             die "$(basename "$pf" .pid) is not running (state: '${state:-no answer}')"; }
        done
    fi
    if [ "$el" -ge "$TIMEOUT" ]; then
        show_logs "$CTLD_LOG" "$SLURMD_LOG"
        die "node $HOST not idle after ${TIMEOUT}s (sinfo state: '${state:-no answer}')"
    fi
    sleep 0.5
done
echo "slurm-up: cluster up, node $HOST idle after $(( $(date +%s) - start ))s (state dir $D)" >&2
echo "export SLURM_CONF=$CONF"
