#!/usr/bin/env bash
# A single-node SLURM cluster on localhost, private to one folder (no file under /etc is touched):
# its own munge key and socket, slurm.conf, spool, state and logs, daemons on loopback ports.
# One link outside it: /run/slurm/conf -> the folder, the place where SLURM's commands look for the
# configuration of the node they run on (the executor plugin's job steps call `srun` with SLURM_CONF
# removed from their environment). It is refused if /etc/slurm/slurm.conf or another
# /run/slurm/conf exists (a real SLURM installation), and removed by `stop`.
#
#   scripts/slurm-local.sh start   # install slurm-wlm + munge if missing (Debian, as root), start
#   scripts/slurm-local.sh env     # prints `export SLURM_CONF=...` for the clients (sbatch, squeue)
#   scripts/slurm-local.sh status  # sinfo of the running cluster
#   scripts/slurm-local.sh stop    # stop the daemons (the folder stays, for the logs)
#
# SLURM_LOCAL_DIR (default /tmp/slipstudy-slurm) is the folder; SLURM_LOCAL_PORT (default 16817)
# the controller's port (the node daemon's is one above). No accounting database: the SLURM executor
# plugin queries job states with squeue (MinJobAge below keeps finished jobs visible to it).
set -euo pipefail

DIR="$(realpath -m "${SLURM_LOCAL_DIR:-/tmp/slipstudy-slurm}")"
PORT="${SLURM_LOCAL_PORT:-16817}"
NODE=localnode
CONF="$DIR/slurm.conf"
RUN_LINK=/run/slurm/conf
SOCKET="$DIR/munge/munge.socket"

die() { echo "slurm-local: $*" >&2; exit 1; }

install_packages() {
    command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v munged >/dev/null \
        && command -v sbatch >/dev/null && return 0
    [ "$(id -u)" = 0 ] || die "slurm-wlm and munge are not installed; as root: apt-get install -y slurm-wlm munge"
    command -v apt-get >/dev/null || die "slurm-wlm and munge are not installed and there is no apt-get here"
    echo "slurm-local: installing slurm-wlm and munge (Debian packages)" >&2
    apt-get update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
}

write_config() {
    local cpus mem_mb host
    cpus="$(nproc)"
    mem_mb="$(awk '/MemTotal/ {printf "%d", $2 / 1024 * 0.8}' /proc/meminfo)"
    host="$(hostname -s)"
    mkdir -p "$DIR/state" "$DIR/spool" "$DIR/log" "$DIR/munge"
    chmod 700 "$DIR" "$DIR/munge"
    cat > "$CONF" <<EOF
# written by scripts/slurm-local.sh: a one-node cluster on localhost
ClusterName=slipstudy-local
SlurmctldHost=${host}(127.0.0.1)
SlurmctldPort=${PORT}
SlurmdPort=$((PORT + 1))
SlurmUser=$(id -un)
SlurmdUser=$(id -un)
AuthType=auth/munge
AuthInfo=socket=${SOCKET}
CredType=cred/munge
StateSaveLocation=${DIR}/state
SlurmdSpoolDir=${DIR}/spool/%n
SlurmctldPidFile=${DIR}/slurmctld.pid
SlurmdPidFile=${DIR}/slurmd.pid
SlurmctldLogFile=${DIR}/log/slurmctld.log
SlurmdLogFile=${DIR}/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MinJobAge=600
SchedulerParameters=sched_interval=2
MpiDefault=none
NodeName=${NODE} NodeAddr=127.0.0.1 NodeHostname=${host} CPUs=${cpus} RealMemory=${mem_mb} State=UNKNOWN
PartitionName=local Nodes=${NODE} Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
EOF
}

start_munge() {
    if [ -S "$SOCKET" ] && munge -s "$SOCKET" -n </dev/null >/dev/null 2>&1; then return 0; fi
    [ -f "$DIR/munge/munge.key" ] || {
        dd if=/dev/urandom of="$DIR/munge/munge.key" bs=1024 count=1 status=none
        chmod 400 "$DIR/munge/munge.key"
    }
    munged --force --socket="$SOCKET" --key-file="$DIR/munge/munge.key" \
        --pid-file="$DIR/munge/munged.pid" --log-file="$DIR/munge/munged.log" \
        --seed-file="$DIR/munge/munged.seed"
}

wait_for_node() {
    local i
    for i in $(seq 1 60); do
        if sinfo -h -n "$NODE" -o '%T' 2>/dev/null | grep -Eq '^(idle|mixed|allocated)'; then return 0; fi
        sleep 0.5
    done
    sinfo -N -l >&2 || true
    tail -n 20 "$DIR/log/slurmctld.log" "$DIR/log/slurmd.log" >&2 || true
    die "the node did not come up within 30 s (logs above, in $DIR/log)"
}

running() {  # running <pidfile>
    [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null
}

link_config() {
    [ -e /etc/slurm/slurm.conf ] && die "/etc/slurm/slurm.conf exists: this machine has its own SLURM set-up; use that"
    if [ -e "$RUN_LINK" ] || [ -L "$RUN_LINK" ]; then
        local target
        target="$(readlink "$RUN_LINK" || true)"
        [ "$target" = "$DIR" ] && return 0
        # another slurm-local cluster's link: refused while its controller runs, replaced if stale
        [ -L "$RUN_LINK" ] && [ -f "$target/slurm.conf" ] && grep -q '^# written by scripts/slurm-local.sh' "$target/slurm.conf" \
            && ! running "$target/slurmctld.pid" \
            || die "$RUN_LINK exists and is not a stopped slurm-local cluster's (stop that cluster, or use that SLURM)"
        rm -f "$RUN_LINK"
    fi
    mkdir -p "$(dirname "$RUN_LINK")"
    ln -s "$DIR" "$RUN_LINK"
}

start() {
    install_packages
    write_config
    link_config
    export SLURM_CONF="$CONF"
    start_munge
    running "$DIR/slurmctld.pid" || slurmctld -f "$CONF"
    running "$DIR/slurmd.pid" || slurmd -f "$CONF" -N "$NODE"
    wait_for_node
    echo "slurm-local: cluster up (SLURM_CONF=$CONF)" >&2
}

stop_pid() {  # stop_pid <pidfile> <name>
    local pid i
    [ -f "$1" ] || return 0
    pid="$(cat "$1")"
    if kill -0 "$pid" 2>/dev/null; then
        kill "$pid"
        for i in $(seq 1 40); do kill -0 "$pid" 2>/dev/null || break; sleep 0.25; done
        kill -0 "$pid" 2>/dev/null && { echo "slurm-local: $2 ($pid) did not stop; killing it" >&2; kill -9 "$pid"; }
    fi
    rm -f "$1"
}

stop() {
    stop_pid "$DIR/slurmd.pid" slurmd
    stop_pid "$DIR/slurmctld.pid" slurmctld
    stop_pid "$DIR/munge/munged.pid" munged
    if [ -L "$RUN_LINK" ] && [ "$(readlink "$RUN_LINK")" = "$DIR" ]; then rm -f "$RUN_LINK"; fi
    echo "slurm-local: stopped (logs in $DIR/log)" >&2
}

case "${1:-}" in
    start) start ;;
    stop) stop ;;
    env) echo "export SLURM_CONF=$(printf '%q' "$CONF")" ;;
    status) SLURM_CONF="$CONF" sinfo -N -l ;;
    *) die "usage: $0 start|stop|env|status" ;;
esac
