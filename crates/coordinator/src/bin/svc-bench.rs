//! Service benchmark: lease -> result round trips per second and their latency, with N
//! concurrent simulated workers on loopback (analytic objective, zero delay), against a
//! `coordinator serve` child process on a fresh database; and proposal latency as a GP study
//! grows.
//!
//! ```text
//! svc-bench roundtrips --workers 50,200 --secs 10 [--mode queued|prefetch|inline]
//! svc-bench proposals --sizes 10,50,100,200
//! ```
//! Round trips of the first `--warmup` seconds are not counted. With `--think-ms`, each worker
//! pauses an exponentially distributed time (that mean) between round trips, from a seeded
//! stream, and the workers start spread over one mean pause.
//!
//! `queued`: designs enqueued up front (proposals excluded, i.e. precomputed); `prefetch`: the
//! optimizer's background proposals (one ahead); `inline`: the proposal is computed inside the
//! lease request.

use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use clap::{Parser, Subcommand, ValueEnum};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Exp};
use skate_coordinator::api::*;
use skate_coordinator::{Client, StudyConfig};

#[derive(Parser)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum, Debug)]
enum Mode {
    Queued,
    Prefetch,
    Inline,
}

#[derive(Subcommand)]
enum Cmd {
    Roundtrips {
        #[arg(long, value_delimiter = ',', default_value = "50,200")]
        workers: Vec<usize>,
        #[arg(long, default_value_t = 10.0)]
        secs: f64,
        #[arg(long, value_enum, default_value_t = Mode::Queued)]
        mode: Mode,
        /// Mean pause (ms) of each simulated worker between round trips (0: closed loop,
        /// saturating). Pauses are exponentially distributed and the workers start spread over
        /// one mean pause, so the load arrives the way independent workers send it instead of
        /// in synchronized waves of `workers` requests.
        #[arg(long, default_value_t = 0)]
        think_ms: u64,
        /// Seconds at the start whose round trips are not counted (connection set-up and the
        /// first burst of every worker at once are not the steady state).
        #[arg(long, default_value_t = 1.0)]
        warmup: f64,
        /// Seed of the think-time stream.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    Proposals {
        #[arg(long, value_delimiter = ',', default_value = "10,50,100,200")]
        sizes: Vec<usize>,
    },
}

const TOKEN: &str = "bench-token-bench-admin";
/// Workers need a token of their own: `serve` refuses a worker token equal to the admin token.
const WORKER_TOKEN: &str = "bench-token-bench-worker";

struct Server {
    child: Child,
    url: String,
    _dir: PathBuf,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_dir_all(&self._dir);
    }
}

fn start_server() -> anyhow::Result<Server> {
    let bin = std::env::current_exe()?.with_file_name("coordinator");
    let dir = std::env::temp_dir().join(format!(
        "svc-bench-{}-{}",
        std::process::id(),
        rand::random::<u32>()
    ));
    std::fs::create_dir_all(&dir)?;
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    let child = Command::new(bin)
        .args(["serve", "--bind", &format!("127.0.0.1:{port}")])
        .arg("--db")
        .arg(dir.join("bench.db"))
        .env("SKATE_WORKER_TOKEN", WORKER_TOKEN)
        .env("SKATE_ADMIN_TOKEN", TOKEN)
        // SVC_BENCH_LOG=skate_coordinator::writer=debug shows the writer's slow batches.
        .env(
            "RUST_LOG",
            std::env::var("SVC_BENCH_LOG").unwrap_or_else(|_| "warn".into()),
        )
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()?;
    Ok(Server {
        child,
        url: format!("http://127.0.0.1:{port}"),
        _dir: dir,
    })
}

