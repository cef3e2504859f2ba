#!/usr/bin/env bash
# Runs every starplate test, the GPU ones on Mesa lavapipe (Vulkan), installing it if missing.
# Usage: bash scripts/test.sh   (as root or with sudo, on Debian/Ubuntu with Rust installed)
set -euo pipefail
cd "$(dirname "$0")/.."

ICD=/usr/share/vulkan/icd.d/lvp_icd.x86_64.json
if [ ! -f "$ICD" ] || ! ldconfig -p | grep -q libvulkan.so.1; then
  echo "== installing Mesa lavapipe (mesa-vulkan-drivers, libvulkan1)"
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
fi

# Pin the Vulkan loader to lavapipe so every machine tests the same driver, and make the CLI
# tests render through the GPU path too. With CI=true a missing adapter fails the GPU tests.
export VK_ICD_FILENAMES="$ICD"
export STARPLATE_TEST_BACKEND=vulkan
export STARPLATE_CLI_BACKEND=vulkan

echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy (warnings are errors)"
cargo clippy --release --all-targets -- -D warnings
echo "== cargo test --release"
log=$(mktemp)
set +e
cargo test --release --lib --bins --tests --no-fail-fast 2>&1 | tee "$log"
status=${PIPESTATUS[0]}
set -e
echo "== benches compile"
cargo build --release --benches
fuzz_status=0
if [ "${CI:-}" = "true" ] || [ -n "${STARPLATE_FUZZ_SECONDS:-}" ]; then
  # A short libFuzzer smoke run of every target (scripts/fuzz.sh; longer runs by hand).
  echo "== fuzz smoke run"
  FUZZ_SEED=1 FUZZ_SANITIZE_READ=0 bash scripts/fuzz.sh "${STARPLATE_FUZZ_SECONDS:-15}" || fuzz_status=$?
fi
passed=$(grep -Eo '^test result: [a-zA-Z]+\. [0-9]+ passed' "$log" | awk '{s+=$4} END {print s+0}')
failed=$(grep -Eo '[0-9]+ failed' "$log" | awk '{s+=$1} END {print s+0}')
rm -f "$log"
if [ "$fuzz_status" -ne 0 ]; then failed=$((failed + 1)); status=$fuzz_status; fi
echo "tests: ${passed} passed, ${failed} failed"
exit "$status"
