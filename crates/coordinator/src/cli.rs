//! The `coordinator` command line: `serve`, and the client commands (create, list, show,
//! pause, resume, cancel, enqueue, trials, leaderboard, events, download) that talk to a running
//! coordinator over HTTP.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};

use crate::auth::{self, Auth};
use crate::client::Client;
use crate::config::StudyConfig;
use crate::db::Durability;
use crate::server::{ServeOptions, serve};

#[derive(Parser, Debug)]
#[command(
    name = "coordinator",
    version,
    about = "Skating co-design coordinator: the service and its client commands"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Args, Debug, Clone)]
pub struct ServeArgs {
    /// SQLite database file (created if missing); artifacts go to `<db>.artifacts/` beside it.
    #[arg(long, default_value = "coordinator.db")]
    pub db: PathBuf,
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub bind: String,
    /// File holding the worker token (else env SKATE_WORKER_TOKEN).
    #[arg(long)]
    pub worker_token_file: Option<PathBuf>,
    /// File holding the admin token (else env SKATE_ADMIN_TOKEN).
    #[arg(long)]
    pub admin_token_file: Option<PathBuf>,
    /// Read-only queries need no token.
    #[arg(long)]
    pub public_reads: bool,
    /// Accept every call without a token (local development only).
    #[arg(long)]
    pub no_auth: bool,
    /// Largest JSON request body in bytes.
    #[arg(long, default_value_t = 1 << 20)]
    pub max_body: usize,
    /// Largest artifact upload in bytes.
    #[arg(long, default_value_t = 256 << 20)]
    pub max_artifact: usize,
    #[arg(long, value_enum, default_value_t = Durability::Normal)]
    pub durability: Durability,
}

#[derive(Args, Debug, Clone)]
pub struct ClientArgs {
    /// Coordinator URL.
    #[arg(
        long,
        env = "SKATE_URL",
        default_value = "http://127.0.0.1:8080",
        global = true
    )]
    pub url: String,
    /// Bearer token (admin for changes; env SKATE_ADMIN_TOKEN, else SKATE_TOKEN).
    #[arg(long, global = true)]
    pub token: Option<String>,
    /// Print raw JSON instead of tables.
    #[arg(long, global = true)]
    pub json: bool,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Run the coordinator service.
    Serve(ServeArgs),
    /// Create a study from a TOML or JSON config file (`objective.trainer.recipe` paths start
    /// from the file's folder).
    Create {
        file: PathBuf,
        /// Do nothing if a study of the same name exists (for init jobs that run on every
        /// start, e.g. the compose cluster's).
        #[arg(long)]
        if_absent: bool,
        #[command(flatten)]
        c: ClientArgs,
    },
    /// Exit 0 if the coordinator at --url answers /healthz, else 1 (container health checks:
    /// the runtime image has no shell or curl).
    Health {
        #[command(flatten)]
        c: ClientArgs,
    },
    /// List studies.
    List {
        #[command(flatten)]
        c: ClientArgs,
    },
    /// Show one study.
    Show {
        id: i64,
        #[command(flatten)]
        c: ClientArgs,
    },
    Pause {
        id: i64,
        #[command(flatten)]
        c: ClientArgs,
    },
    Resume {
        id: i64,
        #[command(flatten)]
        c: ClientArgs,
    },
    Cancel {
        id: i64,
        #[command(flatten)]
        c: ClientArgs,
    },
    /// Enqueue hand-chosen designs, e.g. `--design 0.3` or `--design 0.2,-0.1` (repeatable).
    Enqueue {
        id: i64,
        #[arg(long = "design", required = true)]
        designs: Vec<String>,
        #[arg(long)]
        note: Option<String>,
        #[command(flatten)]
        c: ClientArgs,
    },
    /// Start the confirmation phase: the `--top-k` best evaluated designs by the GP's posterior
    /// mean, each retrained `--seeds` more times with other seeds (once per study).
    Confirm {
        id: i64,
        #[arg(long, default_value_t = 3)]
        top_k: u32,
        #[arg(long, default_value_t = 2)]
        seeds: u32,
        #[command(flatten)]
        c: ClientArgs,
    },
    /// Enqueue the `--top-k` best evaluated designs of study `FROM` (by the GP's posterior mean,
    /// as the leaderboard ranks them) into study `--to`, `--seeds` runs each: a cheap study's
    /// pick retrained in a study of another fidelity (e.g. fine-tunes -> full trainings), where
    /// its J enters that study's own model.
    Promote {
        from: i64,
        #[arg(long)]
        to: i64,
        #[arg(long, default_value_t = 3)]
        top_k: u32,
        #[arg(long, default_value_t = 2)]
        seeds: u32,
        #[command(flatten)]
        c: ClientArgs,
    },
    /// List a study's trials.
    Trials {
        id: i64,
        #[command(flatten)]
        c: ClientArgs,
    },
    /// Print the leaderboard (by observed J and by the GP's predicted J).
    Leaderboard {
        id: i64,
        #[arg(long, default_value_t = 10)]
        limit: u32,
        #[command(flatten)]
        c: ClientArgs,
    },
    /// Print a study's event log.
    Events {
        id: i64,
        #[command(flatten)]
        c: ClientArgs,
    },
    /// Download a trial's policy checkpoint (or its training metrics, replay, dircot, ...).
    Download {
        trial: i64,
        #[arg(long, default_value = "checkpoint")]
        kind: String,
        #[arg(long, short)]
        out: PathBuf,
        #[command(flatten)]
        c: ClientArgs,
    },
    /// Write a study's data into a folder, readable without a coordinator: study.json (config,
    /// state), trials.json (every trial: design, seed, state, J, SEM, metrics), leaderboard.json,
    /// events.json, and each succeeded trial's policy as policies/trial-<id>.safetensors.
    Export {
        id: i64,
        #[arg(long, short)]
        out: PathBuf,
        /// Leave the policies out.
        #[arg(long)]
        no_policies: bool,
        #[command(flatten)]
        c: ClientArgs,
    },
}

