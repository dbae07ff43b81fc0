#!/usr/bin/env bash
# Reproduces the figures of docs/results.md and docs/benchmarks.md on one 2-core machine (several
# hours in all on an idle machine). Every step is deterministic (seeded) on the same kind of CPU
# (gemm picks AVX-512 or AVX2 kernels at run time; see crates/ppo/README.md); see docs/results.md
# for what each produced. Steps are dated and listed newest first.
set -euo pipefail
cd "$(dirname "$0")/../.."
cargo build --release -p skate-worker -p skate-trainer -p skate-analysis -p skate-coordinator --bins
B=target/release
OUT=docs/results
mkdir -p runs/results

# A run's config.toml lists every table, defaults included: drop one before appending a new one.
without_table() { awk -v t="[$1]" '$0 == t {skip = 1; next} /^\[/ {skip = 0} !skip' "$2"; }

# 000000000000000000000. 2026-12-22 (an AMD EPYC without AVX-512, family 25 model 1): the speed
#                        reference, MuJoCo + rsl_rl, on this host beside `skate-train bench`,
#                        three alternating rounds with and without mirror augmentation, and the
#                        physics alone on both sides (docs/benchmarks.md); then the shipped World
#                        Frame config's seed 2 again (the seed-2 run of the 2026-12-22 step with
#                        seeds 4, 2 and 3 below, same CPU kind).
cargo build --release -p skate-sim --example mjcf --example group_bench --bin sim-bench
target/release/examples/mjcf --psi 0.7 --out runs/results/skate_go1.xml
target/release/examples/mjcf --psi 0 --out runs/results/skate_go1_psi0.xml
python3 -m venv runs/mjv && runs/mjv/bin/pip install mujoco==4.2.0 rsl-rl-lib==5.5.2 torch==2.9.1
MJ="runs/mjv/bin/python crates/trainer/tools/mujoco_rsl_bench.py"
$MJ runs/results/skate_go1.xml --check | tee runs/results/mjcf-check-psi0.7.json       # standing height
$MJ runs/results/skate_go1_psi0.xml --check | tee runs/results/mjcf-check-psi0.json    # and the launches
sed 's/^symmetry_augmentation = true/symmetry_augmentation = false/' configs/train/human-1d-base.toml \
    > runs/results/base-nomirror.toml
tag() { python3 -c "import json,sys; d=json.loads(sys.stdin.readlines()[-1]); d.update($1); print(json.dumps(d))"; }
DATA=crates/trainer/tools/data/skate-vs-mujoco-rsl.jsonl
: > $DATA
for r in 1 2 3; do
    $B/skate-train bench --config configs/train/human-1d-base.toml --iterations 10 --json 2>/dev/null \
        | tag "{'side': 'skate', 'mirror': True, 'round': $r}" >> $DATA
    $MJ runs/results/skate_go1.xml --iterations 10 --json 2>/dev/null | tag "{'side': 'mujoco-rsl', 'round': $r}" >> $DATA
    $MJ runs/results/skate_go1.xml --iterations 10 --skip-mirror-logging --json 2>/dev/null \
        | tag "{'side': 'mujoco-rsl', 'round': $r}" >> $DATA
    $B/skate-train bench --config runs/results/base-nomirror.toml --iterations 10 --json 2>/dev/null \
        | tag "{'side': 'skate', 'mirror': False, 'round': $r}" >> $DATA
    $MJ runs/results/skate_go1.xml --iterations 10 --no-mirror --json 2>/dev/null | tag "{'side': 'mujoco-rsl', 'round': $r}" >> $DATA
    target/release/examples/group_bench --sizes 1 | tail -1 \
        | python3 -c "import json,sys; print(json.dumps({'side': 'rapier-group_bench', 'round': $r, 'text': sys.stdin.read().strip()}))" >> $DATA
    target/release/sim-bench --psi 0.7 --json | tag "{'side': 'rapier-sim-bench', 'psi': 0.7, 'round': $r}" >> $DATA
done
# Where rapier's physics step goes (perf from Debian's linux-perf; cpu-clock sampling).
perf record -F 2000 -g -o runs/results/sim.perf target/release/sim-bench --envs 1 --steps 3000
perf report -i runs/results/sim.perf --no-children --sort symbol > runs/results/sim-perf.txt
$B/skate-train run --config configs/train/human-1d-world.toml --seed 2 --out runs/exp25/world-fade-s2
$B/skate-analyze checkpoints --run fade-s2=runs/exp25/world-fade-s2 --out $OUT/world-ent-fade-s2-again \
    --from 1800 --episodes 256 --seed 777 --seed 778 --average 300
cp runs/exp25/world-fade-s2/summary.json $OUT/world-ent-fade-s2-again/

# 00000000000000000000. 2026-12-22 (an AMD EPYC without AVX-512, family 25 model 1): the World
#                       Frame config on shorter schedules (1300 and 1600 iterations, curricula at
#                       the same fractions of the run), the averaged policy at every checkpoint.
$B/skate-train run --config configs/train/experiments/world-1300.toml --seed 1 --out runs/exp23/world-1300-s1
$B/skate-analyze checkpoints --run w1300-s1=runs/exp23/world-1300-s1 --out $OUT/world-1300-s1 \
    --from 800 --episodes 256 --seed 777 --seed 778 --average 300
for s in 1 2; do
    $B/skate-train run --config configs/train/experiments/world-1600.toml --seed $s --out runs/exp23/world-1600-s$s
    $B/skate-analyze checkpoints --run w1600-s$s=runs/exp23/world-1600-s$s --out $OUT/world-1600-s$s \
        --from 1000 --episodes 256 --seed 777 --seed 778 --average 300
