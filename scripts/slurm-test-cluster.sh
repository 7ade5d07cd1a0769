#!/usr/bin/env bash
# Starts / stops a throw-away 2-node Slurm cluster on this machine for the
# cluster tests (docs/cluster.md): one munged, one slurmctld and two slurmd
# (`slurmd -N node1`, `-N node2`; Debian's build has MULTIPLE_SLURMD), all
# as root, without systemd, every daemon started and stopped by its pid.
#
#   bash scripts/slurm-test-cluster.sh start          # prints: export SLURM_CONF=...
#   bash scripts/slurm-test-cluster.sh stop           # every daemon and every job process of this cluster
#   bash scripts/slurm-test-cluster.sh kill-node N    # kill -9 the slurmd of nodeN (its jobs keep running, as on a real node failure)
#   bash scripts/slurm-test-cluster.sh start-node N   # start the slurmd of nodeN again
#   bash scripts/slurm-test-cluster.sh restart-ctld   # stop slurmctld, start it again on its saved state
#   bash scripts/slurm-test-cluster.sh install        # apt-get only what is missing (slurm-wlm, munge)
#
# State lives in ${CAPFARM_SLURM_DIR:-target/slurm-test} (config, pids, logs,
# the controller's state). `start` begins with an empty state (no jobs).
# CAPFARM_SLURM_MAX_ARRAY=N at `start` sets the cluster's MaxArraySize
# (Slurm's default 1001), so that a small sweep needs several array jobs; a
# running cluster with another MaxArraySize is stopped and started afresh.
# Every daemon runs with CAPFARM_SLURM_CLUSTER=<dir> in its environment and
# every job with SLURM_CONF=<dir>/slurm.conf: `stop` ends exactly the
# processes that carry one of them, by pid, and no other.
set -euo pipefail
dir="${CAPFARM_SLURM_DIR:-$(cd "$(dirname "$0")/.." && pwd)/target/slurm-test}"
mkdir -p "$dir"
dir="$(cd "$dir" && pwd)"
conf="$dir/slurm.conf"
nodes=(node1 node2)

free_port() {
  python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1]); s.close()'
}

