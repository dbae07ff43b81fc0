//! Analyses of trained policies (paper Sec. V). Each command writes its files into the folder
//! it is given and prints their paths.
//!
//! ```text
//! skate-analyze dircot  --policy walking=runs/walk/policy.safetensors --policy human=runs/h/policy.safetensors --out runs/analysis/dircot [--speed 1.5 --step-deg 15]
//! skate-analyze stop    --policy base=runs/hb/policy.safetensors --policy world=runs/hw/policy.safetensors --out runs/analysis/stop [--speed 2 --threshold 0.1]
//! skate-analyze heading --policy world=runs/hw/policy.safetensors --out runs/analysis/heading [--script cmds.toml | --segments 10]
//! skate-analyze replay  --policy runs/hw/policy.safetensors [--script cmds.toml] --out runs/analysis/replay.html
//! skate-analyze checkpoints --run base=runs/hb --run world=runs/hw --out runs/analysis/checkpoints [--every 2 --from 1000 --episodes 64 --steps 1000 --seed 777 [--seed 778] --average 300]
//! skate-analyze fidelity --full runs/full-0.2 --full runs/full-0.6 ... --cheap runs/ft-0.2 ... --out runs/analysis/fidelity [--at 50,75,100]
//! ```

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Parser, Subcommand, ValueEnum};
use skate_analysis::output::OutDir;
use skate_analysis::rollout::WorldMode;
use skate_analysis::{
    LabeledPolicy, axes, checkpoints, curves, dircot, dirgroups, fidelity, heading, load_labeled,
    load_script, replay, stop,
};

#[derive(Parser)]
#[command(
    about = "Directional CoT, stopping test, heading statistics and replays of trained skating policies"
)]
struct Cli {
    /// Worker threads for the rollouts (0: all cores).
    #[arg(long, global = true, default_value_t = 0)]
    threads: usize,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Args)]
struct Policies {
    /// A policy as LABEL=PATH (or PATH, labelled by its folder); repeat for several.
    #[arg(long = "policy", required = true)]
    policies: Vec<String>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Seed of the rollouts (they are deterministic for a given seed).
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(Clone, Copy, ValueEnum)]
enum Mode {
    /// World Frame policies get the body-frame command rotated by their heading every step.
    HoldBody,
    /// Commands are passed unchanged (world frame for a World Frame policy).
    AsScripted,
}

