#!/usr/bin/env bash
# Soak test of the hardware-in-loop bench: a 10-minute office run at 181 values
# (1 deg) / 75 Hz over 500000 baud. Passes when the resident memory of every process stays flat
# within 5 % (first sample after the 60 s warm-up vs. the last) for the daemon, the hw process and
# the emulator, and the daemon had no overrun.
# Not run in CI (10 minutes). Usage: scripts/soak.sh [DURATION_S] [OUT_DIR]
set -euo pipefail

DURATION_S=${1:-600}
OUT=${2:-reports/soak-$(date -u +%Y%m%d-%H%M%S)}
WARMUP_S=60
cd "$(dirname "$0")/.."

cargo build --release -p fuzzyloc-e2e -p fuzzyloc-emu -p fuzzyloc-hw -p fuzzyloc-daemon --bins
TARGET=${CARGO_TARGET_DIR:-target}
BENCH="$TARGET/release/fuzzyloc-bench"

mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
# The office scenario at 1 deg resolution (181 values: 75 Hz at 500000 baud), longer than the run.
sed -e 's/^resolution_cdeg = .*/resolution_cdeg = 100/' \
    -e "s/^duration_s = .*/duration_s = $((DURATION_S + 60)).0/" \
    -e 's/^name = .*/name = "office-soak"/' \
    hw/scenarios/office.toml > "$OUT/office-soak.toml"

"$BENCH" "$OUT/office-soak.toml" --duration "$DURATION_S" --quiet --out "$OUT/run" \
    > "$OUT/bench.stdout" 2> "$OUT/bench.stderr" &
BENCH_PID=$!

rss_kb() { awk '/^VmRSS:/ {print $2}' "/proc/$1/status" 2>/dev/null || echo 0; }
echo "t_s,process,pid,rss_kb" > "$OUT/rss.csv"
T0=$(date +%s)
while kill -0 "$BENCH_PID" 2>/dev/null; do
    now=$(( $(date +%s) - T0 ))
    for pid in $BENCH_PID $(ps -o pid= --ppid "$BENCH_PID" 2>/dev/null); do
        comm=$(cat "/proc/$pid/comm" 2>/dev/null || true)
        [ -n "$comm" ] && echo "$now,$comm,$pid,$(rss_kb "$pid")" >> "$OUT/rss.csv"
    done
    sleep 10
done
wait "$BENCH_PID" || { echo "soak: the bench failed:"; tail -20 "$OUT/bench.stderr"; exit 1; }

python3 - "$OUT" "$WARMUP_S" <<'PY'
import csv, json, sys
out, warmup = sys.argv[1], float(sys.argv[2])
rows = list(csv.DictReader(open(f"{out}/rss.csv")))
report = json.load(open(f"{out}/run/report.json"))
ok = True
for proc in sorted({r["process"] for r in rows}):
    s = [(float(r["t_s"]), int(r["rss_kb"])) for r in rows if r["process"] == proc and int(r["rss_kb"]) > 0]
    s = [x for x in s if x[0] >= warmup] or s
    if len(s) < 2:
        continue
    first, last, peak = s[0][1], s[-1][1], max(v for _, v in s)
    growth = (last - first) / first * 100.0
    flat = abs(growth) <= 5.0
    # The bench keeps every sample of the run for its report: it grows by design.
    judged = proc != "fuzzyloc-bench"
    if judged:
        ok &= flat
    verdict = ("ok" if flat else "NOT FLAT") if judged else "(records the run; not judged)"
    print(f"{proc:14} rss {first/1024:7.1f} MiB -> {last/1024:7.1f} MiB (peak {peak/1024:.1f}), "
          f"{growth:+.1f} % {verdict}")
print(f"scans {report['scans']}, overruns {report['overruns']}, skipped {report['scans_skipped']}, "
      f"lost uncounted {report['scans_lost_uncounted']}, cycle {report['cycle_ms']}")
if report["overruns"] != 0:
    ok = False
    print("overruns: NOT ZERO")
print("soak:", "PASS" if ok else "FAIL", f"(report: {out}/run)")
sys.exit(0 if ok else 1)
PY
