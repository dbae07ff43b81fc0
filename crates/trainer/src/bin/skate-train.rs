//! Train one design by itself (no coordinator), resume a run, or evaluate a policy.
//!
//! ```text
//! skate-train run --config configs/train/human-1d-base.toml --out runs/human-1d [--iterations N] [--seed S]
//! skate-train resume --run runs/human-1d [--iterations N]
//! skate-train eval --policy runs/human-1d/policy.safetensors [--episodes 32] [--script cmds.toml] [--json]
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
    },
    /// Continue a run from its newest checkpoint.
    Resume {
        #[arg(long)]
        run: PathBuf,
        /// Train to this many iterations instead of the config's budget.
        #[arg(long)]
        iterations: Option<usize>,
    },
    /// Run a policy deterministically and report tracking errors, CoT and falls.
    Eval {
        #[arg(long)]
        policy: PathBuf,
        /// A command script (TOML); without it, commands are drawn from the training
        /// distribution.
        #[arg(long)]
        script: Option<PathBuf>,
        /// Episodes (parallel environments) to run.
        #[arg(long, default_value_t = 32)]
        episodes: usize,
        /// Policy steps per episode when drawing commands.
        #[arg(long, default_value_t = 1000)]
        steps: usize,
        #[arg(long, default_value_t = 12345)]
        seed: u64,
        #[arg(long)]
        json: bool,
    },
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
        } => {
            let mut cfg = TrainConfig::from_file(&config)?;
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
        Cmd::Eval {
            policy,
            script,
            episodes,
            steps,
            seed,
            json,
        } => {
            let p = skate_trainer::Policy::load(&policy)
                .with_context(|| format!("loading {}", policy.display()))?;
            let report = match script {
                Some(path) => {
                    let s = skate_trainer::CommandScript::from_file(&path)?;
                    skate_trainer::run_script(&p, &s, seed)?.0
                }
                None => skate_trainer::evaluate_random(&p, episodes, steps, seed)?,
            };
            if json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!(
                    "{} episodes, {} steps: lin vel error {:.3} m/s, yaw rate error {:.3} rad/s, CoT {:.3}, falls {} ({:.1} %), rolling {:.0} % of wheel distance, speed {:.2} m/s",
                    report.episodes,
                    report.steps,
                    report.lin_vel_error,
                    report.yaw_rate_error,
                    report.cot,
                    report.falls,
                    100.0 * report.fall_rate,
                    100.0 * report.roll_fraction,
                    report.speed
                );
            }
        }
    }
    Ok(())
}
