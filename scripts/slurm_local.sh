#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, from Debian's packages (slurmctld, slurmd, munge), for
# trying and testing `criticvla campaign slurm` for real. Run as root; no systemd involved.
#
#   eval "$(scripts/slurm_local.sh start)"   # prints `export SLURM_CONF=DIR/slurm.conf`
#   sinfo; sbatch FILE; squeue               # the usual clients, through $SLURM_CONF
#   scripts/slurm_local.sh status            # the daemons' pids and the node's state
#   scripts/slurm_local.sh stop              # cancels its jobs, ends its daemons, removes DIR
#
# start [DIR] [--watch PID]: DIR (default: a new /tmp/cvla-slurm.XXXXXX) holds everything: a fresh
#   munge key and munged's socket, slurm.conf (one node with this machine's CPUs and memory as
#   `slurmd -C` sees them, proctrack/linuxproc, task/none, no accounting), the daemons' state,
#   spool, pid files and logs. Ports: $CVLA_SLURM_PORT and the next one, or two free ones picked at
#   random. Waits until `sinfo` shows the node idle. --watch PID: the cluster stops by itself when
#   that process ends (a test that dies still takes its cluster with it).
# stop [DIR] / status [DIR]: DIR defaults to the folder of $SLURM_CONF. stop ends exactly the
#   daemons start wrote down (by pid), and any slurmstepd they left, then removes DIR.
# Exit status: 0 ok; 1 failure with a one-line reason on stderr; 2 bad usage.
set -uo pipefail

MARK=.cvla-slurm-local
die() { echo "slurm_local: $*" >&2; exit 1; }

usage() { echo "usage: slurm_local.sh start [DIR] [--watch PID] | stop [DIR] | status [DIR]" >&2; exit 2; }

# The cluster folder: the argument, or the folder of $SLURM_CONF; it must be one start made.
cluster_dir() {
  local d=${1:-}
  if [ -z "$d" ]; then
    [ -n "${SLURM_CONF:-}" ] || die "no DIR given and \$SLURM_CONF is not set"
    d=$(dirname "$SLURM_CONF")
  fi
  [ -f "$d/$MARK" ] || die "$d is not a cluster folder made by slurm_local.sh start"
  (cd "$d" && pwd)
}

port_in_use() {  # LISTEN sockets on TCP port $1 (IPv4 and IPv6)
  local hex
  hex=$(printf ':%04X ' "$1")
  awk -v p="$hex" 'NR > 1 && $4 == "0A" && index($2 " ", p) { found = 1 } END { exit !found }' \
    /proc/net/tcp /proc/net/tcp6 2>/dev/null
}

pick_ports() {
  if [ -n "${CVLA_SLURM_PORT:-}" ]; then
    PORT=$CVLA_SLURM_PORT
    return
  fi
  local i
  for i in $(seq 1 200); do
    PORT=$((20000 + (RANDOM * 32768 + RANDOM) % 40000))
    port_in_use "$PORT" || port_in_use $((PORT + 1)) || return 0
  done
  die "no two free TCP ports found"
}

alive() { [ -n "${1:-}" ] && kill -0 "$1" 2>/dev/null; }

pid_of() { cat "$DIR/$1.pid" 2>/dev/null; }

