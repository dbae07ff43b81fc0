//! Benchmarks of skate-bo.
//!
//! `bo-bench regret [--json] [--seeds N]`: median simple regret at 20 and 40 evaluations over
//! Forrester, Branin, Hartmann-3 and Hartmann-6 for skate-bo (LogEI, the setting BoTorch was
//! measured with, and the default phased schedule), random search and a pure Sobol design,
//! with BoTorch 0.18's published reference numbers and BoTorch itself run here on seeds 0-9
//! alongside (`tools/botorch_bench.py`; `--per-seed FILE` writes this side's per-seed regrets
//! for its `compare` command).
//!
//! `bo-bench latency [--json]`: wall time of one proposal (GP fit + acquisition optimization)
//! at 10/50/200/1000 observations in 1D/2D/4D, single-threaded, cold (no warm start) and warm
//! (hyperparameters of the previous fit as a start, as in a running study).

use std::time::Instant;

use clap::{Parser, Subcommand};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use skate_bo::sobol::Sobol;
use skate_bo::testfns::{SUITE, TestFunction};
use skate_bo::{
    AcqOptConfig, AcquisitionSchedule, FitSpace, GpConfig, Kernel, Outcome, OutputWarp,
    StartSelection, Study, StudyConfig,
};

#[derive(Parser)]
#[command(about = "skate-bo benchmarks")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

