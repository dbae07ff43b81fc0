"""The BoTorch reference of skate-bo's regret benchmark, run with BoTorch itself (not a
replica): the closed loop of BoTorch's own tutorials with the reference settings, so that
skate-bo's regret table can be compared seed block by seed block, on this machine, against the
library it is measured against.

Per seed: a scrambled Sobol start of max(5, 2d) points (torch's SobolEngine, seed = the seed),
then one point at a time: SingleTaskGP with its defaults (Normalize to the test function's
box, Standardize, RBF with the dimension-scaled LogNormal lengthscale prior, learned noise),
fit_gpytorch_mll, analytic LogExpectedImprovement at the best observed value, optimize_acqf
with q = 1, 10 restarts and 512 raw samples. Minimization is done by maximizing -f.

Install (PyPI): python3 -m venv V && V/bin/pip install botorch==0.18.0
Usage: OMP_NUM_THREADS=1 V/bin/python -W ignore botorch_bench.py FUNC SEED0 SEED1 [OUT.jsonl]
       [--noise LEVEL]
FUNC: one of bo-bench's suite (forrester, gramacylee, branin, sixhumpcamel, michalewicz2,
rastrigin2, eggholder, dropwave, hartmann3, ackley4, levy4, rosenbrock4, styblinskitang4, shekel,
hartmann6). One JSON line per seed: function, noise, seed, regret after 20 and 40 evaluations
(min f - f*; with --noise, Gaussian noise of LEVEL x f's standard deviation over its box and the
regret of the evaluated point with the best posterior mean), seconds. Summarize with
`botorch_bench.py summary OUT.jsonl...` (median over all seeds and over blocks of 10), and put
skate-bo beside it on the same seeds with
`bo-bench regret --methods logei --seeds N --per-seed SKATE.jsonl` and
`botorch_bench.py compare SKATE.jsonl OUT.jsonl...`.
"""
import json
import math
import statistics
import sys
import time

# Functions on the unit cube with the constants of skate-bo's testfns.rs (and BoTorch's).
HARTMANN6_OPT = -3.32236801141551
HARTMANN3_OPT = -3.86277979


def hartmann(x, A, P):
    al = [1.0, 1.2, 3.0, 3.2]
    return -sum(
        al[i] * math.exp(-sum(A[i][j] * (x[j] - P[i][j]) ** 2 for j in range(len(x))))
        for i in range(4)
    )


def hartmann6(x):
    A = [[10, 3, 17, 3.5, 1.7, 8], [0.05, 10, 17, 0.1, 8, 14], [3, 3.5, 1.7, 10, 17, 8], [17, 8, 0.05, 10, 0.1, 14]]
    P = [[1e-4 * v for v in r] for r in [[1312, 1696, 5569, 124, 8283, 5886], [2329, 4135, 8307, 3736, 1004, 9991], [2348, 1451, 3522, 2883, 3047, 6650], [4047, 8828, 8732, 5743, 1091, 381]]]
    return hartmann(x, A, P)


def hartmann3(x):
    A = [[3.0, 10, 30], [0.1, 10, 35], [3.0, 10, 30], [0.1, 10, 35]]
    P = [[1e-4 * v for v in r] for r in [[3689, 1170, 2673], [4699, 4387, 7470], [1091, 8732, 5547], [381, 5743, 8828]]]
    return hartmann(x, A, P)


def branin(x):
    x0, x1 = -5 + 15 * x[0], 15 * x[1]
    b, c, t = 5.1 / (4 * math.pi ** 2), 5 / math.pi, 1 / (8 * math.pi)
    return (x1 - b * x0 ** 2 + c * x0 - 6) ** 2 + 10 * (1 - t) * math.cos(x0) + 10


def forrester(x):
    return (6 * x[0] - 2) ** 2 * math.sin(12 * x[0] - 4)


def on_box(g, box):
    """g on its own box, called with a point of the unit cube."""
    return lambda u: g([lo + (hi - lo) * v for v, (lo, hi) in zip(u, box)])


def ackley(x):
    d = len(x)
    sq = sum(v * v for v in x) / d
    cs = sum(math.cos(2 * math.pi * v) for v in x) / d
    return -20 * math.exp(-0.2 * math.sqrt(sq)) - math.exp(cs) + 20 + math.e


def levy(x):
    w = [1 + (v - 1) / 4 for v in x]
    f = math.sin(math.pi * w[0]) ** 2
    f += sum((wi - 1) ** 2 * (1 + 10 * math.sin(math.pi * wi + 1) ** 2) for wi in w[:-1])
    return f + (w[-1] - 1) ** 2 * (1 + math.sin(2 * math.pi * w[-1]) ** 2)


def rosenbrock(x):
    return sum(100 * (x[i + 1] - x[i] ** 2) ** 2 + (x[i] - 1) ** 2 for i in range(len(x) - 1))