done

# 0000000000000000000. 2026-12-22 (an AMD EPYC without AVX-512, family 25 model 1): the shipped
#                      World Frame config (entropy fade included) with seeds 4, 2 and 3, their
#                      averaged policy at every checkpoint from 1200.
for s in 4 2 3; do
    $B/skate-train run --config configs/train/human-1d-world.toml --seed $s --out runs/exp22/world-fade-s$s
    $B/skate-analyze checkpoints --run fade-s$s=runs/exp22/world-fade-s$s --out $OUT/world-ent-fade-s$s \
        --from 1200 --episodes 256 --seed 777 --seed 778 --average 300
done

# 000000000000000000. 2026-12-21 (an AMD EPYC with AVX-512, family 25 model 17, the kind of the
#                     2026-12-20 to 2026-12-21 step below): the World Frame config with the entropy bonus faded out
#                     over iterations 1000 -> 1200, seeds 5 and 1, their averaged policy at
#                     every checkpoint from 1200; `skate-train bench` with the host's steal share.
$B/skate-train run --config configs/train/experiments/world-ent-fade-seed5.toml --out runs/exp21/world-ent-fade-s5
$B/skate-train run --config configs/train/experiments/world-ent-fade-seed5.toml --seed 1 --out runs/exp21/world-ent-fade-s1
for s in 5 1; do
    $B/skate-analyze checkpoints --run fade-s$s=runs/exp21/world-ent-fade-s$s --out $OUT/world-ent-fade-s$s \
        --from 1200 --episodes 256 --seed 777 --seed 778 --average 300
done
$B/skate-train bench --config configs/train/human-1d-base.toml --iterations 20

# 00000000000000000. 2026-12-21 (an AMD EPYC without AVX-512, family 25 model 1): the World Frame
#                    config's default seed trained to 2400 iterations (its first 2000 are the
#                    shipped run), its averaged policy at every checkpoint from 1400; World
#                    seed 4 to 1000 iterations against the 2026-12-20 run below (another CPU,
#                    another draw); `skate-train bench` on the same host.
$B/skate-train run --config configs/train/human-1d-world.toml --seed 1 --iterations 2400 --out runs/exp20/world-s1-2400
$B/skate-analyze checkpoints --run world-s1=runs/exp20/world-s1-2400 --out $OUT/world-s1-2400 \
    --from 1400 --episodes 256 --seed 777 --seed 778 --average 300
$B/skate-train run --config configs/train/human-1d-world.toml --seed 4 --iterations 1000 --out runs/exp20/world-s4-1000
$B/skate-analyze checkpoints --run world-s4=runs/exp20/world-s4-1000 --out runs/analysis/world-s4-1000 \
    --from 1000 --episodes 256 --seed 777 --seed 778 --average 300
$B/skate-train bench --config configs/train/human-1d-base.toml --iterations 20

# 0000000000000000. 2026-12-20 to 2026-12-21: the shipped configs alone on both threads, and how
#                   many env steps and seconds each needs to meet the three tracking targets (checkpoints
#                   --average: what [averaging] would have shipped had the run stopped there;
#                   512 test episodes per checkpoint). Base Frame seed 1 (J must be
#                   12.397361685666954), World Frame seeds 4 and 5 (J 13.4912..., 14.2912...),
#                   walking seed 1; then `skate-train bench` on the same machine.
$B/skate-train run --config configs/train/human-1d-base.toml --out runs/exp18/base-shipped
for s in 4 5; do $B/skate-train run --config configs/train/human-1d-world.toml --seed $s --out runs/exp18/world-s$s; done
$B/skate-train run --config configs/train/walking-base.toml --out runs/exp18/walking
for r in base-shipped world-s4 world-s5 walking; do
    for s in 777 778; do $B/skate-train eval --policy runs/exp18/$r/policy.safetensors --seed $s; done
done
$B/skate-train eval --policy runs/exp18/base-shipped/policy.safetensors --seed 777   # the breakdown
$B/skate-analyze checkpoints --run base-s1=runs/exp18/base-shipped --out runs/analysis/reached-base-s1 \
    --from 1000 --episodes 256 --seed 777 --seed 778 --average 300
$B/skate-analyze checkpoints --run world-s4=runs/exp18/world-s4 --out $OUT/reached-world-s4 \
    --from 1000 --episodes 256 --seed 777 --seed 778 --average 300
$B/skate-analyze checkpoints --run walking=runs/exp18/walking --out $OUT/reached-walking \
    --from 500 --episodes 256 --seed 777 --seed 778
$B/skate-train bench --config configs/train/human-1d-base.toml --iterations 20
# the update with and without gemm's AVX-512 kernels (x86-v4 off in crates/nn/Cargo.toml, built apart)
cargo run --release -p skate-ppo --bin ppo-bench
sed -i 's/, features = \["x86-v4"\]//' crates/nn/Cargo.toml
CARGO_TARGET_DIR=/tmp/tgt-v3 cargo run --release -p skate-ppo --bin ppo-bench
git checkout crates/nn/Cargo.toml