// Parsed once per run: the size of the `Regret` variant does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Cmd {
    /// The GP's learned noise against the measured seed-to-seed spread of J: fits a study's
    /// default GP to observations (JSON lines `{"design": [..], "j": .., "sem": ..}`, `sem`
    /// optional) and prints, per design observed more than once, the sample standard deviation
    /// of its J, its mean SEM and the learned noise standard deviation there.
    Noise {
        /// The observations (e.g. crates/optimizer/tools/data/replicates-base-frame.jsonl).
        #[arg(long)]
        data: std::path::PathBuf,
        /// The design box, one `LOWER:UPPER` per coordinate.
        #[arg(long = "bounds", required = true)]
        bounds: Vec<String>,
        #[arg(long)]
        json: bool,
    },
    /// Simple regret on standard test functions.
    Regret {
        #[arg(long)]
        json: bool,
        #[arg(long, default_value_t = 10)]
        seeds: u64,
        /// GP kernel: matern52 or rbf (default: the study default).
        #[arg(long)]
        kernel: Option<String>,
        /// Density of the log-normal priors on the parameter value (BoTorch) or on its log.
        #[arg(long)]
        prior_on_value: Option<bool>,
        /// Learn an output scale (false: fixed at 1 on standardized data, as BoTorch 0.18).
        #[arg(long)]
        learn_outputscale: Option<bool>,
        /// Sobol raw samples of the acquisition optimizer (default: the study default).
        #[arg(long)]
        raw_samples: Option<usize>,
        /// L-BFGS restarts of the acquisition optimizer (default: the study default).
        #[arg(long)]
        num_restarts: Option<usize>,
        /// Standard deviation of the Normal prior on the constant mean (standardized units).
        #[arg(long)]
        mean_prior_sigma: Option<f64>,
        /// Random restarts of the GP fit from prior samples.
        #[arg(long)]
        fit_restarts: Option<usize>,
        /// Warm start the fit from the previous one while the fit set is small.
        #[arg(long)]
        warm_start: Option<bool>,
        /// Lower bound of the learned noise variance (standardized units).
        #[arg(long)]
        noise_min: Option<f64>,
        /// Upper bound of the lengthscales (unit-cube inputs; default 2, 50 with --botorch).
        #[arg(long)]
        lengthscale_max: Option<f64>,
        /// Lower bound of the lengthscales (unit cube).
        #[arg(long)]
        lengthscale_min: Option<f64>,
        /// The leave-one-out model check (`StudyConfig::model_check`; default: the study
        /// default, on; off with --botorch).
        #[arg(long)]
        model_check: Option<bool>,
        /// Output warp: yeo-johnson (the default) or none (BoTorch's plain standardization).
        #[arg(long)]
        output_warp: Option<String>,
        /// Coordinates of the hyperparameter fit: log (default) or value (BoTorch's).
        #[arg(long)]
        fit_space: Option<String>,
        /// Pick acquisition starts by Boltzmann weights exp(eta z) (BoTorch: eta = 1) instead
        /// of the best raw samples.
        #[arg(long)]
        start_eta: Option<f64>,
        /// Also refine the acquisition from the incumbent (default true; BoTorch: false).
        #[arg(long)]
        incumbent_start: Option<bool>,
        /// BoTorch 0.18 replica: RBF, output scale fixed at 1, noise >= 1e-4, flat mean prior,
        /// one fit from the prior mode in value coordinates, 512 raw samples, Boltzmann starts
        /// (eta 1), no incumbent start. Later flags override it.
        #[arg(long)]
        botorch: bool,
        /// EI's exploration margin xi in standardized units (default 0, BoTorch's LogEI).
        #[arg(long, default_value_t = 0.0)]
        ei_xi: f64,
        /// Points of the initial Sobol design (default: the study default, max(5, d + 2); with
        /// --botorch, BoTorch's max(5, 2d)).
        #[arg(long)]
        n_initial: Option<usize>,
        /// Hyperparameter samples the acquisition is averaged over (0: MAP only).
        #[arg(long)]
        hyper_samples: Option<usize>,
        /// Slice-sampling burn-in sweeps and sweeps between samples.
        #[arg(long)]
        mcmc_burn_in: Option<usize>,
        #[arg(long)]
        mcmc_thin: Option<usize>,
        /// Observations above which the MAP fit alone is used.
        #[arg(long)]
        mcmc_max_points: Option<usize>,
        /// Comma-separated subset of forrester,branin,hartmann3,hartmann6 (default: all).
        #[arg(long)]
        functions: Option<String>,
        /// Comma-separated subset of logei,phased,random,sobol (default: all).
        #[arg(long)]
        methods: Option<String>,
        /// Per-seed regrets and final hyperparameters on stderr.
        #[arg(long)]
        verbose: bool,
        /// Also write every seed's regrets at 20 and 40 evaluations to FILE, one JSON object
        /// per line (function, method, seed, regret_20, regret_40): the format of
        /// `tools/botorch_bench.py`, whose `compare` command puts the two side by side.
        #[arg(long, value_name = "FILE")]
        per_seed: Option<std::path::PathBuf>,
        /// Observation noise: Gaussian with this fraction of each function's standard deviation
        /// over its box (0 = noiseless). With noise, a BO run answers with
        /// `Study::recommend(1)` and the regret is the true value there.
        #[arg(long, default_value_t = 0.0)]
        noise: f64,
    },
    /// Proposal latency versus number of observations and dimension.
    Latency {
        #[arg(long)]
        json: bool,
    },
}

/// BoTorch 0.18 (SingleTaskGP + analytic LogEI, Sobol start of max(5, 2d)), as the reference numbers the benchmark was first compared with.
fn botorch_reference(name: &str) -> (f64, f64) {
    match name {
        "Forrester" => (2.8e-5, 1.2e-6),
        "Branin" => (0.10, 0.0010),
        "Hartmann-3" => (0.0086, 0.0053),
        "Hartmann-6" => (0.86, 0.047),
        _ => (f64::NAN, f64::NAN),
    }
}

/// BoTorch 0.18.0 itself on seeds 0-9 of this machine (`tools/botorch_bench.py`,
/// torch 2.9.1): the same setup as the reference figures, which it reproduces for Forrester and
/// Hartmann-3; see the crate README. The seeds 0-9 block of `botorch_bench.py summary
/// tools/data/botorch-0.18.0.jsonl`.
fn botorch_measured(name: &str) -> (f64, f64) {
    match name {
        "Forrester" => (2.79e-5, 1.16e-6),
        "Branin" => (0.0948, 0.00178),
        "Hartmann-3" => (0.00857, 0.00533),
        "Hartmann-6" => (1.01, 0.0751),
        _ => (f64::NAN, f64::NAN),
    }
}