impl From<Mode> for WorldMode {
    fn from(m: Mode) -> Self {
        match m {
            Mode::HoldBody => WorldMode::HoldBody,
            Mode::AsScripted => WorldMode::AsScripted,
        }
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Steady-state CoT per body-frame command direction (paper Fig. 6): dircot.csv, dircot.json,
    /// dircot.svg, dircot.png.
    Dircot {
        #[command(flatten)]
        p: Policies,
        /// Commanded speed (m/s).
        #[arg(long, default_value_t = 1.5)]
        speed: f32,
        /// Degrees between directions.
        #[arg(long, default_value_t = 15.0)]
        step_deg: f64,
        /// Seconds of the command before measuring.
        #[arg(long, default_value_t = 2.0)]
        spin_up: f32,
        /// Seconds measured.
        #[arg(long, default_value_t = 4.0)]
        measure: f32,
        /// How World Frame policies are commanded.
        #[arg(long, value_enum, default_value_t = Mode::HoldBody)]
        world_mode: Mode,
        /// Compare two groups of seeds direction by direction, as A/B (policies labelled
        /// GROUP/NAME form groups, e.g. `--policy walking/s1=... --compare codesign/walking`);
        /// repeatable.
        #[arg(long)]
        compare: Vec<String>,
    },
    /// Per-axis controllability: every axis (v_x, v_y, yaw rate) commanded alone at fractions
    /// of the training range from random initial states; achieved against commanded and the
    /// gain (slope): axes.csv, axes_levels.csv, axes.json, axes.svg, axes.png.
    Axes {
        #[command(flatten)]
        p: Policies,
        /// Initial states (environments) per axis and level.
        #[arg(long, default_value_t = 32)]
        episodes: usize,
        /// Seconds each command is held.
        #[arg(long, default_value_t = 6.0)]
        seconds: f32,
        /// Seconds not measured at the start.
        #[arg(long, default_value_t = 2.0)]
        settle: f32,
        /// Command levels as fractions of the training range, comma-separated.
        #[arg(long, value_delimiter = ',', default_values_t = vec![-1.0, -0.75, -0.5, -0.25, 0.25, 0.5, 0.75, 1.0])]
        levels: Vec<f64>,
    },
    /// Stop from a steady forward speed: stop.csv, stop.json, stop_series.csv, stop.svg, stop.png.
    Stop {
        #[command(flatten)]
        p: Policies,
        /// Initial and commanded forward speed (m/s).
        #[arg(long, default_value_t = 2.0)]
        speed: f32,
        /// Seconds at that speed before the zero command.
        #[arg(long, default_value_t = 3.0)]
        steady: f32,
        /// Seconds of the zero command.
        #[arg(long, default_value_t = 6.0)]
        window: f32,
        /// Stopped below this planar speed (m/s).
        #[arg(long, default_value_t = 0.1)]
        threshold: f64,
        /// Ratio of two groups' mean stop times with its interval, as NUM/DEN (policies
        /// labelled GROUP/NAME form groups, e.g. `--policy world/s1=... --ratio world/base`).
        #[arg(long)]
        ratio: Option<String>,
    },
    /// Angle between the body x-axis and the velocity under world-frame commands:
    /// heading_bins.csv, heading_summary.csv, heading.json, heading.svg, heading.png,
    /// heading_script.toml (the commands played).
    Heading {
        #[command(flatten)]
        p: Policies,
        /// A command script (TOML) instead of random commands.
        #[arg(long)]
        script: Option<PathBuf>,
        /// Random commands: number of segments, seconds each, speed range (m/s).
        #[arg(long, default_value_t = 10)]
        segments: usize,
        #[arg(long, default_value_t = 4.0)]
        segment_s: f32,
        #[arg(long, default_value_t = 0.5)]
        speed_min: f32,
        #[arg(long, default_value_t = 1.5)]
        speed_max: f32,
        /// Only steps faster than this count (m/s).
        #[arg(long, default_value_t = 0.3)]
        min_speed: f64,
        /// Seconds skipped after each new command.
        #[arg(long, default_value_t = 1.0)]
        settle: f64,
        /// Histogram bin width (deg).
        #[arg(long, default_value_t = 10.0)]
        bin_deg: f64,
    },
    /// Training curves of one or more runs (their metrics.jsonl): curves.svg, curves.png.
    Curves {
        /// A run folder (or its metrics.jsonl) as LABEL=PATH or PATH; repeat for several.
        #[arg(long = "run", required = true)]
        runs: Vec<String>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Moving average over this many iterations.
        #[arg(long, default_value_t = 20)]
        window: usize,
    },
    /// Every (or every k-th) checkpoint of one or more runs evaluated deterministically, as
    /// `skate-train eval` does, against env steps: checkpoints.csv, checkpoints.json,
    /// checkpoints.svg, checkpoints.png.
    Checkpoints {
        /// A run folder (holding checkpoints/) as LABEL=PATH or PATH; repeat for several.
        #[arg(long = "run", required = true)]
        runs: Vec<String>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        /// Evaluate every k-th checkpoint (the last one always).
        #[arg(long, default_value_t = 1)]
        every: usize,
        /// Skip the checkpoints before this iteration (they still enter `--average` windows).
        #[arg(long, default_value_t = 0)]
        from: u64,
        /// Episodes (parallel environments) per checkpoint and seed.
        #[arg(long, default_value_t = 64)]
        episodes: usize,
        /// Policy steps per episode.
        #[arg(long, default_value_t = 1000)]
        steps: usize,
        /// Evaluation seed; repeat to pool several (`--seed 777 --seed 778 --episodes 256`:
        /// docs/results.md's 512 test episodes).
        #[arg(long = "seed", default_values_t = [777])]
        seeds: Vec<u64>,
        /// Evaluate at each checkpoint k the mean actor of the checkpoints k - N ..= k: what
        /// `[averaging] iterations = N` would have shipped had the run stopped at k.
        #[arg(long, default_value_t = 0)]
        average: u64,
    },
    /// Whether a cheap design evaluation ranks designs as full training does: full-budget run
    /// folders and cheap run folders (e.g. fine-tunes) paired by design; Spearman's rho of the
    /// two J, both argmins, the bias and spread of cheap - full, the full J's seed-to-seed
    /// spread, and every policy's tracking: fidelity.json, fidelity.csv, fidelity.svg/png.
    Fidelity {
        /// A full-budget run folder (summary.json, policy); repeat, several seeds per design
        /// allowed.
        #[arg(long = "full", required = true)]
        full: Vec<PathBuf>,
        /// A cheap run folder; repeat.
        #[arg(long = "cheap", required = true)]
        cheap: Vec<PathBuf>,
        /// Read the cheap runs at these iterations too (their metrics' J and the checkpoint
        /// saved there): what shorter cheap runs would have measured.
        #[arg(long, value_delimiter = ',')]
        at: Vec<usize>,
        /// Label of the cheap evaluation in the figure.
        #[arg(long, default_value = "fine-tune")]
        label: String,
        #[arg(long)]
        out: PathBuf,
        /// Episodes of every policy's tracking check.
        #[arg(long, default_value_t = 128)]
        episodes: usize,
        #[arg(long, default_value_t = 1000)]
        steps: usize,
        #[arg(long, default_value_t = 777)]
        seed: u64,
    },
    /// A self-contained HTML replay of one policy playing a command script.
    Replay {
        /// The policy, PATH or LABEL=PATH.
        #[arg(long)]
        policy: String,
        /// A command script (TOML); the built-in 11 s tour without it.
        #[arg(long)]
        script: Option<PathBuf>,
        /// The HTML file to write.
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// How World Frame policies are commanded.
        #[arg(long, value_enum, default_value_t = Mode::AsScripted)]
        world_mode: Mode,
    },
}

fn load_all(specs: &[String]) -> anyhow::Result<Vec<LabeledPolicy>> {
    let mut out = Vec::new();
    for s in specs {
        let p = load_labeled(s)?;
        if out.iter().any(|q: &LabeledPolicy| q.label == p.label) {
            anyhow::bail!(
                "two policies are labelled {:?}: name them LABEL=PATH",
                p.label
            );
        }
        tracing::info!(label = %p.label, frame = ?p.policy.config.env.command_frame, "loaded {s}");
        out.push(p);
    }
    Ok(out)
}

/// A run folder given as LABEL=PATH or PATH (labelled by the folder's name).
fn run_spec(spec: &str) -> (String, PathBuf) {
    match skate_analysis::split_label(spec) {
        Some((l, p)) => (l.to_string(), PathBuf::from(p)),
        None => {
            let p = PathBuf::from(spec);
            let label = p
                .file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_else(|| spec.to_string());
            (label, p)
        }
    }
}

fn print(out: &OutDir) {
    for p in &out.written {
        println!("wrote {}", p.display());
    }
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_target(false)
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    if cli.threads > 0 {
        rayon::ThreadPoolBuilder::new()
            .num_threads(cli.threads)
            .build_global()
            .context("starting the thread pool")?;
    }
    let t0 = std::time::Instant::now();
    match cli.cmd {
        Cmd::Dircot {
            p,
            speed,
            step_deg,
            spin_up,
            measure,
            world_mode,
            compare,
        } => {
            let policies = load_all(&p.policies)?;
            let names: Vec<&str> =
                skate_analysis::stats::group_names(policies.iter().map(|p| p.label.as_str()));
            let mut pairs = Vec::new();
            for spec in &compare {
                let Some((a, b)) = spec.split_once('/') else {
                    anyhow::bail!("--compare {spec}: expected A/B, two group names");
                };
                for g in [a, b] {
                    if !names.contains(&g) {
                        anyhow::bail!("--compare {spec}: no policy is in group {g:?}");
                    }
                }
                pairs.push((a.to_string(), b.to_string()));
            }
            let cfg = dircot::DirCotConfig {
                speed,
                step_deg,
                spin_up_s: spin_up,
                measure_s: measure,
                seed: p.seed,
                parallel: true,
                world_mode: world_mode.into(),
            };
            let rows = dircot::run(&policies, &cfg)?;
            let mut out = OutDir::create(&p.out)?;
            out.write("dircot.csv", dircot::csv(&rows))?;
            out.json("dircot.json", &rows)?;
            out.figure("dircot", &dircot::polar_svg(&rows, &cfg))?;
            if names.len() < policies.len() || !pairs.is_empty() {
                let g = dirgroups::groups(&rows);
                out.write("dircot_groups.csv", dirgroups::groups_csv(&g))?;
                out.figure("dircot_groups", &dirgroups::svg(&g, &cfg))?;
                let comparisons: Vec<dirgroups::DirComparison> = pairs
                    .iter()
                    .map(|(a, b)| dirgroups::compare(&rows, a, b))
                    .collect();
                for c in &comparisons {
                    let safe = |g: &str| -> String {
                        g.chars()
                            .map(|ch| {
                                if ch.is_ascii_alphanumeric() || ch == '-' {
                                    ch
                                } else {
                                    '_'
                                }
                            })
                            .collect()
                    };
                    out.write(
                        &format!("dircot_{}_vs_{}.csv", safe(&c.a), safe(&c.b)),
                        dirgroups::compare_csv(c),
                    )?;
                    println!(
                        "{} cheaper than {} in {} of {} directions (95 % interval of the difference below 0: {:?} deg), {} cheaper in {}, {} not resolved",
                        c.a,
                        c.b,
                        c.a_cheaper,
                        c.directions,
                        c.a_cheaper_at,
                        c.b,
                        c.b_cheaper,
                        c.unresolved
                    );
                }
                out.json(
                    "dircot_groups.json",
                    &serde_json::json!({"groups": g, "comparisons": comparisons}),
                )?;
            }
            for r in rows.iter().filter(|r| r.fell) {
                tracing::warn!(policy = %r.policy, direction = r.direction_deg, "fell: no CoT for this direction");
            }
            print(&out);
        }
        Cmd::Axes {
            p,
            episodes,
            seconds,
            settle,
            levels,
        } => {
            let policies = load_all(&p.policies)?;
            let cfg = axes::AxesConfig {
                episodes,
                seconds,
                settle_s: settle,
                levels,
                seed: p.seed,
            };
            let r = axes::run(&policies, &cfg)?;
            let mut out = OutDir::create(&p.out)?;
            out.write("axes.csv", axes::axes_csv(&r))?;
            out.write("axes_levels.csv", axes::levels_csv(&r))?;
            out.json("axes.json", &r)?;
            out.figure("axes", &axes::svg(&r))?;
            for a in &r.axes {
                println!(
                    "{}: {} gain {:.3} +- {:.3}, mean |error| {:.3} {}, {} falls in {} runs",
                    a.policy,
                    a.axis.name(),
                    a.gain,
                    a.gain_se,
                    a.abs_error,
                    a.axis.unit(),
                    a.falls,
                    a.measured + a.falls
                );
            }
            print(&out);
        }
        Cmd::Stop {
            p,
            speed,
            steady,
            window,
            threshold,
            ratio,
        } => {
            let policies = load_all(&p.policies)?;
            let cfg = stop::StopConfig {
                speed,
                steady_s: steady,
                window_s: window,
                threshold,
                seed: p.seed,
            };
            let res = stop::run(&policies, &cfg)?;
            let mut out = OutDir::create(&p.out)?;
            let results: Vec<stop::StopResult> = res.iter().map(|r| r.0.clone()).collect();
            let series: Vec<stop::StopSeries> = res
                .iter()
                .map(|r| stop::StopSeries {
                    policy: r.1.policy.clone(),
                    points: r.1.points.clone(),
                })
                .collect();
            out.write("stop.csv", stop::csv(&results))?;
            out.json("stop.json", &results)?;
            out.write("stop_series.csv", stop::series_csv(&series))?;
            let groups = stop::groups(&results);
            let ratio = match ratio.as_deref() {
                None => None,
                Some(spec) => {
                    let Some((a, b)) = spec.split_once('/') else {
                        anyhow::bail!("--ratio {spec}: expected NUM/DEN, two group names");
                    };
                    for g in [a, b] {
                        if !groups.iter().any(|x| x.group == g) {
                            anyhow::bail!("--ratio {spec}: no policy is in group {g:?}");
                        }
                    }
                    let r = stop::ratio(&results, a, b);
                    if r.is_none() {
                        tracing::warn!(
                            "--ratio {spec}: needs two policies that stopped in each group"
                        );
                    }
                    r
                }
            };
            out.json(
                "stop_groups.json",
                &serde_json::json!({"groups": groups, "ratio": ratio}),
            )?;
            for g in &groups {
                if g.policies > 1 || groups.len() > 1 {
                    println!(
                        "group {}: {} of {} stopped, mean stop time {}{}",
                        g.group,
                        g.stopped,
                        g.policies,
                        g.stop_time_s.map_or("-".into(), |t| format!("{t:.2} s")),
                        g.stop_time_ci
                            .map_or(String::new(), |(lo, hi)| format!(" (95 % {lo:.2}-{hi:.2})"))
                    );
                }
            }
            if let Some(r) = &ratio {
                println!(
                    "stop time {}/{}: {:.2} (95 % {:.2}-{:.2})",
                    r.numerator, r.denominator, r.ratio, r.ci.0, r.ci.1
                );
            }
            out.figure("stop", &stop::svg(&res, &cfg))?;
            for r in &results {
                if r.speed_at_command < 0.8 * speed as f64 {
                    tracing::warn!(policy = %r.policy, "only {:.2} m/s when the zero command came: the policy did not hold {speed} m/s", r.speed_at_command);
                }
                match r.stop_time_s {
                    Some(t) => println!(
                        "{}: stopped in {t:.2} s over {:.2} m",
                        r.policy,
                        r.stop_distance_m.unwrap_or(f64::NAN)
                    ),
                    None => println!("{}: {}", r.policy, r.outcome),
                }
            }
            print(&out);
        }
        Cmd::Heading {
            p,
            script,
            segments,
            segment_s,
            speed_min,
            speed_max,
            min_speed,
            settle,
            bin_deg,
        } => {
            let policies = load_all(&p.policies)?;
            let cfg = heading::HeadingConfig {
                min_speed,
                bin_deg,
                settle_s: settle,
                segments,
                segment_s,
                speed_range: [speed_min, speed_max],
                seed: p.seed,
                script: script.map(load_script).transpose()?,
            };
            let res = heading::run(&policies, &cfg)?;
            let mut out = OutDir::create(&p.out)?;
            out.write("heading_bins.csv", heading::bins_csv(&res))?;
            out.write("heading_summary.csv", heading::summary_csv(&res))?;
            out.json("heading.json", &res)?;
            out.figure("heading", &heading::svg(&res, &cfg))?;
            out.write(
                "heading_script.toml",
                toml::to_string(&cfg.command_script()).context("writing the script as TOML")?,
            )?;
            print(&out);
        }
        Cmd::Curves { runs, out, window } => {
            let mut loaded = Vec::new();
            for spec in &runs {
                let (label, path) = run_spec(spec);
                loaded.push(curves::load(&label, &path)?);
            }
            let mut dir = OutDir::create(&out)?;
            dir.figure("curves", &curves::svg(&loaded, window))?;
            print(&dir);
        }
        Cmd::Fidelity {
            full,
            cheap,
            at,
            label,
            out,
            episodes,
            steps,
            seed,
        } => {
            let check = fidelity::TrackingCheck {
                episodes,
                steps,
                seed,
            };
            let load = |d: &PathBuf, at: Option<usize>| {
                let r = fidelity::load_run(d, at, check)
                    .with_context(|| format!("reading {}", d.display()))?;
                eprintln!(
                    "{} @ {}: design {:?} J {:.3} +- {:.3} | lin err {:.3} | yaw err {:.3} | falls {:.1}%",
                    d.display(),
                    r.iteration,
                    r.design,
                    r.j,
                    r.j_sem,
                    r.lin_vel_error,
                    r.yaw_rate_error,
                    100.0 * r.fall_rate
                );
                anyhow::Ok(r)
            };
            let full: Vec<_> = full
                .iter()
                .map(|d| load(d, None))
                .collect::<Result<_, _>>()?;
            let mut dir = OutDir::create(&out)?;
            dir.json("full-runs.json", &full)?;
            let mut budgets: Vec<Option<usize>> = at.iter().map(|k| Some(*k)).collect();
            budgets.push(None);
            let mut report = Vec::new();
            for b in budgets {
                let runs: Vec<_> = cheap.iter().map(|d| load(d, b)).collect::<Result<_, _>>()?;
                let name = match b {
                    Some(k) => format!("fidelity-{k}"),
                    None => "fidelity".to_string(),
                };
                // every cheap run, with or without a full run of its design
                dir.json(&format!("{name}-cheap-runs.json"), &runs)?;
                let a = fidelity::compare(&full, &runs)?;
                println!(
                    "{name}: {} designs | Spearman {:.3} | argmin full {:?} cheap {:?} | bias {:+.3} | spread {:.3} | full seed sd {} | cheap {:.2} M env steps, full {:.2} M",
                    a.rows.len(),
                    a.spearman,
                    a.argmin_full,
                    a.argmin_cheap,
                    a.bias,
                    a.spread,
                    a.full_seed_sd.map_or("-".into(), |s| format!("{s:.3}")),
                    a.cheap_env_steps / 1e6,
                    a.full_env_steps / 1e6
                );
                dir.write(&format!("{name}.csv"), fidelity::csv(&a))?;
                dir.figure(&name, &fidelity::figure(&a, &label))?;
                report.push((name, a));
            }
            dir.json("fidelity.json", &report)?;
            print(&dir);
        }
        Cmd::Checkpoints {
            runs,
            out,
            every,
            from,
            episodes,
            steps,
            seeds,
            average,
        } => {
            let settings = checkpoints::EvalSettings {
                episodes,
                steps,
                seeds,
                average,
            };
            type Todo = (String, u64, Vec<(u64, PathBuf)>, Option<f64>);
            let mut todo: Vec<Todo> = Vec::new();
            for spec in &runs {
                let (label, path) = run_spec(spec);
                if todo.iter().any(|(l, ..)| *l == label) {
                    anyhow::bail!("two runs are labelled {label:?}: name them LABEL=PATH");
                }
                let all = checkpoints::list(&path)?;
                let wall = checkpoints::wall_clock(&path)?;
                for (it, _) in checkpoints::select(&all, every)
                    .into_iter()
                    .filter(|(it, _)| *it >= from)
                {
                    let window = checkpoints::window(&all, it, average);
                    todo.push((label.clone(), it, window, wall.get(&it).copied()));
                }
            }
            let start = std::time::Instant::now();
            let mut rows = Vec::with_capacity(todo.len());
            for (k, (label, it, window, wall)) in todo.iter().enumerate() {
                let newest = &window.last().map(|w| w.1.display().to_string());
                let mut r = checkpoints::evaluate(label, *it, window, &settings)
                    .with_context(|| format!("evaluating {}", newest.as_deref().unwrap_or("?")))?;
                r.wall_seconds = *wall;
                let done = k + 1;
                let per = start.elapsed().as_secs_f64() / done as f64;
                tracing::info!(
                    "{done}/{} {label} iteration {it}: lin err {:.3} m/s, yaw err {:.3} rad/s, falls {} of {} | {:.1} s each, ETA {:.0} s",
                    todo.len(),
                    r.lin_vel_error,
                    r.yaw_rate_error,
                    r.falls,
                    r.episodes,
                    per,
                    per * (todo.len() - done) as f64
                );
                rows.push(r);
            }
            let reached = checkpoints::reached(&rows);
            for r in &reached {
                tracing::info!("{}", checkpoints::describe(r));
            }
            let mut dir = OutDir::create(&out)?;
            dir.write("checkpoints.csv", checkpoints::csv(&rows))?;
            dir.json(
                "checkpoints.json",
                &serde_json::json!({ "settings": settings, "reached": reached, "checkpoints": rows }),
            )?;
            dir.figure("checkpoints", &checkpoints::svg(&rows))?;
            print(&dir);
        }
        Cmd::Replay {
            policy,
            script,
            out,
            seed,
            world_mode,
        } => {
            let p = load_labeled(&policy)?;
            let script = match script {
                Some(s) => load_script(s)?,
                None => replay::default_script(),
            };
            let trace =
                skate_analysis::rollout::trace(&p.policy, &script, seed, world_mode.into())?;
            let html = replay::html(&p.policy, &p.label, &script, &trace)?;
            if let Some(d) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            }
            std::fs::write(&out, &html).with_context(|| format!("writing {}", out.display()))?;
            println!(
                "wrote {} ({} frames, {} kB)",
                out.display(),
                trace.iter().filter(|s| !s.failed).count(),
                html.len() / 1024
            );
        }
    }
    tracing::info!("done in {:.1} s", t0.elapsed().as_secs_f64());
    Ok(())
}
