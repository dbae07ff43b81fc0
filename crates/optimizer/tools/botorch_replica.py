"""Independent numpy/SciPy re-implementation of BoTorch 0.18's loop (SingleTaskGP defaults +
analytic LogEI + optimize_acqf), written from BoTorch's documented behaviour, to check
skate-bo's `bo-bench regret --botorch` replica against SciPy's own L-BFGS-B paths.

Model: inputs in the unit box (or, with `learned`, min-max scaled by the data like Normalize
without bounds), outputs standardized, constant mean without prior, ARD RBF (or Matern-5/2)
without output scale, LogNormal(sqrt2 + ln(d)/2, sqrt3) lengthscale prior (>= 0.025),
LogNormal(-4, 1) noise prior (>= 1e-4); MAP objective / n by SciPy L-BFGS-B in the values from
the prior mode, retried from prior samples if SciPy reports failure (like `_fit_fallback`).
Acquisition: analytic LogEI with exact gradients, 512 scrambled-Sobol raw samples, 10 starts by
Boltzmann weights exp(z) (best kept), L-BFGS-B (maxiter 2000) from each, best value wins.

Needs numpy and scipy. Single-threaded: OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1.
Usage: python3 -W ignore botorch_replica.py FUNC SEED0 SEED1 [rbf|matern] [learned]
FUNC: forrester, branin, hartmann3, hartmann6. Prints 'seed regret@20 regret@40 fit_retries'.
~13 s per Hartmann-6 seed."""
import sys, math
import numpy as np
from scipy.optimize import minimize
from scipy.special import log_ndtr, erfcx
from scipy.stats import qmc

SQ2, SQ3 = math.sqrt(2), math.sqrt(3)

def hartmann6(x):
    A = np.array([[10, 3, 17, 3.5, 1.7, 8], [0.05, 10, 17, 0.1, 8, 14], [3, 3.5, 1.7, 10, 17, 8], [17, 8, 0.05, 10, 0.1, 14]])
    P = 1e-4 * np.array([[1312, 1696, 5569, 124, 8283, 5886], [2329, 4135, 8307, 3736, 1004, 9991], [2348, 1451, 3522, 2883, 3047, 6650], [4047, 8828, 8732, 5743, 1091, 381]])
    al = np.array([1.0, 1.2, 3.0, 3.2])
    return -np.sum(al * np.exp(-np.sum(A * (x - P) ** 2, axis=1)))

def hartmann3(x):
    A = np.array([[3.0, 10, 30], [0.1, 10, 35], [3.0, 10, 30], [0.1, 10, 35]])
    P = 1e-4 * np.array([[3689, 1170, 2673], [4699, 4387, 7470], [1091, 8732, 5547], [381, 5743, 8828]])
    al = np.array([1.0, 1.2, 3.0, 3.2])
    return -np.sum(al * np.exp(-np.sum(A * (x - P) ** 2, axis=1)))

def branin(x):
    x0, x1 = -5 + 15 * x[0], 15 * x[1]
    b, c, t = 5.1 / (4 * math.pi ** 2), 5 / math.pi, 1 / (8 * math.pi)
    return (x1 - b * x0 ** 2 + c * x0 - 6) ** 2 + 10 * (1 - t) * math.cos(x0) + 10

def forrester(x):
    return (6 * x[0] - 2) ** 2 * math.sin(12 * x[0] - 4)

FUNCS = {"hartmann6": (hartmann6, 6, -3.32236801141551), "hartmann3": (hartmann3, 3, -3.86277979),
         "branin": (branin, 2, 0.397887357729738), "forrester": (forrester, 1, -6.020740055767083)}

def kern(X1, X2, ls, matern):
    D = (X1[:, None, :] - X2[None, :, :]) / ls
    r2 = np.sum(D * D, axis=-1)
    if matern:
        r = np.sqrt(np.maximum(r2, 1e-36))
        return (1 + math.sqrt(5) * r + 5.0 / 3 * r2) * np.exp(-math.sqrt(5) * r), D, r
    return np.exp(-0.5 * r2), D, None

