#!/usr/bin/env python3
"""Failure classes of the scans with a large position error, from the per-scan
trace of `fuzzyloc -vv eval` (client/cli/src/offline/eval.rs: one DEBUG line per scan). Python 3
standard library only.

Usage: scripts/failure-classes.py [--threshold M] [--no-onsets] [--json] TRACE...
  TRACE: the stderr of `fuzzyloc -vv eval ...` (scripts/eval-protocol.sh writes OUT/<tag>.trace).
  When TRACE's sibling <stem>.json (`--json` output of the same run) exists, it gives the mode and
  each global run's length; otherwise a run starts where the scan index does not increase and the
  mode is "global" when the file name contains "global".
Prints two markdown tables, one row per trace (its file stem) and a pooled row per log and mode:
 - every scan with position error > THRESHOLD (default 0.3 m, the scorer's convergence radius),
   then each class's share of them (where the time goes). Every scan of every run counts (global
   runs from their first scan: before convergence is a class of its own);
 - the episodes (maximal runs of consecutive scans > THRESHOLD) by the class of their first scan
   (what the belief was doing as it left the truth; --no-onsets leaves this table out).

Signals per scan (from the trace line): position error e, heading error h, reported heading width,
truth in box, hypotheses n_hyp, localized, segments extracted / in the LPS / applied (obs) /
rejected (rej, includes "no candidate"), and the cumulative reset counters (a reset in this scan =
either counter grew since the previous line). Derived: the run's first convergence (localized and
e < 0.3 m); the last "good" scan (e ≤ THRESHOLD); the last reset; whether `localized` was
reported since; the observations applied and rejected over the recent scans; the error's
components along and across the robot's true heading.

Classes, decided in this priority order (the first rule that holds wins); "recent" = this scan
and the RECENT_SCANS−1 (9) before it in the run:
 1. not yet converged   global mode, the run has not converged yet and is not `localized`: the
                        search from ignorance is still on.
 2. after a reset       the belief was reset (rejection streak or collapse) since the last good
                        scan, and has not reported `localized` since that reset (re-searching).
 3. no evidence         recent scans applied ≤ STARVED (2) observations in all and rejected
                        ≤ STARVED: (almost) nothing reaches the grid, it dead-reckons on odometry
                        (wall segments not re-observed, too short, or none extracted).
 4. walls rejected      recent scans applied ≤ STARVED observations, rejected > STARVED: the gate
                        refuses what the scans see (true walls, against a belief already off).
 5. rotated pose held   `localized`, heading error within ROT_TOL (20°) of 90° or of 180°: the
                        belief holds a pose rotated by a quarter or half turn that explains the
                        perpendicular / opposite walls (a symmetry of the building).
 6. heading lost        heading error > HEADING_LOST_DEG (10°), otherwise.
 7. wrong place held    `localized`, error > FAR_M (1 m), heading fine: a confident wrong
                        position (a look-alike place) the applied observations keep confirming.
 8. ambiguous           more than one hypothesis (the estimate sits on the wrong one or between).
 9. far, not localized  error > 1 m, not `localized`, one hypothesis: a wide, unconfident belief.
10. along-track slip    error ≤ 1 m, mostly along the robot's true heading (|along| ≥ 2 |across|):
                        the corridor direction, which the walls beside the robot do not fix.
11. sparse evidence     error ≤ 1 m, at most 1 observation applied per scan on average over the
                        recent scans.
12. off-centre, wide    error ≤ 1 m, truth inside the reported box: the belief is wide enough (a
                        plateau) and its estimate sits off its true part.
13. overconfident shift error ≤ 1 m, truth outside the reported box: the belief moved off the truth
                        and claims to exclude it (an observation that fitted the tail).
14. unclassified        none of the above (12 and 13 cover the rest; only a malformed line
                        could land here).
"""
import argparse
import json
import math
import os
import re
import sys
from collections import Counter, OrderedDict

HEADING_LOST_DEG = 10.0
ROT_TOL = 20.0
RECENT_SCANS = 10
STARVED = 2
FAR_M = 1.0