/// Simple regret after `k` evaluations of a running-minimum trace.
fn regret_at(trace: &[f64], k: usize, optimum: f64) -> f64 {
    (trace[k - 1] - optimum).max(0.0)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The noise of an observation of `tf` at relative level `level`: `level` times the standard
/// deviation of `tf` over 1024 Sobol points of its box (so one level means the same for every
/// function's scale).
fn noise_sd(tf: &TestFunction, level: f64) -> f64 {
    if level == 0.0 {
        return 0.0;
    }
    let s = Sobol::new(tf.bounds.len(), 0).expect("dim");
    let ys: Vec<f64> = (0..1024u64)
        .map(|i| (tf.f)(&skate_bo::space::from_unit(tf.bounds, &s.point(i))))
        .collect();
    let m = ys.iter().sum::<f64>() / ys.len() as f64;
    level * (ys.iter().map(|y| (y - m).powi(2)).sum::<f64>() / ys.len() as f64).sqrt()
}

/// Observations of `tf` with Gaussian noise of standard deviation `sd` (none at 0), one seeded
/// stream per seed, shared by every method.
struct Observer<'a> {
    tf: &'a TestFunction,
    sd: f64,
    rng: ChaCha8Rng,
}

impl<'a> Observer<'a> {
    fn new(tf: &'a TestFunction, sd: f64, seed: u64) -> Self {
        Self {
            tf,
            sd,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x4E01_5E00),
        }
    }
    fn observe(&mut self, x: &[f64]) -> f64 {
        let y = (self.tf.f)(x);
        if self.sd == 0.0 {
            return y;
        }
        y + self.sd * self.rng.sample::<f64, _>(rand_distr::StandardNormal)
    }
}

/// After each evaluation, the true value of the design the method would answer with:
/// noiseless, the best observation (the running minimum); noisy, `Study::recommend(1)` (the
/// evaluated design with the lowest posterior mean), computed after 20 and 40 evaluations only
/// (NaN elsewhere).
#[allow(clippy::too_many_arguments)]
fn trace_bo(
    tf: &TestFunction,
    seed: u64,
    budget: usize,
    schedule: AcquisitionSchedule,
    gp: &GpConfig,
    acq: &AcqOptConfig,
    n_initial: Option<usize>,
    verbose: bool,
    sd: f64,
    model_check: bool,
) -> Vec<f64> {
    let mut obs = Observer::new(tf, sd, seed);
    let mut cfg = StudyConfig::new(tf.bounds.to_vec(), seed);
    cfg.model_check = model_check;
    cfg.n_initial = n_initial;
    cfg.schedule = schedule;
    cfg.gp = gp.clone();
    cfg.acq_opt = acq.clone();
    let mut study = Study::new(cfg).expect("valid config");
    let mut best = f64::INFINITY;
    let mut out = Vec::with_capacity(budget);
    for _ in 0..budget {
        let p = study.ask(1).expect("proposal").remove(0);
        let y = obs.observe(&p.design);
        best = best.min(y);
        out.push(if sd == 0.0 { best } else { f64::NAN });
        if verbose && std::env::var_os("BO_BENCH_TRACE").is_some() {
            let u: Vec<String> = p.design.iter().map(|v| format!("{v:.3}")).collect();
            let ls: Vec<String> = study
                .last_hyper()
                .map(|h| h.lengthscales.iter().map(|v| format!("{v:.2}")).collect())
                .unwrap_or_default();
            eprintln!(
                "    seed {seed} #{:2} x=[{}] regret {:.3e} ls=[{}] {:?}",
                out.len(),
                u.join(","),
                y - tf.optimum,
                ls.join(","),
                p.kind
            );
        }
        study
            .tell(
                p.trial_id,
                Outcome::Completed {
                    value: y,
                    noise_var: None,
                },
            )
            .expect("finite value");
        if sd > 0.0 && (out.len() == 20 || out.len() == budget) {
            let rec = study.recommend(1).expect("model").remove(0);
            *out.last_mut().expect("pushed") = (tf.f)(&rec.design);
        }
    }
    if verbose {
        let h = study.last_hyper();
        let b = study.best_observed().expect("completed");
        let x: Vec<String> = b.design.iter().map(|v| format!("{v:.3}")).collect();
        eprintln!(
            "  seed {seed}: @20 {:.3e} @40 {:.3e} best x=[{}] ls={:?} os={:.3?} noise={:.2e}",
            out[19] - tf.optimum,
            out[budget - 1] - tf.optimum,
            x.join(","),
            h.map(|h| h
                .lengthscales
                .iter()
                .map(|v| (v * 100.0).round() / 100.0)
                .collect::<Vec<_>>()),
            h.map(|h| h.outputscale),
            h.map_or(f64::NAN, |h| h.noise)
        );
    }
    out
}

