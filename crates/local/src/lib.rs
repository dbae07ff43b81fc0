//! One command for a whole study on this machine: a coordinator on an embedded SQLite file and
//! local workers in one process, until the study completes; then the leaderboard and a report
//! (best design, J, the GP posterior plot, the convergence plot).
//!
//! The database lives in the study's folder, so interrupting the command (Ctrl-C hands the
//! leases back) and running it again resumes the same study.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use rand::Rng;
use skate_api::wire::{
    Leaderboard, ObjectiveKind, PosteriorView, StudyState, TrialList, TrialState,
};
use skate_api::{Client, StudyConfig};
use skate_coordinator::auth::Auth;
use skate_coordinator::db::Durability;
use skate_coordinator::server::{ServeOptions, serve};
use skate_worker::{Worker, WorkerConfig};
use tokio::sync::watch;
use tracing::info;

/// What `skate-local` was asked to do.
#[derive(Clone, Debug)]
pub struct LocalOptions {
    /// Study config file (TOML or JSON).
    pub config: PathBuf,
    /// Folder for the database, the workers' runs and the report (default `runs/<study name>`).
    pub dir: Option<PathBuf>,
    /// Local workers (default: one per core).
    pub workers: usize,
    /// Threads per worker's training.
    pub threads: usize,
}

