//! Benchmarks of skate-bo.
//!
//! `bo-bench regret [--json] [--seeds N]`: median simple regret at 20 and 40 evaluations over
//! Forrester, Branin, Hartmann-3 and Hartmann-6 for skate-bo (LogEI, the setting BoTorch was
//! measured with, and the default phased schedule), random search and a pure Sobol design,
//! with BoTorch 0.18's numbers from issue 4 alongside.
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
use skate_bo::testfns::{TestFunction, BRANIN, FORRESTER, HARTMANN3, HARTMANN6};
use skate_bo::{AcquisitionSchedule, Kernel, Outcome, Study, StudyConfig};

#[derive(Parser)]
#[command(about = "skate-bo benchmarks")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Simple regret on standard test functions.
    Regret {
        #[arg(long)]
        json: bool,
        #[arg(long, default_value_t = 10)]
        seeds: u64,
        /// GP kernel: matern52 (default) or rbf.
        #[arg(long, default_value = "matern52")]
        kernel: String,
    },
    /// Proposal latency versus number of observations and dimension.
    Latency {
        #[arg(long)]
        json: bool,
    },
}

/// BoTorch 0.18 (SingleTaskGP + analytic LogEI, Sobol start of max(5, 2d)), from issue 4.
fn botorch_reference(name: &str) -> (f64, f64) {
    match name {
        "Forrester" => (2.8e-5, 1.2e-6),
        "Branin" => (0.10, 0.0010),
        "Hartmann-3" => (0.0086, 0.0053),
        "Hartmann-6" => (0.86, 0.047),
        _ => (f64::NAN, f64::NAN),
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

/// Running minimum of J after each evaluation.
fn trace_bo(tf: &TestFunction, seed: u64, budget: usize, schedule: AcquisitionSchedule, kernel: Kernel) -> Vec<f64> {
    let mut cfg = StudyConfig::new(tf.bounds.to_vec(), seed);
    cfg.schedule = schedule;
    cfg.gp.kernel = kernel;
    let mut study = Study::new(cfg).expect("valid config");
    let mut best = f64::INFINITY;
    let mut out = Vec::with_capacity(budget);
    for _ in 0..budget {
        let p = study.ask(1).expect("proposal").remove(0);
        let y = (tf.f)(&p.design);
        best = best.min(y);
        out.push(best);
        study.tell(p.trial_id, Outcome::Completed { value: y, noise_var: None }).expect("finite value");
    }
    out
}

fn trace_random(tf: &TestFunction, seed: u64, budget: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xABCD);
    let mut best = f64::INFINITY;
    (0..budget)
        .map(|_| {
            let x: Vec<f64> = tf.bounds.iter().map(|&(lo, hi)| rng.random_range(lo..hi)).collect();
            best = best.min((tf.f)(&x));
            best
        })
        .collect()
}

fn trace_sobol(tf: &TestFunction, seed: u64, budget: usize) -> Vec<f64> {
    let s = Sobol::new(tf.bounds.len(), seed).expect("dim");
    let mut best = f64::INFINITY;
    (0..budget as u64)
        .map(|i| {
            let x = skate_bo::optimizer::from_unit(tf.bounds, &s.point(i));
            best = best.min((tf.f)(&x));
            best
        })
        .collect()
}

#[derive(Serialize)]
struct RegretRow {
    function: String,
    method: String,
    regret_20: f64,
    regret_40: f64,
    seconds: f64,
}

fn regret(json: bool, seeds: u64, kernel: Kernel) {
    let mut rows = Vec::new();
    for tf in [FORRESTER, BRANIN, HARTMANN3, HARTMANN6] {
        let methods: [(&str, Box<dyn Fn(u64) -> Vec<f64>>); 4] = [
            ("skate-bo LogEI", Box::new(|s| trace_bo(&tf, s, 40, AcquisitionSchedule::log_ei_only(), kernel))),
            ("skate-bo phased", Box::new(|s| trace_bo(&tf, s, 40, AcquisitionSchedule::default(), kernel))),
            ("random", Box::new(|s| trace_random(&tf, s, 40))),
            ("sobol", Box::new(|s| trace_sobol(&tf, s, 40))),
        ];
        for (name, run) in methods.iter() {
            let t0 = Instant::now();
            let traces: Vec<Vec<f64>> = (0..seeds).map(run).collect();
            let r = |k: usize| median(traces.iter().map(|t| (t[k - 1] - tf.optimum).max(0.0)).collect());
            rows.push(RegretRow { function: tf.name.into(), method: name.to_string(), regret_20: r(20), regret_40: r(40), seconds: t0.elapsed().as_secs_f64() });
            if !json {
                eprintln!("{} {} done in {:.1}s", tf.name, name, t0.elapsed().as_secs_f64());
            }
        }
        let (b20, b40) = botorch_reference(tf.name);
        rows.push(RegretRow { function: tf.name.into(), method: "BoTorch 0.18 (issue 4)".into(), regret_20: b20, regret_40: b40, seconds: f64::NAN });
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&rows).expect("serializable"));
    } else {
        println!("median simple regret over {seeds} seeds, kernel {kernel:?}");
        println!("| function | method | @20 | @40 | wall s (all seeds) |");
        println!("|---|---|---|---|---|");
        for r in &rows {
            let secs = if r.seconds.is_nan() { "-".to_string() } else { format!("{:.1}", r.seconds) };
            println!("| {} | {} | {:.2e} | {:.2e} | {} |", r.function, r.method, r.regret_20, r.regret_40, secs);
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
    x.iter().enumerate().map(|(i, v)| (3.0 * v + i as f64).sin() + 0.5 * v * v).sum::<f64>() + 0.01 * (rng.random::<f64>() - 0.5)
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
                study.add_observation(&x, Outcome::Completed { value: y, noise_var: None }).expect("valid");
            }
            let t0 = Instant::now();
            let _ = study.ask(1).expect("proposal");
            let cold = t0.elapsed().as_secs_f64();
            // one more observation, then a warm-started proposal as in a running study
            let x = sob.point(n as u64 + 7);
            let y = surface(&x, &mut rng);
            study.add_observation(&x, Outcome::Completed { value: y, noise_var: None }).expect("valid");
            let t0 = Instant::now();
            let _ = study.ask(1).expect("proposal");
            let warm = t0.elapsed().as_secs_f64();
            if !json {
                eprintln!("d={d} n={n}: cold {cold:.3}s warm {warm:.3}s");
            }
            rows.push(LatencyRow { dim: d, observations: n, cold_seconds: cold, warm_seconds: warm });
        }
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&rows).expect("serializable"));
    } else {
        println!("| dim | observations | cold proposal (s) | warm proposal (s) |");
        println!("|---|---|---|---|");
        for r in &rows {
            println!("| {} | {} | {:.4} | {:.4} |", r.dim, r.observations, r.cold_seconds, r.warm_seconds);
        }
    }
}

fn main() {
    match Cli::parse().cmd {
        Cmd::Regret { json, seeds, kernel } => {
            let k = if kernel == "rbf" { Kernel::Rbf } else { Kernel::Matern52 };
            regret(json, seeds, k)
        }
        Cmd::Latency { json } => latency(json),
    }
}
