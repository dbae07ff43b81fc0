//! Train one design by itself (no coordinator), resume a run, or evaluate a policy.
//!
//! ```text
//! skate-train run --config configs/train/human-1d-base.toml --out runs/human-1d [--iterations N] [--seed S]
//! skate-train resume --run runs/human-1d [--iterations N]
//! skate-train eval --policy runs/human-1d/policy.safetensors [--episodes 256] [--script cmds.toml] [--json]
//! skate-train select --run runs/human-1d [--checkpoints 4] [--episodes 128] [--seed S]
//! skate-train average --run runs/human-1d --from 1300 [--to 1500] [--out policy-averaged.safetensors]
//! ```

use std::ops::ControlFlow;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand};
use skate_trainer::TrainConfig;

#[derive(Parser)]
#[command(about = "Train a skating policy for one design and measure its cost of transport J")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Train a design from a config file into a run folder.
    Run {
        #[arg(long)]
        config: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Override budget.iterations.
        #[arg(long)]
        iterations: Option<usize>,
        /// Override budget.num_envs.
        #[arg(long)]
        envs: Option<usize>,
        /// Override the seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Override the design parameters (comma-separated radians).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        params: Option<Vec<f64>>,
        /// Override init.policy: the trained policy the run starts from (`[init]`).
        #[arg(long)]
        init: Option<PathBuf>,
    },
    /// Continue a run from its newest checkpoint.
    Resume {
        #[arg(long)]
        run: PathBuf,
        /// Train to this many iterations instead of the config's budget.
        #[arg(long)]
        iterations: Option<usize>,
    },
    /// Checkpoint selection on a finished run, as `[selection]` does at the end of training:
    /// scores the newest checkpoint and the ones before it on held-out episodes, copies the
    /// best to the run's policy.safetensors and writes selection.json beside it. The options
    /// override the run config's `[selection]` table.
    Select {
        #[arg(long)]
        run: PathBuf,
        /// Candidates, the newest checkpoint included (at least 2).
        #[arg(long)]
        checkpoints: Option<usize>,
        #[arg(long)]
        episodes: Option<usize>,
        #[arg(long)]
        seed: Option<u64>,
        #[arg(long)]
        json: bool,
    },
    /// Average the actors of a run's saved checkpoints from iteration `--from` to `--to` (the
    /// newest by default) into one policy file for `eval`; the newest of them supplies the
    /// observation normaliser, critic and config.
    Average {
        #[arg(long)]
        run: PathBuf,
        #[arg(long)]
        from: u64,
        #[arg(long)]
        to: Option<u64>,
        /// Where to write the policy (default: RUN/policy-averaged.safetensors).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Time training: env steps/s of collection, of the PPO update and end to end, over
    /// `--iterations` iterations of `--config` after two warm-up iterations (a throwaway run
    /// folder in the system temp directory).
    Bench {
        #[arg(long)]
        config: PathBuf,
        #[arg(long, default_value_t = 20)]
        iterations: usize,
        #[arg(long)]
        json: bool,
    },
    /// The floor that a finite acceleration and top speed set under `eval`'s linear tracking
    /// error: what an ideal robot whose planar velocity changes by at most `--accel` m/s^2, up
    /// to `--max-speed` m/s, would score on the config's command distribution (resampled as in
    /// training, each episode from rest). One row per acceleration, one column per top speed.
    Floor {
        #[arg(long)]
        config: PathBuf,
        /// Accelerations (m/s^2), comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "0.25,0.5,0.75,1,1.5,2")]
        accel: Vec<f32>,
        /// Top speeds (m/s), comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "0.8,1,1.2,1.5")]
        max_speed: Vec<f32>,
        /// Policy steps per episode (as `eval --steps`).
        #[arg(long, default_value_t = 1000)]
        steps: usize,
        #[arg(long, default_value_t = 2000)]
        episodes: usize,
        #[arg(long, default_value_t = 12345)]
        seed: u64,
        #[arg(long)]
        json: bool,
    },
    /// Run a policy deterministically and report tracking errors, CoT and falls.
    Eval {
        #[arg(long)]
        policy: PathBuf,
        /// A command script (TOML); without it, commands are drawn from the training
        /// distribution.
        #[arg(long)]
        script: Option<PathBuf>,
        /// Episodes (parallel environments) to run. 256 by default: the figure then comes
        /// with a standard error of about 0.005 m/s (64 episodes gave figures about 0.02 m/s
        /// below the distribution's).
        #[arg(long, default_value_t = 256)]
        episodes: usize,
        /// Policy steps per episode when drawing commands.
        #[arg(long, default_value_t = 1000)]
        steps: usize,
        #[arg(long, default_value_t = 12345)]
        seed: u64,
        /// Policy steps between drawn commands, instead of the training config's (e.g. 200, the
        /// paper's interval, for a policy trained on another one).
        #[arg(long)]
        resample_steps: Option<usize>,
        /// Draw each action from the policy's Gaussian (its learned std, seeded by --seed) as
        /// the training rollouts do, instead of taking its mean: a diagnostic for a gap between
        /// training and evaluation (random commands only).
        #[arg(long)]
        sample_actions: bool,
        /// Evaluate on this design (its parameters in the policy's design space, e.g. `0.4`
        /// or `0.3,0.9`) instead of the one in the policy's config: for a design-conditioned
        /// policy (trained with `[design_range]`).
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        design: Option<Vec<f64>>,
        #[arg(long)]
        json: bool,
    },
}