async fn wait_up(c: &Client) -> anyhow::Result<()> {
    for _ in 0..100 {
        if c.healthz().await.is_ok() {
            return Ok(());
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    anyhow::bail!("coordinator did not come up")
}

fn study(budget: u64, prefetch: usize, n_initial: usize) -> StudyConfig {
    StudyConfig::parse(&format!(
        "name = \"bench\"\ntrial_budget = {budget}\nmax_parallel = 100000\nlease_seconds = 120\n[objective]\nkind = \"analytic\"\nfunction = \"forrester\"\n[optimizer]\nprefetch = {prefetch}\nn_initial = {n_initial}\n"
    ))
    .expect("bench config")
}

fn pct(v: &[f64], p: f64) -> f64 {
    v.get(((v.len() as f64 * p) as usize).min(v.len().saturating_sub(1)))
        .copied()
        .unwrap_or(f64::NAN)
        * 1e3
}

/// One benchmark run's settings.
#[derive(Clone, Copy)]
struct Load {
    workers: usize,
    secs: f64,
    mode: Mode,
    think_ms: u64,
    warmup: f64,
    seed: u64,
}

async fn roundtrips(load: Load) -> anyhow::Result<()> {
    let Load {
        workers,
        secs,
        mode,
        think_ms,
        warmup,
        seed,
    } = load;
    let srv = start_server()?;
    let admin = Client::new(&srv.url, Some(TOKEN.into()))?;
    wait_up(&admin).await?;
    let (budget, prefetch, n_init) = match mode {
        Mode::Queued => (200_000, 1, 5),
        Mode::Prefetch => (200_000, 1, 1_000_000),
        Mode::Inline => (200_000, 0, 1_000_000),
    };
    // Prefetch/inline use the optimizer's Sobol initial design (n_initial = budget) so the
    // proposal cost is the service's, not a GP's; `proposals` measures the GP.
    let id = admin
        .create_study(&study(budget, prefetch, n_init.min(budget as usize)))
        .await?
        .summary
        .id;
    if let Mode::Queued = mode {
        for c in 0..20 {
            let d = (0..10_000)
                .map(|i| vec![((c * 10_000 + i) as f64 + 0.5) / 200_000.0])
                .collect();
            admin.enqueue(id, d, None).await?;
        }
    }
    let done = Arc::new(AtomicU64::new(0));
    let lat: Arc<Mutex<Vec<f64>>> = Arc::default();
    let lease_lat: Arc<Mutex<Vec<f64>>> = Arc::default();
    let start = Instant::now() + Duration::from_secs_f64(warmup);
    let deadline = start + Duration::from_secs_f64(secs);
    let think = (think_ms > 0).then(|| Exp::new(1.0 / think_ms as f64).expect("positive rate"));
    let mut tasks = Vec::new();
    for k in 0..workers {
        let (url, done, lat, lease_lat) = (
            srv.url.clone(),
            done.clone(),
            lat.clone(),
            lease_lat.clone(),
        );
        tasks.push(tokio::spawn(async move {
            let w = Client::new(&url, Some(TOKEN.into())).expect("client");
            let req = LeaseRequest {
                worker: format!("b{k}"),
                kinds: vec![ObjectiveKind::Analytic],
            };
            let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_mul(1_000_003) + k as u64);
            if think_ms > 0 {
                let offset = rng.random_range(0.0..think_ms as f64);
                tokio::time::sleep(Duration::from_secs_f64(offset / 1e3)).await;
            }
            let (mut l1, mut l2) = (Vec::new(), Vec::new());
            while Instant::now() < deadline {
                let t0 = Instant::now();
                let counted = t0 >= start;
                let Ok(r) = w.lease(&req).await else { continue };
                let l = match r {
                    LeaseResponse::Lease(l) => l,
                    LeaseResponse::NoWork { retry_after_ms, .. } => {
                        tokio::time::sleep(Duration::from_millis(retry_after_ms.min(20))).await;
                        continue;
                    }
                };
                if counted {
                    l2.push(t0.elapsed().as_secs_f64());
                }
                let j = skate_bo::testfns::forrester(&l.design);
                let post = ResultRequest {
                    trial_id: l.trial_id,
                    j,
                    j_sem: None,
                    metrics: None,
                    checkpoint_sha256: None,
                    metrics_sha256: None,
                    artifacts: Default::default(),
                };
                if w.result(l.lease_id, &post).await.is_ok() && counted {
                    done.fetch_add(1, Ordering::Relaxed);
                    l1.push(t0.elapsed().as_secs_f64());
                }
                if let Some(think) = &think {
                    let ms: f64 = think.sample(&mut rng);
                    tokio::time::sleep(Duration::from_secs_f64(ms / 1e3)).await;
                }
            }
            lat.lock().unwrap().extend(l1);
            lease_lat.lock().unwrap().extend(l2);
        }));
    }
    for t in tasks {
        t.await?;
    }
    let n = done.load(Ordering::Relaxed);
    let mut v = lat.lock().unwrap().clone();
    v.sort_by(f64::total_cmp);
    let mut lv = lease_lat.lock().unwrap().clone();
    lv.sort_by(f64::total_cmp);
    println!(
        "| {mode:?} | {workers} | {think_ms} | {:.0} | {:.2} | {:.2} | {:.2} | {:.2} |",
        n as f64 / secs,
        pct(&v, 0.5),
        pct(&v, 0.99),
        pct(&lv, 0.5),
        pct(&lv, 0.99)
    );
    Ok(())
}

async fn proposals(sizes: Vec<usize>) -> anyhow::Result<()> {
    let srv = start_server()?;
    let c = Client::new(&srv.url, Some(TOKEN.into()))?;
    wait_up(&c).await?;
    let max = *sizes.iter().max().unwrap_or(&10) as u64 + 1;
    let id = c.create_study(&study(max, 0, 5)).await?.summary.id;
    let req = LeaseRequest {
        worker: "p".into(),
        kinds: vec![ObjectiveKind::Analytic],
    };
    println!("| observations | lease incl. GP proposal (ms) |");
    println!("|---|---|");
    let mut n = 0usize;
    for &target in &sizes {
        let mut last = 0.0;
        while n <= target {
            let t0 = Instant::now();
            let LeaseResponse::Lease(l) = c.lease(&req).await? else {
                anyhow::bail!("no work at {n}")
            };
            last = t0.elapsed().as_secs_f64();
            let j = skate_bo::testfns::forrester(&l.design);
            c.result(
                l.lease_id,
                &ResultRequest {
                    trial_id: l.trial_id,
                    j,
                    j_sem: None,
                    metrics: None,
                    checkpoint_sha256: None,
                    metrics_sha256: None,
                    artifacts: Default::default(),
                },
            )
            .await?;
            n += 1;
        }
        println!("| {target} | {:.1} |", last * 1e3);
    }
    let _ = id;
    Ok(())
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Cmd::Roundtrips {
            workers,
            secs,
            mode,
            think_ms,
            warmup,
            seed,
        } => {
            println!(
                "| mode | workers | think ms | round trips/s | p50 ms | p99 ms | lease p50 ms | lease p99 ms |"
            );
            println!("|---|---|---|---|---|---|---|---|");
            for w in workers {
                roundtrips(Load {
                    workers: w,
                    secs,
                    mode,
                    think_ms,
                    warmup,
                    seed,
                })
                .await?;
            }
        }
        Cmd::Proposals { sizes } => proposals(sizes).await?,
    }
    Ok(())
}