def styblinski_tang(x):
    return 0.5 * sum(v ** 4 - 16 * v * v + 5 * v for v in x)


def six_hump_camel(x):
    a, b = x
    return (4 - 2.1 * a * a + a ** 4 / 3) * a * a + a * b + (-4 + 4 * b * b) * b * b


def michalewicz(x):
    return -sum(math.sin(v) * math.sin((i + 1) * v * v / math.pi) ** 20 for i, v in enumerate(x))


def shekel(x):
    beta = [0.1 * v for v in (1, 2, 2, 4, 4, 6, 3, 7, 5, 5)]
    C = [[4, 1, 8, 6, 3, 2, 5, 8, 6, 7], [4, 1, 8, 6, 7, 9, 3, 1, 2, 3.6]] * 2
    return -sum(1 / (sum((x[j] - C[j][i]) ** 2 for j in range(4)) + beta[i]) for i in range(10))


def rastrigin(x):
    return 10 * len(x) + sum(v * v - 10 * math.cos(2 * math.pi * v) for v in x)


def eggholder(x):
    a, b = x
    return -(b + 47) * math.sin(math.sqrt(abs(b + a / 2 + 47))) - a * math.sin(math.sqrt(abs(a - (b + 47))))


def drop_wave(x):
    r2 = x[0] ** 2 + x[1] ** 2
    return -(1 + math.cos(12 * math.sqrt(r2))) / (0.5 * r2 + 2)


def gramacy_lee(x):
    return math.sin(10 * math.pi * x[0]) / (2 * x[0]) + (x[0] - 1) ** 4


# name -> (f on the unit cube, dimension, optimum); the names and optima of bo-bench's suite
# (skate-bo's testfns.rs, checked there against their minimizers)
FUNCS = {
    "forrester": (forrester, 1, -6.020740055767083),
    "gramacylee": (on_box(gramacy_lee, [(0.5, 2.5)]), 1, -0.8690111349895006),
    "branin": (branin, 2, 0.397887357729738),
    "sixhumpcamel": (on_box(six_hump_camel, [(-3, 3), (-2, 2)]), 2, -1.0316284534898774),
    "michalewicz2": (on_box(michalewicz, [(0, math.pi)] * 2), 2, -1.801303410098554),
    "rastrigin2": (on_box(rastrigin, [(-5.12, 5.12)] * 2), 2, 0.0),
    "eggholder": (on_box(eggholder, [(-512, 512)] * 2), 2, -959.6406627208507),
    "dropwave": (on_box(drop_wave, [(-5.12, 5.12)] * 2), 2, -1.0),
    "hartmann3": (hartmann3, 3, HARTMANN3_OPT),
    "ackley4": (on_box(ackley, [(-32.768, 32.768)] * 4), 4, 0.0),
    "levy4": (on_box(levy, [(-10, 10)] * 4), 4, 0.0),
    "rosenbrock4": (on_box(rosenbrock, [(-5, 10)] * 4), 4, 0.0),
    "styblinskitang4": (on_box(styblinski_tang, [(-5, 5)] * 4), 4, -39.16616570377141 * 4),
    "shekel": (on_box(shekel, [(0, 10)] * 4), 4, -10.536443153483525),
    "hartmann6": (hartmann6, 6, HARTMANN6_OPT),
}


def noise_sd(f, d, level):
    """level x the standard deviation of f over 1024 Sobol points of its box (bo-bench's
    definition; torch's Sobol points, so the figure differs from bo-bench's by the sampling
    error of 1024 points)."""
    if level == 0:
        return 0.0
    import torch
    ys = [f(x.tolist()) for x in torch.quasirandom.SobolEngine(d, scramble=True, seed=0).draw(1024).double()]
    return level * statistics.pstdev(ys)


