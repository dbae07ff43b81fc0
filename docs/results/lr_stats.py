#!/usr/bin/env python3
"""Where the adaptive learning rate is over a slice of a run's iterations (docs/results.md,
2026-12-14, "Smaller steps late"): the share of iterations that end on the 1e-5 floor, the mean rate over an update
(`mean_learning_rate`) and the mean KL.

    python3 docs/results/lr_stats.py runs/exp/base-2000/metrics.jsonl 1000 1200
"""
import json
import statistics
import sys

path, first, last = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
with open(path) as f:
    rows = [json.loads(line) for line in f][first:last]
floor = statistics.mean(r["learning_rate"] <= 1.01e-5 for r in rows)
rate = statistics.mean(r["mean_learning_rate"] for r in rows)
kl = statistics.mean(r["kl"] for r in rows)
print(f"iterations {first + 1}-{last}: {100 * floor:.0f} % end on the floor, mean rate {rate:.1e}, mean KL {kl:.4f}")
