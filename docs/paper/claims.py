#!/usr/bin/env python3
"""Writes docs/paper/claims.json: one object per claim of the paper, with the paper's statement,
our figure with its interval, a verdict and the command that measures it.

    python3 docs/paper/claims.py            # from the files in the repository (docs/paper/make.sh runs it)

Claims with data in the repository are computed from it: p_config from the per-axis analysis
(docs/paper/p-config/axes/axes.json), codesign_1d from the banked 1D study
(studies/paper-1d-base/export/). The others are stated here until their runs exist
(docs/paper.md, "Runs needed").
"""
import json
import os

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
STUDY = os.path.join(ROOT, "studies", "paper-1d-base", "export")
AXES = os.path.join(ROOT, "docs", "paper", "p-config", "axes", "axes.json")
HUMAN_PSI = 0.7

PAPER = {
    "p_config": "psi = 0 (P configuration, every wheel rolling along the body x-axis) leaves v_x uncontrollable (Sec. IV)",
    "codesign_1d": "BO over [-psi, psi, psi, -psi] under Base Frame Command finds a co-designed angle cheaper than the human-engineered one (Sec. V-B)",
    "dircot_codesign_vs_walking": "at 1.5 m/s the co-designed 1D angle has lower CoT than walking in almost all directions (Fig. 6 left)",
    "dircot_human_forward_only": "the human-engineered angle is cheaper than walking only in the forward direction (Fig. 6 left)",
    "hockey_stop": "World Frame Command learns a hockey stop: stopping from 2 m/s takes about half the time of the Base Frame policy (Sec. V-C)",
    "self_align_2d": "2D co-design under World Frame Command self-aligns: the body's backward direction aligns with the commanded velocity (Sec. V-D)",
    "cot_2d_vs_1d": "the 2D co-design lowers mean CoT by about 14.6 % against the 1D co-design under World Frame Command (Sec. V-D)",
    "dircot_2d_cheapest_backward": "the 2D optimum retrained under Base Frame Command is cheapest moving backward (Sec. V-D)"
}

# Claims whose runs do not exist yet: what one seed of the shipped recipes showed (2026-12-23).
PENDING = [
    {
        "id": "dircot_codesign_vs_walking",
        "paper": "at 1.5 m/s the co-designed 1D angle has lower CoT than walking in almost all directions (Fig. 6 left)",
        "ours": None,
        "value": None,
        "ci_low": None,
        "ci_high": None,
        "verdict": "pending",
        "reason": "needs psi* from the 1D study and 3 training seeds each of walking, psi = 0.7 and psi*",
        "command": "skate-analyze dircot --policy walking/s1=... --policy codesign/s1=... (3+ seeds each) --compare codesign/walking"
    },
    {
        "id": "dircot_human_forward_only",
        "paper": "the human-engineered angle is cheaper than walking only in the forward direction (Fig. 6 left)",
        "ours": "one training seed (seed 7, 2026-12-23): psi = 0.7 Base Frame cheaper than walking in 17 of 24 directions (mean CoT 2.69 against 3.05), walking cheaper backward",
        "value": 17,
        "ci_low": None,
        "ci_high": None,
        "verdict": "pending",
        "reason": "one seed points against the paper; needs 3 seeds each with per-direction bands and the policies committed",
        "command": "skate-analyze dircot --policy walking/s1=... --policy human/s1=... (3+ seeds each) --compare human/walking"
    },
    {
        "id": "hockey_stop",
        "paper": "World Frame Command learns a hockey stop: stopping from 2 m/s takes about half the time of the Base Frame policy (Sec. V-C)",
        "ours": "one training seed (seed 7, 2026-12-23), from 1.5 m/s: Base Frame stops in 0.60 s over 0.31 m, World Frame in 0.78 s over 0.43 m with about 10 deg of body yaw; from 2 m/s the Base Frame policy falls and the World Frame one does not hold 2 m/s",
        "value": 1.3,
        "ci_low": None,
        "ci_high": None,
        "verdict": "pending",
        "reason": "one seed points against the paper (World / Base stop time 1.3, no body turn); needs 3 seeds each, trained with a command range that includes 2 m/s: the first such Base Frame seed (2026-12-25) falls from 2 m/s and holds only 1.03 m/s of 1.5 commanded (docs/paper.md)",
        "command": "skate-analyze stop --speed 2 --policy base/s1=... --policy world/s1=... (3 seeds each, studies 2 and 3 of studies/paper-1d-base) --ratio world/base"
    },
    {
        "id": "self_align_2d",
        "paper": "2D co-design under World Frame Command self-aligns: the body's backward direction aligns with the commanded velocity (Sec. V-D)",
        "ours": None,
        "value": None,
        "ci_low": None,
        "ci_high": None,
        "verdict": "pending",
        "reason": "the 2D study has not been run",
        "command": "skate-analyze heading --policy ..."
    },
    {
        "id": "cot_2d_vs_1d",
        "paper": "the 2D co-design lowers mean CoT by about 14.6 % against the 1D co-design under World Frame Command (Sec. V-D)",
        "ours": None,
        "value": None,
        "ci_low": None,
        "ci_high": None,
        "verdict": "pending",
        "reason": "the 2D study has not been run",
        "command": "configs/paper/study-2d-world.toml"
    },
    {
        "id": "dircot_2d_cheapest_backward",
        "paper": "the 2D optimum retrained under Base Frame Command is cheapest moving backward (Sec. V-D)",
        "ours": None,
        "value": None,
        "ci_low": None,
        "ci_high": None,
        "verdict": "pending",
        "reason": "the 2D study has not been run",
        "command": "skate-analyze dircot --policy 2d-base=..."
    }
]


