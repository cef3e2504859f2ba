#!/usr/bin/env bash
# Runs every starplate test, the GPU ones on Mesa lavapipe (Vulkan), installing it if missing.
# Usage: bash scripts/test.sh   (as root or with sudo, on Debian/Ubuntu with Rust installed)
set -euo pipefail
cd "$(dirname "$0")/.."

ICD=/usr/share/vulkan/icd.d/lvp_icd.x86_64.json
# Mesa's llvmpipe through EGL as well, for the GPU tests' second run on wgpu's GL backend.
if [ ! -f "$ICD" ] || ! ldconfig -p | grep -q libvulkan.so.1 || ! ldconfig -p | grep -q libEGL_mesa.so.0; then
  echo "== installing Mesa lavapipe and llvmpipe (mesa-vulkan-drivers, libvulkan1, libegl1, libegl-mesa0, libgl1-mesa-dri)"
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq mesa-vulkan-drivers libvulkan1 \
    libegl1 libegl-mesa0 libgl1-mesa-dri >/dev/null
fi

# Pin the Vulkan loader to lavapipe so every machine tests the same driver, and make the CLI
# tests render through the GPU path too. With CI=true a missing adapter fails the GPU tests.
export VK_ICD_FILENAMES="$ICD"
export STARPLATE_TEST_BACKEND=vulkan
export STARPLATE_CLI_BACKEND=vulkan

echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy (warnings are errors)"
cargo clippy --release --workspace --all-targets -- -D warnings
echo "== cargo test --release"
log=$(mktemp)
set +e
cargo test --release --lib --bins --tests --no-fail-fast 2>&1 | tee "$log"
status=${PIPESTATUS[0]}
# The GPU frame tests again on wgpu's GL backend (llvmpipe through EGL): a downlevel adapter,
# which takes the paths a Vulkan adapter does not (no storage mapping, no direct signal
# texture, 32-bit Philox words where it lacks u64).
echo "== cargo test --release, GPU frame tests on the GL backend"
STARPLATE_TEST_BACKEND=gl cargo test --release --no-fail-fast \
  --test detector --test star_pass --test sensor --test atlas 2>&1 | tee -a "$log"
gl_status=${PIPESTATUS[0]}
if [ "$gl_status" -ne 0 ]; then status=$gl_status; fi
set -e
echo "== benches compile"
cargo build --release --benches
# The Python module: `pip install ./python` (maturin, from PyPI, builds it into this
# workspace's target/) in a venv this script makes, then pytest against the CLI just built.
echo "== python module: pip install ./python, pytest"
# The CLI the tests compare with: target/release/starplate, which the integration tests built.
py_log=$(mktemp)
set +e
(
  set -e
  VENV=target/pyvenv
  if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV" 2>/dev/null || {
      SUDO=""; if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; fi
      $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq python3-venv >/dev/null
      python3 -m venv "$VENV"
    }
  fi
  "$VENV/bin/pip" install -q --disable-pip-version-check numpy pytest astropy pandas kubernetes-validate
  start=$(date +%s)
  "$VENV/bin/pip" install -q --disable-pip-version-check --force-reinstall --no-deps ./python
  echo "pip install ./python: $(( $(date +%s) - start )) s"
  STARPLATE_BIN="$PWD/target/release/starplate" "$VENV/bin/python" -m pytest python/tests -q -p no:cacheprovider
) 2>&1 | tee "$py_log"
py_status=${PIPESTATUS[0]}
set -e
# A real one-node Slurm (Debian's slurm-wlm and munge on localhost): the committed sbatch
# script as a job array of 4 shards, merged, against one process (scripts/slurm-test.sh).
slurm_passed=0
slurm_failed=0
if [ "${CI:-}" = "true" ] || [ "${STARPLATE_SLURM:-}" = "1" ]; then
  echo "== slurm job array"
  set +e
  slurm_out=$(bash scripts/slurm-test.sh "$PWD/target/release/starplate" 2>&1)
  slurm_status=$?
  set -e
  echo "$slurm_out"
  if [ "$slurm_status" -eq 0 ]; then slurm_passed=1; else slurm_failed=1; status=$slurm_status; fi
fi
fuzz_status=0
if [ "${CI:-}" = "true" ] || [ -n "${STARPLATE_FUZZ_SECONDS:-}" ]; then
  # A short libFuzzer smoke run of every target (scripts/fuzz.sh; longer runs by hand).
  echo "== fuzz smoke run"
  FUZZ_SEED=1 FUZZ_SANITIZE_READ=0 bash scripts/fuzz.sh "${STARPLATE_FUZZ_SECONDS:-15}" || fuzz_status=$?
fi
passed=$(grep -Eo '^test result: [a-zA-Z]+\. [0-9]+ passed' "$log" | awk '{s+=$4} END {print s+0}')
failed=$(grep -Eo '[0-9]+ failed' "$log" | awk '{s+=$1} END {print s+0}')
# pytest's summary line: "N passed[, M failed][, K skipped] in T s" (or "N failed, M passed").
py_summary=$(grep -E '^[=]* ?[0-9]+ (passed|failed)' "$py_log" | tail -1 || true)
py_passed=$( (echo "$py_summary" | grep -Eo '[0-9]+ passed' || true) | awk '{s+=$1} END {print s+0}')
py_failed=$( (echo "$py_summary" | grep -Eo '[0-9]+ (failed|error|errors)' || true) | awk '{s+=$1} END {print s+0}')
passed=$((passed + ${py_passed:-0} + slurm_passed))
failed=$((failed + ${py_failed:-0} + slurm_failed))
if [ "$py_status" -ne 0 ]; then
  if [ "${py_failed:-0}" -eq 0 ]; then failed=$((failed + 1)); fi
  status=$py_status
fi
rm -f "$log" "$py_log"
if [ "$fuzz_status" -ne 0 ]; then failed=$((failed + 1)); status=$fuzz_status; fi
echo "tests: ${passed} passed, ${failed} failed"
exit "$status"