def lognormal_logp(x, mu, s):
    lx = np.log(x)
    return -lx - math.log(s) - 0.5 * math.log(2 * math.pi) - 0.5 * ((lx - mu) / s) ** 2, -1 / x - (lx - mu) / (s * s * x)

def loss(p, X, y, d, matern):
    n = len(y)
    ls, noise, mean = p[:d], p[d], p[d + 1]
    K, D, r = kern(X, X, ls, matern)
    Kn = K + noise * np.eye(n)
    try:
        L = np.linalg.cholesky(Kn)
    except np.linalg.LinAlgError:
        return 1e10, np.zeros_like(p)
    res = y - mean
    a = np.linalg.solve(L.T, np.linalg.solve(L, res))
    Ki = np.linalg.solve(L.T, np.linalg.solve(L, np.eye(n)))
    mll = -0.5 * res @ a - np.sum(np.log(np.diag(L))) - 0.5 * n * math.log(2 * math.pi)
    W = np.outer(a, a) - Ki
    g = np.zeros_like(p)
    for j in range(d):
        if matern:
            dK = (5.0 / 3) * (1 + math.sqrt(5) * r) * np.exp(-math.sqrt(5) * r) * D[:, :, j] ** 2 / ls[j]
        else:
            dK = K * D[:, :, j] ** 2 / ls[j]
        g[j] = 0.5 * np.sum(W * dK)
    g[d] = 0.5 * np.trace(W)
    g[d + 1] = np.sum(a)
    lp, dlp = lognormal_logp(ls, SQ2 + 0.5 * math.log(d), SQ3)
    mll += lp.sum(); g[:d] += dlp
    lp, dlp = lognormal_logp(noise, -4.0, 1.0)
    mll += lp; g[d] += dlp
    return -mll / n, -g / n

def fit(X, y, d, matern, rng):
    mode_ls = math.exp(SQ2 + 0.5 * math.log(d) - 3.0)
    p0 = np.r_[np.full(d, mode_ls), math.exp(-5.0), 0.0]
    bounds = [(0.025, None)] * d + [(1e-4, None), (None, None)]
    for attempt in range(5):
        r = minimize(loss, p0, args=(X, y, d, matern), jac=True, method="L-BFGS-B", bounds=bounds)
        if r.success:
            return r.x, attempt
        p0 = np.r_[np.exp(SQ2 + 0.5 * math.log(d) + SQ3 * rng.standard_normal(d)), np.exp(-4 + rng.standard_normal()), 0.0]
        p0[:d] = np.maximum(p0[:d], 0.025); p0[d] = max(p0[d], 1e-4)
    return r.x, 5

def log_h(z):
    z = np.asarray(z, dtype=float)
    out = np.empty_like(z)
    big = z > -1
    zb = z[big]
    out[big] = np.log(np.exp(-0.5 * zb ** 2) / math.sqrt(2 * math.pi) + zb * np.exp(log_ndtr(zb)))
    zs = z[~big]
    out[~big] = -0.5 * zs ** 2 + np.log(np.maximum(1 / math.sqrt(2 * math.pi) + 0.5 * zs * erfcx(-zs / math.sqrt(2)), 1e-300))
    return out

class Post:
    def __init__(self, X, y, p, d, matern):
        self.X, self.d, self.matern = X, d, matern
        self.ls, noise, self.mean = p[:d], p[d], p[d + 1]
        K, _, _ = kern(X, X, self.ls, matern)
        self.L = np.linalg.cholesky(K + noise * np.eye(len(y)))
        self.a = np.linalg.solve(self.L.T, np.linalg.solve(self.L, y - self.mean))

    def pred(self, U):
        k, _, _ = kern(U, self.X, self.ls, self.matern)
        mu = self.mean + k @ self.a
        v = np.linalg.solve(self.L, k.T)
        var = np.maximum(1 - np.sum(v * v, axis=0), 1e-20)
        return mu, var

def logei(post, U, best):
    mu, var = post.pred(U)
    s = np.sqrt(var)
    z = (best - mu) / s
    return np.log(s) + log_h(z)

