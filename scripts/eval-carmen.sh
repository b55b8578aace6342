#!/usr/bin/env bash
# Evaluation of fuzzyloc on the real CARMEN logs in ../shared/data (issue #8). Not part of the
# test suite: it reads logs the project does not ship and takes minutes of CPU.
#
# For each log (default: Intel Research Lab, Freiburg 079): build a line map from the even scans,
# render it over the odd scans, then evaluate on the odd scans with both odometry kinds (derived
# from the log, synthetic = truth + declared skid-steer noise; ODOMETRY below) in tracking and
# global mode. Every result is a JSON file (the bench's report.json keys + global_success_ratio,
# starts) plus figures; a summary table in markdown goes to stdout and $OUT/summary.md.
#
# Usage: scripts/eval-carmen.sh [OUT_DIR]
# Environment: DATA (log directory, default ../shared/data), STARTS (global starts, default 20),
#   SEED (synthetic odometry seed, default 1), MAX_SCANS (evaluate only the first N scans of the
#   subset: a quick run), LOGS (default "intel freiburg-079"), NICE (default "nice -n 10";
#   NICE= for none),
#   CONFIG (localizer profile passed to `fuzzyloc eval --config`, e.g. docs/real-data.toml, the
#   experimental profile for maps built from a real building's scans; default none = the core's
#   defaults, set on the simulated maps; docs/real-data.md has both side by side),
#   ODOMETRY (default "derived synthetic"; "synthetic" for logs whose ODOM lines are the corrected
#   poses or unusable: seattle, infinite-corridor, orebro, see ../shared/data/README.txt; with
#   other LOGS set HALVES= too),
#   HALVES (logs also evaluated with a map from the first half and the second half's every scan,
#   default "intel": its scans are subsampled, so every other scan is 1.1 m / 32° apart).
set -euo pipefail
cd "$(dirname "$0")/.."

OUT=${1:-target/eval-carmen}
DATA=${DATA:-../shared/data}
STARTS=${STARTS:-20}
SEED=${SEED:-1}
LOGS=${LOGS:-intel freiburg-079}
HALVES=${HALVES-intel}
ODOMETRY=${ODOMETRY:-derived synthetic}
NICE=${NICE-nice -n 10}
LIMIT=()
if [[ -n "${MAX_SCANS:-}" ]]; then LIMIT=(--max-scans "$MAX_SCANS"); fi
CONFIG=${CONFIG:-}
if [[ -n "$CONFIG" ]]; then LIMIT+=(--config "$CONFIG"); fi

cargo build --release -p fuzzyloc-cli --bin fuzzyloc
FUZZYLOC="${CARGO_TARGET_DIR:-target}/release/fuzzyloc"
mkdir -p "$OUT"

for name in $LOGS; do
  log="$DATA/$name-corrected.log.gz"
  [[ -f "$log" ]] || { echo "missing $log" >&2; exit 1; }
  map="$OUT/$name-even.toml"
  echo "== $name: map from the even scans" >&2
  $NICE "$FUZZYLOC" map build --carmen "$log" --subset even --out "$map" --json >"$OUT/$name-map.json"
  $NICE "$FUZZYLOC" map render "$map" --png "$OUT/$name-even.png" --carmen "$log" --subset odd
  for odo in $ODOMETRY; do
    for mode in tracking global; do
      tag="$name-$odo-$mode"
      echo "== $tag" >&2
      $NICE "$FUZZYLOC" eval --map "$map" --carmen "$log" --subset odd --odometry "$odo" \
        --seed "$SEED" --mode "$mode" --starts "$STARTS" ${LIMIT[@]+"${LIMIT[@]}"} --json \
        --figures "$OUT/$tag" >"$OUT/$tag.json"
    done
  done
done

for name in $HALVES; do
  log="$DATA/$name-corrected.log.gz"
  map="$OUT/$name-first-half.toml"
  echo "== $name: map from the first half" >&2
  $NICE "$FUZZYLOC" map build --carmen "$log" --subset first-half --out "$map" --json >"$OUT/$name-halves-map.json"
  for odo in $ODOMETRY; do
    for mode in tracking global; do
      tag="$name-halves-$odo-$mode"
      echo "== $tag" >&2
      $NICE "$FUZZYLOC" eval --map "$map" --carmen "$log" --subset second-half --odometry "$odo" \
        --seed "$SEED" --mode "$mode" --starts "$STARTS" ${LIMIT[@]+"${LIMIT[@]}"} --json \
        --figures "$OUT/$tag" >"$OUT/$tag.json"
    done
  done
done

# Summary table (one row per run).
{
  echo "| log | odometry | mode | scans | pos. median / p95 / max (m) | heading median / p95 (°) | truth in box | global success | cycle median / p99 (ms) |"
  echo "|---|---|---|---|---|---|---|---|---|"
  rows=()
  for name in $LOGS; do rows+=("$name:$name"); done
  for name in $HALVES; do rows+=("$name (halves):$name-halves"); done
  for row in "${rows[@]}"; do
    label=${row%%:*}
    prefix=${row#*:}
    for odo in $ODOMETRY; do
      for mode in tracking global; do
        jq -r --arg n "$label" '
          def f(x; d): if x == null then "n/a" else (x * pow(10; d) | round / pow(10; d) | tostring) end;
          "| \($n) | \(.odometry) | \(.mode) | \(.scans) | " +
          "\(f(.position_error_m.median; 3)) / \(f(.position_error_m.p95; 3)) / \(f(.position_error_m.max; 2)) | " +
          "\(f(.heading_error_deg.median; 2)) / \(f(.heading_error_deg.p95; 2)) | " +
          "\(f(.truth_in_box_ratio; 3)) | " +
          (if .global_success_ratio == null then "–" else "\(f(.global_success_ratio; 2)) of \(.starts)" end) + " | " +
          "\(f(.cycle_ms.median; 2)) / \(f(.cycle_ms.p99; 2)) |"' "$OUT/$prefix-$odo-$mode.json"
      done
    done
  done
} | tee "$OUT/summary.md"