/// Runs the study to completion (or until Ctrl-C) and writes the report. Returns the report
/// folder.
pub async fn run(opts: LocalOptions) -> anyhow::Result<PathBuf> {
    let cfg = StudyConfig::from_file(&opts.config).map_err(anyhow::Error::msg)?;
    let dir = opts
        .dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(&cfg.name));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let db = dir.join("coordinator.db");

    // A free loopback port, and fresh tokens for this process's coordinator and workers.
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let bind = format!("127.0.0.1:{port}");
    let url = format!("http://{bind}");
    let token = |rng: &mut rand::rngs::ThreadRng| {
        (0..32)
            .map(|_| format!("{:x}", rng.random_range(0..16u8)))
            .collect::<String>()
    };
    let mut rng = rand::rng();
    let (admin_token, worker_token) = (token(&mut rng), token(&mut rng));
    let auth = Auth {
        worker_token: Some(worker_token.clone()),
        admin_token: Some(admin_token.clone()),
        public_reads: false,
        disabled: false,
    };
    let (stop_server_tx, mut stop_server_rx) = watch::channel(false);
    // The server runs on a runtime of its own thread (its future is not `Send`-general enough
    // for `tokio::spawn`).
    let opts_srv = ServeOptions {
        db: db.clone(),
        bind,
        auth,
        max_body: 1 << 20,
        max_artifact: 256 << 20,
        durability: Durability::Normal,
    };
    let server = std::thread::spawn(move || -> Result<(), String> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .map_err(|e| e.to_string())?;
        rt.block_on(serve(opts_srv, async move {
            let _ = stop_server_rx.wait_for(|s| *s).await;
        }))
        .map_err(|e| e.to_string())
    });
    let admin = Client::new(&url, Some(admin_token))?;
    let t0 = Instant::now();
    loop {
        if admin.healthz().await.is_ok() {
            break;
        }
        if server.is_finished() || t0.elapsed() > Duration::from_secs(20) {
            let why = match server.is_finished().then(|| server.join()) {
                Some(Ok(Err(e))) => e,
                _ => "it did not answer within 20 s".into(),
            };
            anyhow::bail!("the coordinator did not start: {why}");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }

    // The same study again if this folder already has it: that is what makes a rerun resume.
    let existing = admin
        .list_studies()
        .await?
        .into_iter()
        .find(|s| s.name == cfg.name);
    let id = match existing {
        Some(s) => {
            info!(
                study = s.id,
                "resuming study '{}' from {}",
                s.name,
                db.display()
            );
            if s.state == StudyState::Paused {
                admin.study_action(s.id, "resume").await?;
            }
            s.id
        }
        None => {
            if let Some(path) = cfg.upload_before_create() {
                let bytes =
                    std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
                let sha = admin.upload(bytes).await?;
                info!(artifact = %sha, "uploaded the warm-start policy {}", path.display());
            }
            let s = admin.create_study(&cfg).await?;
            info!(
                study = s.summary.id,
                "created study '{}' in {}",
                s.summary.name,
                db.display()
            );
            s.summary.id
        }
    };

    let (stop_tx, stop_rx) = watch::channel(false);
    let mut workers = Vec::new();
    for k in 0..opts.workers.max(1) {
        let client = Client::new(&url, Some(worker_token.clone()))?;
        let wc = WorkerConfig {
            name: format!("local-{k}"),
            threads: opts.threads.max(1),
            work_dir: dir.join("workers").join(k.to_string()),
            kinds: vec![ObjectiveKind::Rl, ObjectiveKind::Analytic],
            max_trials: None,
            idle_exit: None,
            backoff_base: Duration::from_millis(100),
            backoff_cap: Duration::from_millis(2000),
            keep_runs: false,
        };
        workers.push(tokio::spawn(Worker::new(client, wc, stop_rx.clone()).run()));
    }

    let started = Instant::now();
    let mut interrupted = false;
    let ctrl_c = skate_api::shutdown_signal();
    tokio::pin!(ctrl_c);
    let mut last_line = String::new();
    let state = loop {
        tokio::select! {
            _ = &mut ctrl_c => { interrupted = true; break None; }
            _ = tokio::time::sleep(Duration::from_secs(2)) => {}
        }
        let s = admin.study(id).await?.summary;
        let c = &s.counts;
        let done = c.succeeded + c.failed + c.infeasible + c.cancelled;
        let elapsed = started.elapsed().as_secs_f64();
        let eta = if done > 0 {
            elapsed / done as f64 * (s.trial_budget.saturating_sub(done)) as f64
        } else {
            f64::NAN
        };
        let line = format!(
            "study '{}': {}/{} trials done ({} running, {} failed), best J {}, {:.0} s elapsed, ETA {}",
            s.name,
            done,
            s.trial_budget,
            c.running,
            c.failed,
            s.best_j.map_or("-".into(), |j| format!("{j:.4}")),
            elapsed,
            if eta.is_finite() {
                format!("{eta:.0} s")
            } else {
                "-".into()
            }
        );
        if line != last_line {
            info!("{line}");
            last_line = line;
        }
        if matches!(s.state, StudyState::Completed | StudyState::Cancelled) {
            break Some(s.state);
        }
    };
    let _ = stop_tx.send(true);
    for w in workers {
        match w.await {
            Ok(Err(e)) => tracing::warn!("a worker stopped with an error: {e}"),
            Err(e) => tracing::warn!("a worker panicked: {e}"),
            Ok(Ok(())) => {}
        }
    }
    if interrupted || state.is_none() {
        let _ = stop_server_tx.send(true);
        let _ = server.join();
        anyhow::bail!(
            "interrupted: the leases were handed back; run the same command again to resume the study in {}",
            dir.display()
        );
    }

    let lb = admin.leaderboard(id, 20).await?;
    let trials = admin.trials(id).await?;
    let posterior = admin.posterior(id, 101).await.ok();
    println!();
    skate_coordinator::cli::print_leaderboard(&lb);
    let report = write_report(
        &dir.join("report"),
        &cfg.name,
        &lb,
        &trials,
        posterior.as_ref(),
    )?;
    println!("report: {}", report.display());
    let _ = stop_server_tx.send(true);
    let _ = server.join();
    Ok(report)
}