# 000000000000000. 2026-12-15: eq. 5c's yaw-weight thresholds widened to 0.5 / 1.0 under World
#                  Frame Command, on the 2026-12-13 World recipe (1500 iterations) and on the
#                  Base Frame recipe (2000, [averaging]; seeds 1-3), every test figure over
#                  512 episodes; the sampled-action diagnostic; the shipped Base Frame config
#                  alone on both threads (the wall time; J must be 12.397361685666954).
for c in world-k-0.5-1.0 world-push-all-sharp-k-avg world-push-all-sharp-k-avg-seed2 world-push-all-sharp-k-avg-seed3; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/exp17/$c
done
eval2() { for s in 777 778; do $B/skate-train eval --policy $1 --seed $s "${@:2}"; done; }
eval2 runs/exp17/world-k-0.5-1.0/policy.safetensors
eval2 runs/exp17/world-k-0.5-1.0/checkpoints/iter_001400.safetensors
$B/skate-train average --run runs/exp17/world-k-0.5-1.0 --from 1200 --to 1500 --out runs/exp17/world-k-avg1200.safetensors
eval2 runs/exp17/world-k-avg1200.safetensors
eval2 runs/exp17/world-push-all-sharp-k-avg-seed3/policy.safetensors   # seed 3: the shipped policy only
for r in world-push-all-sharp-k-avg world-push-all-sharp-k-avg-seed2; do
    eval2 runs/exp17/$r/policy.safetensors
    for k in 1700 1800 1900 2000; do eval2 runs/exp17/$r/checkpoints/iter_00$k.safetensors; done
done
eval2 runs/exp17/world-push-all-sharp-k-avg/policy.safetensors --sample-actions   # seed 1 only
$B/skate-train eval --policy runs/exp17/world-push-all-sharp-k-avg/policy.safetensors --seed 777   # the breakdown
$B/skate-train run --config configs/train/human-1d-base.toml --out runs/exp17/shipped
# the side-by-side timing (3-9 % less time): the shipped Base Frame config at 60 iterations on one
# thread, the build before the faster one (bec77c2) and this one at once, two rounds; compare the
# sums of collect_seconds + update_seconds over iterations 3-60 of the two metrics.jsonl
git worktree add -f /tmp/skate-old bec77c2 && (cd /tmp/skate-old && CARGO_TARGET_DIR=/tmp/skate-old/target cargo build --release -p skate-trainer -p skate-analysis -p skate-bo -p skate-sim --bins)
sed 's/^seed = 1$/seed = 1\nthreads = 1/; s/^iterations = 2000/iterations = 60/; s/^symmetry_augmentation = true/symmetry_augmentation = true\nthreads = 1/' configs/train/human-1d-base.toml \
    | without_table averaging /dev/stdin > runs/exp17/ab.toml
for round in 1 2; do
    /tmp/skate-old/target/release/skate-train run --config runs/exp17/ab.toml --out runs/exp17/ab-old-$round &
    $B/skate-train run --config runs/exp17/ab.toml --out runs/exp17/ab-new-$round &
    wait
done
# sim-bench, old and new alternating three times each, and the instruction counts
cargo build --release -p skate-sim --bin sim-bench
for i in 1 2 3; do /tmp/skate-old/target/release/sim-bench --envs 256; $B/sim-bench --envs 256; done
valgrind --tool=callgrind --callgrind-out-file=/dev/null /tmp/skate-old/target/release/sim-bench --envs 1 --steps 100
valgrind --tool=callgrind --callgrind-out-file=/dev/null $B/sim-bench --envs 1 --steps 100

# 00000000000000. 2026-12-15: push-all-sharp trained straight to 2000 iterations with a
#                 checkpoint every 10: seed 3 (averaged afterwards over several windows), the
#                 same recipe under World Frame Command, and seeds 4 and 5 with [averaging] on
#                 (policy.safetensors is the mean actor of checkpoints 1700-2000). Two at a
#                 time, one thread each; every test figure over 512 episodes.
for c in push-all-sharp-2000-seed3 world-push-all-sharp-2000 push-all-sharp-avg-seed4 push-all-sharp-avg-seed5; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/exp16/$c
done
avg_eval() { # RUN FROM: the average of checkpoints FROM..=2000 on the two test seeds
    $B/skate-train average --run $1 --from $2 --to 2000 --out $1/avg-$2-2000.safetensors
    for s in 777 778; do $B/skate-train eval --policy $1/avg-$2-2000.safetensors --seed $s; done
}
for k in 1500 1800 1900 2000; do
    for s in 777 778; do $B/skate-train eval --policy runs/exp16/push-all-sharp-2000-seed3/checkpoints/iter_00$k.safetensors --seed $s; done
done
for from in 1700 1800 1900; do avg_eval runs/exp16/push-all-sharp-2000-seed3 $from; done
for k in 1500 2000; do
    for s in 777 778; do $B/skate-train eval --policy runs/exp16/world-push-all-sharp-2000/checkpoints/iter_00$k.safetensors --seed $s; done
done
avg_eval runs/exp16/world-push-all-sharp-2000 1700
# the average of every 100th checkpoint only, as the 2026-12-15 averaging step below averaged seeds 1 and 2
rm -rf runs/exp16/seed3-x4 && mkdir -p runs/exp16/seed3-x4/checkpoints
cp runs/exp16/push-all-sharp-2000-seed3/checkpoints/iter_00{17,18,19,20}00.safetensors runs/exp16/seed3-x4/checkpoints/
$B/skate-train average --run runs/exp16/seed3-x4 --from 1700 --to 2000
for s in 777 778; do $B/skate-train eval --policy runs/exp16/seed3-x4/policy-averaged.safetensors --seed $s; done
# the shipped config itself, seed 1, alone on both threads (the wall time)
$B/skate-train run --config configs/train/human-1d-base.toml --out runs/exp16/shipped
for s in 777 778; do $B/skate-train eval --policy runs/exp16/shipped/policy.safetensors --seed $s; done
for c in push-all-sharp-avg-seed4 push-all-sharp-avg-seed5; do
    for s in 777 778; do $B/skate-train eval --policy runs/exp16/$c/policy.safetensors --seed $s; done
    for s in 777 778; do $B/skate-train eval --policy runs/exp16/$c/checkpoints/iter_002000.safetensors --seed $s; done
