#!/usr/bin/env bash
# The batch runner on a real Slurm: Debian's slurm-wlm and munge, started on this machine as a
# one-node cluster (slurmctld + slurmd on localhost), run `docs/slurm-batch.sbatch` as a job
# array of 4 shards, `starplate batch merge` the result, and require the merged manifest's
# SHA-256 sums to equal a single-process run of the same job.
#
#   bash scripts/slurm-test.sh [path/to/starplate]     (as root; installs slurm-wlm and munge)
#
# scripts/test.sh runs it when CI=true (or STARPLATE_SLURM=1). It prints "slurm: 1 passed, 0
# failed" or "slurm: 0 passed, 1 failed" last, and stops every daemon it started.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-$PWD/target/release/starplate}
[ -x "$BIN" ] || { echo "slurm: $BIN is missing (cargo build --release)"; exit 1; }

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; fi
if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
  echo "== installing slurm-wlm and munge (Debian's)"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq slurm-wlm munge >/dev/null
fi

WORK=$(mktemp -d /tmp/starplate-slurm.XXXXXX)
chmod 755 "$WORK"
PIDS=()
cleanup() {
  for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
  sleep 1
  for p in "${PIDS[@]}"; do kill -9 "$p" 2>/dev/null || true; done
}
trap cleanup EXIT
fail() {
  echo "slurm test failed: $*"
  for f in "$WORK"/log/*.log; do echo "--- $f"; tail -20 "$f"; done
  echo "slurm: 0 passed, 1 failed"
  exit 1
}

# munge: its own key, socket and state in $WORK (no system service needed).
mkdir -p "$WORK/munge/etc" "$WORK/munge/lib" "$WORK/munge/log" "$WORK/munge/run" "$WORK/log"
mungekey --create --keyfile="$WORK/munge/etc/munge.key" --force >/dev/null 2>&1 \
  || dd if=/dev/urandom of="$WORK/munge/etc/munge.key" bs=1 count=1024 2>/dev/null
chmod 700 "$WORK/munge/etc" "$WORK/munge/lib" "$WORK/munge/log"
chmod 711 "$WORK/munge"
chmod 755 "$WORK/munge/run"
chmod 400 "$WORK/munge/etc/munge.key"
SOCKET="$WORK/munge/run/munge.socket.2"
munged --force --foreground --key-file="$WORK/munge/etc/munge.key" --socket="$SOCKET" \
  --pid-file="$WORK/munge/run/munged.pid" --seed-file="$WORK/munge/lib/munged.seed" \
  --log-file="$WORK/log/munged.log" >"$WORK/log/munged.out" 2>&1 &
PIDS+=($!)
for _ in $(seq 50); do [ -S "$SOCKET" ] && break; sleep 0.2; done
[ -S "$SOCKET" ] || fail "munged did not start"

# A one-node cluster on localhost. Root runs the daemons (no SlurmUser to create); proctrack
# by /proc and no task plugin, since a container has no cgroup controllers of its own to give.
HOST=$(hostname -s)
CPUS=$(nproc)
cat > "$WORK/slurm.conf" <<EOF
ClusterName=starplate-test
SlurmctldHost=$HOST(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$SOCKET
CredType=cred/munge
SlurmctldPort=46817
SlurmdPort=46818
StateSaveLocation=$WORK/state
SlurmdSpoolDir=$WORK/spool
SlurmctldPidFile=$WORK/slurmctld.pid
SlurmdPidFile=$WORK/slurmd.pid
SlurmctldLogFile=$WORK/log/slurmctld.log
SlurmdLogFile=$WORK/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
ReturnToService=2
SchedulerType=sched/builtin
InactiveLimit=0
KillWait=5
MinJobAge=60
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$CPUS RealMemory=2048 State=UNKNOWN
PartitionName=test Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
EOF
mkdir -p "$WORK/state" "$WORK/spool"
export SLURM_CONF="$WORK/slurm.conf"
slurmctld -D -i -f "$SLURM_CONF" >"$WORK/log/slurmctld.out" 2>&1 &
PIDS+=($!)
slurmd -D -f "$SLURM_CONF" >"$WORK/log/slurmd.out" 2>&1 &
PIDS+=($!)
ready=""
for _ in $(seq 60); do
  if sinfo -h -o '%T' 2>/dev/null | grep -Eq '^(idle|mixed|allocated)'; then ready=1; break; fi
  sleep 1
done
[ -n "$ready" ] || fail "the node did not come up: $(sinfo 2>&1 | tail -2)"
echo "== slurm: $(sinfo -h -o '%P %a %D %T %c') ($(sinfo -V))"

# The job: small frames, two views, a few varied parameters, 8 frames.
cat > "$WORK/job.toml" <<'EOF'
[frame]
width_px = 96
height_px = 96
[scene]
kind = "random"
star_count = 30
[defects]
prnu_sigma = 0.01
cosmic_rate_per_cm2_s = 50.0
[batch]
frames = 8
seed = 5
views = ["star-sensor", "x-ccd"]
formats = ["fits", "png16"]
exposure_s = [0.05, 0.2]
EOF

# The array: the committed script as users run it; the machine's size overrides its resource
# lines (command-line options win over #SBATCH ones).
export PATH="$(dirname "$BIN"):$PATH"
export STARPLATE_BACKEND=${STARPLATE_BACKEND:-${STARPLATE_CLI_BACKEND:-cpu}}
export STARPLATE_ATLAS_CACHE=off
cd "$WORK"
start=$(date +%s)
sbatch --wait --array=0-3 --cpus-per-task=1 --mem=256M --time=00:10:00 \
  --output="$WORK/log/task-%A_%a.log" "$OLDPWD/docs/slurm-batch.sbatch" "$WORK/job.toml" \
  "$WORK/array" >"$WORK/log/sbatch.out" 2>&1 || fail "sbatch --wait failed: $(cat "$WORK/log/sbatch.out")"
cd "$OLDPWD"
tasks=$(ls "$WORK"/array/manifest/shard-*-of-4.jsonl 2>/dev/null | wc -l)
[ "$tasks" -eq 4 ] || fail "expected 4 shard manifests, found $tasks"
echo "== slurm: 4 array tasks done in $(( $(date +%s) - start )) s"
"$BIN" batch merge "$WORK/array" --frames 8 >/dev/null || fail "merge failed"

"$BIN" batch "$WORK/job.toml" --out "$WORK/single" >/dev/null || fail "the single run failed"
"$BIN" batch merge "$WORK/single" --frames 8 >/dev/null

# frame → the sorted (path, sha256) of its files, from each merged manifest.
sums() {
  python3 - "$1" <<'EOF'
import json, sys
for line in open(sys.argv[1]):
    e = json.loads(line)
    for f in sorted(e["files"], key=lambda f: f["path"]):
        print(e["frame"], f["path"], f["sha256"])
EOF
}
sums "$WORK/array/manifest.jsonl" > "$WORK/array.sums"
sums "$WORK/single/manifest.jsonl" > "$WORK/single.sums"
lines=$(wc -l < "$WORK/single.sums")
# 8 frames × 2 views × (FITS, PNG, truth CSV, truth JSON).
[ "$lines" -eq 64 ] || fail "the single run lists $lines files, expected 64"
diff "$WORK/array.sums" "$WORK/single.sums" >/dev/null \
  || fail "the array's files differ from the single run's: $(diff "$WORK/array.sums" "$WORK/single.sums" | head -5)"
# Self-test: the comparison sees one changed sum.
sed '1s/ [0-9a-f]*$/ 0000/' "$WORK/single.sums" > "$WORK/changed.sums"
if diff -q "$WORK/array.sums" "$WORK/changed.sums" >/dev/null; then fail "the comparison cannot fail"; fi
echo "== slurm: the merged manifest of 4 array tasks equals the single run's ($lines files)"
cleanup
trap - EXIT
rm -rf "$WORK"
echo "slurm: 1 passed, 0 failed"