/// Model-free methods answer with their best (noisy) observation; the trace holds its true
/// value.
fn best_of(tf: &TestFunction, xs: impl Iterator<Item = Vec<f64>>, obs: &mut Observer) -> Vec<f64> {
    let mut best = (f64::INFINITY, f64::NAN);
    xs.map(|x| {
        let y = obs.observe(&x);
        if y < best.0 {
            best = (y, (tf.f)(&x));
        }
        best.1
    })
    .collect()
}

fn trace_random(tf: &TestFunction, seed: u64, budget: usize, sd: f64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xABCD);
    let xs = (0..budget).map(|_| {
        tf.bounds
            .iter()
            .map(|&(lo, hi)| rng.random_range(lo..hi))
            .collect::<Vec<f64>>()
    });
    best_of(tf, xs, &mut Observer::new(tf, sd, seed))
}

fn trace_sobol(tf: &TestFunction, seed: u64, budget: usize, sd: f64) -> Vec<f64> {
    let s = Sobol::new(tf.bounds.len(), seed).expect("dim");
    let xs = (0..budget as u64).map(|i| skate_bo::space::from_unit(tf.bounds, &s.point(i)));
    best_of(tf, xs, &mut Observer::new(tf, sd, seed))
}

#[derive(Serialize)]
struct RegretRow {
    function: String,
    method: String,
    regret_20: f64,
    regret_40: f64,
    seconds: f64,
}

struct RegretArgs {
    json: bool,
    seeds: u64,
    gp: GpConfig,
    acq: AcqOptConfig,
    functions: Option<Vec<String>>,
    methods: Option<Vec<String>>,
    n_initial: Option<usize>,
    /// The BoTorch replica: its initial design is max(5, 2d) unless `n_initial` is given.
    botorch: bool,
    /// EI's exploration margin (`AcquisitionSchedule::ei_xi`).
    ei_xi: f64,
    verbose: bool,
    per_seed: Option<std::path::PathBuf>,
    /// Observation noise as a fraction of each function's standard deviation over its box.
    noise: f64,
    /// `StudyConfig::model_check` of the BO runs.
    model_check: bool,
}

fn selected(filter: &Option<Vec<String>>, key: &str) -> bool {
    filter.as_ref().is_none_or(|f| f.iter().any(|k| k == key))
}

/// One benchmark method: seed -> running minimum of J after each evaluation.
type SeedRun<'a> = Box<dyn Fn(u64) -> Vec<f64> + 'a>;