CLASSES = [
    "not yet converged",
    "after a reset",
    "no evidence",
    "walls rejected",
    "rotated pose held",
    "heading lost",
    "wrong place held",
    "ambiguous",
    "far, not localized",
    "along-track slip",
    "sparse evidence",
    "off-centre, wide",
    "overconfident shift",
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


def classify_run(run, mode, thr):
    """Yields (class, onset) for every scan of the run with err > thr; onset: the first scan of an
    episode (the previous scan was good, or it is the run's first)."""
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
        onset = last_good == i - 1
        yield decide(run, i, s, mode, converged, last_good, last_reset, loc_since_reset), onset


def decide(run, i, s, mode, converged, last_good, last_reset, loc_since_reset):
    if mode == "global" and not converged and not s["loc"]:
        return "not yet converged"
    if last_reset > last_good and not loc_since_reset:
        return "after a reset"
    recent = run[max(0, i - RECENT_SCANS + 1):i + 1]
    applied = sum(r["obs"] for r in recent)
    rejected = sum(r["rej"] for r in recent)
    if applied <= STARVED:
        return "no evidence" if rejected <= STARVED else "walls rejected"
    h = s["herr"]
    if s["loc"] and (abs(h - 90.0) <= ROT_TOL or h >= 180.0 - ROT_TOL):
        return "rotated pose held"
    if h > HEADING_LOST_DEG:
        return "heading lost"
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
    if s["box"]:
        return "off-centre, wide"
    if not s["box"]:
        return "overconfident shift"
    return "unclassified"


def log_of(stem):
    for sep in ("-derived", "-synthetic"):
        if sep in stem:
            return stem.split(sep)[0]
    return stem


def table(rows, pooled, what, thr):
    used = [k for k in CLASSES if any(c[k] for _, c, _ in rows.values())] or ["unclassified"]
    print(f"| run | scans | {what} | " + " | ".join(used) + " |")
    print("|---|---|---|" + "---|" * len(used))
    for name, (n, c, t) in list(rows.items()) + (list(pooled.items()) if len(rows) > 1 else []):
        cells = [f"{100 * c[k] / n:.0f} %" if n and c[k] else "–" for k in used]
        print(f"| {name} | {t} | {n} | " + " | ".join(cells) + " |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threshold", type=float, default=0.3, help="position error, m (0.3)")
    ap.add_argument("--json", action="store_true", help="counts as JSON instead of markdown")
    ap.add_argument("--no-onsets", action="store_true", help="only the per-scan table")
    ap.add_argument("traces", nargs="+")
    a = ap.parse_args()
    rows, pooled = OrderedDict(), OrderedDict()
    erows, epooled = OrderedDict(), OrderedDict()
    for path in a.traces:
        stem = os.path.basename(path)
        stem = stem[:-len(".trace")] if stem.endswith(".trace") else stem
        scans = parse(path)
        if not scans:
            print(f"{path}: no per-scan lines (was it run with -vv?)", file=sys.stderr)
            rows[stem] = erows[stem] = (0, Counter(), 0)
            continue
        mode, runs = split_runs(path, scans)
        c, e = Counter(), Counter()
        for run in runs:
            for cls, onset in classify_run(run, mode, a.threshold):
                c[cls] += 1
                e[cls] += onset
        e = +e
        key = f"{log_of(stem)} ({mode}, pooled)"
        for r, p, cnt in ((rows, pooled, c), (erows, epooled, e)):
            r[stem] = (sum(cnt.values()), cnt, len(scans))
            n0, c0, t0 = p.get(key, (0, Counter(), 0))
            p[key] = (n0 + sum(cnt.values()), c0 + cnt, t0 + len(scans))
    if a.json:
        print(json.dumps({k: {"scans": t, "above": n, "classes": dict(c),
                              "episodes": erows.get(k, epooled.get(k))[0],
                              "episode_onsets": dict(erows.get(k, epooled.get(k))[1])}
                          for k, (n, c, t) in list(rows.items()) + list(pooled.items())}, indent=1))
        return
    print(f"Every scan with a position error > {a.threshold:g} m, by class (share of those scans):")
    print()
    table(rows, pooled, f"> {a.threshold:g} m", a.threshold)
    if not a.no_onsets:
        print()
        print(f"Episodes (consecutive scans > {a.threshold:g} m), by the class of their first scan "
              "(what the belief was doing when it left the truth):")
        print()
        table(erows, epooled, "episodes", a.threshold)


if __name__ == "__main__":
    main()
