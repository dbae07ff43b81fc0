#!/usr/bin/env python3
"""How well a truncated training ranks designs: J at iteration k of each full-budget training
of a banked study, against the same training's final J.

    python3 docs/cheap-evaluation/truncated.py studies/paper-1d-base [--at 250,500,750,1000,1500]

Reads the banked study (coordinator.db and artifacts/, see studies/README.md): every succeeded
trial's per-iteration metrics (JSON lines, `j` is the paper's J over the window ending at that
iteration). Prints, per design, J at each iteration k and at the end, then per k the Spearman
rank correlation with the final J over all trials, the argmin of each, and the mean and spread
of J(k) - J(end). A truncated training costs k / 2000 of a full one; note that its schedules
(curricula, entropy fade, learning rate) are those of the 2000-iteration run cut at k, not a
shorter run's.
"""
import argparse
import json
import os
import sqlite3
import statistics
import sys


def ranks(xs):
    order = sorted(range(len(xs)), key=lambda i: xs[i])
    r = [0.0] * len(xs)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and xs[order[j + 1]] == xs[order[i]]:
            j += 1
        for k in range(i, j + 1):
            r[order[k]] = (i + j) / 2.0 + 1.0
        i = j + 1
    return r


def spearman(a, b):
    ra, rb = ranks(a), ranks(b)
    ma, mb = statistics.fmean(ra), statistics.fmean(rb)
    num = sum((x - ma) * (y - mb) for x, y in zip(ra, rb))
    den = (sum((x - ma) ** 2 for x in ra) * sum((y - mb) ** 2 for y in rb)) ** 0.5
    return num / den if den > 0 else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("study", help="a banked study folder (coordinator.db, artifacts/) or a coordinator's run folder (coordinator.db, coordinator.db.artifacts/)")
    ap.add_argument("--at", default="250,500,750,1000,1500", help="iterations to truncate at")
    ap.add_argument("--json", help="also write the table as JSON to this file")
    args = ap.parse_args()
    at = [int(x) for x in args.at.split(",")]
    db = sqlite3.connect(f"file:{os.path.join(args.study, 'coordinator.db')}?mode=ro", uri=True)
    rows = db.execute(
        "SELECT id, number, design_json, j, metrics_sha FROM trials WHERE state = 'succeeded' ORDER BY number"
    ).fetchall()
    trials = []
    for tid, number, design, j_final, sha in rows:
        if not sha:
            continue
        store = "artifacts" if os.path.isdir(os.path.join(args.study, "artifacts")) else "coordinator.db.artifacts"
        path = os.path.join(args.study, store, sha[:2], sha)
        if not os.path.exists(path):
            print(f"trial {tid}: metrics {sha} not banked, skipped", file=sys.stderr)
            continue
        by_it = {}
        with open(path) as f:
            for line in f:
                m = json.loads(line)
                by_it[m["iteration"]] = m["j"]
        last = max(by_it)
        if any(k not in by_it for k in at):
            print(f"trial {tid}: metrics end at iteration {last}, skipped", file=sys.stderr)
            continue
        trials.append({"trial": tid, "design": json.loads(design), "j_final": j_final,
                       "iterations": last, "j_at": {k: by_it[k] for k in at}})
    if len(trials) < 3:
        sys.exit(f"{len(trials)} finished full trainings: need at least 3 to rank")
    head = "trial  design            " + "".join(f"  J@{k:<6}" for k in at) + "  J final"
    print(head)
    for t in trials:
        d = ",".join(f"{x:.3f}" for x in t["design"])
        print(f"{t['trial']:>5}  {d:<16}  " + "".join(f"  {t['j_at'][k]:<8.2f}" for k in at) + f"  {t['j_final']:.2f}")
    final = [t["j_final"] for t in trials]
    best = min(trials, key=lambda t: t["j_final"])
    print(f"\n{len(trials)} trainings; final argmin: trial {best['trial']} design {best['design']}")
    summary = []
    for k in at:
        cheap = [t["j_at"][k] for t in trials]
        rho = spearman(cheap, final)
        arg = min(trials, key=lambda t: t["j_at"][k])
        diffs = [c - f for c, f in zip(cheap, final)]
        print(f"J@{k}: Spearman rho {rho:+.3f}, argmin trial {arg['trial']} design {arg['design']}, "
              f"bias {statistics.fmean(diffs):+.2f}, spread (sd) {statistics.pstdev(diffs):.2f}, cost {k / trials[0]['iterations']:.3f} of a full training")
        summary.append({"iteration": k, "spearman": rho, "argmin_trial": arg["trial"],
                        "bias": statistics.fmean(diffs), "spread": statistics.pstdev(diffs)})
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"trials": trials, "truncations": summary}, f, indent=2)


if __name__ == "__main__":
    main()
