#!/usr/bin/env bash
# Runs every cargo-fuzz (libFuzzer) target for SECONDS each (default 60) from its committed seed
# corpus (fuzz/corpus/<target>, read only; new inputs go to a scratch folder). Installs cargo-fuzz
# from crates.io when missing. A crash, a hang (-timeout: 60 s; ASan makes the centroider ~20×
# slower, and a hostile 64² frame can take 1 s unsanitised) or an allocation past -rss_limit_mb
# fails the run and leaves the input under fuzz/artifacts/<target>/.
#   scripts/fuzz.sh 600        # ten minutes a target
#   scripts/fuzz.sh 20         # the smoke run scripts/test.sh does under CI=true
# FUZZ_SEED=N fixes libFuzzer's seed (0, the default, draws one): the CI smoke run uses 1, so it
# explores the same inputs every time (a slower machine, a prefix of them) and a new finding
# comes from a longer run by hand, not from a random CI failure.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-60}
command -v cargo-fuzz >/dev/null 2>&1 || cargo install cargo-fuzz --locked
# cargo-fuzz passes -Z sanitizer flags; the machine's one toolchain is stable, so let it accept them.
export RUSTC_BOOTSTRAP=1
# LeakSanitizer's one known false positive (a glibc thread-local destructor node): fuzz/lsan.supp.
export LSAN_OPTIONS="suppressions=$PWD/fuzz/lsan.supp${LSAN_OPTIONS:+:$LSAN_OPTIONS}"
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
# AddressSanitizer where C code runs (cfitsio, behind the `read` target); the Rust-only targets
# run without a sanitizer (safe Rust needs none), ~20x faster: the centroider's fits dominate.
# FUZZ_SANITIZE_READ=0 (the CI smoke run) skips ASan there too: one build instead of two.
sanitizer() {
  if [ "$1" = read ] && [ "${FUZZ_SANITIZE_READ:-1}" = 1 ]; then echo address; else echo none; fi
}
for t in config read centroid; do
  mkdir -p "$scratch/$t"
  log="$scratch/$t.log"
  if ! cargo fuzz run --release -s "$(sanitizer "$t")" "$t" "$scratch/$t" "fuzz/corpus/$t" -- \
      -max_total_time="$secs" -rss_limit_mb=4096 -timeout=60 -max_len=65536 \
      -seed="${FUZZ_SEED:-0}" >"$log" 2>&1; then
    tail -n 40 "$log"
    echo "fuzz: target $t FAILED (input under fuzz/artifacts/$t/)"
    exit 1
  fi
  # libFuzzer's last status line: #execs ... exec/s ...
  runs=$(grep -o 'Done [0-9]* runs' "$log" | tail -n1 | grep -o '[0-9]*' || echo "?")
  echo "fuzz: $t: $runs executions in ${secs} s, no finding"
done
