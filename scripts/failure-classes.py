#!/usr/bin/env python3
"""Failure classes of the scans with a large position error (issue #12, item 1), from the per-scan
trace of `fuzzyloc -vv eval` (client/cli/src/offline/eval.rs: one DEBUG line per scan). Python 3
standard library only.

Usage: scripts/failure-classes.py [--threshold M] TRACE...
  TRACE: the stderr of `fuzzyloc -vv eval ...` (scripts/eval-protocol.sh writes OUT/<tag>.trace).
  When TRACE's sibling <stem>.json (`--json` output of the same run) exists, it gives the mode and
  each global run's length; otherwise a run starts where the scan index does not increase and the
  mode is "global" when the file name contains "global".
Prints a markdown table: one row per trace (its file stem) and a pooled row per log, columns: the
number of scans with position error > THRESHOLD (default 0.3 m, the scorer's convergence radius),
then each class's share of them. Every scan of every run counts (global runs from their first
scan: before convergence is a class of its own).

Signals per scan (from the trace line): position error e, heading error h, reported heading width,
truth in box, hypotheses n_hyp, localized, segments extracted / in the LPS / applied (obs) /
rejected (rej, includes "no candidate"), and the cumulative reset counters (a reset in this scan =
either counter grew since the previous line). Derived: the run's first convergence (localized and
e < 0.3 m); the last "good" scan (e ≤ THRESHOLD); the onset of the current bad episode (the first
scan after the last good one); the truth's heading sweep (sum of |Δheading| of the truth) over the
TURN_SCANS scans up to the onset.

Classes, decided in this priority order (the first rule that holds wins):
 1. not yet converged   global mode, the run has not converged yet (the search from ignorance).
 2. after a reset       the belief was reset (rejection streak or collapse) since the last good
                        scan, and has not reported `localized` since that reset (re-searching).
 3. heading lost, turn  h > HEADING_LOST_DEG (10°) and the truth turned ≥ TURN_DEG (30°) within
                        the TURN_SCANS (10) scans up to the episode's onset: lost in/after a turn.
 4. heading lost        h > 10° otherwise.
 5. no evidence         no observation applied in this scan nor in the EVIDENCE_SCANS−1 (3)
                        before, and none rejected either (nothing reached the grid).
 6. walls rejected      no observation applied in those EVIDENCE_SCANS scans, but some rejected:
                        the gate refuses what the scans see (true walls, at a wrong belief).
 7. wrong place held    localized, e > 1 m, heading fine: a confident wrong pose (aliasing,
                        a look-alike place) that the applied observations keep confirming.
 8. ambiguous           more than one hypothesis (the estimate sits on the wrong one or between).
 9. far, not localized  e > 1 m, not localized, one hypothesis: a wide, unconfident belief.
10. along-track slip    e ≤ 1 m, the error mostly along the robot's true heading (|along| ≥ 2
                        |across|): the corridor direction, which the walls beside it do not fix.
11. sparse evidence     e ≤ 1 m, at most 1 observation applied per scan on average over the last
                        EVIDENCE_SCANS scans.
12. unclassified        none of the above.
"""
import argparse
import json
import math
import os
import re
import sys
from collections import Counter, OrderedDict

HEADING_LOST_DEG = 10.0
TURN_DEG = 30.0
TURN_SCANS = 10
EVIDENCE_SCANS = 4
FAR_M = 1.0

CLASSES = [
    "not yet converged",
    "after a reset",
    "heading lost, turn",
    "heading lost",
    "no evidence",
    "walls rejected",
    "wrong place held",
    "ambiguous",
    "far, not localized",
    "along-track slip",
    "sparse evidence",
    "unclassified",
]

F = r"([-+]?(?:\d+(?:\.\d*)?|NaN|inf))"
LINE = re.compile(
    r"scan (\d+): truth \(F, F, F°\) est \(F, F, F°\) err F m F° \(width F°\) box (true|false) "
    r"rel F hyp (\d+) loc (true|false) floor F \| segs (\d+) lps (\d+) obs (\d+) rej (\d+) \| "
    r"total applied (\d+) rejected (\d+) resets (\d+)/(\d+)".replace("F", F))
ANSI = re.compile(r"\x1b\[[0-9;]*m")


def parse(path):
    scans = []
    with open(path, errors="replace") as f:
        for line in f:
            m = LINE.search(ANSI.sub("", line))
            if not m:
                continue
            g = m.groups()
            scans.append({
                "k": int(g[0]),
                "tx": float(g[1]), "ty": float(g[2]), "th": math.radians(float(g[3])),
                "ex": float(g[4]), "ey": float(g[5]),
                "err": float(g[7]), "herr": float(g[8]), "width": float(g[9]),
                "box": g[10] == "true", "rel": float(g[11]), "hyp": int(g[12]),
                "loc": g[13] == "true", "floor": float(g[14]),
                "segs": int(g[15]), "lps": int(g[16]), "obs": int(g[17]), "rej": int(g[18]),
                "resets": int(g[21]) + int(g[22]),
            })
    return scans