/// Means over one segment of a scripted evaluation.
#[derive(serde::Serialize)]
struct SegmentSummary {
    segment: usize,
    command: [f32; 3],
    /// Mean body-frame linear velocity.
    v_body: [f32; 3],
    /// Mean body yaw rate.
    w_z: f32,
    lin_err: f32,
    yaw_err: f32,
    steps: usize,
    failed: bool,
}

fn segment_summaries(trace: &[skate_trainer::TraceStep]) -> Vec<SegmentSummary> {
    let mut out: Vec<SegmentSummary> = Vec::new();
    for t in trace {
        if out.last().is_none_or(|s| s.segment != t.segment) {
            out.push(SegmentSummary {
                segment: t.segment,
                command: t.command,
                v_body: [0.0; 3],
                w_z: 0.0,
                lin_err: 0.0,
                yaw_err: 0.0,
                steps: 0,
                failed: false,
            });
        }
        let s = out.last_mut().expect("pushed above");
        for k in 0..3 {
            s.v_body[k] += t.v_body[k];
        }
        s.w_z += t.w_body[2];
        s.lin_err += t.lin_err;
        s.yaw_err += t.yaw_err;
        s.steps += 1;
        s.failed |= t.failed;
    }
    for s in &mut out {
        let n = s.steps.max(1) as f32;
        for v in &mut s.v_body {
            *v /= n;
        }
        s.w_z /= n;
        s.lin_err /= n;
        s.yaw_err /= n;
    }
    out
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_target(false)
        .init();
    match Cli::parse().cmd {
        Cmd::Run {
            config,
            out,
            iterations,
            envs,
            seed,
            params,
            init,
        } => {
            let mut cfg = TrainConfig::from_file(&config)?;
            if let Some(p) = init {
                match &mut cfg.init {
                    Some(i) => i.policy = p,
                    None => anyhow::bail!(
                        "--init given for a config without [init] (which names the schedule iteration to continue from)"
                    ),
                }
            }
            if let Some(n) = iterations {
                cfg.budget.iterations = n;
            }
            if let Some(n) = envs {
                cfg.budget.num_envs = n;
            }
            if let Some(s) = seed {
                cfg.seed = s;
            }
            if let Some(p) = params {
                match &mut cfg.design {
                    skate_trainer::DesignSpec::Wheels { params, .. } => *params = p,
                    skate_trainer::DesignSpec::Plain => {
                        anyhow::bail!("--params given for a plain-feet design")
                    }
                }
            }
            cfg.validate()?;
            let s = skate_trainer::train(&cfg, &out, &mut |_| ControlFlow::Continue(()))
                .with_context(|| format!("training {}", config.display()))?;
            println!(
                "J = {:.4} +- {:.4} (sem) over {} steps x {} envs; {} iterations, {} env steps in {:.0} s; policy {}",
                s.j,
                s.j_sem,
                s.objective.steps,
                s.objective.envs,
                s.iterations,
                s.env_steps,
                s.wall_seconds,
                s.checkpoint.display()
            );
        }
        Cmd::Resume { run, iterations } => {
            let s = skate_trainer::resume(&run, iterations, &mut |_| ControlFlow::Continue(()))
                .with_context(|| format!("resuming {}", run.display()))?;
            println!(
                "J = {:.4} +- {:.4} (sem); {} iterations, {} env steps; policy {}",
                s.j,
                s.j_sem,
                s.iterations,
                s.env_steps,
                s.checkpoint.display()
            );
        }
        Cmd::Select {
            run,
            checkpoints,
            episodes,
            seed,
            json,
        } => {
            let mut cfg = TrainConfig::from_file(run.join("config.toml"))
                .with_context(|| format!("reading {}", run.join("config.toml").display()))?;
            let sel = &mut cfg.selection;
            if let Some(k) = checkpoints {
                sel.checkpoints = k;
            }
            if let Some(n) = episodes {
                sel.episodes = n;
            }
            if let Some(s) = seed {
                sel.seed = s;
            }
            cfg.validate()?;
            anyhow::ensure!(
                cfg.selection.enabled(),
                "selection needs at least 2 candidates (--checkpoints)"
            );
            let (newest, _) = skate_trainer::newest_checkpoint(&run)?;
            let report = skate_trainer::select_checkpoint(&cfg, &run, newest)
                .with_context(|| format!("selecting a checkpoint of {}", run.display()))?;
            let text = serde_json::to_string_pretty(&report)?;
            std::fs::write(run.join("selection.json"), &text)
                .with_context(|| format!("writing {}", run.join("selection.json").display()))?;
            if json {
                println!("{text}");
            } else {
                for c in &report.candidates {
                    println!(
                        "iteration {:>6}: lin err {:.3}, yaw err {:.3}, falls {:.1} %, score {:.3}{}",
                        c.iteration,
                        c.lin_vel_error,
                        c.yaw_rate_error,
                        100.0 * c.fall_rate,
                        c.score,
                        if c.iteration == report.chosen {
                            "  <- policy.safetensors"
                        } else {
                            ""
                        }
                    );
                }
            }
        }
        Cmd::Average { run, from, to, out } => {
            let to = to.unwrap_or(u64::MAX);
            anyhow::ensure!(from <= to, "--from {from} is after --to {to}");
            let found = skate_trainer::checkpoints_between(&run, from, to)?;
            anyhow::ensure!(
                !found.is_empty(),
                "no checkpoint of {} between iterations {from} and {to}",
                run.display()
            );
            let out = out.unwrap_or_else(|| run.join("policy-averaged.safetensors"));
            let r = skate_trainer::average_checkpoints(&found, &out)
                .with_context(|| format!("averaging the checkpoints of {}", run.display()))?;
            println!(
                "averaged the actors of {} checkpoints (iterations {}..={}) into {}",
                r.iterations.len(),
                r.iterations[0],
                r.iterations[r.iterations.len() - 1],
                r.out.display()
            );
        }
        Cmd::Bench {
            config,
            iterations,
            json,
        } => {
            let warmup = 2;
            let cfg = TrainConfig::from_file(&config)?
                .for_benchmark(iterations + warmup)
                .with_context(|| format!("benchmarking {}", config.display()))?;
            let dir =
                std::env::temp_dir().join(format!("skate-train-bench-{}", std::process::id()));
            let per_iteration = cfg.steps_per_iteration() as f64;
            let (mut steps, mut collect, mut update) = (0.0f64, 0.0f64, 0.0f64);
            let run = skate_trainer::train(&cfg, &dir, &mut |m| {
                if m.iteration > warmup {
                    steps += per_iteration;
                    collect += m.collect_seconds;
                    update += m.update_seconds;
                }
                ControlFlow::Continue(())
            });
            // The run folder is throwaway either way.
            let _ = std::fs::remove_dir_all(&dir);
            // The trainer measured the host's load over the run, warm-up included.
            let cpu_load = run
                .with_context(|| format!("training {}", config.display()))?
                .cpu_load;
            let host = skate_trainer::Host::current();
            let threads = if cfg.threads == 0 {
                host.cores
            } else {
                cfg.threads
            };
            let r = serde_json::json!({
                "host": &host,
                "cpu_load": cpu_load,
                "envs": cfg.budget.num_envs,
                "threads": threads,
                "iterations": iterations,
                "collect_steps_per_s": steps / collect.max(1e-9),
                "update_samples_per_s": steps / update.max(1e-9),
                "end_to_end_steps_per_s": steps / (collect + update).max(1e-9),
            });
            if json {
                println!("{r}");
            } else {
                println!(
                    "{} envs, {} threads, {} iterations: collection {:.0} env steps/s, PPO update {:.0} rollout samples/s ({} epochs), end to end {:.0} env steps/s",
                    cfg.budget.num_envs,
                    threads,
                    iterations,
                    r["collect_steps_per_s"].as_f64().unwrap_or(f64::NAN),
                    r["update_samples_per_s"].as_f64().unwrap_or(f64::NAN),
                    cfg.ppo.num_learning_epochs,
                    r["end_to_end_steps_per_s"].as_f64().unwrap_or(f64::NAN),
                );
                println!("host: {host}");
                if let Some(load) = cpu_load {
                    // A figure measured while the hypervisor took a share of the cores is the
                    // neighbours' as much as ours.
                    println!("host load over the run (warm-up included): {load}");
                }
            }
        }
        Cmd::Floor {
            config,
            accel,
            max_speed,
            steps,
            episodes,
            seed,
            json,
        } => {
            let cfg = TrainConfig::from_file(&config)?;
            if let Some(a) = accel
                .iter()
                .chain(&max_speed)
                .find(|a| !(a.is_finite() && **a >= 0.0))
            {
                anyhow::bail!("{a}: accelerations and speeds must be finite and >= 0");
            }
            let c = &cfg.env.commands;
            let dt = cfg.env.sim.policy_dt();
            let mut rows = Vec::new();
            for &a in &accel {
                for &v in &max_speed {
                    rows.push(serde_json::json!({
                        "accel": a,
                        "max_speed": v,
                        "lin_err_floor": c.tracking_floor(a, v, dt, steps, episodes, seed),
                    }));
                }
            }
            if json {
                println!("{}", serde_json::Value::Array(rows));
            } else {
                println!(
                    "commands up to {} m/s, resampled every {} steps ({:.1} s), {} episodes x {} steps from rest",
                    c.lin_vel_max,
                    c.resample_steps,
                    c.resample_steps as f32 * dt,
                    episodes,
                    steps
                );
                let head: Vec<String> = max_speed.iter().map(|v| format!("top {v} m/s")).collect();
                println!("| max acceleration (m/s^2) | {} |", head.join(" | "));
                println!("|---|{}", "---|".repeat(max_speed.len()));
                for (i, a) in accel.iter().enumerate() {
                    let cells: Vec<String> = rows[i * max_speed.len()..(i + 1) * max_speed.len()]
                        .iter()
                        .map(|r| format!("{:.3}", r["lin_err_floor"].as_f64().unwrap_or(f64::NAN)))
                        .collect();
                    println!("| {a} | {} |", cells.join(" | "));
                }
            }
        }
        Cmd::Eval {
            policy,
            script,
            episodes,
            steps,
            seed,
            resample_steps,
            sample_actions,
            design,
            json,
        } => {
            anyhow::ensure!(
                !(sample_actions && script.is_some()),
                "--sample-actions applies to random-command evaluations, not to --script"
            );
            let mut p = skate_trainer::Policy::load(&policy)
                .with_context(|| format!("loading {}", policy.display()))?;
            if let Some(d) = design {
                p.set_design(&d)?;
            }
            if let Some(n) = resample_steps {
                anyhow::ensure!(n >= 1, "--resample-steps must be at least 1");
                p.config.env.commands.resample_steps = n;
            }
            let mut segments = Vec::new();
            let report = match script {
                Some(path) => {
                    let s = skate_trainer::CommandScript::from_file(&path)?;
                    let (report, trace) = skate_trainer::run_script(&p, &s, seed)?;
                    segments = segment_summaries(&trace);
                    report
                }
                None => {
                    let choice = if sample_actions {
                        skate_trainer::ActionChoice::Sampled { seed }
                    } else {
                        skate_trainer::ActionChoice::Mean
                    };
                    skate_trainer::evaluate_random_with(&p, episodes, steps, seed, choice)?
                }
            };
            if json {
                let mut v = serde_json::to_value(&report)?;
                if !segments.is_empty() {
                    v["segments"] = serde_json::to_value(&segments)?;
                }
                println!("{v}");
            } else {
                for s in &segments {
                    println!(
                        "segment {}: command [{:.2}, {:.2}, {:.2}] -> mean body velocity [{:.2}, {:.2}, {:.2}], lin err {:.3}, yaw err {:.3}, {} steps{}",
                        s.segment,
                        s.command[0],
                        s.command[1],
                        s.command[2],
                        s.v_body[0],
                        s.v_body[1],
                        s.w_z,
                        s.lin_err,
                        s.yaw_err,
                        s.steps,
                        if s.failed { " (fell)" } else { "" }
                    );
                }
                // the walking baseline has no wheels: no rolling fraction to report
                let rolling = match p.config.design {
                    skate_trainer::DesignSpec::Plain => "no wheels".to_string(),
                    _ => format!(
                        "rolling {:.0} % of wheel distance",
                        100.0 * report.roll_fraction
                    ),
                };
                // the standard errors exist for drawn commands only (one script run has none)
                let pm = |se: f64| {
                    if se > 0.0 {
                        format!(" +- {se:.3}")
                    } else {
                        String::new()
                    }
                };
                println!(
                    "{} episodes, {} steps: lin vel error {:.3}{} m/s, yaw rate error {:.3}{} rad/s, CoT {:.3}, falls {} ({:.1} %), {rolling}, speed {:.2} m/s",
                    report.episodes,
                    report.steps,
                    report.lin_vel_error,
                    pm(report.lin_vel_error_se),
                    report.yaw_rate_error,
                    pm(report.yaw_rate_error_se),
                    report.cot,
                    report.falls,
                    100.0 * report.fall_rate,
                    report.speed
                );
                let mut group = "";
                for b in &report.breakdown {
                    if b.group != group {
                        group = &b.group;
                        println!("  by {group}:");
                    }
                    println!(
                        "    {:>8}: {:>4.1} % of steps, lin err {:.3}, yaw err {:.3}, falls {}",
                        b.label,
                        100.0 * b.fraction,
                        b.lin_vel_error,
                        b.yaw_rate_error,
                        b.falls
                    );
                }
                if !report.falls_by_cause.is_empty() {
                    let causes: Vec<String> = report
                        .falls_by_cause
                        .iter()
                        .map(|(c, n)| format!("{c} {n}"))
                        .collect();
                    println!("  falls by cause: {}", causes.join(", "));
                }
            }
        }
    }
    Ok(())
}