install() {
  local need=()
  for pkg in slurm-wlm munge; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
  done
  if ((${#need[@]})) && [[ "${CAPFARM_NO_INSTALL:-0}" == 1 ]]; then
    echo "capfarm setup: missing ${need[*]} (the cluster tests' Slurm); CAPFARM_NO_INSTALL=1, so not installing them" >&2
    return 0
  fi
  if ((${#need[@]})); then
    local sudo=""; [[ $(id -u) -eq 0 ]] || sudo="sudo"
    echo "capfarm setup: installing ${need[*]} with ${sudo:-root} apt-get (a local Slurm cluster for the cluster tests). Set CAPFARM_NO_INSTALL=1 to skip." >&2
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
  fi
}

alive() { [[ -f "$1" ]] && kill -0 "$(cat "$1")" 2>/dev/null; }

# Waits until the process in pid file $1 is gone (at most ~5 s, then -9).
stop_pid() {
  local f="$1" pid
  [[ -f "$f" ]] || return 0
  pid="$(cat "$f")"
  kill "$pid" 2>/dev/null || true
  for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
  kill -9 "$pid" 2>/dev/null || true
  rm -f "$f"
}

write_conf() {
  local host; host="$(hostname -s)"
  cat > "$conf" <<EOF
# Written by scripts/slurm-test-cluster.sh: a 2-node test cluster on one machine.
ClusterName=capfarmtest
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$(free_port)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$dir/munge/munge.socket
CredType=cred/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool/%n
SlurmctldPidFile=$dir/slurmctld.pid.slurm
SlurmdPidFile=$dir/slurmd-%n.pid.slurm
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd-%n.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$dir/jobcomp.txt
MpiDefault=none
SwitchType=switch/none
SchedulerType=sched/backfill
ReturnToService=2
SlurmdTimeout=5
SlurmctldTimeout=10
MessageTimeout=5
KillWait=5
MinJobAge=300
InactiveLimit=0
MaxArraySize=$max_array
NodeName=node1 NodeHostname=localhost NodeAddr=127.0.0.1 Port=$(free_port) CPUs=2 State=UNKNOWN
NodeName=node2 NodeHostname=localhost NodeAddr=127.0.0.1 Port=$(free_port) CPUs=2 State=UNKNOWN
PartitionName=test Nodes=node1,node2 Default=YES MaxTime=INFINITE State=UP
EOF
}

start_munge() {
  alive "$dir/munged.pid" && return 0
  mkdir -p "$dir/munge"
  chmod 700 "$dir/munge"
  [[ -f "$dir/munge/munge.key" ]] || { head -c 1024 /dev/urandom > "$dir/munge/munge.key"; chmod 400 "$dir/munge/munge.key"; }
  CAPFARM_SLURM_CLUSTER="$dir" munged --force --foreground --socket="$dir/munge/munge.socket" \
    --key-file="$dir/munge/munge.key" --pid-file="$dir/munge/munged.pid" \
    --log-file="$dir/munge/munged.log" --seed-file="$dir/munge/munged.seed" \
    </dev/null >>"$dir/munge/munged.out" 2>&1 &
  echo $! > "$dir/munged.pid"
  for _ in $(seq 50); do [[ -S "$dir/munge/munge.socket" ]] && return 0; sleep 0.1; done
  echo "munged did not come up; see $dir/munge/munged.log" >&2; exit 1
}

start_ctld() {
  alive "$dir/slurmctld.pid" && return 0
  mkdir -p "$dir/state"
  CAPFARM_SLURM_CLUSTER="$dir" SLURM_CONF="$conf" setsid slurmctld -D -f "$conf" "$@" \
    </dev/null >>"$dir/slurmctld.out" 2>&1 &
  echo $! > "$dir/slurmctld.pid"
}

start_node() {
  local n="$1"
  alive "$dir/slurmd-$n.pid" && return 0
  mkdir -p "$dir/spool/$n"
  CAPFARM_SLURM_CLUSTER="$dir" SLURM_CONF="$conf" setsid slurmd -D -N "$n" -f "$conf" \
    </dev/null >>"$dir/slurmd-$n.out" 2>&1 &
  echo $! > "$dir/slurmd-$n.pid"
}

# Waits until every node is idle or allocated (up to 60 s).
wait_up() {
  for _ in $(seq 600); do
    local states
    states="$(SLURM_CONF="$conf" sinfo -h -N -o '%N %t' 2>/dev/null || true)"
    if [[ -n "$states" ]] && ! grep -qvE ' (idle|alloc|mix)$' <<<"$states"; then
      return 0
    fi
    sleep 0.1
  done
  echo "the Slurm test cluster did not come up; see $dir/*.log; sinfo says: $states" >&2
  exit 1
}

# Every process of this cluster: the daemons and whatever they started
# (slurmstepd inherits CAPFARM_SLURM_CLUSTER, jobs get SLURM_CONF).
cluster_pids() {
  local p
  for p in /proc/[0-9]*; do
    p="${p#/proc/}"
    [[ "$p" == "$$" ]] && continue
    if tr '\0' '\n' 2>/dev/null < "/proc/$p/environ" \
        | grep -qxF -e "CAPFARM_SLURM_CLUSTER=$dir" -e "SLURM_CONF=$conf"; then
      echo "$p"
    fi
  done
}

stop_all() {
  stop_pid "$dir/slurmctld.pid"
  for n in "${nodes[@]}"; do stop_pid "$dir/slurmd-$n.pid"; done
  local pids
  pids="$(cluster_pids | grep -vxF "$(cat "$dir/munged.pid" 2>/dev/null || echo none)" || true)"
  if [[ -n "$pids" ]]; then
    # shellcheck disable=SC2086
    kill -9 $pids 2>/dev/null || true
  fi
  stop_pid "$dir/munged.pid"
}

case "${1:-}" in
  install)
    install
    ;;
  start)
    install
    max_array="${CAPFARM_SLURM_MAX_ARRAY:-1001}"
    [[ "$max_array" =~ ^[1-9][0-9]*$ ]] || { echo "CAPFARM_SLURM_MAX_ARRAY=$max_array: expected a positive integer" >&2; exit 2; }
    if alive "$dir/slurmctld.pid" && grep -qxF "MaxArraySize=$max_array" "$conf" 2>/dev/null; then
      echo "export SLURM_CONF=$conf"; exit 0
    fi
    stop_all
    rm -rf "$dir/state" "$dir/spool" "$dir"/*.log "$dir/jobcomp.txt"
    write_conf
    start_munge
    start_ctld -c
    for n in "${nodes[@]}"; do start_node "$n"; done
    wait_up
    echo "export SLURM_CONF=$conf"
    ;;
  stop)
    stop_all
    ;;
  kill-node)
    n="node${2:?usage: kill-node N}"
    [[ -f "$dir/slurmd-$n.pid" ]] && kill -9 "$(cat "$dir/slurmd-$n.pid")" 2>/dev/null || true
    rm -f "$dir/slurmd-$n.pid"
    ;;
  start-node)
    start_node "node${2:?usage: start-node N}"
    ;;
  restart-ctld)
    stop_pid "$dir/slurmctld.pid"
    start_ctld
    wait_up
    ;;
  *)
    echo "usage: $0 install|start|stop|kill-node N|start-node N|restart-ctld" >&2; exit 2
    ;;
esac