def split_runs(path, scans):
    """(mode, [runs]) with runs as lists of scan records."""
    stem = path[:-len(".trace")] if path.endswith(".trace") else path
    mode = "global" if "global" in os.path.basename(path) else "tracking"
    lengths = None
    if os.path.exists(stem + ".json"):
        try:
            j = json.load(open(stem + ".json"))
            mode = j.get("mode", mode)
            lengths = [r["scans"] for r in j.get("runs", [])]
            if sum(lengths) != len(scans):
                lengths = None
        except (ValueError, KeyError):
            lengths = None
    runs = []
    if lengths is not None:
        i = 0
        for n in lengths:
            runs.append(scans[i:i + n])
            i += n
    else:
        for s in scans:
            if not runs or s["k"] <= runs[-1][-1]["k"]:
                runs.append([])
            runs[-1].append(s)
    return mode, runs


def angdiff(a, b):
    return (a - b + math.pi) % (2 * math.pi) - math.pi


def classify_run(run, mode, thr):
    """Yields the class of every scan of the run with err > thr."""
    converged = False
    last_good = -1
    last_reset = -1
    loc_since_reset = True
    prev_resets = None
    for i, s in enumerate(run):
        reset = prev_resets is not None and s["resets"] > prev_resets
        prev_resets = s["resets"]
        if reset:
            last_reset = i
            loc_since_reset = False
        elif s["loc"]:
            loc_since_reset = True
        if s["loc"] and s["err"] < 0.3:
            converged = True
        if s["err"] <= thr:
            last_good = i
            continue
        yield decide(run, i, s, mode, converged, last_good, last_reset, loc_since_reset)


def decide(run, i, s, mode, converged, last_good, last_reset, loc_since_reset):
    if mode == "global" and not converged:
        return "not yet converged"
    if last_reset > last_good and not loc_since_reset:
        return "after a reset"
    heading_ok = s["herr"] <= HEADING_LOST_DEG
    if not heading_ok:
        onset = last_good + 1
        lo = max(1, onset - TURN_SCANS + 1)
        sweep = sum(abs(angdiff(run[j]["th"], run[j - 1]["th"])) for j in range(lo, onset + 1))
        return "heading lost, turn" if math.degrees(sweep) >= TURN_DEG else "heading lost"
    recent = run[max(0, i - EVIDENCE_SCANS + 1):i + 1]
    applied = sum(r["obs"] for r in recent)
    if applied == 0:
        return "walls rejected" if sum(r["rej"] for r in recent) > 0 else "no evidence"
    if s["loc"] and s["err"] > FAR_M:
        return "wrong place held"
    if s["hyp"] > 1:
        return "ambiguous"
    if s["err"] > FAR_M:
        return "far, not localized"
    dx, dy = s["ex"] - s["tx"], s["ey"] - s["ty"]
    along = abs(dx * math.cos(s["th"]) + dy * math.sin(s["th"]))
    across = abs(-dx * math.sin(s["th"]) + dy * math.cos(s["th"]))
    if along >= 2 * across:
        return "along-track slip"
    if applied / len(recent) <= 1.0:
        return "sparse evidence"
    return "unclassified"


def log_of(stem):
    for sep in ("-derived", "-synthetic"):
        if sep in stem:
            return stem.split(sep)[0]
    return stem


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threshold", type=float, default=0.3, help="position error, m (0.3)")
    ap.add_argument("--json", action="store_true", help="counts as JSON instead of markdown")
    ap.add_argument("traces", nargs="+")
    a = ap.parse_args()
    rows = OrderedDict()
    pooled = OrderedDict()
    for path in a.traces:
        stem = os.path.basename(path)
        stem = stem[:-len(".trace")] if stem.endswith(".trace") else stem
        scans = parse(path)
        if not scans:
            print(f"{path}: no per-scan lines (was it run with -vv?)", file=sys.stderr)
            rows[stem] = (0, Counter(), 0)
            continue
        mode, runs = split_runs(path, scans)
        c = Counter()
        for run in runs:
            c.update(classify_run(run, mode, a.threshold))
        rows[stem] = (sum(c.values()), c, len(scans))
        key = f"{log_of(stem)} ({mode}, pooled)"
        n0, c0, t0 = pooled.get(key, (0, Counter(), 0))
        pooled[key] = (n0 + sum(c.values()), c0 + c, t0 + len(scans))
    if a.json:
        print(json.dumps({k: {"scans": t, "above": n, "classes": dict(c)}
                          for k, (n, c, t) in list(rows.items()) + list(pooled.items())}, indent=1))
        return
    used = [k for k in CLASSES if any(c[k] for _, c, _ in rows.values())] or ["unclassified"]
    print(f"| run | scans | > {a.threshold:g} m | " + " | ".join(used) + " |")
    print("|---|---|---|" + "---|" * len(used))
    for name, (n, c, t) in list(rows.items()) + (list(pooled.items()) if len(rows) > 1 else []):
        cells = [f"{100 * c[k] / n:.0f} %" if n and c[k] else "–" for k in used]
        print(f"| {name} | {t} | {n} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