/// `println!` for the client commands' output: a closed pipe (`coordinator events 1 | head`)
/// ends the process quietly with success instead of panicking, and any other failure to write
/// stdout ends it with a message and status 1.
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        if let Err(e) = writeln!(std::io::stdout().lock(), $($arg)*) {
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                std::process::exit(0);
            }
            eprintln!("error: writing to stdout: {e}");
            std::process::exit(1);
        }
    }};
}

fn client(c: &ClientArgs) -> anyhow::Result<Client> {
    let token = c
        .token
        .clone()
        .or_else(|| std::env::var("SKATE_ADMIN_TOKEN").ok())
        .or_else(|| std::env::var("SKATE_TOKEN").ok());
    Ok(Client::new(&c.url, token)?)
}

fn parse_design(s: &str) -> anyhow::Result<Vec<f64>> {
    s.split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .map_err(|e| anyhow::anyhow!("design value {v:?}: {e}"))
        })
        .collect()
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.6}")).unwrap_or_else(|| "-".into())
}

fn print_json(v: &impl serde::Serialize) -> anyhow::Result<()> {
    out!("{}", serde_json::to_string_pretty(v)?);
    Ok(())
}

/// Run a parsed command line.
pub async fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Serve(a) => {
            let worker_token =
                auth::load_token(a.worker_token_file.as_deref(), "SKATE_WORKER_TOKEN")
                    .map_err(anyhow::Error::msg)?;
            let admin_token = auth::load_token(a.admin_token_file.as_deref(), "SKATE_ADMIN_TOKEN")
                .map_err(anyhow::Error::msg)?;
            auth::check_token_pair(worker_token.as_deref(), admin_token.as_deref())
                .map_err(anyhow::Error::msg)?;
            if !a.no_auth && (worker_token.is_none() || admin_token.is_none()) {
                anyhow::bail!(
                    "tokens missing: set SKATE_WORKER_TOKEN and SKATE_ADMIN_TOKEN (or --worker-token-file / --admin-token-file), or pass --no-auth for a local, trusted setup"
                );
            }
            let auth = Auth {
                worker_token,
                admin_token,
                public_reads: a.public_reads,
                disabled: a.no_auth,
            };
            let opts = ServeOptions {
                db: a.db,
                bind: a.bind,
                auth,
                max_body: a.max_body,
                max_artifact: a.max_artifact,
                durability: a.durability,
            };
            serve(opts, skate_api::shutdown_signal()).await?;
        }
        Command::Create { file, if_absent, c } => {
            let cfg = StudyConfig::from_file(&file).map_err(anyhow::Error::msg)?;
            let cl = client(&c)?;
            if if_absent {
                let list = cl.list_studies().await?;
                if let Some(s) = list.iter().find(|s| s.name == cfg.name) {
                    if c.json {
                        print_json(s)?;
                    } else {
                        out!("study {} '{}' exists ({})", s.id, s.name, s.state.as_str());
                    }
                    return Ok(());
                }
            }
            if let Some(path) = cfg.upload_before_create() {
                let bytes =
                    std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
                let sha = cl.upload(bytes).await?;
                if !c.json {
                    out!("uploaded the warm-start policy {} as {sha}", path.display());
                }
            }
            let s = cl.create_study(&cfg).await?;
            if c.json {
                print_json(&s)?;
            } else {
                out!("created study {} '{}'", s.summary.id, s.summary.name);
            }
        }
        Command::Health { c } => {
            let cl = client(&c)?;
            match tokio::time::timeout(std::time::Duration::from_secs(3), cl.healthz()).await {
                Ok(Ok(_)) => out!("ok {}", c.url),
                Ok(Err(e)) => anyhow::bail!("{} unhealthy: {e}", c.url),
                Err(_) => anyhow::bail!("{} did not answer /healthz within 3 s", c.url),
            }
        }
        Command::List { c } => {
            let list = client(&c)?.list_studies().await?;
            if c.json {
                return print_json(&list);
            }
            out!(
                "{:>4}  {:<24} {:<10} {:<9} {:>6} {:>6} {:>6} {:>6} {:>12}",
                "id",
                "name",
                "state",
                "objective",
                "done",
                "run",
                "queue",
                "budget",
                "best J"
            );
            for s in list {
                let done = s.counts.succeeded + s.counts.failed + s.counts.infeasible;
                out!(
                    "{:>4}  {:<24} {:<10} {:<9} {:>6} {:>6} {:>6} {:>6} {:>12}",
                    s.id,
                    s.name,
                    s.state.as_str(),
                    s.objective.as_str(),
                    done,
                    s.counts.running,
                    s.counts.queued,
                    s.trial_budget,
                    fmt_opt(s.best_j)
                );
            }
        }
        Command::Show { id, c } => print_json(&client(&c)?.study(id).await?)?,
        Command::Pause { id, c } => out!(
            "study {id}: {}",
            client(&c)?
                .study_action(id, "pause")
                .await?
                .summary
                .state
                .as_str()
        ),
        Command::Resume { id, c } => out!(
            "study {id}: {}",
            client(&c)?
                .study_action(id, "resume")
                .await?
                .summary
                .state
                .as_str()
        ),
        Command::Cancel { id, c } => out!(
            "study {id}: {}",
            client(&c)?
                .study_action(id, "cancel")
                .await?
                .summary
                .state
                .as_str()
        ),
        Command::Enqueue {
            id,
            designs,
            note,
            c,
        } => {
            let designs = designs
                .iter()
                .map(|d| parse_design(d))
                .collect::<anyhow::Result<Vec<_>>>()?;
            let r = client(&c)?.enqueue(id, designs, note).await?;
            out!("enqueued trials {:?}", r.trial_ids);
        }
        Command::Confirm {
            id,
            top_k,
            seeds,
            c,
        } => {
            let r = client(&c)?.confirm(id, top_k, seeds).await?;
            if c.json {
                return print_json(&r);
            }
            out!(
                "confirmation phase of study {id}: {} design(s) x {} seed(s), trials {:?}",
                r.designs.len(),
                r.seeds,
                r.trial_ids
            );
            for d in &r.designs {
                out!("  design {d:?}");
            }
        }
        Command::Promote {
            from,
            to,
            top_k,
            seeds,
            c,
        } => {
            let (designs, r) = promote(&client(&c)?, from, to, top_k, seeds).await?;
            if c.json {
                return print_json(&r);
            }
            out!(
                "promoted {} design(s) of study {from} into study {to} x {seeds} seed(s): trials {:?}",
                designs.len(),
                r.trial_ids
            );
            for d in &designs {
                out!("  design {d:?}");
            }
        }
        Command::Trials { id, c } => {
            let list = client(&c)?.trials(id).await?;
            if c.json {
                return print_json(&list);
            }
            out!(
                "{:>6} {:>4} {:<10} {:<10} {:>3} {:>12} {:>10}  design / iterations by attempt",
                "id",
                "#",
                "source",
                "state",
                "try",
                "J",
                "sem"
            );
            for t in list.trials {
                let spans: Vec<String> = t
                    .attempt_iterations
                    .iter()
                    .map(|a| format!("#{}: {}-{}", a.attempt, a.from_iteration, a.to_iteration))
                    .collect();
                out!(
                    "{:>6} {:>4} {:<10} {:<10} {:>3} {:>12} {:>10}  {:?} {}",
                    t.id,
                    t.number,
                    t.source.as_str(),
                    t.state.as_str(),
                    t.attempts,
                    fmt_opt(t.j),
                    fmt_opt(t.j_sem),
                    t.design,
                    spans.join(" ")
                );
            }
        }
        Command::Leaderboard { id, limit, c } => {
            let lb = client(&c)?.leaderboard(id, limit).await?;
            if c.json {
                return print_json(&lb);
            }
            print_leaderboard(&lb);
        }
        Command::Events { id, c } => {
            let ev = client(&c)?.events(id).await?;
            if c.json {
                return print_json(&ev);
            }
            for e in ev {
                out!("{:>6} {:>14} {:<16} {}", e.id, e.at_ms, e.kind, e.message);
            }
        }
        Command::Export {
            id,
            out,
            no_policies,
            c,
        } => {
            let cl = client(&c)?;
            let write = |name: &str, v: &dyn PrettyJson| -> anyhow::Result<()> {
                let p = out.join(name);
                std::fs::write(&p, v.pretty_json()? + "\n")
                    .with_context(|| format!("writing {}", p.display()))
            };
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let study = cl.study(id).await?;
            let trials = cl.trials(id).await?;
            write("study.json", &study)?;
            write("trials.json", &trials)?;
            write("leaderboard.json", &cl.leaderboard(id, 1000).await?)?;
            write("events.json", &cl.events(id).await?)?;
            let mut n = 0;
            if !no_policies {
                std::fs::create_dir_all(out.join("policies"))?;
                for t in trials
                    .trials
                    .iter()
                    .filter(|t| t.checkpoint_sha256.is_some())
                {
                    let data = cl.trial_artifact(t.id, "checkpoint").await?;
                    let p = out
                        .join("policies")
                        .join(format!("trial-{}.safetensors", t.id));
                    std::fs::write(&p, data).with_context(|| format!("writing {}", p.display()))?;
                    n += 1;
                }
            }
            out!(
                "exported study {id} '{}': {} trials, {n} policies, to {}",
                study.summary.name,
                trials.trials.len(),
                out.display()
            );
        }
        Command::Download {
            trial,
            kind,
            out,
            c,
        } => {
            let data = client(&c)?.trial_artifact(trial, &kind).await?;
            std::fs::write(&out, &data)
                .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", out.display()))?;
            out!(
                "wrote {} bytes ({kind} of trial {trial}, sha256 {}) to {}",
                data.len(),
                crate::artifacts::sha256_hex(&data),
                out.display()
            );
        }
    }
    Ok(())
}

