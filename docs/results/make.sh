#!/usr/bin/env bash
# Reproduces docs/results.md's figures on one 2-core machine (about 1 h 15 min in all).
# Every step is deterministic (seeded); see docs/results.md for what each produced.
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo build --release -p skate-worker -p skate-trainer -p skate-analysis -p skate-coordinator --bins
B=target/release
OUT=docs/results
mkdir -p runs/results

# 1. The README's first command: the quick 1D co-design study (8 designs x 100 PPO iterations x 64 envs).
$B/skate-local --config configs/study-quick.toml
cp runs/quick-1d/report/{convergence.svg,posterior.svg,leaderboard.json} $OUT/

# 2. Trainings for the analyses: walking (400 PPO iterations x 256 envs), the human-engineered
#    design psi = 0.35 with Base and World Frame Command, and the quick study's best design
#    psi = 0.1395 (Base Frame), each 250 iterations x 256 envs.
$B/skate-train run --config configs/train/walking-base.toml --out runs/results/walking-base --iterations 400
$B/skate-train run --config configs/train/human-1d-base.toml --out runs/results/human-1d-base --iterations 250
$B/skate-train run --config configs/train/human-1d-world.toml --out runs/results/human-1d-world --iterations 250
$B/skate-train run --config configs/train/human-1d-base.toml --params 0.1395 --out runs/results/codesigned --iterations 250

# 3. The analyses.
P=runs/results
$B/skate-analyze dircot --out $OUT/dircot \
    --policy walking=$P/walking-base/policy.safetensors \
    --policy "human psi=0.35"=$P/human-1d-base/policy.safetensors \
    --policy "co-designed psi=0.14"=$P/codesigned/policy.safetensors
$B/skate-analyze stop --out $OUT/stop \
    --policy "base frame"=$P/human-1d-base/policy.safetensors \
    --policy "world frame"=$P/human-1d-world/policy.safetensors
$B/skate-analyze heading --out $OUT/heading --policy "world frame"=$P/human-1d-world/policy.safetensors
$B/skate-analyze replay --policy "co-designed psi=0.14"=$P/codesigned/policy.safetensors \
    --out $OUT/replay-codesigned.html
