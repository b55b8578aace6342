#!/usr/bin/env bash
# The real-data measurement protocol and its targets, in one script (results: docs/real-data.md).
# Not part of the test suite: it reads logs the project does not ship and takes a minute or more of
# CPU. The logs are the corrected CARMEN logs of the Radish repository (Intel Research Lab Seattle,
# Freiburg building 079, University of Washington Seattle, MIT infinite corridor, Örebro), as
# collected in the folder data/carmen of the GitHub repository acschaefer/ple; DATA names the
# directory that holds them as <log>-corrected.log.gz.
#
# For each log: a line map from the even scans (built once, cached in OUT), then evaluation on
# the odd scans in tracking and global mode (STARTS runs from ignorance):
#   - intel, freiburg-079: derived odometry (one run: it has no seed) and synthetic odometry with
#     each seed of SEEDS;
#   - seattle (and infinite-corridor, orebro), whose ODOM lines are the corrected poses or
#     unusable: synthetic odometry with each seed only.
# Every run writes OUT/<tag>.json (`fuzzyloc eval --json`) and OUT/<tag>.trace (its `-vv`
# stderr: one line per scan), tag = <log>-<odometry>[-s<seed>]-<mode>. Then a markdown table,
# one row per run, with a ✓/✗ per row against the targets below, goes to stdout and
# OUT/summary.md (scripts/protocol-summary.py), followed by the failure-class table of every
# trace (scripts/failure-classes.py).
#
# Targets (each run on its own, not pooled):
#   tracking: position median ≤ 0.08 m, p95 ≤ 0.25 m, max ≤ 1.0 m; heading median ≤ 1.5°,
#             p95 ≤ 5°; truth in box ≥ 0.95;
#   global:   success ≥ 0.9 of the starts; at most 1 run holding a confident wrong pose
#             (localized, > 1 m off) for more than 5 scans.
#
# Usage: scripts/eval-protocol.sh [OUT_DIR]            (default target/protocol)
# Environment:
#   FUZZYLOC   the binary to evaluate (default: `cargo build --release` and
#              target/release/fuzzyloc; when set, nothing is built)
#   DATA       the directory of the logs (required unless SUMMARY_ONLY)
#   CONFIG     localizer profile passed as `fuzzyloc eval --config` (default none = core defaults)
#   LOGS       default "intel freiburg-079 seattle"
#   SEEDS      synthetic odometry seeds (default "1 2 3")
#   STARTS     global starts (default 20)
#   JOBS       runs in parallel (default 1)
#   NICE       prefix of every run (default "nice -n 10"; NICE= for none)
#   MAX_SCANS  evaluate only the first N odd scans (a quick check of the script, not the protocol)
#   MODES      default "tracking global"
#   SUMMARY_ONLY=1  run nothing: rewrite OUT/summary.md from the JSON and traces already in OUT
#              (e.g. after changing scripts/failure-classes.py)
# Relative paths (OUT, DATA, CONFIG, FUZZYLOC) are taken from the repository root.
set -euo pipefail
cd "$(dirname "$0")/.."

OUT=${1:-target/protocol}
DATA=${DATA:-}
CONFIG=${CONFIG:-}
LOGS=${LOGS:-intel freiburg-079 seattle}
SEEDS=${SEEDS:-1 2 3}
STARTS=${STARTS:-20}
JOBS=${JOBS:-1}
NICE=${NICE-nice -n 10}
MODES=${MODES:-tracking global}

if [[ -n "${SUMMARY_ONLY:-}" ]]; then
  FUZZYLOC=${FUZZYLOC:-target/release/fuzzyloc}
elif [[ -z "${FUZZYLOC:-}" ]]; then
  cargo build --release -p fuzzyloc-cli --bin fuzzyloc
  FUZZYLOC="${CARGO_TARGET_DIR:-target}/release/fuzzyloc"
fi
[[ -n "${SUMMARY_ONLY:-}" || -x "$FUZZYLOC" ]] || { echo "FUZZYLOC=$FUZZYLOC: not an executable" >&2; exit 1; }
if [[ -n "$CONFIG" && ! -f "$CONFIG" ]]; then echo "CONFIG=$CONFIG: no such file" >&2; exit 1; fi
if [[ -z "${SUMMARY_ONLY:-}" && -z "$DATA" ]]; then
  echo "DATA: set it to the directory of the corrected CARMEN logs (<log>-corrected.log.gz)" >&2
  exit 1