fn regret(a: &RegretArgs) {
    let (json, seeds, gp, acq, verbose) = (a.json, a.seeds, &a.gp, &a.acq, a.verbose);
    let mut rows = Vec::new();
    let mut per_seed = a.per_seed.as_ref().map(|p| match std::fs::File::create(p) {
        Ok(f) => std::io::BufWriter::new(f),
        Err(e) => {
            eprintln!("cannot write --per-seed {}: {e}", p.display());
            std::process::exit(2);
        }
    });
    for tf in SUITE {
        let key = tf.name.to_lowercase().replace('-', "");
        if !selected(&a.functions, &key) {
            continue;
        }
        let sd = noise_sd(&tf, a.noise);
        let n_initial = a
            .n_initial
            .or(a.botorch.then(|| (2 * tf.bounds.len()).max(5)));
        let methods: [(&str, &str, SeedRun); 4] = [
            (
                "logei",
                "skate-bo LogEI",
                Box::new(|s| {
                    trace_bo(
                        &tf,
                        s,
                        40,
                        AcquisitionSchedule {
                            ei_xi: a.ei_xi,
                            ..AcquisitionSchedule::log_ei_only()
                        },
                        gp,
                        acq,
                        n_initial,
                        verbose,
                        sd,
                        a.model_check,
                    )
                }),
            ),
            (
                "phased",
                "skate-bo phased",
                Box::new(|s| {
                    trace_bo(
                        &tf,
                        s,
                        40,
                        AcquisitionSchedule {
                            ei_xi: a.ei_xi,
                            ..AcquisitionSchedule::default()
                        },
                        gp,
                        acq,
                        n_initial,
                        verbose,
                        sd,
                        a.model_check,
                    )
                }),
            ),
            (
                "random",
                "random",
                Box::new(|s| trace_random(&tf, s, 40, sd)),
            ),
            ("sobol", "sobol", Box::new(|s| trace_sobol(&tf, s, 40, sd))),
        ];
        for (method_key, name, run) in methods.iter() {
            if !selected(&a.methods, method_key) {
                continue;
            }
            if verbose {
                eprintln!("{} {}", tf.name, name);
            }
            let t0 = Instant::now();
            let traces: Vec<Vec<f64>> = (0..seeds).map(run).collect();
            if let Some(w) = per_seed.as_mut() {
                use std::io::Write;
                for (seed, t) in traces.iter().enumerate() {
                    let line = serde_json::json!({
                        "function": key,
                        "noise": a.noise,
                        "method": method_key,
                        "seed": seed,
                        "regret_20": regret_at(t, 20, tf.optimum),
                        "regret_40": regret_at(t, 40, tf.optimum),
                    });
                    if let Err(e) = writeln!(w, "{line}") {
                        eprintln!("cannot write --per-seed: {e}");
                        std::process::exit(2);
                    }
                }
                if let Err(e) = w.flush() {
                    eprintln!("cannot write --per-seed: {e}");
                    std::process::exit(2);
                }
            }
            let r = |k: usize| median(traces.iter().map(|t| regret_at(t, k, tf.optimum)).collect());
            if verbose && traces.len() >= 20 {
                // Each run of 10 seeds is a "10-seed figure" like the reference's: their spread and how
                // many are at or below BoTorch's.
                let refs = botorch_reference(tf.name);
                for (k, reference) in [(20, refs.0), (40, refs.1)] {
                    let blocks: Vec<f64> = traces
                        .chunks_exact(10)
                        .map(|b| median(b.iter().map(|t| regret_at(t, k, tf.optimum)).collect()))
                        .collect();
                    let lo = blocks.iter().copied().fold(f64::INFINITY, f64::min);
                    let hi = blocks.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    let met = blocks.iter().filter(|b| **b <= reference).count();
                    eprintln!(
                        "  @{k}: median {:.3e}, 10-seed medians {lo:.2e} .. {hi:.2e}, {met}/{} at or below BoTorch",
                        r(k),
                        blocks.len()
                    );
                }
            }
            rows.push(RegretRow {
                function: tf.name.into(),
                method: name.to_string(),
                regret_20: r(20),
                regret_40: r(40),
                seconds: t0.elapsed().as_secs_f64(),
            });
            if !json {
                eprintln!(
                    "{} {} done in {:.1}s",
                    tf.name,
                    name,
                    t0.elapsed().as_secs_f64()
                );
            }
        }
        let (b20, b40) = botorch_reference(tf.name);
        if b20.is_nan() || a.noise > 0.0 {
            // no BoTorch figures for this function or noise level in the binary: compare with
            // tools/botorch_bench.py (crate README)
            continue;
        }
        rows.push(RegretRow {
            function: tf.name.into(),
            method: "BoTorch 0.18 (reference)".into(),
            regret_20: b20,
            regret_40: b40,
            seconds: f64::NAN,
        });
        let (m20, m40) = botorch_measured(tf.name);
        rows.push(RegretRow {
            function: tf.name.into(),
            method: "BoTorch 0.18.0, seeds 0-9 run here".into(),
            regret_20: m20,
            regret_40: m40,
            seconds: f64::NAN,
        });
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&rows).expect("serializable")
        );
    } else {
        println!(
            "median simple regret over {seeds} seeds, kernel {:?}, fit in {:?} space, acquisition starts {:?} ({} raw), priors on {}, output scale {}",
            gp.kernel,
            gp.fit_space,
            acq.start_selection,
            acq.raw_samples,
            if gp.prior_on_value {
                "values"
            } else {
                "log values"
            },
            if gp.learn_outputscale {
                "learned"
            } else {
                "fixed 1"
            }
        );
        println!("| function | method | @20 | @40 | wall s (all seeds) |");
        println!("|---|---|---|---|---|");
        for r in &rows {
            let secs = if r.seconds.is_nan() {
                "-".to_string()
            } else {
                format!("{:.1}", r.seconds)
            };
            println!(
                "| {} | {} | {:.2e} | {:.2e} | {} |",
                r.function, r.method, r.regret_20, r.regret_40, secs
            );
        }
    }
}

