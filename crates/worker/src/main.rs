//! `worker --url URL [--token T] [--threads N] [--name NAME]`: leases trials from a coordinator
//! until stopped; Ctrl-C / SIGTERM hands the current lease back. See the crate README.

use skate_worker::run;

use std::path::PathBuf;
use std::time::Duration;

use clap::Parser;
use skate_api::Client;
use skate_api::wire::ObjectiveKind;
use tracing_subscriber::EnvFilter;

#[derive(Parser, Debug)]
#[command(
    name = "worker",
    version,
    about = "Lease designs from a skate coordinator, train them, post J and the policy"
)]
struct Args {
    /// Coordinator URL.
    #[arg(long, env = "SKATE_URL")]
    url: String,
    /// Worker token (else --token-file, else env SKATE_WORKER_TOKEN).
    #[arg(long)]
    token: Option<String>,
    #[arg(long)]
    token_file: Option<PathBuf>,
    /// Threads for the simulator and the networks of one training.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Name in the coordinator's records (default: host-pid).
    #[arg(long)]
    name: Option<String>,
    /// Folder for training runs.
    #[arg(long, default_value = "worker-runs")]
    work_dir: PathBuf,
    /// Objective kinds to take (default: all).
    #[arg(long, value_delimiter = ',')]
    kinds: Option<Vec<String>>,
    /// Exit after this many trials.
    #[arg(long)]
    max_trials: Option<u64>,
    /// Exit after this many seconds without work.
    #[arg(long)]
    idle_exit: Option<f64>,
    /// First retry wait (ms) when the coordinator is unreachable; doubles up to --backoff-cap-ms.
    #[arg(long, default_value_t = 100)]
    backoff_base_ms: u64,
    #[arg(long, default_value_t = 5000)]
    backoff_cap_ms: u64,
    /// Keep the run folders of finished trials.
    #[arg(long)]
    keep_runs: bool,
}

fn parse_kinds(k: Option<Vec<String>>) -> anyhow::Result<Vec<ObjectiveKind>> {
    let Some(k) = k else {
        return Ok(vec![ObjectiveKind::Rl, ObjectiveKind::Analytic]);
    };
    k.iter()
        .map(|s| match s.trim() {
            "rl" => Ok(ObjectiveKind::Rl),
            "analytic" => Ok(ObjectiveKind::Analytic),
            o => anyhow::bail!("unknown objective kind {o:?} (rl, analytic)"),
        })
        .collect()
}

async fn main_inner() -> anyhow::Result<()> {
    let a = Args::parse();
    let token = match (a.token, a.token_file) {
        (Some(t), _) => Some(t),
        (None, Some(f)) => Some(
            std::fs::read_to_string(&f)
                .map_err(|e| anyhow::anyhow!("cannot read {}: {e}", f.display()))?
                .trim()
                .to_string(),
        ),
        (None, None) => std::env::var("SKATE_WORKER_TOKEN").ok(),
    };
    let name = a.name.unwrap_or_else(|| {
        let host = std::fs::read_to_string("/etc/hostname")
            .map(|h| h.trim().to_string())
            .unwrap_or_else(|_| "worker".into());
        format!("{host}-{}", std::process::id())
    });
    let cfg = run::WorkerConfig {
        name,
        threads: a.threads.max(1),
        work_dir: a.work_dir,
        kinds: parse_kinds(a.kinds)?,
        max_trials: a.max_trials,
        idle_exit: a.idle_exit.map(Duration::from_secs_f64),
        backoff_base: Duration::from_millis(a.backoff_base_ms.max(1)),
        backoff_cap: Duration::from_millis(a.backoff_cap_ms.max(a.backoff_base_ms.max(1))),
        keep_runs: a.keep_runs,
    };
    let client = Client::new(&a.url, token)?;
    let (tx, rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        skate_api::shutdown_signal().await;
        let _ = tx.send(true);
    });
    run::Worker::new(client, cfg, rx).run().await?;
    Ok(())
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    match main_inner().await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