fi
mkdir -p "$OUT"

EXTRA=()
if [[ -n "$CONFIG" ]]; then EXTRA+=(--config "$CONFIG"); fi
if [[ -n "${MAX_SCANS:-}" ]]; then EXTRA+=(--max-scans "$MAX_SCANS"); fi

if [[ -z "${SUMMARY_ONLY:-}" ]]; then
t_start=$(date +%s)

# Maps: once per log, cached.
for name in $LOGS; do
  log="$DATA/$name-corrected.log.gz"
  [[ -f "$log" ]] || { echo "missing $log" >&2; exit 1; }
  map="$OUT/$name-even.toml"
  if [[ -s "$map" && -s "$OUT/$name-map.json" ]]; then
    echo "== $name: map cached ($map)" >&2
  else
    echo "== $name: map from the even scans" >&2
    $NICE "$FUZZYLOC" map build --carmen "$log" --subset even --out "$map" --json >"$OUT/$name-map.json"
  fi
done

# The run list: one line per run, "tag log odometry seed mode".
runs=()
for name in $LOGS; do
  case "$name" in
    intel | freiburg-079) odos="derived synthetic" ;;
    *) odos="synthetic" ;;
  esac
  for odo in $odos; do
    if [[ $odo == derived ]]; then seeds=1; else seeds=$SEEDS; fi
    for seed in $seeds; do
      for mode in $MODES; do
        if [[ $odo == derived ]]; then tag="$name-$odo-$mode"; else tag="$name-$odo-s$seed-$mode"; fi
        runs+=("$tag $name $odo $seed $mode")
      done
    done
  done
done
printf '%s\n' "${runs[@]}" >"$OUT/runs.txt"

# One run: JSON on stdout, the -vv trace on stderr, its wall time in <tag>.time.
run_one() {
  local tag=$1 name=$2 odo=$3 seed=$4 mode=$5
  local t0 t1
  echo "== $tag" >&2
  t0=$(date +%s.%N)
  if ! NO_COLOR=1 $NICE "$FUZZYLOC" -vv eval --map "$OUT/$name-even.toml" \
    --carmen "$DATA/$name-corrected.log.gz" --subset odd --odometry "$odo" --seed "$seed" \
    --mode "$mode" --starts "$STARTS" ${EXTRA[@]+"${EXTRA[@]}"} --json --quiet \
    >"$OUT/$tag.json.part" 2>"$OUT/$tag.trace"; then
    echo "!! $tag failed (see $OUT/$tag.trace)" >&2
    return 1
  fi
  mv "$OUT/$tag.json.part" "$OUT/$tag.json"
  t1=$(date +%s.%N)
  echo "$t0 $t1" | awk '{printf "%.1f\n", $2 - $1}' >"$OUT/$tag.time"
}
export -f run_one
export OUT DATA FUZZYLOC NICE STARTS
EXTRA_STR=${EXTRA[*]+"${EXTRA[*]}"}
export EXTRA_STR

if [[ "$JOBS" -le 1 ]]; then
  for r in "${runs[@]}"; do
    # shellcheck disable=SC2086
    run_one $r
  done
else
  printf '%s\n' "${runs[@]}" | xargs -P "$JOBS" -L 1 bash -c \
    'EXTRA=($EXTRA_STR); run_one "$@"' _
fi

t_end=$(date +%s)
echo "$((t_end - t_start)) $(date -u +%FT%TZ)" >"$OUT/wall.txt"
fi

wall=? finished=?
[[ -f "$OUT/wall.txt" ]] && read -r wall finished <"$OUT/wall.txt"
{
  echo "# fuzzyloc real-data protocol"
  echo
  echo "binary \`$FUZZYLOC\`, config \`${CONFIG:-core defaults}\`, starts $STARTS, seeds $SEEDS${MAX_SCANS:+, first $MAX_SCANS odd scans only}; JOBS=$JOBS; wall time ${wall} s (finished $finished)"
  echo
  python3 scripts/protocol-summary.py "$OUT"
  echo
  echo "## Failure classes (scans with position error > 0.3 m)"
  echo
  traces=()
  while read -r tag _; do traces+=("$OUT/$tag.trace"); done <"$OUT/runs.txt"
  python3 scripts/failure-classes.py "${traces[@]}"
} | tee "$OUT/summary.md"