done

# 0000000000000. 2026-12-15: the shipped recipe with a checkpoint every 10 iterations (two seeds,
#                the same runs as the 2026-12-14 base-2000 step's to 1500), the actors of the last 50 /
#                100 / 200 iterations before 1300, 1400 and 1500 averaged, each policy on 512
#                test episodes; and random pushes for the whole run (push-all, two seeds).
#                Two at a time, one thread each.
for c in avg avg-seed2 push-all push-all-seed2; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/exp15/$c --iterations 1500
done
for c in avg avg-seed2; do
    for end in 1300 1400 1500; do
        for s in 777 778; do $B/skate-train eval --policy runs/exp15/$c/checkpoints/iter_00$end.safetensors --seed $s; done
        for w in 50 100 200; do
            $B/skate-train average --run runs/exp15/$c --from $((end - w + 10)) --to $end --out runs/exp15/$c/avg-$end-$w.safetensors
            for s in 777 778; do $B/skate-train eval --policy runs/exp15/$c/avg-$end-$w.safetensors --seed $s; done
        done
    done
done
for c in push-all push-all-seed2; do
    for k in 1300 1400 1500; do
        for s in 777 778; do $B/skate-train eval --policy runs/exp15/$c/checkpoints/iter_00$k.safetensors --seed $s; done
    done