/// Pretty JSON of any serializable value behind a `dyn` (for writers of several files).
pub trait PrettyJson {
    fn pretty_json(&self) -> anyhow::Result<String>;
}

impl<T: serde::Serialize> PrettyJson for T {
    fn pretty_json(&self) -> anyhow::Result<String> {
        Ok(serde_json::to_string_pretty(self)?)
    }
}

fn fmt_design(d: &[f64]) -> String {
    let v: Vec<String> = d.iter().map(|x| format!("{x:.4}")).collect();
    format!("[{}]", v.join(", "))
}

/// Prints a leaderboard as the `leaderboard` command does.
pub fn print_leaderboard(lb: &crate::api::Leaderboard) {
    out!("by observed J (lower is better):");
    out!(
        "{:>4} {:>6} {:>10} {:>8} {:>10} {:>8} {:>8} {:>8} {:>6}  design / fidelity",
        "rank",
        "trial",
        "J",
        "sem",
        "GP mean",
        "GP std",
        "lin err",
        "yaw err",
        "falls"
    );
    for e in &lb.by_observed {
        let t = e.tracking.as_ref();
        out!(
            "{:>4} {:>6} {:>10} {:>8} {:>10} {:>8} {:>8} {:>8} {:>6}  {} {}",
            e.rank,
            e.trial_id,
            format!("{:.4}", e.j),
            fmt_opt(e.j_sem),
            fmt_opt(e.predicted_j),
            fmt_opt(e.predicted_std),
            t.map_or("-".into(), |t| format!("{:.3}", t.lin_vel_error)),
            t.map_or("-".into(), |t| format!("{:.3}", t.yaw_rate_error)),
            t.map_or("-".into(), |t| format!("{:.1}%", 100.0 * t.fall_rate)),
            fmt_design(&e.design),
            e.fidelity.clone().unwrap_or_default()
        );
    }
    if lb.by_observed.iter().any(|e| e.tracking.is_some()) {
        out!(
            "(lin err m/s, yaw err rad/s, falls: the trained policy on commands of its training distribution)"
        );
    }
    if !lb.by_predicted.is_empty() {
        out!("by the GP's predicted J:");
        for e in &lb.by_predicted {
            out!(
                "{:>4} {:>6} {:>12} {:>10}  {:?}",
                e.rank,
                e.trial_id,
                fmt_opt(e.predicted_j),
                fmt_opt(e.predicted_std),
                e.design
            );
        }
    }
    match (&lb.predicted_best, &lb.model_note) {
        (Some(b), _) => out!(
            "GP predicted best: design {:?}, J = {:.6} +- {:.6}",
            b.design,
            b.mean,
            b.std
        ),
        (None, Some(n)) => out!("no GP ranking: {n}"),
        _ => {}
    }
    if let Some(c) = &lb.confirmation {
        out!(
            "confirmation phase: the top {} design(s) by the GP, {} more seed(s) each: {}",
            c.designs.len(),
            c.seeds,
            c.designs
                .iter()
                .map(|d| fmt_design(d))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if !lb.replicated.is_empty() {
        out!("designs trained with several seeds (mean J and its 95 % interval over the runs):");
        out!(
            "{:>5} {:>10} {:>21} {:>9} {:>10} {:>8} {:>6}  design / trials",
            "runs",
            "mean J",
            "95 % CI",
            "seed sd",
            "GP mean",
            "lin err",
            "falls"
        );
        for r in &lb.replicated {
            let t = r.tracking.as_ref();
            out!(
                "{:>5} {:>10} {:>21} {:>9} {:>10} {:>8} {:>6}  {} {:?}",
                r.trial_numbers.len(),
                format!("{:.4}", r.mean_j),
                format!("[{:.3}, {:.3}]", r.ci_low, r.ci_high),
                format!("{:.3}", r.seed_std),
                fmt_opt(r.predicted_j),
                t.map_or("-".into(), |t| format!("{:.3}", t.lin_vel_error)),
                t.map_or("-".into(), |t| format!("{:.1}%", 100.0 * t.fall_rate)),
                fmt_design(&r.design),
                r.trial_numbers
            );
        }
    }
}

/// Enqueues the `top_k` best evaluated designs of study `from` (the leaderboard's ranking by
/// the GP's posterior mean, replicates of a design counted once) into study `to`, `seeds` runs
/// each, and returns the designs and the new trials. Refuses `from == to` (that is the
/// confirmation phase), counts outside 1..=[`crate::config::MAX_CONFIRM`], and a study without
/// a model ranking; the target refuses designs outside its box (422), so nothing is enqueued
/// then.
pub async fn promote(
    cl: &Client,
    from: i64,
    to: i64,
    top_k: u32,
    seeds: u32,
) -> anyhow::Result<(Vec<Vec<f64>>, crate::api::EnqueueResponse)> {
    let max = crate::config::MAX_CONFIRM;
    if from == to {
        anyhow::bail!(
            "promote into the same study is its confirmation phase: `coordinator confirm {from}`"
        );
    }
    if !(1..=max).contains(&top_k) || !(1..=max).contains(&seeds) {
        anyhow::bail!("--top-k and --seeds must be in 1..={max}, got {top_k} and {seeds}");
    }
    let lb = cl.leaderboard(from, 1000).await?;
    if lb.by_predicted.is_empty() {
        anyhow::bail!(
            "study {from} has no ranking by the GP{}",
            lb.model_note.map_or(String::new(), |n| format!(": {n}"))
        );
    }
    let mut designs: Vec<Vec<f64>> = Vec::new();
    for e in &lb.by_predicted {
        if designs.len() == top_k as usize {
            break;
        }
        if !designs.contains(&e.design) {
            designs.push(e.design.clone());
        }
    }
    let runs: Vec<Vec<f64>> = designs
        .iter()
        .flat_map(|d| std::iter::repeat_n(d.clone(), seeds as usize))
        .collect();
    let note = format!(
        "(promoted from study {from}: top {} designs by the GP x {seeds} seeds)",
        designs.len()
    );
    let r = cl.enqueue(to, runs, Some(note)).await?;
    Ok((designs, r))
}