#[derive(Serialize)]
struct LatencyRow {
    dim: usize,
    observations: usize,
    cold_seconds: f64,
    warm_seconds: f64,
}

/// A smooth test surface in any dimension with a little noise.
fn surface(x: &[f64], rng: &mut ChaCha8Rng) -> f64 {
    x.iter()
        .enumerate()
        .map(|(i, v)| (3.0 * v + i as f64).sin() + 0.5 * v * v)
        .sum::<f64>()
        + 0.01 * (rng.random::<f64>() - 0.5)
}

fn latency(json: bool) {
    let mut rows = Vec::new();
    for d in [1usize, 2, 4] {
        for n in [10usize, 50, 200, 1000] {
            let mut cfg = StudyConfig::new(vec![(0.0, 1.0); d], 1);
            cfg.schedule = AcquisitionSchedule::log_ei_only();
            let mut study = Study::new(cfg).expect("config");
            let sob = Sobol::new(d, 99).expect("dim");
            let mut rng = ChaCha8Rng::seed_from_u64(5);
            for i in 0..n as u64 {
                let x = sob.point(i);
                let y = surface(&x, &mut rng);
                study
                    .add_observation(
                        &x,
                        Outcome::Completed {
                            value: y,
                            noise_var: None,
                        },
                    )
                    .expect("valid");
            }
            let t0 = Instant::now();
            let _ = study.ask(1).expect("proposal");
            let cold = t0.elapsed().as_secs_f64();
            // one more observation, then a warm-started proposal as in a running study
            let x = sob.point(n as u64 + 7);
            let y = surface(&x, &mut rng);
            study
                .add_observation(
                    &x,
                    Outcome::Completed {
                        value: y,
                        noise_var: None,
                    },
                )
                .expect("valid");
            let t0 = Instant::now();
            let _ = study.ask(1).expect("proposal");
            let warm = t0.elapsed().as_secs_f64();
            if !json {
                eprintln!("d={d} n={n}: cold {cold:.3}s warm {warm:.3}s");
            }
            rows.push(LatencyRow {
                dim: d,
                observations: n,
                cold_seconds: cold,
                warm_seconds: warm,
            });
        }
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&rows).expect("serializable")
        );
    } else {
        println!("| dim | observations | cold proposal (s) | warm proposal (s) |");
        println!("|---|---|---|---|");
        for r in &rows {
            println!(
                "| {} | {} | {:.4} | {:.4} |",
                r.dim, r.observations, r.cold_seconds, r.warm_seconds
            );
        }
    }
}