done
# Resumes from iteration 1000 with the tracking kernel narrowed to 0.2 instead of 0.3: of avg with
# the hardest pushes of the 2026-12-15 push step below (pushf-sharp), and of push-all (push-all-sharp).
for c in pushf-sharp pushf-sharp-seed2 push-all-sharp push-all-sharp-seed2; do
    case $c in
        pushf-sharp*) src=runs/exp15/avg${c#pushf-sharp} ;;
        *) src=runs/exp15/push-all${c#push-all-sharp} ;;
    esac
    d=runs/exp15/$c
    rm -rf $d && mkdir -p $d/checkpoints
    cp $src/checkpoints/iter_001000.* $d/checkpoints/
    head -n 1000 $src/metrics.jsonl > $d/metrics.jsonl
    if [[ $c == pushf-sharp* ]]; then
        { without_table push $src/config.toml | without_table tracking_curriculum /dev/stdin
          printf '\n[tracking_curriculum]\nstart = 1000\niterations = 200\nend = 0.2\n\n[push]\nstart = 1000\ninterval_steps = 100\nmax_vel = 1.0\n'; } > $d/config.toml
    else
        { without_table tracking_curriculum $src/config.toml
          printf '\n[tracking_curriculum]\nstart = 1000\niterations = 200\nend = 0.2\n'; } > $d/config.toml
    fi
    $B/skate-train resume --run $d --iterations 1500
    for k in 1300 1400 1500; do
        for s in 777 778; do $B/skate-train eval --policy $d/checkpoints/iter_00$k.safetensors --seed $s; done
    done
done
# push-all-sharp trained on to 2000 iterations (seed 2 on two threads), and the average of the
# last four checkpoints.
rm -rf runs/exp15/push-all-sharp-2000 && cp -r runs/exp15/push-all-sharp runs/exp15/push-all-sharp-2000
$B/skate-train resume --run runs/exp15/push-all-sharp-2000 --iterations 2000
rm -rf runs/exp15/push-all-sharp-seed2-2000 && cp -r runs/exp15/push-all-sharp-seed2 runs/exp15/push-all-sharp-seed2-2000
sed -i 's/^threads = 1$/threads = 2/' runs/exp15/push-all-sharp-seed2-2000/config.toml
$B/skate-train resume --run runs/exp15/push-all-sharp-seed2-2000 --iterations 2000
$B/skate-train average --run runs/exp15/push-all-sharp-seed2-2000 --from 1700 --to 2000 --out runs/exp15/push-all-sharp-seed2-2000/avg-1700-2000.safetensors
for s in 777 778; do $B/skate-train eval --policy runs/exp15/push-all-sharp-seed2-2000/avg-1700-2000.safetensors --seed $s; done
for k in 1800 1900 2000; do
    for s in 777 778; do $B/skate-train eval --policy runs/exp15/push-all-sharp-2000/checkpoints/iter_00$k.safetensors --seed $s; done
done
$B/skate-train average --run runs/exp15/push-all-sharp-2000 --from 1700 --to 2000 --out runs/exp15/push-all-sharp-2000/avg-1700-2000.safetensors
for s in 777 778; do $B/skate-train eval --policy runs/exp15/push-all-sharp-2000/avg-1700-2000.safetensors --seed $s; done
for c in pushf-sharp pushf-sharp-seed2; do
    for k in 1300 1400 1500; do
        $B/skate-train average --run runs/exp15/$c --from $((k - 190)) --to $k --out runs/exp15/$c/avg-$k-200.safetensors
        for s in 777 778; do $B/skate-train eval --policy runs/exp15/$c/avg-$k-200.safetensors --seed $s; done
    done
done

# 00000000000. 2026-12-14: the shipped recipe to 1500 iterations (two seeds; base-2000 with
#              --iterations 1500, the same run up to there), the KL target and floor faded over
#              1200-1500 as a resume from iteration 1200, and checkpoint selection over the
#              last four checkpoints. Two at a time, one thread each. Every test figure over
#              512 episodes; selection on its own held-out seed.
for c in base-2000 base-2000-seed2; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/exp13/$c --iterations 1500
done
for c in kl-fade kl-fade-seed2; do
    src=runs/exp13/base-2000$( [[ $c == *seed2 ]] && echo -seed2 )
    rm -rf runs/exp13/$c && mkdir -p runs/exp13/$c/checkpoints
    cp $src/checkpoints/iter_000{1,2,3,4,5,6,7,8,9}00.* $src/checkpoints/iter_001{0,1,2}00.* runs/exp13/$c/checkpoints/
    head -n 1200 $src/metrics.jsonl > runs/exp13/$c/metrics.jsonl
    { without_table kl_curriculum $src/config.toml; printf '\n[kl_curriculum]\nstart = 1200\niterations = 300\nend = 0.2\n'; } > runs/exp13/$c/config.toml
    $B/skate-train resume --run runs/exp13/$c --iterations 1500
    for s in 777 778; do $B/skate-train eval --policy runs/exp13/$c/checkpoints/iter_001500.safetensors --seed $s; done
done
for c in base-2000 base-2000-seed2; do
    $B/skate-train eval --policy runs/exp13/$c/checkpoints/iter_001500.safetensors --seed 777
    $B/skate-train select --run runs/exp13/$c --checkpoints 4
    python3 $OUT/lr_stats.py runs/exp13/$c/metrics.jsonl 1000 1200
done
for c in base-2000 base-2000-seed2 kl-fade kl-fade-seed2; do
    python3 $OUT/lr_stats.py runs/exp13/$c/metrics.jsonl 1400 1500
done

# 000000000000. 2026-12-15 (after the 2026-12-14 step above, whose runs it resumes): random pushes from
#               iteration 1000 on ([push]): 0.5 and 1 m/s every 250 steps on average, 1 m/s every
#               100; each as a resume of that step's base-2000 runs (runs/exp13) from iteration 1000
#               (two at a time, one thread each); test figures over 512 episodes, and the last
#               four checkpoints on selection's held-out seed.
for c in push push-seed2 push1 push1-seed2 push1f push1f-seed2; do
    src=runs/exp13/base-2000$( [[ $c == *seed2 ]] && echo -seed2 )
    rm -rf runs/exp14/$c && mkdir -p runs/exp14/$c/checkpoints
    cp $src/checkpoints/iter_001000.* runs/exp14/$c/checkpoints/
    head -n 1000 $src/metrics.jsonl > runs/exp14/$c/metrics.jsonl
    v=$( [[ $c == push1* ]] && echo 1.0 || echo 0.5 )
    n=$( [[ $c == push1f* ]] && echo 100 || echo 250 )
    { without_table push $src/config.toml; printf '\n[push]\nstart = 1000\ninterval_steps = %s\nmax_vel = %s\n' $n $v; } > runs/exp14/$c/config.toml
    $B/skate-train resume --run runs/exp14/$c --iterations 1500
    for s in 777 778; do $B/skate-train eval --policy runs/exp14/$c/checkpoints/iter_001500.safetensors --seed $s; done
    $B/skate-train select --run runs/exp14/$c --checkpoints 4
done

# The hardest pushes switched off for the last 100 or 200 iterations: resumes of push1f from
# its iteration-1400 / 1300 checkpoint with interval_steps = 0.
for c in push1f push1f-seed2; do
    for k in 1400 1300; do
        d=runs/exp14/${c/push1f/push1f-off$k}
        rm -rf $d && mkdir -p $d/checkpoints
        cp runs/exp14/$c/checkpoints/iter_00$k.* $d/checkpoints/
        head -n $k runs/exp14/$c/metrics.jsonl > $d/metrics.jsonl
        { without_table push runs/exp14/$c/config.toml; printf '\n[push]\nstart = 1000\ninterval_steps = 0\n'; } > $d/config.toml
        $B/skate-train resume --run $d --iterations 1500
        for s in 777 778; do $B/skate-train eval --policy $d/checkpoints/iter_001500.safetensors --seed $s; done
    done
done

# 0000000000. 2026-12-14: the shipped Base Frame recipe to 2000 iterations (two seeds); the
#             entropy bonus faded, a dearer fall, a stronger roll/pitch-rate penalty and a command every 2 s, each as a resume of those runs from their
#             iteration-1000 checkpoints (a copy of the run folder cut back to iteration 1000,
#             config.toml changed to the experiment config's; see docs/results.md). Two at a
#             time, one thread each. Every figure over 512 episodes.
for c in base-2000 base-2000-seed2; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/exp/$c
done
for c in ent-fade ent-fade-seed2 term20 term20-seed2 angvel4 angvel4-seed2 resample100 resample100-seed2; do
    src=runs/exp/base-2000$( [[ $c == *seed2 ]] && echo -seed2 )
    rm -rf runs/exp/$c && mkdir -p runs/exp/$c/checkpoints
    cp $src/checkpoints/iter_000{1,2,3,4,5,6,7,8,9}00.* $src/checkpoints/iter_001000.* runs/exp/$c/checkpoints/
    head -n 1000 $src/metrics.jsonl > runs/exp/$c/metrics.jsonl
    # the experiment's settings over the run's own config.toml
    case $c in
        ent-fade*) sed -e 's/^iterations = 2000/iterations = 1800/' \
                       -e 's/^\[tracking_curriculum\]/[entropy_curriculum]\nstart = 1000\niterations = 200\nend = 0.0\n\n[tracking_curriculum]/' \
                       $src/config.toml > runs/exp/$c/config.toml ;;
        term20*) sed -e 's/^iterations = 2000/iterations = 1500/' -e 's/^termination = -10.0/termination = -20.0/' \
                     $src/config.toml > runs/exp/$c/config.toml ;;
        angvel4*) sed -e 's/^iterations = 2000/iterations = 1500/' -e 's/^ang_vel_xy = -0.05$/ang_vel_xy = -0.2/' \
                      $src/config.toml > runs/exp/$c/config.toml ;;
        resample100*) sed -e 's/^iterations = 2000/iterations = 1500/' -e 's/^resample_steps = 200$/resample_steps = 100/' \
                          $src/config.toml > runs/exp/$c/config.toml ;;
    esac
    $B/skate-train resume --run runs/exp/$c
