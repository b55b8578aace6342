#!/usr/bin/env bash
# Runs every protocol fuzz target of fuzzyloc-codecs (stable toolchain, see
# hw/codecs/examples/fuzz_decoders.rs) for a bounded time each and fails on the first violated
# invariant.
# Usage: scripts/fuzz-decoders.sh [SECONDS_PER_TARGET=10] [SEED=random]
set -euo pipefail
secs="${1:-10}"
seed="${2:-$RANDOM$RANDOM}"
cd "$(dirname "$0")/.."
cargo build --release -q -p fuzzyloc-codecs --example fuzz_decoders
bin="${CARGO_TARGET_DIR:-target}/release/examples/fuzz_decoders"
for t in lms session rflex arduino; do
  "$bin" "$t" "$secs" "$seed"
done
