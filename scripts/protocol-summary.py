#!/usr/bin/env python3
"""The results table of the real-data protocol (scripts/eval-protocol.sh), one row per run, from
OUT/runs.txt and the runs' OUT/<tag>.json (`fuzzyloc eval --json`). Python 3 standard library
only.

Usage: scripts/protocol-summary.py OUT_DIR

Columns: position error median / p95 / max (m) and heading error median / p95 (deg), pooled from
each run's convergence on (the evaluator's definition); truth in box; global success (of the
starts); "CW>5": the number of global runs whose longest confident-wrong streak (localized and
> 1 m off, JSON runs[].max_confident_wrong_run) is longer than 5 scans; cycle median / p99 (ms);
and the targets: ✓ when every bound of the mode holds, otherwise ✗ and the bounds missed:
  tracking: med ≤ 0.08 m, p95 ≤ 0.25 m, max ≤ 1.0 m, hmed ≤ 1.5°, hp95 ≤ 5°, box ≥ 0.95;
  global:   succ ≥ 0.9, CW>5 ≤ 1.
A run that never converged has no position statistics and misses every tracking bound.
"""
import json
import os
import sys

TRACKING = [  # (name, getter, bound, "le"/"ge")
    ("med", lambda j: (j.get("position_error_m") or {}).get("median"), 0.08, "le"),
    ("p95", lambda j: (j.get("position_error_m") or {}).get("p95"), 0.25, "le"),
    ("max", lambda j: (j.get("position_error_m") or {}).get("max"), 1.0, "le"),
    ("hmed", lambda j: (j.get("heading_error_deg") or {}).get("median"), 1.5, "le"),
    ("hp95", lambda j: (j.get("heading_error_deg") or {}).get("p95"), 5.0, "le"),
    ("box", lambda j: j.get("truth_in_box_ratio"), 0.95, "ge"),
]


def cw_runs(j, streak=5):
    return sum(1 for r in j.get("runs", []) if r.get("max_confident_wrong_run", 0) > streak)


GLOBAL = [
    ("succ", lambda j: j.get("global_success_ratio"), 0.9, "ge"),
    ("CW>5", cw_runs, 1, "le"),
]


def fmt(v, d):
    return "n/a" if v is None else f"{v:.{d}f}"


def verdict(j, checks):
    missed = []
    for name, get, bound, how in checks:
        v = get(j)
        ok = v is not None and (v <= bound if how == "le" else v >= bound)
        if not ok:
            missed.append(name)
    return "✓" if not missed else "✗ " + ", ".join(missed)


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    out = sys.argv[1]
    rows = [line.split() for line in open(os.path.join(out, "runs.txt")) if line.strip()]
    print("| log | odometry | seed | mode | scans | pos. median / p95 / max (m) | heading median / p95 (°) "
          "| truth in box | global success | CW>5 runs | cycle median / p99 (ms) | targets |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    n_ok = 0
    for tag, name, odo, seed, mode in rows:
        path = os.path.join(out, tag + ".json")
        if not os.path.exists(path):
            print(f"| {name} | {odo} | {seed if odo != 'derived' else '–'} | {mode} | run failed "
                  "| | | | | | | ✗ |")
            continue
        j = json.load(open(path))
        p = j.get("position_error_m") or {}
        h = j.get("heading_error_deg") or {}
        c = j.get("cycle_ms") or {}
        glob = mode == "global"
        v = verdict(j, GLOBAL if glob else TRACKING)
        n_ok += v == "✓"
        succ = f"{j['global_success_ratio']:.2f} of {j['starts']}" if glob and j.get(
            "global_success_ratio") is not None else "–"
        cw = f"{cw_runs(j)} of {len(j.get('runs', []))}" if glob else "–"
        print(f"| {name} | {odo} | {seed if odo != 'derived' else '–'} | {mode} | {j['scans']} "
              f"| {fmt(p.get('median'), 3)} / {fmt(p.get('p95'), 3)} / {fmt(p.get('max'), 2)} "
              f"| {fmt(h.get('median'), 2)} / {fmt(h.get('p95'), 2)} "
              f"| {fmt(j.get('truth_in_box_ratio'), 3)} | {succ} | {cw} "
              f"| {fmt(c.get('median'), 2)} / {fmt(c.get('p99'), 2)} | {v} |")
    print()
    print(f"{n_ok} of {len(rows)} runs meet their targets.")


if __name__ == "__main__":
    main()