done
for c in base-2000 base-2000-seed2 ent-fade ent-fade-seed2 term20 term20-seed2 angvel4 angvel4-seed2; do
    for p in runs/exp/$c/checkpoints/iter_001[5-9]00.safetensors runs/exp/$c/policy.safetensors; do
        for s in 777 778; do $B/skate-train eval --policy $p --seed $s; done
    done
done
for c in resample100 resample100-seed2; do   # evaluated on the 4 s commands of the others
    for s in 777 778; do $B/skate-train eval --policy runs/exp/$c/policy.safetensors --seed $s --resample-steps 200; done
done
$B/skate-train eval --policy runs/exp/base-2000-seed2/checkpoints/iter_001800.safetensors --seed 777 --steps 60 --episodes 1024
$B/skate-analyze --threads 2 checkpoints --every 2 --episodes 128 --out $OUT/long \
    --run "shipped recipe"=runs/exp/base-2000 --run "shipped recipe, seed 2"=runs/exp/base-2000-seed2 \
    --run "entropy faded"=runs/exp/ent-fade --run "entropy faded, seed 2"=runs/exp/ent-fade-seed2

# 000000000. 2026-12-14: the tracking kernel narrowed late (tracking_curriculum) on the
#            1200-iteration schedule and on the shipped one (to 0.5 and 0.3 of sigma, two
#            seeds); the shipped config (now with it) on seed 3, alone on both threads, for the
#            wall clock. Two at a time, one thread each, but the last.
for c in base-1200 base-1200-sharpen base-sharpen base-sharpen-seed2 base-sharpen-0.3 base-sharpen-0.3-seed2 base-sharpen-0.2 sharpen-0.2-seed3 world-sharpen-0.3; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/exp/$c
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --episodes 64 --steps 1000 --seed 777
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --script $OUT/forward-script.toml
done
$B/skate-train run --config configs/train/human-1d-base.toml --out runs/exp/shipped-seed3 --seed 3
$B/skate-train eval --policy runs/exp/shipped-seed3/policy.safetensors --episodes 64 --steps 1000 --seed 777
$B/skate-train eval --policy runs/exp/shipped-seed3/policy.safetensors --script $OUT/forward-script.toml
for c in base-sharpen-0.3 base-sharpen-0.3-seed2 shipped-seed3 base-sharpen base-1200; do
    for s in 777 778; do
        $B/skate-train eval --policy runs/exp/$c/policy.safetensors --episodes 256 --steps 1000 --seed $s
    done
done
$B/skate-analyze --threads 2 checkpoints --every 2 --out $OUT/sharpen \
    --run "sigma 1 -> 0.5"=runs/exp/base-sharpen --run "sigma 1 -> 0.5, seed 2"=runs/exp/base-sharpen-seed2 \
    --run "sigma 1 -> 0.3"=runs/exp/base-sharpen-0.3 --run "sigma 1 -> 0.3, seed 2"=runs/exp/base-sharpen-0.3-seed2

# 00000000. 2026-12-14: the shipped Base Frame recipe on wheel angles 0.5, 0.7 (two seeds) and
#           0.9 rad, and the World Frame config at 0.7 (now the human-engineered design). Two or
#           three at a time, one thread each.
for c in psi-0.5 psi-0.7 psi-0.7-seed2 psi-0.9 world-psi-0.7; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/exp/$c
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --episodes 64 --steps 1000 --seed 777
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --script $OUT/forward-script.toml
done
# (seed 3 ran as the then-shipped human-1d-base.toml, on both threads)
$B/skate-train run --config configs/train/experiments/psi-0.7.toml --out runs/exp/psi-0.7-seed3 --seed 3
$B/skate-train eval --policy runs/exp/psi-0.7-seed3/policy.safetensors --episodes 64 --steps 1000 --seed 777
$B/skate-train eval --policy runs/exp/psi-0.7-seed3/policy.safetensors --script $OUT/forward-script.toml
$B/skate-analyze --threads 2 checkpoints --every 2 --out $OUT/psi \
    --run "psi 0.5 rad"=runs/exp/psi-0.5 --run "psi 0.7 rad"=runs/exp/psi-0.7 \
    --run "psi 0.7 rad, seed 2"=runs/exp/psi-0.7-seed2 --run "psi 0.9 rad"=runs/exp/psi-0.9

