#!/usr/bin/env bash
# Stop the cluster started by slurm-up.sh STATE_DIR (slurmd, slurmctld, munged),
# using their pid files.  Bounded waits; escalates to SIGKILL; never hangs.
set -u
if [ $# -ne 1 ]; then
    echo "usage: $0 STATE_DIR" >&2
    exit 2
fi
D=$1
[ -d "$D" ] || { echo "slurm-down: $D does not exist, nothing to stop" >&2; exit 0; }
D=$(cd "$D" && pwd)

stop() {  # name pidfile
    local name=$1 pf=$2 pid i
    [ -f "$pf" ] || { echo "slurm-down: $name: no pid file ($pf)" >&2; return 0; }
    pid=$(cat "$pf" 2>/dev/null)
    case "$pid" in ''|*[!0-9]*) echo "slurm-down: $name: bad pid file" >&2; rm -f "$pf"; return 0 ;; esac
    if ! kill -0 "$pid" 2>/dev/null; then
        echo "slurm-down: $name (pid $pid) not running" >&2; rm -f "$pf"; return 0
    fi
    if ! tr '\0' ' ' < "/proc/$pid/cmdline" 2>/dev/null | grep -qF "$D/"; then
        echo "slurm-down: $name: pid $pid is not ours (stale pid file), leaving it alone" >&2
        rm -f "$pf"; return 0
    fi
    kill -TERM "$pid" 2>/dev/null
    for i in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    if kill -0 "$pid" 2>/dev/null; then
        echo "slurm-down: $name (pid $pid) ignored SIGTERM for 10s, sending SIGKILL" >&2
        kill -KILL "$pid" 2>/dev/null
        for i in $(seq 30); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    fi
    if kill -0 "$pid" 2>/dev/null; then
        echo "slurm-down: $name (pid $pid) still alive" >&2; return 1
    fi
    echo "slurm-down: stopped $name (pid $pid)" >&2
    rm -f "$pf"
}

rc=0
# Cancel remaining jobs first so their slurmstepd processes exit (bounded).
if [ -f "$D/slurm/slurm.conf" ] && [ -f "$D/slurm/run/slurmctld.pid" ] \
   && kill -0 "$(cat "$D/slurm/run/slurmctld.pid" 2>/dev/null)" 2>/dev/null; then
    jobs=$(SLURM_CONF=$D/slurm/slurm.conf timeout 5 squeue -h -o %A 2>/dev/null | tr '\n' ' ')
    if [ -n "${jobs// /}" ]; then
        SLURM_CONF=$D/slurm/slurm.conf timeout 5 scancel $jobs 2>/dev/null
        for i in $(seq 50); do
            [ -z "$(SLURM_CONF=$D/slurm/slurm.conf timeout 2 squeue -h -o %A 2>/dev/null)" ] && break
            sleep 0.2
        done
    fi
fi
stop slurmd    "$D/slurm/run/slurmd.pid"    || rc=1
stop slurmctld "$D/slurm/run/slurmctld.pid" || rc=1
stop munged    "$D/munge/munged.pid"        || rc=1
exit $rc
