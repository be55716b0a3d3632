#!/usr/bin/env bash
# A throwaway single-node Slurm on this machine, for trying `clo -m hydra/launcher=slurm ...`.
#
#   tools/slurm_local.sh start [DIR]   # then: export SLURM_CONF=DIR/slurm.conf
#   tools/slurm_local.sh stop [DIR]
#
# Needs Debian's slurm-wlm and munge (apt-get install slurm-wlm munge) and root: the daemons and
# the jobs run as root. Everything lives in DIR (default /tmp/clo-slurm): a fresh munge key and a
# munged on its own socket, a generated slurm.conf (this host as controller and its one node, all
# its CPUs, its real memory from /proc/meminfo, no cgroups, no accounting), their logs, state and
# pid files. Nothing under /etc is read or changed. Ports: SLURMCTLD_PORT (6817), SLURMD_PORT (6818).
# `start` returns once sinfo shows the node idle; `stop` cancels this cluster's jobs and ends the
# daemons it started.
set -euo pipefail

cmd=${1:-}
dir=${2:-/tmp/clo-slurm}
export SLURM_CONF=$dir/slurm.conf

die() { echo "slurm_local: $*" >&2; exit 1; }

write_conf() {
  local node mem cpus
  node=$(hostname -s)
  mem=$(awk '/^MemTotal:/ {print int($2 / 1024)}' /proc/meminfo)
  cpus=$(nproc)
  cat > "$SLURM_CONF" <<EOF
ClusterName=clo-local
SlurmctldHost=$node(127.0.0.1)
SlurmctldPort=${SLURMCTLD_PORT:-6817}
SlurmdPort=${SLURMD_PORT:-6818}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$dir/munge.socket
CredType=cred/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=local Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
}

wait_idle() {
  local state=""
  for _ in $(seq 120); do
    state=$(sinfo -h -N -o %T 2>/dev/null || true)
    [ "$state" = idle ] && return 0
    sleep 0.5
  done
  die "the node is not idle after 60 s (sinfo says '${state:-nothing}'); see $dir/slurmctld.log and $dir/slurmd.log"
}

start() {
  [ "$(id -u)" = 0 ] || die "run as root: the daemons and the jobs run as root"
  for tool in munged mungekey slurmctld slurmd sinfo sbatch; do
    command -v "$tool" > /dev/null || die "$tool not found; install it: apt-get install slurm-wlm munge"
  done
  [ ! -e "$dir/slurmctld.pid" ] || die "$dir holds a running cluster; stop it first: $0 stop $dir"
  mkdir -p "$dir/state" "$dir/spool"
  chmod 755 "$dir"  # munged wants its socket directory searchable by all
  rm -f "$dir/munge.key"
  mungekey --create --keyfile="$dir/munge.key"
  munged --key-file="$dir/munge.key" --socket="$dir/munge.socket" --pid-file="$dir/munged.pid" \
    --log-file="$dir/munged.log" --seed-file="$dir/munged.seed"
  if ! (write_conf && slurmctld -f "$SLURM_CONF" -i && slurmd -f "$SLURM_CONF" && wait_idle); then
    stop > /dev/null
    die "the cluster did not start; see the logs in $dir"
  fi
  echo "slurm_local: node $(hostname -s) idle; export SLURM_CONF=$SLURM_CONF"
}

# kill_pidfile FILE: end the daemon FILE names and wait (10 s) until it has gone
kill_pidfile() {
  local pid
  [ -s "$1" ] || return 0
  pid=$(cat "$1")
  kill "$pid" 2>/dev/null || true
  for _ in $(seq 50); do
    kill -0 "$pid" 2>/dev/null || { rm -f "$1"; return 0; }
    sleep 0.2
  done
  kill -KILL "$pid" 2>/dev/null || true
  rm -f "$1"
}

stop() {
  [ -d "$dir" ] || die "no cluster in $dir"
  if [ -s "$dir/slurmctld.pid" ]; then  # the jobs' steps end before their slurmd
    scancel --full --quiet --user="$(id -un)" 2>/dev/null || true
    for _ in $(seq 50); do
      [ -z "$(squeue -h -o %i 2>/dev/null)" ] && break
      sleep 0.2
    done
  fi
  kill_pidfile "$dir/slurmd.pid"
  kill_pidfile "$dir/slurmctld.pid"
  kill_pidfile "$dir/munged.pid"
  echo "slurm_local: stopped the cluster in $dir"
}

case "$cmd" in
  start) start ;;
  stop) stop ;;
  *) echo "usage: $0 start|stop [DIR]" >&2; exit 2 ;;
esac