# 0000000. 2026-12-14: mirror-symmetry augmentation on the Base Frame and walking recipes; a
#          quarter of the entropy bonus, a command every 2 s in training, a kernel twice as
#          wide (stopped at iteration 1000: evaluate its iteration-800 and -1000 checkpoints);
#          the World Frame config with the mirror. Two or three at a time, one thread each.
for c in base-symmetry walking-symmetry base-entropy-0.0025 base-resample-100 world-symmetry; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/exp/$c
done
$B/skate-train run --config configs/train/experiments/base-sigma-2.0.toml --out runs/exp/base-sigma-2.0 --iterations 1000
for c in base-symmetry walking-symmetry base-entropy-0.0025 world-symmetry; do
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --episodes 64 --steps 1000 --seed 777
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --script $OUT/forward-script.toml
done
$B/skate-train eval --policy runs/exp/base-resample-100/policy.safetensors --episodes 64 --steps 1000 --seed 777 --resample-steps 200
$B/skate-train eval --policy runs/exp/world-symmetry/checkpoints/iter_000800.safetensors --episodes 64 --steps 1000 --seed 777
for i in 000800 001000; do
    $B/skate-train eval --policy runs/exp/base-sigma-2.0/checkpoints/iter_$i.safetensors --episodes 64 --steps 1000 --seed 777
done
$B/skate-analyze --threads 1 checkpoints --every 2 --out $OUT/symmetry \
    --run "Base Frame, mirror augmentation"=runs/exp/base-symmetry \
    --run "walking, mirror augmentation"=runs/exp/walking-symmetry

# 000000. 2026-12-14: the shipped Base recipe at twice the budget, as 3000 iterations of 256
#         environments (resumed from 1500) and as 1500 iterations of 512; both narrow tracking
#         kernels at 256 and 512 environments; every second checkpoint evaluated
#         deterministically. Two at a time, one thread each.
$B/skate-train run --config configs/train/experiments/base-budget-3000.toml --out runs/exp/base-budget-3000
$B/skate-train resume --run runs/exp/base-budget-3000 --iterations 3000
for c in base-envs-512 fine-kernels fine-kernels-512; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/exp/$c
done
for c in base-budget-3000 base-envs-512 fine-kernels fine-kernels-512; do
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --episodes 64 --steps 1000 --seed 777
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --script $OUT/forward-script.toml
done
$B/skate-analyze --threads 1 checkpoints --every 2 --out $OUT/budget \
    --run "256 envs x 3000 iterations"=runs/exp/base-budget-3000 \
    --run "512 envs x 1500 iterations"=runs/exp/base-envs-512 \
    --run "both narrow kernels, 256 envs"=runs/exp/fine-kernels \
    --run "both narrow kernels, 512 envs"=runs/exp/fine-kernels-512

# 00000. 2026-12-14: a second, narrow tracking kernel on the Base Frame recipe and on walking, and
#        walking with the 0.4 s clock and the dearer fall on seeds 2 and 3; two at a time, one
#        thread each.
for c in fine-kernel walking-fine-kernel walking-clock-0.4-term10-seed2 walking-clock-0.4-term10-seed3; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/exp/$c
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --episodes 64 --steps 1000 --seed 777
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --script $OUT/forward-script.toml
done
$B/skate-analyze curves --out $OUT/training-fine \
    --run "base, narrow kernel added"=runs/exp/fine-kernel \
    --run "walking, 0.4 s clock, fall -10, narrow kernel added"=runs/exp/walking-fine-kernel \
    --run "walking, 0.4 s clock, fall -10, seed 2"=runs/exp/walking-clock-0.4-term10-seed2 \
    --run "walking, 0.4 s clock, fall -10, seed 3"=runs/exp/walking-clock-0.4-term10-seed3

# 0000. 2026-12-14: a dearer fall with the 0.4 s clock (now the shipped Base Frame recipe), its
#       neighbours, and the World Frame config on the same recipe; two at a time, one thread each.
for c in clock-0.4-term10 clock-0.4-term10-seed2 clock-0.4-term10-seed3 clock-0.4-term10-kl02 \
         clock-0.35-term10 clock-0.45-gait-fade world-clock-0.4-term10 walking-clock-0.4-term10; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/exp/$c
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --episodes 64 --steps 1000 --seed 777
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --script $OUT/forward-script.toml
done
$B/skate-analyze curves --out $OUT/training-term \
    --run "base, 0.4 s clock, fall -10 (shipped)"=runs/exp/clock-0.4-term10 \
    --run "base, shipped recipe, seed 2"=runs/exp/clock-0.4-term10-seed2 \
    --run "base, 0.45 s clock, fall -2"=runs/exp/clock-0.45-gait-fade \
    --run "base, 0.35 s clock, fall -10"=runs/exp/clock-0.35-term10 \
    --run "base, shipped recipe, desired KL 0.02"=runs/exp/clock-0.4-term10-kl02 \
    --run "world, base recipe"=runs/exp/world-clock-0.4-term10

# 000. 2026-12-13: the 0.5 s gait clock and the faded gait prior (now in the shipped configs),
#      two at a time with one thread each, and the tracking floor.
for c in clock-0.5-gait-fade gait-fade-seed2 gait-fade-gamma995 clock-0.4-gait-fade \
         human-1d-world-clock-0.5 human-1d-world-clock-0.5-seed2 walking-clock-0.5; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/exp/$c
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --episodes 64 --steps 1000 --seed 777
    $B/skate-train eval --policy runs/exp/$c/policy.safetensors --script $OUT/forward-script.toml
done
$B/skate-train eval --policy runs/exp/gait-fade-seed2/policy.safetensors --script $OUT/accel-script.toml
$B/skate-train floor --config configs/train/human-1d-base.toml
$B/skate-analyze curves --out $OUT/training-clock \
    --run "base, 0.5 s clock, fade (shipped)"=runs/exp/clock-0.5-gait-fade \
    --run "base, fade, seed 2"=runs/exp/gait-fade-seed2 \
    --run "base, 0.4 s clock, fade"=runs/exp/clock-0.4-gait-fade \
    --run "world, 0.5 s clock (shipped)"=runs/exp/human-1d-world-clock-0.5 \
    --run "walking, 0.5 s clock (shipped)"=runs/exp/walking-clock-0.5