fn main() {
    match Cli::parse().cmd {
        Cmd::Regret {
            json,
            seeds,
            kernel,
            prior_on_value,
            learn_outputscale,
            raw_samples,
            num_restarts,
            noise_min,
            lengthscale_max,
            lengthscale_min,
            model_check,
            output_warp,
            fit_restarts,
            warm_start,
            mean_prior_sigma,
            fit_space,
            start_eta,
            incumbent_start,
            botorch,
            ei_xi,
            n_initial,
            hyper_samples,
            mcmc_burn_in,
            mcmc_thin,
            mcmc_max_points,
            functions,
            methods,
            verbose,
            per_seed,
            noise,
        } => {
            if !(noise.is_finite() && (0.0..=10.0).contains(&noise)) {
                eprintln!("--noise must be in [0, 10], got {noise}");
                std::process::exit(2);
            }
            let mut gp = GpConfig::default();
            let mut acq = AcqOptConfig::default();
            if botorch {
                gp = GpConfig {
                    noise_bounds: (1e-4, gp.noise_bounds.1),
                    // GPyTorch's ConstantMean has no prior
                    mean_prior_sigma: 1e6,
                    restarts: 0,
                    fit_space: FitSpace::Value,
                    ..GpConfig::botorch()
                };
                acq.raw_samples = 512;
                acq.start_selection = StartSelection::Boltzmann { eta: 1.0 };
                acq.extra_starts = false;
            }
            match fit_space.as_deref() {
                Some("log") => gp.fit_space = FitSpace::Log,
                Some("value") => gp.fit_space = FitSpace::Value,
                Some(k) => {
                    eprintln!("unknown --fit-space {k} (log or value)");
                    std::process::exit(2);
                }
                None => {}
            }
            if let Some(eta) = start_eta {
                acq.start_selection = StartSelection::Boltzmann { eta };
            }
            if let Some(v) = incumbent_start {
                acq.extra_starts = v;
            }
            match kernel.as_deref() {
                Some("rbf") => gp.kernel = Kernel::Rbf,
                Some("matern52") => gp.kernel = Kernel::Matern52,
                Some(k) => {
                    eprintln!("unknown --kernel {k} (matern52 or rbf)");
                    std::process::exit(2);
                }
                None => {}
            }
            if let Some(v) = prior_on_value {
                gp.prior_on_value = v;
            }
            if let Some(v) = learn_outputscale {
                gp.learn_outputscale = v;
            }
            if let Some(v) = mean_prior_sigma {
                gp.mean_prior_sigma = v;
            }
            if let Some(v) = fit_restarts {
                gp.restarts = v;
            }
            if let Some(v) = warm_start {
                gp.warm_start_small = v;
            }
            if let Some(v) = noise_min {
                gp.noise_bounds.0 = v;
            }
            match output_warp.as_deref() {
                Some("none") => gp.output_warp = OutputWarp::None,
                Some("yeo-johnson") => gp.output_warp = OutputWarp::YeoJohnson,
                Some(k) => {
                    eprintln!("unknown --output-warp {k} (yeo-johnson or none)");
                    std::process::exit(2);
                }
                None => {}
            }
            if let Some(v) = lengthscale_min {
                gp.lengthscale_bounds.0 = v;
            }
            if let Some(v) = lengthscale_max {
                gp.lengthscale_bounds.1 = v;
            }
            if let Some(v) = raw_samples {
                acq.raw_samples = v;
            }
            if let Some(v) = hyper_samples {
                gp.hyper_samples = v;
            }
            if let Some(v) = mcmc_burn_in {
                gp.mcmc_burn_in = v;
            }
            if let Some(v) = mcmc_thin {
                gp.mcmc_thin = v;
            }
            if let Some(v) = mcmc_max_points {
                gp.mcmc_max_points = v;
            }
            if let Some(v) = num_restarts {
                acq.num_restarts = v;
            }
            let split = |s: Option<String>| {
                s.map(|s| {
                    s.split(',')
                        .map(|t| t.trim().to_lowercase())
                        .collect::<Vec<_>>()
                })
            };
            let model_check = model_check.unwrap_or(!botorch);
            regret(&RegretArgs {
                model_check,
                json,
                seeds,
                gp,
                acq,
                functions: split(functions),
                methods: split(methods),
                n_initial,
                botorch,
                ei_xi,
                verbose,
                per_seed,
                noise,
            })
        }
        Cmd::Latency { json } => latency(json),
        Cmd::Noise { data, bounds, json } => {
            if let Err(e) = noise(&data, &bounds, json) {
                eprintln!("bo-bench noise: {e}");
                std::process::exit(2);
            }
        }
    }
}