# slurmstepd processes of this cluster (slurmd forks them; they outlive it): their working folder
# or an open file is in DIR.
stepd_pids() {
  local p f
  for p in /proc/[0-9]*; do
    [ "$(cat "$p/comm" 2>/dev/null)" = slurmstepd ] || continue
    for f in "$p/cwd" "$p"/fd/*; do
      case $(readlink "$f" 2>/dev/null) in "$DIR"/*) echo "${p#/proc/}"; break ;; esac
    done
  done
}

descendants() {  # every process below $1, children first listed after their parent
  local kids k
  kids=$(ps -o pid= --ppid "$1" 2>/dev/null)
  for k in $kids; do echo "$k"; descendants "$k"; done
}

wait_gone() {  # wait_gone SECONDS PID...: true when none of them is alive any more
  local end=$((SECONDS + $1)) p left
  shift
  while :; do
    left=0
    for p in "$@"; do alive "$p" && left=1; done
    [ $left -eq 0 ] && return 0
    [ $SECONDS -ge $end ] && return 1
    sleep 0.2
  done
}

do_stop() {
  DIR=$(cluster_dir "${1:-}") || exit 1
  export SLURM_CONF=$DIR/slurm.conf
  local ctld
  ctld=$(pid_of slurmctld)
  if alive "$ctld" && alive "$(pid_of slurmd)"; then  # end the jobs first, so no job outlives the cluster
    scancel --quiet --user="$(id -un)" >/dev/null 2>&1  # pending and running (SIGTERM, KillWait, SIGKILL)
    local end=$((SECONDS + 20))
    while [ $SECONDS -lt $end ] && [ -n "$(squeue -h -o %i 2>/dev/null)" ]; do sleep 0.5; done
  fi
  local watch pids=()
  watch=$(pid_of watch)
  alive "$watch" && [ "$watch" != "$$" ] && [ "$watch" != "$PPID" ] && kill "$watch" 2>/dev/null
  for d in slurmd slurmctld munged; do
    local p
    p=$(pid_of $d)
    alive "$p" && { kill -TERM "$p" 2>/dev/null; pids+=("$p"); }
  done
  if ! wait_gone 15 "${pids[@]}"; then
    for p in "${pids[@]}"; do alive "$p" && kill -KILL "$p" 2>/dev/null; done
    wait_gone 5 "${pids[@]}"
  fi
  local left="" s
  for s in $(stepd_pids); do left="$left $s $(descendants "$s")"; done  # a job's processes go with its stepd
  if [ -n "${left// /}" ]; then
    kill -KILL $left 2>/dev/null
    wait_gone 5 $left
  fi
  rm -rf "$DIR"
  echo "slurm_local: stopped; removed $DIR" >&2
}

do_status() {
  DIR=$(cluster_dir "${1:-}") || exit 1
  export SLURM_CONF=$DIR/slurm.conf
  local rc=0 d p
  for d in munged slurmctld slurmd; do
    p=$(pid_of $d)
    if alive "$p"; then echo "$d: running (pid $p)"; else echo "$d: not running"; rc=1; fi
  done
  echo "SLURM_CONF=$SLURM_CONF"
  [ $rc -eq 0 ] && sinfo -h -N -o '%N %T %c CPUs %m MB' 2>/dev/null
  return $rc
}

start_failed() {  # start_failed WHY: stop what started, keep nothing, one line
  local why=$1
  do_stop "$DIR" >/dev/null 2>&1
  die "$why"
}

# Writes slurm.conf for $PORT, starts slurmctld and slurmd, waits for the node to be idle; on
# failure prints why (one line) and returns 1, leaving the daemons to the caller.
launch_slurm() {
  cat >"$DIR/slurm.conf" <<EOF
# One-node cluster made by scripts/slurm_local.sh in $DIR
ClusterName=cvlalocal
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$PORT
SlurmdPort=$((PORT + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$DIR/munge/munge.socket
StateSaveLocation=$DIR/ctld
SlurmdSpoolDir=$DIR/spool/%n
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
SchedulerType=sched/builtin
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MaxArraySize=100001
KillWait=5
MinJobAge=900
SlurmdTimeout=60
InactiveLimit=0
NodeName=$node NodeHostname=$host NodeAddr=127.0.0.1 CPUs=$cpus SocketsPerBoard=$sockets CoresPerSocket=$cores ThreadsPerCore=$threads RealMemory=$mem State=UNKNOWN
PartitionName=local Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
  slurmctld -f "$DIR/slurm.conf" >>"$DIR/log/slurmctld.out" 2>&1 || { echo "slurmctld did not start: $(tail -n 1 "$DIR/log/slurmctld.log" 2>/dev/null)"; return 1; }
  slurmd -f "$DIR/slurm.conf" -N "$node" >>"$DIR/log/slurmd.out" 2>&1 || { echo "slurmd did not start: $(tail -n 1 "$DIR/log/slurmd.log" 2>/dev/null)"; return 1; }
  local state="" end=$((SECONDS + ${CVLA_SLURM_START_TIMEOUT:-60})) d i
  while [ $SECONDS -lt $end ]; do
    for d in slurmctld slurmd; do
      for i in $(seq 1 20); do [ -s "$DIR/$d.pid" ] && break; sleep 0.1; done
      alive "$(pid_of $d)" || { echo "$d exited: $(grep -iE 'error|fatal' "$DIR/log/$d.log" 2>/dev/null | tail -n 1)"; return 1; }
    done
    state=$(sinfo -h -n "$node" -o %T 2>/dev/null)
    [ "$state" = idle ] && return 0
    sleep 0.5
  done
  echo "node $node is '${state:-unknown}', not idle, after ${CVLA_SLURM_START_TIMEOUT:-60} s: $(grep -iE 'error|fatal' "$DIR/log/slurmd.log" "$DIR/log/slurmctld.log" 2>/dev/null | tail -n 1)"
  return 1
}

do_start() {
  local dir="" watch=""
  while [ $# -gt 0 ]; do
    case $1 in
      --watch) [ $# -ge 2 ] || usage; watch=$2; shift 2 ;;
      -*) usage ;;
      *) [ -z "$dir" ] || usage; dir=$1; shift ;;
    esac
  done
  [ "$(id -u)" -eq 0 ] || die "start needs root (slurmd runs jobs as their users)"
  local b
  for b in munged slurmctld slurmd sinfo sbatch squeue scancel; do
    command -v $b >/dev/null 2>&1 || [ -x /usr/sbin/$b ] || die "$b not found; install munge slurm-wlm (scripts/install_deps.sh)"
  done
  export PATH=$PATH:/usr/sbin
  if [ -z "$dir" ]; then
    dir=$(mktemp -d /tmp/cvla-slurm.XXXXXX) || die "cannot make a temporary folder"
  else
    mkdir -p "$dir" || die "cannot make $dir"
    [ -z "$(ls -A "$dir")" ] || die "$dir is not empty"
  fi
  DIR=$(cd "$dir" && pwd)
  chmod 0700 "$DIR"
  touch "$DIR/$MARK"
  mkdir -p "$DIR/munge" "$DIR/ctld" "$DIR/spool" "$DIR/log"
  chmod 0700 "$DIR/munge"
  export SLURM_CONF=$DIR/slurm.conf

  # munge: a fresh key, its own socket.
  dd if=/dev/urandom of="$DIR/munge/munge.key" bs=1024 count=1 status=none || start_failed "cannot write a munge key"
  chmod 0400 "$DIR/munge/munge.key"
  munged --force --key-file="$DIR/munge/munge.key" --socket="$DIR/munge/munge.socket" \
    --pid-file="$DIR/munged.pid" --log-file="$DIR/log/munged.log" --seed-file="$DIR/munge/munged.seed" \
    >>"$DIR/log/munged.log" 2>&1 || start_failed "munged did not start: $(tail -n 1 "$DIR/log/munged.log")"
  local i
  for i in $(seq 1 50); do [ -S "$DIR/munge/munge.socket" ] && break; sleep 0.1; done
  [ -S "$DIR/munge/munge.socket" ] || start_failed "munged made no socket: $(tail -n 1 "$DIR/log/munged.log")"

  # slurm.conf: this machine as one node, as slurmd itself measures it.
  local hw cpus sockets cores threads mem p
  hw=$(slurmd -C 2>/dev/null | head -n 1)
  [ -n "$hw" ] || start_failed "slurmd -C printed nothing"
  field() { echo "$hw" | tr ' ' '\n' | sed -n "s/^$1=//p"; }
  cpus=$(field CPUs); sockets=$(field SocketsPerBoard); cores=$(field CoresPerSocket)
  threads=$(field ThreadsPerCore); mem=$(field RealMemory)
  host=$(hostname -s)
  node=cvla$(printf '%05d' $((RANDOM % 100000)))
  local self
  self=$(readlink -f "$0")
  if [ -n "$watch" ]; then  # stops the cluster when $watch ends
    (
      trap '' HUP
      while kill -0 "$watch" 2>/dev/null; do sleep 2; done
      "$self" stop "$DIR" >/dev/null 2>&1
    ) </dev/null >/dev/null 2>&1 &
    echo $! >"$DIR/watch.pid"
  fi

  # Two clusters picking the same free port at once: the loser tries other ports.
  local attempt why
  for attempt in 1 2 3 4 5; do
    pick_ports
    why=$(launch_slurm) && break
    case $why in
      *"Address already in use"*) [ -z "${CVLA_SLURM_PORT:-}" ] && [ $attempt -lt 5 ] || start_failed "$why" ;;
      *) start_failed "$why" ;;
    esac
    for d in slurmd slurmctld; do
      p=$(pid_of $d)
      alive "$p" && kill -KILL "$p" 2>/dev/null && wait_gone 5 "$p"
      rm -f "$DIR/$d.pid"
    done
    rm -rf "$DIR/ctld" "$DIR/spool" && mkdir -p "$DIR/ctld" "$DIR/spool"
  done
  echo "slurm_local: node $node ($cpus CPUs, $mem MB) idle; slurmctld port $PORT; state in $DIR" >&2
  echo "export SLURM_CONF=$DIR/slurm.conf"
}

case ${1:-} in
  start) shift; do_start "$@" ;;
  stop) [ $# -le 2 ] || usage; do_stop "${2:-}" ;;
  status) [ $# -le 2 ] || usage; do_status "${2:-}" ;;
  *) usage ;;
esac