# 00. 2026-12-13: the wider tracking kernel (tracking_sigma = 1.0, now in the shipped Base Frame
#     and walking configs) on the human-engineered design, World Frame and walking (one thread
#     each, two at a time).
for c in sigma-1.0 sigma-0.5; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/exp/$c
done
$B/skate-train eval --policy runs/exp/sigma-1.0/policy.safetensors --episodes 128 --steps 1000 --seed 777
$B/skate-train eval --policy runs/exp/sigma-0.5/policy.safetensors --episodes 32 --steps 1000
$B/skate-train eval --policy runs/exp/sigma-1.0/policy.safetensors --script $OUT/forward-script.toml
for c in human-1d-world walking-base; do
    $B/skate-train run --config configs/train/experiments/$c-sigma1.toml --out runs/exp/$c-sigma1
    $B/skate-train eval --policy runs/exp/$c-sigma1/policy.safetensors --episodes 32 --steps 1000
done
$B/skate-analyze curves --out $OUT/training-sigma \
    --run "psi=0.35 base, sigma 1.0"=runs/exp/sigma-1.0 \
    --run "psi=0.35 base, sigma 0.5"=runs/exp/sigma-0.5 \
    --run "psi=0.35 world, sigma 1.0"=runs/exp/human-1d-world-sigma1 \
    --run "walking base, sigma 1.0"=runs/exp/walking-base-sigma1

# 0. 2026-12-13: full-budget trainings with the trot recipe (tracking_sigma 0.25; about 17 min
#    each on that day's idle machine), as in docs/results.md's trot-recipe section.
for c in human-1d-base human-1d-world walking-base; do
    cfg=configs/train/experiments/$c-sigma0.25.toml
    [ -f $cfg ] || cfg=configs/train/$c.toml
    $B/skate-train run --config $cfg --out runs/results/full-$c
    $B/skate-train eval --policy runs/results/full-$c/policy.safetensors --episodes 32 --steps 1000
done
$B/skate-train eval --policy runs/results/full-human-1d-base/policy.safetensors --script $OUT/forward-script.toml
for c in trot-LA swing-LB; do
    $B/skate-train run --config configs/train/experiments/$c.toml --out runs/results/$c
done
$B/skate-analyze curves --out $OUT/training \
    --run "psi=0.35 base"=runs/results/full-human-1d-base \
    --run "psi=0.35 world"=runs/results/full-human-1d-world \
    --run "walking base"=runs/results/full-walking-base \
    --run "LA (4x2 solver)"=runs/results/trot-LA \
    --run "LB (4x2, swing reward)"=runs/results/swing-LB
$B/skate-analyze dircot --out $OUT/training-dircot \
    --policy "human psi=0.35, trot recipe (1500 it)"=runs/results/full-human-1d-base/policy.safetensors \
    --policy "walking, trot recipe (1500 it)"=runs/results/full-walking-base/policy.safetensors
$B/skate-analyze replay --policy "human psi=0.35, trot recipe (1500 it)"=runs/results/full-human-1d-base/policy.safetensors \
    --out $OUT/replay-human-trot.html

# 1. 2026-12-13: the README's first command as it was then: the quick 1D co-design study (8
#    designs x 100 PPO iterations x 64 envs; the study config has changed since).
$B/skate-local --config configs/study-quick.toml
cp runs/quick-1d/report/{convergence.svg,posterior.svg,leaderboard.json} $OUT/

# 2. 2026-12-13: trainings for the analyses: walking (400 PPO iterations x 256 envs) and the
#    human-engineered design psi = 0.35 with Base and World Frame Command (250 x 256 each);
#    the quick study's best (trial 8, psi = 0.14) and its trial 2 (psi = 0.34) policies come
#    from the study's coordinator.
$B/skate-train run --config configs/train/walking-base.toml --out runs/results/walking-base --iterations 400
$B/skate-train run --config configs/train/human-1d-base.toml --out runs/results/human-1d-base --iterations 250
$B/skate-train run --config configs/train/human-1d-world.toml --out runs/results/human-1d-world --iterations 250
$B/coordinator serve --db runs/quick-1d/coordinator.db --bind 127.0.0.1:18600 --no-auth &
COORD=$!
sleep 2
mkdir -p runs/results/quick
for t in 8 2; do
    $B/coordinator download $t --out runs/results/quick/trial-$t.safetensors --url http://127.0.0.1:18600
done
kill $COORD

# 3. 2026-12-13: the analyses on those policies (which stand rather than skate).
P=runs/results
$B/skate-analyze dircot --out $OUT/dircot \
    --policy "walking (400 it)"=$P/walking-base/policy.safetensors \
    --policy "human psi=0.35 (250 it)"=$P/human-1d-base/policy.safetensors \
    --policy "study psi=0.34 (100 it)"=$P/quick/trial-2.safetensors \
    --policy "co-designed psi=0.14 (100 it)"=$P/quick/trial-8.safetensors
$B/skate-analyze stop --out $OUT/stop \
    --policy "base frame"=$P/human-1d-base/policy.safetensors \
    --policy "world frame"=$P/human-1d-world/policy.safetensors
$B/skate-analyze heading --out $OUT/heading --policy "world frame"=$P/human-1d-world/policy.safetensors
$B/skate-analyze replay --policy "co-designed psi=0.14 (quick study trial 8)"=$P/quick/trial-8.safetensors \
    --out $OUT/replay-codesigned.html
