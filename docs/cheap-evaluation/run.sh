#!/usr/bin/env bash
# The measurements of docs/cheap-evaluation.md, from the repository root. Each step can be run
# alone; the full-budget trainings come from the paper's 1D study (a coordinator study whose
# trial folders are passed to `fidelity`), or from `skate-train run --config
# configs/train/human-1d-base.toml --params PSI --seed S` directly.
set -euo pipefail
B=target/release
# needs the release binaries: cargo build --release --workspace

step=${1:-all}

# 1. The design-conditioned policy: the Base Frame policy of psi = 0.6 (a full-budget training,
#    also the ground truth at psi = 0.6) trained on 256 designs at once for 500 iterations.
if [[ $step == all || $step == conditioned ]]; then
    $B/skate-train run --config configs/train/conditioned-1d-base.toml --out runs/conditioned-1d
    cp runs/conditioned-1d/policy.safetensors policies/conditioned-1d-base.safetensors
fi

# 2. The cheap evaluation of every grid design: a fine-tune of 125 iterations (checkpoints every
#    25, so `fidelity --at` can read the shorter budgets too).
if [[ $step == all || $step == finetune ]]; then
    for psi in 0.0 0.2 0.4 0.6 0.8 1.0 1.2; do
        $B/skate-train run --config configs/train/finetune-1d-base.toml --params $psi --out runs/ft-1d/psi-$psi
    done
fi

# 3. Agreement with the full-budget trainings (FULL: their run folders).
if [[ $step == all || $step == fidelity ]]; then
    FULL=${FULL:?set FULL to the full-budget run folders}
    args=()
    for d in $FULL; do args+=(--full "$d"); done
    for psi in 0.0 0.2 0.4 0.6 0.8 1.0 1.2; do args+=(--cheap runs/ft-1d/psi-$psi); done
    $B/skate-analyze fidelity "${args[@]}" --at 50,75,100 --episodes 128 --out docs/cheap-evaluation/fidelity
fi