/// Writes the report of study `id` served by the coordinator at `url` into `dir` (see
/// [`write_report`]): for a study run elsewhere, e.g. a paper study banked from its own
/// coordinator. `token` is needed unless the coordinator serves public reads.
pub async fn report_from(
    url: &str,
    token: Option<String>,
    id: i64,
    dir: &Path,
) -> anyhow::Result<PathBuf> {
    let cl = Client::new(url, token)?;
    let study = cl.study(id).await?;
    let lb = cl.leaderboard(id, 1000).await?;
    let trials = cl.trials(id).await?;
    let posterior = cl.posterior(id, 101).await.ok();
    write_report(dir, &study.config.name, &lb, &trials, posterior.as_ref())
}

/// Writes `leaderboard.json`, `trials.json`, `posterior.json`, `convergence.svg`,
/// `posterior.svg` and `report.md` into `dir`.
pub fn write_report(
    dir: &Path,
    name: &str,
    lb: &Leaderboard,
    trials: &TrialList,
    posterior: Option<&PosteriorView>,
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir)?;
    let json =
        |v: &dyn skate_coordinator::cli::PrettyJson| -> anyhow::Result<String> { v.pretty_json() };
    std::fs::write(dir.join("leaderboard.json"), json(lb)?)?;
    std::fs::write(dir.join("trials.json"), json(trials)?)?;
    if let Some(p) = posterior {
        std::fs::write(dir.join("posterior.json"), json(p)?)?;
    }
    // Convergence: J of each succeeded trial in order, and the best so far.
    let mut done: Vec<(i64, f64)> = trials
        .trials
        .iter()
        .filter(|t| t.state == TrialState::Succeeded)
        .filter_map(|t| t.j.map(|j| (t.number, j)))
        .collect();
    done.sort_by_key(|(n, _)| *n);
    let xs: Vec<f64> = (1..=done.len()).map(|i| i as f64).collect();
    let js: Vec<f64> = done.iter().map(|(_, j)| *j).collect();
    let best: Vec<f64> = js
        .iter()
        .scan(f64::INFINITY, |b, &j| {
            *b = b.min(j);
            Some(*b)
        })
        .collect();
    let conv = svg_chart(
        "Convergence",
        "trial",
        "J (cost of transport)",
        &[
            Series {
                points: xs.iter().copied().zip(js.iter().copied()).collect(),
                color: "#9aa0a6",
                dots: true,
                band: None,
            },
            Series {
                points: steps(&xs, &best),
                color: "#1a73e8",
                dots: false,
                band: None,
            },
        ],
    );
    std::fs::write(dir.join("convergence.svg"), conv)?;
    let mut has_posterior = false;
    if let Some(p) = posterior {
        if let Some(slice) = p.slices.iter().find(|s| s.axes.len() == 1) {
            let axis = slice.axes[0];
            let pts: Vec<(f64, f64)> = slice
                .points
                .iter()
                .zip(&slice.mean)
                .map(|(x, m)| (x[axis], *m))
                .collect();
            let band: Vec<(f64, f64, f64)> = slice
                .points
                .iter()
                .zip(slice.mean.iter().zip(&slice.std))
                .map(|(x, (m, s))| (x[axis], m - 2.0 * s, m + 2.0 * s))
                .collect();
            let obs: Vec<(f64, f64)> = p.observations.iter().map(|(x, j)| (x[axis], *j)).collect();
            let svg = svg_chart(
                "GP posterior of J (mean +- 2 std) and observations",
                &format!("design parameter {axis} (rad)"),
                "J",
                &[
                    Series {
                        points: pts,
                        color: "#1a73e8",
                        dots: false,
                        band: Some(band),
                    },
                    Series {
                        points: obs,
                        color: "#d93025",
                        dots: true,
                        band: None,
                    },
                ],
            );
            std::fs::write(dir.join("posterior.svg"), svg)?;
            has_posterior = true;
        }
    }
    let mut md = format!("# Study '{name}'\n\n");
    match lb.by_observed.first() {
        Some(b) => writeln!(
            md,
            "Best observed: trial {} at design {:?}, J = {:.4}{}.",
            b.trial_id,
            b.design,
            b.j,
            b.j_sem
                .map_or(String::new(), |s| format!(" +- {s:.4} (sem)"))
        )?,
        None => writeln!(md, "No trial succeeded.")?,
    }
    match (&lb.predicted_best, &lb.model_note) {
        (Some(p), _) => writeln!(
            md,
            "\nGP's predicted best: design {:?}, J = {:.4} +- {:.4}.",
            p.design, p.mean, p.std
        )?,
        (None, Some(n)) => writeln!(md, "\nNo GP prediction: {n}.")?,
        _ => {}
    }
    writeln!(md, "\n![convergence](convergence.svg)")?;
    if has_posterior {
        writeln!(md, "\n![posterior](posterior.svg)")?;
    }
    writeln!(
        md,
        "\n| rank | trial | design | J | sem | lin err (m/s) | yaw err (rad/s) | falls | fidelity |\n|---|---|---|---|---|---|---|---|---|"
    )?;
    for e in &lb.by_observed {
        let t = e.tracking.as_ref();
        writeln!(
            md,
            "| {} | {} | {:?} | {:.4} | {} | {} | {} | {} | {} |",
            e.rank,
            e.trial_id,
            e.design,
            e.j,
            e.j_sem.map_or("-".into(), |s| format!("{s:.4}")),
            t.map_or("-".into(), |t| format!("{:.3}", t.lin_vel_error)),
            t.map_or("-".into(), |t| format!("{:.3}", t.yaw_rate_error)),
            t.map_or("-".into(), |t| format!("{:.1} %", 100.0 * t.fall_rate)),
            e.fidelity.as_deref().unwrap_or("-")
        )?;
    }
    writeln!(
        md,
        "\nTracking: the trial's trained policy, deterministic, on commands of its training distribution (the worker's check after training)."
    )?;
    let other: Vec<_> = trials
        .trials
        .iter()
        .filter(|t| matches!(t.state, TrialState::Infeasible | TrialState::Failed))
        .collect();
    if !other.is_empty() {
        writeln!(md, "\nDesigns without a ranked J:\n")?;
        for t in other {
            writeln!(
                md,
                "- trial {} {:?}, {}: {}",
                t.id,
                t.design,
                t.state.as_str(),
                t.error.as_deref().unwrap_or("-")
            )?;
        }
    }
    std::fs::write(dir.join("report.md"), md)?;
    Ok(dir.to_path_buf())
}

