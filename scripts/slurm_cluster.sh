#!/usr/bin/env bash
# A single-node Slurm cluster on localhost (munge, slurmctld, slurmd), for the test that runs a
# sweep through `sbatch` (scripts/slurm_sweep_test.sh). `start` installs Debian's packages if
# missing, writes /etc/slurm/slurm.conf, starts what is not running and waits until the node
# is idle; `stop` shuts it all down. Both are idempotent. Needs root (daemons are started
# directly: containers have no systemd) and asks sudo for it otherwise. SLURM_READY_TIMEOUT
# (s, default 60) bounds the wait.
set -euo pipefail

conf=/etc/slurm/slurm.conf
logs=/var/log/slurm
ctld_pid=/run/slurmctld.pid
slurmd_pid=/run/slurmd.pid
munge_pid=/run/munge/munged.pid
node=localhost

say() { echo "[slurm_cluster] $*" >&2; }
diagnose() {
  for f in "$logs/slurmctld.log" "$logs/slurmd.log" /var/log/munge/munged.log; do
    [ -f "$f" ] && { echo "==== tail $f" >&2; tail -n 30 "$f" >&2; }
  done
  sinfo -N -l >&2 2>&1 || true
  ps -eo pid,stat,comm | grep -E 'slurm|munge' >&2 || true
}
die() { say "error: $*"; diagnose; exit 1; }

# alive PIDFILE NAME: the pid in PIDFILE is a live process named NAME (not a zombie, which a
# plain pgrep would still match after a shutdown).
alive() {
  local pid
  pid=$(cat "$1" 2>/dev/null) || return 1
  [ -n "$pid" ] && [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = "$2" ] || return 1
  [ "$(sed 's/^.*) //' "/proc/$pid/stat" | cut -d' ' -f1)" != Z ]
}
wait_for() {
  local end=$((SECONDS + $1)); shift
  until "$@" >/dev/null 2>&1; do
    [ $SECONDS -ge $end ] && return 1
    sleep 0.5
  done
}
stop_daemon() {
  local pid
  for _ in $(seq 40); do
    alive "$1" "$2" || { rm -f "$1"; return 0; }
    sleep 0.25
  done
  pid=$(cat "$1")
  say "$2 ($pid) still running; killing it"
  kill "$pid" 2>/dev/null || true
  sleep 2
  kill -9 "$pid" 2>/dev/null || true
  rm -f "$1"
}

start() {
  if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null \
    || ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
    say "installing slurmctld slurmd slurm-client munge"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
      slurmctld slurmd slurm-client munge >/dev/null || die "apt-get install failed"
  fi

  if [ ! -s /etc/munge/munge.key ]; then
    install -d -o munge -g munge -m 0700 /etc/munge
    mungekey --create --keyfile=/etc/munge/munge.key --force
    chown munge:munge /etc/munge/munge.key
    chmod 0400 /etc/munge/munge.key
  fi
  install -d -o munge -g munge -m 0755 /run/munge
  install -d -o munge -g munge -m 0700 /var/log/munge /var/lib/munge
  if ! alive "$munge_pid" munged; then
    say "starting munged"
    rm -f /run/munge/munge.socket.2.lock
    runuser -u munge -- /usr/sbin/munged || /usr/sbin/munged --force || die "munged did not start"
  fi
  wait_for 10 bash -c 'munge -n | unmunge' || die "munge cannot encode and decode a credential"

  # The node line is what slurmd measures, with RealMemory 2 % lower so that a MemTotal that
  # moves a little never drains the node for "Low RealMemory".
  local hardware memory new changed=0
  hardware=$(slurmd -C | head -n1 | sed -E 's/^NodeName=[^ ]+ //')
  memory=$(sed -nE 's/.*RealMemory=([0-9]+).*/\1/p' <<<"$hardware")
  hardware=$(sed -E "s/RealMemory=[0-9]+/RealMemory=$((memory * 98 / 100))/" <<<"$hardware")
  install -d -m 0755 /etc/slurm /var/spool/peerrl-slurmctld /var/spool/peerrl-slurmd "$logs"
  new=$(mktemp)
  # No cgroups (proctrack/linuxproc, task/none) and no accounting: neither exists in a container.
  cat >"$new" <<EOF
# written by peerrl's scripts/slurm_cluster.sh
ClusterName=peerrl-test
SlurmctldHost=localhost
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
MpiDefault=none
MailProg=/bin/true
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MaxArraySize=10001
MinJobAge=300
KillWait=5
SlurmctldTimeout=30
SlurmdTimeout=30
StateSaveLocation=/var/spool/peerrl-slurmctld
SlurmdSpoolDir=/var/spool/peerrl-slurmd
SlurmctldPidFile=$ctld_pid
SlurmdPidFile=$slurmd_pid
SlurmctldLogFile=$logs/slurmctld.log
SlurmdLogFile=$logs/slurmd.log
NodeName=$node NodeAddr=127.0.0.1 $hardware State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
  if ! cmp -s "$new" "$conf"; then
    install -m 0644 "$new" "$conf"
    changed=1
  fi
  rm -f "$new"
  if [ $changed = 1 ] && { alive "$ctld_pid" slurmctld || alive "$slurmd_pid" slurmd; }; then
    say "configuration changed: restarting"
    scontrol shutdown >/dev/null 2>&1 || true
    wait_for 20 bash -c "! pgrep -x slurmctld >/dev/null && ! pgrep -x slurmd >/dev/null" || true
  fi
  if ! alive "$ctld_pid" slurmctld; then
    say "starting slurmctld"
    rm -f "$ctld_pid"
    slurmctld || die "slurmctld did not start"
  fi
  wait_for 20 scontrol ping || die "slurmctld does not answer"
  if ! alive "$slurmd_pid" slurmd; then
    say "starting slurmd"
    rm -f "$slurmd_pid"
    slurmd -N "$node" || die "slurmd did not start"
  fi

  local end=$((SECONDS + ${SLURM_READY_TIMEOUT:-60})) resumed=0 state=""
  while :; do
    state=$(sinfo -h -n "$node" -o '%T' 2>/dev/null | head -n1 || true)
    case "$state" in
      idle | mixed | allocated | completing) break ;;
      down* | drain* | fail*)
        if [ $resumed = 0 ]; then
          scontrol update nodename="$node" state=resume >/dev/null 2>&1 || true
          resumed=1
        fi
        ;;
    esac
    [ $SECONDS -ge $end ] && die "node $node is not idle after ${SLURM_READY_TIMEOUT:-60} s (state ${state:-unknown})"
    sleep 0.5
  done
  say "ready: node $node is $state"
}

stop() {
  if command -v scontrol >/dev/null && scontrol ping >/dev/null 2>&1; then
    scontrol shutdown >/dev/null 2>&1 || true
  fi
  stop_daemon "$slurmd_pid" slurmd
  stop_daemon "$ctld_pid" slurmctld
  if alive "$munge_pid" munged; then
    munged --stop >/dev/null 2>&1 || true
  fi
  stop_daemon "$munge_pid" munged
  say "stopped"
}

if [ "$(id -u)" != 0 ]; then
  command -v sudo >/dev/null || { say "error: needs root or sudo (it installs packages and starts daemons)"; exit 1; }
  exec sudo bash "$0" "$@"
fi
case "${1:-}" in
  start) start ;;
  stop) stop ;;
  *) echo "usage: $0 start|stop" >&2; exit 2 ;;
esac
