#!/usr/bin/env bash
# A throw-away one-node Slurm cluster for tests, from Debian's slurm-wlm packages.
#
#   scripts/slurm-cluster.sh install      install slurmctld slurmd slurm-client munge (root, apt)
#   scripts/slurm-cluster.sh up BASE      write config under BASE, start munged/slurmctld/slurmd,
#                                         wait until the node is idle; prints SLURM_CONF=...
#   scripts/slurm-cluster.sh down BASE    stop every daemon started by `up` (TERM, then KILL)
#
# Everything (config, state, spool, logs, munge key and socket) lives under BASE; nothing in
# /etc is touched. Needs root (slurmd runs jobs as their submitting user). Works without
# systemd or cgroups: ProctrackType=proctrack/linuxproc, TaskPlugin=task/none, and a
# cgroup.conf with CgroupPlugin=cgroup/v1 (slurmd 22.05 always loads a cgroup plugin).
set -euo pipefail

cmd=${1:-}; BASE=${2:-}
PKGS=(slurmctld slurmd slurm-client munge)
CTLD_PORT=${CTLD_PORT:-6817}
SLURMD_PORT=${SLURMD_PORT:-6818}
TIMEOUT=${TIMEOUT:-60}

die() { echo "slurm-cluster: $*" >&2; exit 1; }
alive() { [ -d "/proc/$1" ] && ! grep -q '^State:.*Z' "/proc/$1/status" 2>/dev/null; }

install_pkgs() {
  local missing=()
  for p in "${PKGS[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  [ "$(id -u)" = 0 ] || die "installing ${missing[*]} needs root"
  echo "slurm-cluster: installing ${missing[*]}" >&2
  local ours=0
  if [ ! -e /usr/sbin/policy-rc.d ]; then printf '#!/bin/sh\nexit 101\n' > /usr/sbin/policy-rc.d; chmod +x /usr/sbin/policy-rc.d; ours=1; fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get -o DPkg::Lock::Timeout=300 update -qq
  apt-get -o DPkg::Lock::Timeout=300 install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  [ $ours = 1 ] && rm -f /usr/sbin/policy-rc.d
  return 0
}

wait_for() { local t=$1; shift; local end=$((SECONDS + t))
  until "$@" >/dev/null 2>&1; do [ $SECONDS -lt $end ] || return 1; sleep 0.2; done; }

up() {
  [ -n "$BASE" ] || die "usage: $0 up BASE"
  [ "$(id -u)" = 0 ] || die "must run as root"
  command -v slurmctld >/dev/null || die "slurmctld not installed (run: $0 install)"
  down_quiet
  rm -rf "$BASE"/{etc,state,spool,log,munge-key,munge-sock}
  mkdir -p "$BASE"/{etc,state,spool,log}
  mkdir -m 700 "$BASE/munge-key"; mkdir -m 755 "$BASE/munge-sock"
  dd if=/dev/urandom of="$BASE/munge-key/munge.key" bs=1024 count=1 status=none
  chmod 400 "$BASE/munge-key/munge.key"
  local H NODE
  H=$(hostname -s)
  NODE=$(slurmd -C 2>/dev/null | head -1 | grep '^NodeName=' || echo "NodeName=$H CPUs=$(nproc)")
  NODE=${NODE/NodeName=* CPUs=/NodeName=$H NodeAddr=127.0.0.1 CPUs=}
  cat > "$BASE/etc/slurm.conf" <<CONF
ClusterName=pushbench-test
SlurmctldHost=$H(127.0.0.1)
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$BASE/munge-sock/munge.socket
StateSaveLocation=$BASE/state
SlurmdSpoolDir=$BASE/spool
SlurmctldPidFile=$BASE/state/slurmctld.pid
SlurmdPidFile=$BASE/spool/slurmd.pid
SlurmctldLogFile=$BASE/log/slurmctld.log
SlurmdLogFile=$BASE/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
SchedulerParameters=batch_sched_delay=0
MpiDefault=none
MailProg=/bin/true
ReturnToService=2
SlurmdTimeout=30
InactiveLimit=0
MinJobAge=300
KillWait=5
$NODE
PartitionName=debug Nodes=$H Default=YES MaxTime=INFINITE State=UP
CONF
  echo 'CgroupPlugin=cgroup/v1' > "$BASE/etc/cgroup.conf"
  export SLURM_CONF=$BASE/etc/slurm.conf
  munged -F --key-file="$BASE/munge-key/munge.key" --socket="$BASE/munge-sock/munge.socket" \
    --pid-file="$BASE/munge-sock/munged.pid" --log-file="$BASE/log/munged.log" \
    --seed-file="$BASE/munge-key/munged.seed" > "$BASE/log/munged.stdout" 2>&1 &
  echo $! >> "$BASE/daemons.pids"
  wait_for 10 sh -c "munge -n -S '$BASE/munge-sock/munge.socket' | unmunge -S '$BASE/munge-sock/munge.socket'" \
    || die "munged did not start (see $BASE/log)"
  slurmctld -D -c > "$BASE/log/slurmctld.stdout" 2>&1 &
  echo $! >> "$BASE/daemons.pids"
  wait_for "$TIMEOUT" sh -c "scontrol ping | grep -q UP" || die "slurmctld did not answer (see $BASE/log)"
  slurmd -D -N "$H" > "$BASE/log/slurmd.stdout" 2>&1 &
  echo $! >> "$BASE/daemons.pids"
  wait_for "$TIMEOUT" sh -c "sinfo -h -n '$H' -o %t | grep -qx idle" || die "node $H never became idle (see $BASE/log)"
  echo "SLURM_CONF=$SLURM_CONF"
}

down_quiet() {
  [ -f "$BASE/daemons.pids" ] || return 0
  local pids p i
  pids=$(tac "$BASE/daemons.pids")
  for p in $pids; do kill -TERM "$p" 2>/dev/null || true; done
  for p in $pids; do
    for i in $(seq 50); do alive "$p" || break; sleep 0.2; done
    alive "$p" && kill -KILL "$p" 2>/dev/null || true
  done
  rm -f "$BASE/daemons.pids"
}

case "$cmd" in
  install) install_pkgs ;;
  up) up ;;
  down) [ -n "$BASE" ] || die "usage: $0 down BASE"; down_quiet ;;
  *) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 2 ;;
esac