def p_config():
    r = json.load(open(AXES))
    ax = {(a["policy"], a["axis"]): a for a in r["axes"]}
    p0 = ax[("psi0", "v_x")]
    g, se = p0["gain"], p0["gain_se"]
    sk = [a for (p, axis), a in ax.items() if p != "psi0"]
    best = ax[("psi1.0", "v_x")]
    lo, hi = min(a["gain"] for a in sk), max(a["gain"] for a in sk)
    vx_sk = [a["gain"] for a in sk if a["axis"] == "v_x"]
    return {
        "id": "p_config",
        "paper": PAPER["p_config"],
        "ours": (
            f"psi = 0 trained with the Base Frame recipe (full budget): gain of achieved on commanded v_x "
            f"{g:.3f} +- {se:.3f} (each axis commanded alone over +-{p0['max_command']:g} m/s, {r['episodes']} "
            f"initial states per level); psi = 1.0 (best of the study so far): v_x gain {best['gain']:.3f} "
            f"+- {best['gain_se']:.3f}; every skating design's gains {lo:.2f}-{hi:.2f} on all three axes. The psi = 0 "
            f"policy follows neither v_y (gain {ax[('psi0', 'v_y')]['gain']:.3f}) nor yaw "
            f"({ax[('psi0', 'yaw_rate')]['gain']:.3f})."
        ),
        "metric": "v_x gain of the psi = 0 policy: least-squares slope of achieved on commanded body v_x",
        "value": round(g, 3),
        "ci_low": round(g - 1.96 * se, 3),
        "ci_high": round(g + 1.96 * se, 3),
        "verdict": "reproduced" if abs(g) + 1.96 * se < 0.1 and min(vx_sk) > 0.5 else "not reproduced",
        "reason": (
            f"v_x is not controllable by the learned psi = 0 policy (gain 0 within +-{1.96 * se:.2f}, 95 % over "
            f"initial states) while the skating designs reach {min(vx_sk):.2f}-{max(vx_sk):.2f}; one training seed "
            "per design, so the interval is over initial states, not over trainings"
        ),
        "date": "2026-12-25",
        "command": (
            "skate-analyze axes --policy psi0=studies/paper-1d-base/export/policies/trial-3.safetensors "
            "--policy psi1.0=studies/paper-1d-base/export/policies/trial-6.safetensors "
            "--policy psi0.6=studies/paper-1d-base/export/policies/trial-2.safetensors --out docs/paper/p-config/axes"
        ),
    }


def codesign_1d():
    study = json.load(open(os.path.join(STUDY, "study.json")))
    lb = json.load(open(os.path.join(STUDY, "leaderboard.json")))
    budget = study["config"]["trial_budget"]
    done = lb["by_observed"]
    rows = sorted(done, key=lambda e: e["design"][0])
    listing = ", ".join(f"psi = {e['design'][0]:g} J {e['j']:.2f}" for e in rows)
    conf = lb.get("confirmation")
    claim = {
        "id": "codesign_1d",
        "paper": PAPER["codesign_1d"],
        "ours": None,
        "value": None,
        "ci_low": None,
        "ci_high": None,
        "verdict": "pending",
        "reason": (
            f"the full-budget 1D study (studies/paper-1d-base) has {len(done)} of its {budget} trials finished: "
            f"{listing}; "
            + ("its confirmation has started" if conf else "no confirmation yet")
            + "; for comparison the human-engineered psi = 0.7 gave J 11.13-12.40 over five training "
            "seeds of the Base Frame recipe (2026-12-15) and 12.58 on seed 7 (2026-12-23)"
        ),
        "command": "coordinator serve + worker --url on configs/paper/study-1d-base.toml (studies/README.md)",
    }
    if lb.get("replicated") and conf and study.get("state") == "completed":
        # the confirmed best design with its interval over seeds, against the human design's J
        best = min(lb["replicated"], key=lambda d: d["mean_j"])
        claim.update({
            "ours": f"psi* = {best['design'][0]:.3f}, J {best['mean_j']:.2f} over {len(best['trial_numbers'])} seeds",
            "value": round(best["mean_j"], 3),
            "ci_low": round(best["ci_low"], 3),
            "ci_high": round(best["ci_high"], 3),
        })
    return claim


def main():
    claims = [p_config(), codesign_1d()] + PENDING
    out = os.path.join(ROOT, "docs", "paper", "claims.json")
    with open(out, "w") as f:
        json.dump(claims, f, indent=2)
        f.write("\n")
    for c in claims:
        print(f"{c['id']:28s} {c['verdict']:15s} {c.get('value')}")


if __name__ == "__main__":
    main()