/// One data series of a chart: a line (or dots) with an optional band (x, low, high).
pub struct Series {
    pub points: Vec<(f64, f64)>,
    pub color: &'static str,
    pub dots: bool,
    pub band: Option<Vec<(f64, f64, f64)>>,
}

/// A small self-contained SVG line chart with axes and tick labels.
pub fn svg_chart(title: &str, xlabel: &str, ylabel: &str, series: &[Series]) -> String {
    let (w, h, ml, mr, mt, mb) = (640.0, 400.0, 70.0, 20.0, 40.0, 50.0);
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    for s in series {
        for (x, y) in &s.points {
            xs.push(*x);
            ys.push(*y);
        }
        if let Some(b) = &s.band {
            for (x, lo, hi) in b {
                xs.push(*x);
                ys.push(*lo);
                ys.push(*hi);
            }
        }
    }
    let finite = |v: &Vec<f64>| {
        v.iter()
            .copied()
            .filter(|x| x.is_finite())
            .collect::<Vec<_>>()
    };
    let (xs, ys) = (finite(&xs), finite(&ys));
    let range = |v: &[f64]| {
        let (lo, hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        if !lo.is_finite() {
            (0.0, 1.0)
        } else if hi - lo < 1e-12 {
            (lo - 0.5, hi + 0.5)
        } else {
            let p = 0.05 * (hi - lo);
            (lo - p, hi + p)
        }
    };
    let (x0, x1) = range(&xs);
    let (y0, y1) = range(&ys);
    let px = |x: f64| ml + (x - x0) / (x1 - x0) * (w - ml - mr);
    let py = |y: f64| h - mb - (y - y0) / (y1 - y0) * (h - mt - mb);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n"
    );
    let _ = writeln!(
        s,
        "<text x=\"{}\" y=\"22\" text-anchor=\"middle\" font-size=\"15\">{}</text>",
        w / 2.0,
        esc(title)
    );
    let _ = writeln!(
        s,
        "<line x1=\"{ml}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" stroke=\"black\"/><line x1=\"{ml}\" y1=\"{mt}\" x2=\"{ml}\" y2=\"{}\" stroke=\"black\"/>",
        h - mb,
        w - mr,
        h - mb,
        h - mb
    );
    for i in 0..=5 {
        let (fx, fy) = (
            x0 + (x1 - x0) * i as f64 / 5.0,
            y0 + (y1 - y0) * i as f64 / 5.0,
        );
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            px(fx),
            h - mb + 16.0,
            tick(fx)
        );
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{:.1}\" text-anchor=\"end\">{}</text>",
            ml - 6.0,
            py(fy) + 4.0,
            tick(fy)
        );
        let _ = writeln!(
            s,
            "<line x1=\"{ml}\" y1=\"{:.1}\" x2=\"{}\" y2=\"{:.1}\" stroke=\"#eeeeee\"/>",
            py(fy),
            w - mr,
            py(fy)
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
        (ml + w - mr) / 2.0,
        h - 12.0,
        esc(xlabel)
    );
    let _ = writeln!(
        s,
        "<text x=\"16\" y=\"{}\" text-anchor=\"middle\" transform=\"rotate(-90 16 {})\">{}</text>",
        (mt + h - mb) / 2.0,
        (mt + h - mb) / 2.0,
        esc(ylabel)
    );
    for se in series {
        if let Some(b) = &se.band {
            let up: Vec<String> = b
                .iter()
                .filter(|p| p.1.is_finite() && p.2.is_finite())
                .map(|(x, _, hi)| format!("{:.1},{:.1}", px(*x), py(*hi)))
                .collect();
            let down: Vec<String> = b
                .iter()
                .rev()
                .filter(|p| p.1.is_finite() && p.2.is_finite())
                .map(|(x, lo, _)| format!("{:.1},{:.1}", px(*x), py(*lo)))
                .collect();
            let _ = writeln!(
                s,
                "<polygon points=\"{} {}\" fill=\"{}\" fill-opacity=\"0.18\" stroke=\"none\"/>",
                up.join(" "),
                down.join(" "),
                se.color
            );
        }
        let pts: Vec<String> = se
            .points
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .map(|(x, y)| format!("{:.1},{:.1}", px(*x), py(*y)))
            .collect();
        if se.dots {
            for p in &pts {
                let (cx, cy) = p.split_once(',').unwrap_or(("0", "0"));
                let _ = writeln!(
                    s,
                    "<circle cx=\"{cx}\" cy=\"{cy}\" r=\"4\" fill=\"{}\"/>",
                    se.color
                );
            }
        } else if !pts.is_empty() {
            let _ = writeln!(
                s,
                "<polyline points=\"{}\" fill=\"none\" stroke=\"{}\" stroke-width=\"2\"/>",
                pts.join(" "),
                se.color
            );
        }
    }
    s.push_str("</svg>\n");
    s
}

/// A staircase through (x, y): best-so-far holds until the next improvement.
fn steps(xs: &[f64], ys: &[f64]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(2 * xs.len());
    for (i, (&x, &y)) in xs.iter().zip(ys).enumerate() {
        if i > 0 {
            out.push((x, ys[i - 1]));
        }
        out.push((x, y));
    }
    out
}

fn tick(v: f64) -> String {
    if v.abs() >= 100.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.2}")
    } else {
        format!("{v:.3}")
    }
}

fn esc(t: &str) -> String {
    t.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}
