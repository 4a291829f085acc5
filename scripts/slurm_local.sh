#!/usr/bin/env bash
# A one-node SLURM cluster on this machine, to try profiles/slurm without a cluster and for
# the tests of it (tests/test_slurm.py).
#
#   scripts/slurm_local.sh start    # install (root, when missing), configure, start, wait idle
#   scripts/slurm_local.sh stop     # stop exactly the daemons `start` started
#   scripts/slurm_local.sh env      # the line to eval for sinfo/sbatch/snakemake to find it
#
# Then, in the same shell:  eval "$(scripts/slurm_local.sh env)"; sinfo
#
# slurmctld and slurmd run as root on localhost with no cgroups and no accounting: one
# partition `cpu` with the node's CPUs and memory as `slurmd -C` reports them. Debian's
# slurm-wlm and munge packages; their own service units do not start here, so the daemons
# are started by hand, from a state folder (SD_SLURM_DIR, default /tmp/sd-slurm) that also
# holds slurm.conf, the logs and the pid files. With accounting off `sacct` knows no job,
# so Snakemake's SLURM executor must be told to ask squeue:
#   --slurm-status-command squeue --slurm-init-seconds-before-status-checks 5
# and MinJobAge below stays well above 3x that (the plugin falls back to sacct otherwise).
set -euo pipefail

DIR=${SD_SLURM_DIR:-/tmp/sd-slurm}
CONF=$DIR/slurm.conf

say() { echo "[slurm_local] $*" >&2; }

install_packages() {
    if command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v munged >/dev/null; then
        return
    fi
    if [ "$(id -u)" != 0 ]; then
        say "slurm-wlm and munge are not installed and this is not root: install them (apt-get install slurm-wlm munge) or run as root"
        exit 2
    fi
    say "installing slurm-wlm and munge (Debian packages, ~2 min)"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge >"$DIR/apt.log" 2>&1 || {
        DEBIAN_FRONTEND=noninteractive apt-get update -q >>"$DIR/apt.log" 2>&1
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q slurm-wlm munge >>"$DIR/apt.log" 2>&1
    } || { say "apt-get failed: see $DIR/apt.log"; exit 1; }
}

write_conf() {
    local node host
    host=$(hostname -s)
    # "NodeName=vm CPUs=2 Boards=1 ... RealMemory=24102": the node line as slurmd sees it
    node=$(slurmd -C | head -n 1)
    mkdir -p "$DIR/state" "$DIR/spool" "$DIR/log"
    cat >"$CONF" <<EOF
# written by scripts/slurm_local.sh
ClusterName=sd-local
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
MinJobAge=600
# seconds between a cancel's (or the time limit's) SIGTERM and its SIGKILL: time for a
# training run to reach its episode end and checkpoint there (clusters set their own;
# a run killed sooner resumes from its last ckpt_every checkpoint)
KillWait=120
SlurmctldTimeout=30
SlurmdTimeout=30
$node State=UNKNOWN
PartitionName=cpu Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
}

start_munge() {
    if [ ! -s /etc/munge/munge.key ]; then
        mkdir -p /etc/munge
        dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=1024 status=none
        chown munge:munge /etc/munge/munge.key 2>/dev/null || true
        chmod 400 /etc/munge/munge.key
    fi
    if munge -n </dev/null >/dev/null 2>&1; then
        return                                  # a munged runs already (not ours: left alone)
    fi
    mkdir -p /run/munge /var/log/munge /var/lib/munge
    chown munge:munge /run/munge /var/log/munge /var/lib/munge 2>/dev/null || true
    if id munge >/dev/null 2>&1; then
        runuser -u munge -- /usr/sbin/munged
    else
        /usr/sbin/munged --force
    fi
    pgrep -n -x munged >"$DIR/munged.pid"
}

start() {
    mkdir -p "$DIR"
    install_packages
    if [ -f "$DIR/slurmctld.pid" ] && kill -0 "$(cat "$DIR/slurmctld.pid")" 2>/dev/null; then
        say "already running (state in $DIR)"
        return
    fi
    write_conf
    # srun inside a job (Snakemake's SLURM executor runs each job's step with it) reads the
    # default path, not SLURM_CONF: link ours there unless a real configuration is in place
    if [ ! -e /etc/slurm/slurm.conf ] || [ "$(readlink /etc/slurm/slurm.conf)" = "$CONF" ]; then
        mkdir -p /etc/slurm
        ln -sfn "$CONF" /etc/slurm/slurm.conf
        echo /etc/slurm/slurm.conf >"$DIR/linked_conf"
    fi
    start_munge
    export SLURM_CONF=$CONF
    slurmctld -f "$CONF"
    slurmd -f "$CONF"
    for _ in $(seq 1 60); do
        state=$(sinfo -h -o %T 2>/dev/null | head -n 1 || true)
        if [ "$state" = idle ]; then
            say "node idle: $(sinfo -h -o '%P %D %c CPUs %m MB' | head -n 1) (SLURM_CONF=$CONF)"
            return
        fi
        sleep 1
    done
    say "the node did not become idle in 60 s (state '${state:-none}'); logs in $DIR/log"
    exit 1
}

stop() {
    for name in slurmd slurmctld munged; do
        pidfile=$DIR/$name.pid
        if [ -f "$pidfile" ] && pid=$(cat "$pidfile") && kill -0 "$pid" 2>/dev/null; then
            kill "$pid"
            for _ in $(seq 1 20); do kill -0 "$pid" 2>/dev/null || break; sleep 0.5; done
        fi
        rm -f "$pidfile"
    done
    if [ -f "$DIR/linked_conf" ] && [ "$(readlink /etc/slurm/slurm.conf)" = "$CONF" ]; then
        rm -f /etc/slurm/slurm.conf
    fi
    rm -f "$DIR/linked_conf"
    say "stopped"
}

case "${1:-}" in
    start) start ;;
    stop) stop ;;
    env) echo "export SLURM_CONF=$CONF" ;;
    *) echo "usage: $0 start|stop|env" >&2; exit 2 ;;
esac
