#!/usr/bin/env bash
# Architecture invariant: fuzzyloc-core must not depend (even transitively) on IPC, serial I/O,
# async runtimes or bincode. (toml parses map text privately; no public core type derives serde.). Fails with the offending crate's name.
set -euo pipefail
cd "$(dirname "$0")/.."
tree=$(cargo tree -p fuzzyloc-core -e normal --prefix none --format '{p}' | awk '{print $1}' | sort -u)
bad=0
for forbidden in iceoryx2 iceoryx2-bb-posix serialport tokio async-std smol mio bincode nix; do
  if grep -qx "$forbidden" <<<"$tree"; then
    echo "fuzzyloc-core depends on '$forbidden': forbidden by ARCHITECTURE.md (core invariant)" >&2
    bad=1
  fi
done
exit $bad