def run(name, seed, n_total=40, noise=0.0):
    import torch
    from botorch.acquisition.analytic import LogExpectedImprovement
    from botorch.fit import fit_gpytorch_mll
    from botorch.models import SingleTaskGP
    from botorch.models.transforms import Normalize, Standardize
    from botorch.optim import optimize_acqf
    from gpytorch.mlls import ExactMarginalLogLikelihood

    f, d, opt = FUNCS[name]
    sd = noise_sd(f, d, noise)
    gen = torch.Generator().manual_seed(seed ^ 0x4E015E00)

    def observe(x):
        y = f(x)
        return y + sd * float(torch.randn(1, generator=gen, dtype=torch.double)) if sd > 0 else y

    torch.manual_seed(seed)
    dtype = torch.double
    bounds = torch.stack([torch.zeros(d, dtype=dtype), torch.ones(d, dtype=dtype)])
    n0 = max(5, 2 * d)
    X = torch.quasirandom.SobolEngine(d, scramble=True, seed=seed).draw(n0).to(dtype)
    Y = torch.tensor([[-observe(x.tolist())] for x in X], dtype=dtype)
    recommended = {}
    while X.shape[0] < n_total:
        model = SingleTaskGP(
            X, Y, input_transform=Normalize(d, bounds=bounds), outcome_transform=Standardize(1)
        )
        fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model))
        acqf = LogExpectedImprovement(model, best_f=Y.max())
        cand, _ = optimize_acqf(acqf, bounds=bounds, q=1, num_restarts=10, raw_samples=512)
        X = torch.cat([X, cand])
        Y = torch.cat([Y, torch.tensor([[-observe(cand[0].tolist())]], dtype=dtype)])
        if sd > 0 and X.shape[0] in (20, n_total):
            # Ax's "best point by model": the evaluated point with the best posterior mean
            model = SingleTaskGP(
                X, Y, input_transform=Normalize(d, bounds=bounds), outcome_transform=Standardize(1)
            )
            fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model))
            with torch.no_grad():
                mean = model.posterior(X).mean.squeeze(-1)
            recommended[X.shape[0]] = f(X[int(mean.argmax())].tolist()) - opt
    if sd > 0:
        return [max(recommended[k], 0.0) for k in (20, n_total)]
    best = [-float(Y[:k].max()) - opt for k in (20, 40)]
    return best


def load(paths, method="logei"):
    """function -> seed -> row. BoTorch's rows have no method; of bo-bench's, `method`'s."""
    rows = {}
    for p in paths:
        with open(p) as fh:
            for line in fh:
                r = json.loads(line)
                if r.get("method", method) == method:
                    rows.setdefault(r["function"], {})[r["seed"]] = r
    return rows


def block_medians(by_seed, seeds, col):
    """Medians of the complete blocks of ten seeds (0-9, 10-19, ...) among `seeds`."""
    out = {}
    for b in sorted({s // 10 for s in seeds}):
        block = [s for s in seeds if s // 10 == b]
        if len(block) == 10:
            out[b] = statistics.median(by_seed[s][col] for s in block)
    return out


def compare(skate_path, botorch_paths):
    skate, botorch = load([skate_path]), load(botorch_paths)
    for name in skate:
        if name not in botorch:
            continue
        seeds = sorted(set(skate[name]) & set(botorch[name]))
        for col in ("regret_20", "regret_40"):
            a = statistics.median(skate[name][s][col] for s in seeds)
            b = statistics.median(botorch[name][s][col] for s in seeds)
            ba, bb = block_medians(skate[name], seeds, col), block_medians(botorch[name], seeds, col)
            met = sum(1 for k in ba if ba[k] <= bb[k])
            print(f"{name} {col}, {len(seeds)} common seeds: skate-bo median {a:.3g}, BoTorch {b:.3g}")
            for k in ba:
                mark = "<=" if ba[k] <= bb[k] else "> "
                print(f"  seeds {10 * k}-{10 * k + 9}: skate-bo {ba[k]:.3g} {mark} BoTorch {bb[k]:.3g}")
            if ba:
                print(f"  skate-bo at or below BoTorch in {met} of {len(ba)} blocks")


def summary(paths):
    for name, by_seed in load(paths).items():
        seeds = sorted(by_seed)
        for col in ("regret_20", "regret_40"):
            med = statistics.median(by_seed[s][col] for s in seeds)
            blocks = " ".join(f"{v:.3g}" for v in block_medians(by_seed, seeds, col).values())
            print(f"{name} {col}: {len(seeds)} seeds, median {med:.3g}; 10-seed block medians {blocks}")


def main():
    if len(sys.argv) < 3 or (sys.argv[1] not in ("summary", "compare") and len(sys.argv) < 4):
        sys.exit(__doc__)
    if sys.argv[1] == "summary":
        summary(sys.argv[2:])
        return
    if sys.argv[1] == "compare":
        compare(sys.argv[2], sys.argv[3:])
        return
    args = sys.argv[1:]
    noise = 0.0
    if "--noise" in args:
        i = args.index("--noise")
        noise = float(args[i + 1])
        del args[i:i + 2]
    name, s0, s1 = args[0], int(args[1]), int(args[2])
    if name not in FUNCS:
        sys.exit(f"unknown function {name!r}: one of {', '.join(FUNCS)}")
    out = open(args[3], "a") if len(args) > 3 else sys.stdout
    for seed in range(s0, s1):
        t = time.time()
        r20, r40 = run(name, seed, noise=noise)
        line = {"function": name, "noise": noise, "seed": seed, "regret_20": r20, "regret_40": r40,
                "seconds": round(time.time() - t, 1)}
        print(json.dumps(line), file=out, flush=True)


if __name__ == "__main__":
    main()