#[derive(serde::Deserialize)]
struct ObservationRow {
    design: Vec<f64>,
    j: f64,
    #[serde(default)]
    sem: Option<f64>,
}

#[derive(Serialize)]
struct NoiseRow {
    design: Vec<f64>,
    runs: usize,
    mean_j: f64,
    seed_sd: f64,
    mean_sem: Option<f64>,
    learned_noise_sd: f64,
}

fn noise(path: &std::path::Path, bounds: &[String], json: bool) -> Result<(), String> {
    let bounds: Vec<(f64, f64)> = bounds
        .iter()
        .map(|b| {
            let (lo, hi) = b
                .split_once(':')
                .ok_or_else(|| format!("--bounds {b}: expected LOWER:UPPER"))?;
            let p = |v: &str| {
                v.trim()
                    .parse::<f64>()
                    .map_err(|e| format!("--bounds {b}: {e}"))
            };
            Ok((p(lo)?, p(hi)?))
        })
        .collect::<Result<_, String>>()?;
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut study = Study::new(StudyConfig::new(bounds, 0)).map_err(|e| e.to_string())?;
    let mut rows: Vec<ObservationRow> = Vec::new();
    for (i, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let r: ObservationRow = serde_json::from_str(line)
            .map_err(|e| format!("{} line {}: {e}", path.display(), i + 1))?;
        study
            .add_observation(
                &r.design,
                Outcome::Completed {
                    value: r.j,
                    noise_var: r.sem.map(|s| s * s),
                },
            )
            .map_err(|e| format!("{} line {}: {e}", path.display(), i + 1))?;
        rows.push(r);
    }
    let gp = study
        .fit_model(1)
        .map_err(|e| e.to_string())?
        .ok_or("no observations")?;
    let mut designs: Vec<Vec<f64>> = Vec::new();
    for r in &rows {
        if !designs.contains(&r.design) {
            designs.push(r.design.clone());
        }
    }
    let n_designs = designs.len();
    let mut out = Vec::new();
    for d in designs {
        let runs: Vec<&ObservationRow> = rows.iter().filter(|r| r.design == d).collect();
        if runs.len() < 2 {
            continue;
        }
        let n = runs.len() as f64;
        let mean_j = runs.iter().map(|r| r.j).sum::<f64>() / n;
        let var = runs.iter().map(|r| (r.j - mean_j).powi(2)).sum::<f64>() / (n - 1.0);
        let sems: Vec<f64> = runs.iter().filter_map(|r| r.sem).collect();
        out.push(NoiseRow {
            learned_noise_sd: gp.learned_noise_at(&d).map_err(|e| e.to_string())?.sqrt(),
            design: d,
            runs: runs.len(),
            mean_j,
            seed_sd: var.sqrt(),
            mean_sem: (!sems.is_empty()).then(|| sems.iter().sum::<f64>() / sems.len() as f64),
        });
    }
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&out).map_err(|e| e.to_string())?
        );
        return Ok(());
    }
    println!(
        "{} observations, {} distinct designs; GP noise (standardized) {:.3e}",
        rows.len(),
        n_designs,
        gp.hyper().noise
    );
    println!(
        "{:>16} {:>5} {:>9} {:>9} {:>9} {:>17}",
        "design", "runs", "mean J", "seed sd", "mean SEM", "learned noise sd"
    );
    for r in &out {
        println!(
            "{:>16} {:>5} {:>9.3} {:>9.3} {:>9} {:>17.3}",
            format!("{:?}", r.design),
            r.runs,
            r.mean_j,
            r.seed_sd,
            r.mean_sem.map_or("-".into(), |s| format!("{s:.3}")),
            r.learned_noise_sd
        );
    }
    Ok(())
}
