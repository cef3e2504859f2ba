#!/usr/bin/env bash
# Soak run (issue #9): FRAMES frames (default 10,000) of SIDE² px (default 256) with the full
# noise model through `starplate batch`, sampling the process's resident memory every second.
# Prints, per tenth of the run, the frames done, the RSS and the median render and write times
# from the manifest: flat columns mean no leak and no slowdown.
#   scripts/soak.sh [FRAMES] [SIDE]
set -euo pipefail
cd "$(dirname "$0")/.."
frames=${1:-10000}
side=${2:-256}
bin=${STARPLATE_BIN:-target/release/starplate}
[ -x "$bin" ] || cargo build --release
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
{
  sed -n '/^\[detector\]/,$p' benches/full_noise.toml
  printf '[frame]\nwidth_px = %s\nheight_px = %s\n' "$side" "$side"
  printf '[scene]\nkind = "random"\nstar_count = 100\n'
  printf '[batch]\nframes = %s\nformats = ["fits"]\nexposure_s = [0.05, 0.2]\ntemperature_c = [-25.0, 60.0]\n' "$frames"
} > "$dir/job.toml"
"$bin" batch "$dir/job.toml" --out "$dir/out" --json > "$dir/report.json" &
pid=$!
: > "$dir/rss"
while kill -0 "$pid" 2>/dev/null; do
  if [ -r "/proc/$pid/status" ]; then
    m="$dir/out/manifest/shard-0-of-1.jsonl"
    n=0; [ -f "$m" ] && n=$(wc -l < "$m")
    rss=$(awk '/VmRSS/ {print $2}' "/proc/$pid/status" 2>/dev/null || echo 0)
    echo "$n $rss" >> "$dir/rss"
  fi
  sleep 1
done
wait "$pid"
cat "$dir/report.json"
python3 - "$dir" "$frames" <<'PY'
import json, statistics, sys
d, n = sys.argv[1], int(sys.argv[2])
rows = [json.loads(l) for l in open(f"{d}/out/manifest/shard-0-of-1.jsonl")]
rss = [tuple(map(int, l.split())) for l in open(f"{d}/rss") if l.strip()]
print("frames_done  max_rss_mb_so_far  render_ms_median  write_ms_median")
step = max(n // 10, 1)
for k in range(step, n + 1, step):
    chunk = rows[k - step:k]
    r = [x for f, x in rss if f <= k]
    print(f"{k:11d}  {max(r or [0]) / 1024:17.1f}  {statistics.median(c['render_ms'] for c in chunk):16.2f}"
          f"  {statistics.median(c['write_ms'] for c in chunk):15.2f}")
PY
