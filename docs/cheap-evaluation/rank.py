#!/usr/bin/env python3
"""How the fine-tune J ranks the grid designs against full training, from files in the
repository:

    python3 docs/cheap-evaluation/rank.py

The cheap J per design: docs/cheap-evaluation/fidelity/fidelity[-50]-cheap-runs.json (the
125- and 50-iteration fine-tunes, `docs/cheap-evaluation/run.sh finetune` and `fidelity`).
The full J: the banked 1D study's leaderboard (studies/paper-1d-base/export/leaderboard.json),
the first training seed of each grid design. Prints per budget the Spearman rho over all grid
designs and over those that skate (psi >= 0.4), the cheap J's bias there, the spread of both,
and the cheap argmin among the designs that meet the tracking requirement (0.3 m/s, 5 % falls).
"""
import json
import os

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FID = os.path.join(ROOT, "docs", "cheap-evaluation", "fidelity")
LB = os.path.join(ROOT, "studies", "paper-1d-base", "export", "leaderboard.json")


def ranks(xs):
    order = sorted(range(len(xs)), key=lambda i: xs[i])
    r = [0.0] * len(xs)
    for k, i in enumerate(order):
        r[i] = k + 1.0
    return r


def spearman(a, b):
    ra, rb = ranks(a), ranks(b)
    n = len(a)
    return 1 - 6 * sum((x - y) ** 2 for x, y in zip(ra, rb)) / (n * (n * n - 1))


def main():
    full = {}
    for e in sorted(json.load(open(LB))["by_observed"], key=lambda e: e["number"]):
        full.setdefault(round(e["design"][0], 6), e["j"])
    for name, budget in [("fidelity-cheap-runs.json", 125), ("fidelity-50-cheap-runs.json", 50)]:
        cheap = {round(r["design"][0], 6): r for r in json.load(open(os.path.join(FID, name)))}
        grid = sorted(d for d in cheap if d in full)
        skate = [d for d in grid if d >= 0.4 - 1e-9]
        rho_all = spearman([full[d] for d in grid], [cheap[d]["j"] for d in grid])
        rho_sk = spearman([full[d] for d in skate], [cheap[d]["j"] for d in skate])
        bias = [cheap[d]["j"] - full[d] for d in skate]
        spread = lambda xs: max(xs) - min(xs)
        ok = [d for d in grid if cheap[d]["lin_vel_error"] <= 0.3 and cheap[d]["fall_rate"] < 0.05]
        feasible_argmin = min(ok, key=lambda d: cheap[d]["j"]) if ok else None
        print(
            f"{budget:>3} it: {len(grid)} designs, rho {rho_all:+.2f} (all), {rho_sk:+.2f} (psi >= 0.4); "
            f"bias {min(bias):+.2f}..{max(bias):+.2f}; spread cheap {spread([cheap[d]['j'] for d in skate]):.2f} "
            f"/ full {spread([full[d] for d in skate]):.2f} (psi >= 0.4), "
            f"{spread([cheap[d]['j'] for d in grid]):.2f} / {spread([full[d] for d in grid]):.2f} (all); "
            f"full argmin {min(grid, key=lambda d: full[d])}, cheap argmin among feasible {feasible_argmin}"
        )


if __name__ == "__main__":
    main()