def logei_grad(post, x, best):
    """-logEI and its gradient at one point."""
    diff = (x[None, :] - post.X) / post.ls ** 2  # n x d
    r2 = np.sum(((x[None, :] - post.X) / post.ls) ** 2, axis=1)
    if post.matern:
        r = np.sqrt(np.maximum(r2, 1e-36))
        e = np.exp(-math.sqrt(5) * r)
        k = (1 + math.sqrt(5) * r + 5.0 / 3 * r2) * e
        dk_dr2 = -(5.0 / 6) * (1 + math.sqrt(5) * r) * e
    else:
        k = np.exp(-0.5 * r2)
        dk_dr2 = -0.5 * k
    J = (2 * dk_dr2)[:, None] * diff  # dk/dx
    mu = post.mean + k @ post.a
    v = np.linalg.solve(post.L, k)
    var = 1 - v @ v
    if var < 1e-20:
        return 1e10, np.zeros_like(x)
    kinvk = np.linalg.solve(post.L.T, v)
    dmu = J.T @ post.a
    dvar = -2 * J.T @ kinvk
    s = math.sqrt(var)
    ds = dvar / (2 * s)
    z = (best - mu) / s
    lh = log_h(np.array([z]))[0]
    rz = math.exp(log_ndtr(z) - lh)
    val = math.log(s) + lh
    g = ds / s + rz * (-dmu / s - z * ds / s)
    return -val, -g

LEARNED_BOUNDS = "learned" in sys.argv

def acq_opt(post, best, d, seed, raw=512, restarts=10, lo=None, hi=None):
    """Optimizes over the search box [0,1]^d, i.e. [(0-lo)/(hi-lo), (1-lo)/(hi-lo)] in model space."""
    blo, bhi = (0 - lo) / (hi - lo), (1 - lo) / (hi - lo)
    R = blo + (bhi - blo) * qmc.Sobol(d, scramble=True, seed=seed).random(raw)
    v = logei(post, R, best)
    zz = (v - v.mean()) / v.std(ddof=1)
    w = np.exp(zz - zz.max())
    rng = np.random.default_rng(seed)
    idx = list(rng.choice(raw, size=restarts, replace=False, p=w / w.sum()))
    im = int(np.argmax(v))
    if im not in idx:
        idx[-1] = im
    bestx, bestv = None, -np.inf
    f = lambda x: logei_grad(post, x, best)
    for i in idx:
        r = minimize(f, R[i], jac=True, method="L-BFGS-B", bounds=list(zip(blo, bhi)), options={"maxiter": 2000})
        if -r.fun > bestv:
            bestv, bestx = -r.fun, r.x
    return np.clip(lo + (hi - lo) * bestx, 0, 1)

def run(name, seed, matern):
    fn, d, opt = FUNCS[name]
    n0 = max(5, 2 * d)
    X = qmc.Sobol(d, scramble=True, seed=seed).random(n0)
    Y = np.array([fn(x) for x in X])
    rng = np.random.default_rng(1000 + seed)
    fails = 0
    while len(Y) < 40:
        ys = (Y - Y.mean()) / Y.std(ddof=1)
        if LEARNED_BOUNDS:
            lo, hi = X.min(axis=0), X.max(axis=0)
        else:
            lo, hi = np.zeros(d), np.ones(d)
        Xm = (X - lo) / (hi - lo)
        p, att = fit(Xm, ys, d, matern, rng)
        fails += att > 0
        post = Post(Xm, ys, p, d, matern)
        x = acq_opt(post, ys.min(), d, seed * 1000 + len(Y), lo=lo, hi=hi)
        X = np.vstack([X, x]); Y = np.r_[Y, fn(x)]
    best = np.minimum.accumulate(Y)
    return best[19] - opt, best[39] - opt, fails

if __name__ == "__main__":
    name, s0, s1 = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    matern = len(sys.argv) > 4 and sys.argv[4] == "matern"
    for s in range(s0, s1):
        r20, r40, fails = run(name, s, matern)
        print(s, r20, r40, fails, flush=True)
