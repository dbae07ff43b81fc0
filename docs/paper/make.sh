#!/usr/bin/env bash
# Regenerates the figures behind docs/paper.md and docs/paper/claims.json from files in the
# repository (the banked studies and their policies), in a few minutes on 2 cores:
#
#   docs/paper/make.sh
#
# 1. p_config: per-axis controllability of the P configuration against skating designs
#    (docs/paper/p-config/axes/);
# 2. the 1D study's report from its banked database: leaderboard (observed and GP-predicted),
#    convergence, GP posterior with its band (studies/paper-1d-base/report/), served by a
#    coordinator on a temporary copy;
# 3. J of truncated trainings against the final J (docs/cheap-evaluation/);
# 4. docs/paper/claims.json.
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo build --release -p skate-analysis -p skate-coordinator -p skate-local --bins
B=target/release
S=studies/paper-1d-base
P=$S/export/policies

$B/skate-analyze axes --policy psi0=$P/trial-3.safetensors --policy psi1.0=$P/trial-6.safetensors \
    --policy psi0.6=$P/trial-2.safetensors --out docs/paper/p-config/axes

tmp=$(mktemp -d)
trap 'kill "${pid:-}" 2>/dev/null || true; rm -rf "$tmp"' EXIT
cp $S/coordinator.db "$tmp/"
cp -r $S/artifacts "$tmp/coordinator.db.artifacts"
port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
url=http://127.0.0.1:$port
SKATE_WORKER_TOKEN=make-worker-token-0123456789 SKATE_ADMIN_TOKEN=make-admin-token-0123456789 \
    $B/coordinator serve --db "$tmp/coordinator.db" --bind 127.0.0.1:$port --public-reads \
    > "$tmp/coordinator.log" 2>&1 &
pid=$!
for _ in $(seq 100); do $B/coordinator health --url "$url" 2>/dev/null && break; sleep 0.1; done
rm -rf $S/report
$B/skate-local --report-from "$url" --study 1 --dir $S/report

python3 docs/cheap-evaluation/truncated.py $S --json docs/cheap-evaluation/truncated-paper-1d-base.json
python3 docs/paper/claims.py
