//! `skate-local --config configs/study-quick.toml [--dir runs/NAME] [--workers N] [--threads T]`:
//! a coordinator on an embedded SQLite file plus local workers, until the study completes; then
//! the leaderboard and a report. Interrupt it and run it again to resume the same study.
//!
//! `skate-local --report-from URL --study ID --dir OUT`: only the report, of a study served by
//! a coordinator elsewhere (its admin token from `SKATE_ADMIN_TOKEN`, unless it serves public
//! reads).

use std::path::PathBuf;

use clap::Parser;
use skate_local::{LocalOptions, report_from, run};

#[derive(Parser)]
#[command(
    name = "skate-local",
    about = "Run a whole co-design study on this machine"
)]
struct Args {
    /// Study config (TOML or JSON).
    #[arg(long, default_value = "configs/study-quick.toml")]
    config: PathBuf,
    /// Folder for the database, runs and report (default runs/<study name>).
    #[arg(long)]
    dir: Option<PathBuf>,
    /// Local workers (default: one per core).
    #[arg(long)]
    workers: Option<usize>,
    /// Threads per training.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Only write the report (into --dir) of study --study served by the coordinator at this
    /// URL.
    #[arg(long, requires_all = ["study", "dir"])]
    report_from: Option<String>,
    /// The study of --report-from.
    #[arg(long)]
    study: Option<i64>,
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,sqlx=warn".into()),
        )
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    let a = Args::parse();
    if let (Some(url), Some(id), Some(dir)) = (&a.report_from, a.study, &a.dir) {
        let token = std::env::var("SKATE_ADMIN_TOKEN").ok();
        return match report_from(url, token, id, dir).await {
            Ok(d) => {
                println!("report: {}", d.join("report.md").display());
                std::process::ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e:#}");
                std::process::ExitCode::FAILURE
            }
        };
    }
    let workers = a
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    match run(LocalOptions {
        config: a.config,
        dir: a.dir,
        workers,
        threads: a.threads,
    })
    .await
    {
        Ok(_) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
