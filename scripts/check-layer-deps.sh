#!/usr/bin/env bash
# Architecture invariants of the layers around core (ARCHITECTURE.md), checked on the normal
# (non-dev) dependency tree, transitively. Fails naming the package and the offending crate.
# - fuzzyloc-codecs is sans-IO: no serial port, no IPC, no libc/nix, no async runtime.
# - fuzzyloc-carmen and fuzzyloc-sim are plain data and models: no serial port, no IPC.
# - The libraries use typed errors and leave logging setup, arguments and signals to binaries:
#   none of anyhow, clap, tracing-subscriber, ctrlc in codecs, carmen or sim.
# - Consumers of CARMEN or the simulator (the fuzzyloc CLI, the bench) link no serial port.
# - fuzzyloc-client never depends on core (planners link only shm-types and iceoryx2).
# - No sideways edge between the daemon and the CLI: neither depends on the other; both read the
#   localizer's keys with fuzzyloc-config, which depends on fuzzyloc-core, toml and thiserror
#   only (so no device I/O, no IPC and no binary-only crate).
# - The bench and `fuzzyloc eval` score with fuzzyloc-score, which depends on fuzzyloc-core and
#   serde only (so it links no IPC, no device I/O and no binary-only crate).
# - The CLI and the bench draw with fuzzyloc-figures (core, image, plotters, its font and
#   thiserror only); the bench's library does not depend on the CLI.
set -euo pipefail
cd "$(dirname "$0")/.."
bad=0

# forbid PACKAGE WHY CRATE...: fails if PACKAGE depends on any CRATE.
forbid() {
  local pkg=$1 why=$2
  shift 2
  local tree
  tree=$(cargo tree -p "$pkg" -e normal --prefix none --format '{p}' | awk '{print $1}' | sort -u)
  for forbidden in "$@"; do
    if grep -qx "$forbidden" <<<"$tree"; then
      echo "$pkg depends on '$forbidden': forbidden by ARCHITECTURE.md ($why)" >&2
      bad=1
    fi
  done
}

# only PACKAGE WHY CRATE...: fails if PACKAGE's direct normal dependencies are not all CRATEs.
only() {
  local pkg=$1 why=$2
  shift 2
  local direct
  direct=$(cargo tree -p "$pkg" -e normal --depth 1 --prefix none --format '{p}' | awk 'NR > 1 {print $1}' | sort -u)
  for dep in $direct; do
    if ! printf '%s\n' "$@" | grep -qx "$dep"; then
      echo "$pkg depends on '$dep': forbidden by ARCHITECTURE.md ($why)" >&2
      bad=1
    fi
  done
}

io="serialport iceoryx2 iceoryx2-bb-posix libc nix mio tokio async-std smol"
bin_only="anyhow clap tracing-subscriber ctrlc"
# shellcheck disable=SC2086 # the lists are word lists on purpose
{
  forbid fuzzyloc-codecs "codecs are sans-IO" $io
  forbid fuzzyloc-carmen "CARMEN links no device I/O" serialport iceoryx2
  forbid fuzzyloc-sim "the simulator links no device I/O" serialport iceoryx2
  for lib in fuzzyloc-codecs fuzzyloc-carmen fuzzyloc-sim; do
    forbid "$lib" "binary-only dependency in a library" $bin_only
  done
  forbid fuzzyloc-cli "a CARMEN consumer links no serial port" serialport
  forbid fuzzyloc-e2e "a simulator consumer links no serial port" serialport
  forbid fuzzyloc-client "the client library never depends on core" fuzzyloc-core
  forbid fuzzyloc-cli "the CLI never depends on the daemon" fuzzyloc-daemon
  forbid fuzzyloc-daemon "the daemon never depends on the CLI" fuzzyloc-cli fuzzyloc-client
  only fuzzyloc-config "the config reader stands on core, toml and thiserror only" \
    fuzzyloc-core toml thiserror
  forbid fuzzyloc-config "the config reader links no device I/O" $io
  forbid fuzzyloc-config "binary-only dependency in a library" $bin_only
  only fuzzyloc-score "the scoring library stands on core and serde only" fuzzyloc-core serde
  forbid fuzzyloc-score "the scoring library links no device I/O" $io
  forbid fuzzyloc-score "binary-only dependency in a library" $bin_only
  only fuzzyloc-figures "the figures stand on core, image, plotters and a font only" \
    fuzzyloc-core image plotters dejavu thiserror
  forbid fuzzyloc-figures "the figures link no device I/O" $io
  forbid fuzzyloc-figures "binary-only dependency in a library" $bin_only
  forbid fuzzyloc-e2e "the bench draws with fuzzyloc-figures, not through the CLI" fuzzyloc-cli
}
exit $bad
