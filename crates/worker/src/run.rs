//! The worker loop: lease, evaluate while heartbeating, deliver (upload artifacts, post the
//! result), repeat. Every call to the coordinator is retried with backoff while it is
//! unreachable or answers 5xx, so a coordinator restart or a network cut is ridden out and a
//! finished result is still delivered; a 4xx is final.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use skate_api::wire::*;
use skate_api::{Client, ClientError};
use tokio::sync::watch;

use crate::backoff::{Backoff, jittered};
use crate::objective::{EvalError, Evaluation, Progress, evaluate};

#[derive(Debug, Clone)]
pub struct WorkerConfig {
    pub name: String,
    pub threads: usize,
    pub work_dir: PathBuf,
    pub kinds: Vec<ObjectiveKind>,
    /// Stop after this many trials (tests, batch jobs).
    pub max_trials: Option<u64>,
    /// Stop after this long without work.
    pub idle_exit: Option<Duration>,
    pub backoff_base: Duration,
    pub backoff_cap: Duration,
    /// Keep the run folder of finished trials.
    pub keep_runs: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    #[error("the coordinator refused this worker: {0}")]
    Refused(ClientError),
}

/// How a trial ended, from the worker's side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TrialEnd {
    Delivered,
    Refused,
    LeaseGone,
    Shutdown,
}

pub struct Worker {
    client: Client,
    cfg: WorkerConfig,
    shutdown: watch::Receiver<bool>,
}

impl Worker {
    pub fn new(client: Client, cfg: WorkerConfig, shutdown: watch::Receiver<bool>) -> Self {
        Self {
            client,
            cfg,
            shutdown,
        }
    }

    fn stopping(&self) -> bool {
        *self.shutdown.borrow()
    }

    /// Sleep, waking early on shutdown. Returns false when shutting down.
    async fn sleep(&self, d: Duration) -> bool {
        let mut rx = self.shutdown.clone();
        tokio::select! {
            _ = tokio::time::sleep(d) => {}
            _ = rx.wait_for(|s| *s) => {}
        }
        !self.stopping()
    }

    /// Retry `op` while it fails with a retryable error. `None` when shutting down (only if
    /// `interruptible`).
    /// Uploads one file of a finished trial; its address, or None (logged) when the file is
    /// missing or the upload is refused: the result is then posted without it.
    async fn upload_file(&self, path: &std::path::Path) -> Option<String> {
        let data = match tokio::fs::read(path).await {
            Ok(d) => d,
            Err(e) => {
                tracing::warn!(path = %path.display(), error = %e, "artifact missing; posting the result without it");
                return None;
            }
        };
        match self
            .retry("upload", false, || self.client.upload(data.clone()))
            .await
        {
            Some(Ok(sha)) => Some(sha),
            Some(Err(e)) => {
                tracing::warn!(path = %path.display(), error = %e, "artifact upload refused; posting the result without it");
                None
            }
            None => None,
        }
    }

    async fn retry<T, F, Fut>(
        &self,
        what: &str,
        interruptible: bool,
        mut op: F,
    ) -> Option<Result<T, ClientError>>
    where
        F: FnMut() -> Fut,
        Fut: std::future::Future<Output = Result<T, ClientError>>,
    {
        let mut b = Backoff::new(self.cfg.backoff_base, self.cfg.backoff_cap);
        let mut failures = 0u32;
        loop {
            match op().await {
                Err(e) if e.is_retryable() => {
                    failures += 1;
                    if failures == 1 || failures % 10 == 0 {
                        tracing::warn!(what, failures, error = %e, "coordinator call failed; retrying with backoff");
                    }
                    let d = b.next_delay();
                    if interruptible {
                        if !self.sleep(d).await {
                            return None;
                        }
                    } else {
                        tokio::time::sleep(d).await;
                    }
                }
                other => {
                    if failures > 0 {
                        tracing::info!(what, failures, "coordinator reachable again");
                    }
                    return Some(other);
                }
            }
        }
    }

    pub async fn run(self) -> Result<(), WorkerError> {
        let req = LeaseRequest {
            worker: self.cfg.name.clone(),
            kinds: self.cfg.kinds.clone(),
        };
        let mut done = 0u64;
        let mut idle_since = std::time::Instant::now();
        let mut last_reason = String::new();
        tracing::info!(name = %self.cfg.name, url = self.client.base(), kinds = ?self.cfg.kinds, "worker started");
        while !self.stopping() {
            if self.cfg.max_trials.is_some_and(|m| done >= m) {
                tracing::info!(done, "trial limit reached");
                break;
            }
            let Some(resp) = self.retry("lease", true, || self.client.lease(&req)).await else {
                break;
            };
            match resp {
                Err(e) => return Err(WorkerError::Refused(e)),
                Ok(LeaseResponse::NoWork {
                    reason,
                    retry_after_ms,
                }) => {
                    if reason != last_reason {
                        tracing::info!(%reason, retry_after_ms, "no work");
                        last_reason = reason;
                    }
                    if self
                        .cfg
                        .idle_exit
                        .is_some_and(|d| idle_since.elapsed() >= d)
                    {
                        tracing::info!("idle for too long, exiting");
                        break;
                    }
                    if !self.sleep(jittered(retry_after_ms)).await {
                        break;
                    }
                }
                Ok(LeaseResponse::Lease(lease)) => {
                    last_reason.clear();
                    let end = self.run_trial(lease).await;
                    idle_since = std::time::Instant::now();
                    match end {
                        TrialEnd::Shutdown => break,
                        TrialEnd::Delivered | TrialEnd::Refused | TrialEnd::LeaseGone => done += 1,
                    }
                }
            }
        }
        tracing::info!(trials = done, "worker stopped");
        Ok(())
    }

    async fn run_trial(&self, lease: Lease) -> TrialEnd {
        tracing::info!(trial = lease.trial_id, lease = lease.lease_id, attempt = lease.attempt, design = ?lease.design, "leased");
        let progress = Arc::new(Progress::default());
        let run_dir = self
            .cfg
            .work_dir
            .join(format!("trial-{}-lease-{}", lease.trial_id, lease.lease_id));
        // Heartbeats run for the whole trial, delivery included, so a slow upload cannot let
        // the lease expire.
        let (hb_stop_tx, hb_stop_rx) = watch::channel(false);
        let (lost_tx, mut lost_rx) = watch::channel(None::<LeaseStatus>);
        let hb = tokio::spawn(heartbeat_loop(
            self.client.clone(),
            lease.clone(),
            progress.clone(),
            run_dir.clone(),
            hb_stop_rx,
            lost_tx,
        ));

        let warm_start = match self.warm_start_file(&lease).await {
            Ok(p) => p,
            Err(e) => {
                let end = self.deliver(&lease, Err(e), &lost_rx).await;
                let _ = hb_stop_tx.send(true);
                let _ = hb.await;
                return end;
            }
        };
        // an earlier attempt's checkpoint, laid out as the trainer's own run folder
        let resume = match &lease.resume {
            Some(r) => match self.fetch_resume_point(r, &run_dir).await {
                Ok(()) => Some(r.checkpoint.iteration),
                Err(e) => {
                    tracing::warn!(trial = lease.trial_id, error = %e, "cannot fetch the trial's checkpoint; training from the start");
                    progress.note_resume_failure(format!("fetching the checkpoint: {e}"));
                    None
                }
            },
            None => None,
        };
        let eval = {
            let (lease, run_dir, threads, progress) = (
                lease.clone(),
                run_dir.clone(),
                self.cfg.threads,
                progress.clone(),
            );
            tokio::task::spawn_blocking(move || {
                evaluate(
                    &lease,
                    &run_dir,
                    threads,
                    warm_start.as_deref(),
                    resume,
                    &progress,
                )
            })
        };
        tokio::pin!(eval);
        let mut shutdown = self.shutdown.clone();
        let outcome = tokio::select! {
            r = &mut eval => Some(r),
            _ = lost_rx.wait_for(|s| s.is_some()) => None,
            _ = shutdown.wait_for(|s| *s) => None,
        };
        let end = match outcome {
            Some(r) => {
                let r = r.unwrap_or_else(|e| {
                    Err(EvalError::Retryable(format!("evaluation panicked: {e}")))
                });
                self.deliver(&lease, r, &lost_rx).await
            }
            None => {
                progress.abort.store(true, Ordering::Relaxed);
                let _ = (&mut eval).await;
                if self.stopping() {
                    self.release(&lease).await;
                    TrialEnd::Shutdown
                } else {
                    tracing::warn!(trial = lease.trial_id, status = ?*lost_rx.borrow(), "lease gone: training aborted");
                    TrialEnd::LeaseGone
                }
            }
        };
        let _ = hb_stop_tx.send(true);
        let _ = hb.await;
        if !self.cfg.keep_runs && end != TrialEnd::Shutdown {
            let _ = tokio::fs::remove_dir_all(&run_dir).await;
        }
        end
    }

    /// The study's warm-start policy as a local file, fetched from the coordinator once per
    /// worker and checked against its address (`None`: the study trains from scratch). A
    /// download that fails or does not hash to its address is a retryable failure of the
    /// trial, never a training from the wrong weights.
    async fn warm_start_file(&self, lease: &Lease) -> Result<Option<PathBuf>, EvalError> {
        let Some(sha) = lease
            .objective
            .warm_start()
            .and_then(|w| w.artifact.as_deref())
        else {
            return Ok(None);
        };
        let dir = self.cfg.work_dir.join("warm-start");
        let path = dir.join(format!("{sha}.safetensors"));
        if let Ok(bytes) = tokio::fs::read(&path).await {
            if skate_api::sha::sha256_hex(&bytes) == sha {
                return Ok(Some(path));
            }
            tracing::warn!(path = %path.display(), "cached warm-start policy does not match its address; fetching it again");
        }
        let bytes = self
            .client
            .get_bytes(&format!("/v1/artifacts/{sha}"))
            .await
            .map_err(|e| {
                EvalError::Retryable(format!("fetching the warm-start policy {sha}: {e}"))
            })?;
        let got = skate_api::sha::sha256_hex(&bytes);
        if got != sha {
            return Err(EvalError::Retryable(format!(
                "the warm-start policy {sha} arrived as {} bytes hashing to {got}",
                bytes.len()
            )));
        }
        let io = |e: std::io::Error| {
            EvalError::Retryable(format!(
                "writing the warm-start policy to {}: {e}",
                path.display()
            ))
        };
        tokio::fs::create_dir_all(&dir).await.map_err(io)?;
        let tmp = path.with_extension("tmp");
        tokio::fs::write(&tmp, &bytes).await.map_err(io)?;
        tokio::fs::rename(&tmp, &path).await.map_err(io)?;
        tracing::info!(
            artifact = sha,
            bytes = bytes.len(),
            "fetched the study's warm-start policy"
        );
        Ok(Some(path))
    }

    /// Downloads a resume point's three files into `run_dir` where the trainer keeps them
    /// (checkpoints/iter_N.safetensors and .env.json, metrics.jsonl), each checked against its
    /// address.
    async fn fetch_resume_point(
        &self,
        r: &ResumePoint,
        run_dir: &std::path::Path,
    ) -> Result<(), String> {
        let c = &r.checkpoint;
        use skate_trainer::run_dir as layout;
        let ck = layout::checkpoints_dir(run_dir);
        tokio::fs::create_dir_all(&ck)
            .await
            .map_err(|e| format!("creating {}: {e}", ck.display()))?;
        let learner = layout::checkpoint_path(run_dir, c.iteration);
        for (sha, path) in [
            (&c.env_sha256, layout::env_snapshot_path(&learner)),
            (&c.learner_sha256, learner),
            (&c.metrics_sha256, layout::metrics_path(run_dir)),
        ] {
            let bytes = self
                .client
                .get_bytes(&format!("/v1/artifacts/{sha}"))
                .await
                .map_err(|e| format!("artifact {sha}: {e}"))?;
            let got = skate_api::sha::sha256_hex(&bytes);
            if got != *sha {
                return Err(format!("artifact {sha} arrived hashing to {got}"));
            }
            tokio::fs::write(&path, &bytes)
                .await
                .map_err(|e| format!("writing {}: {e}", path.display()))?;
        }
        tracing::info!(iteration = c.iteration, "fetched the trial's checkpoint");
        Ok(())
    }

    async fn release(&self, lease: &Lease) {
        // Bounded: a shutdown should not hang on a dead coordinator; the lease then expires.
        let req = ReleaseRequest {
            trial_id: lease.trial_id,
        };
        for i in 0..5 {
            match self.client.release(lease.lease_id, &req).await {
                Ok(_) => {
                    tracing::info!(trial = lease.trial_id, "lease handed back");
                    return;
                }
                Err(e) if e.is_retryable() && i < 4 => {
                    tokio::time::sleep(Duration::from_millis(200 << i)).await
                }
                Err(e) => {
                    tracing::warn!(trial = lease.trial_id, error = %e, "could not hand the lease back; it will expire");
                    return;
                }
            }
        }
    }

    async fn deliver(
        &self,
        lease: &Lease,
        r: Result<Evaluation, EvalError>,
        lost: &watch::Receiver<Option<LeaseStatus>>,
    ) -> TrialEnd {
        if lost.borrow().is_some() {
            return TrialEnd::LeaseGone;
        }
        let ev = match r.and_then(reportable) {
            Ok(ev) => ev,
            Err(EvalError::Aborted) => return TrialEnd::LeaseGone,
            Err(e) => {
                let retryable = matches!(e, EvalError::Retryable(_));
                let infeasible = matches!(e, EvalError::Infeasible(_));
                tracing::warn!(trial = lease.trial_id, error = %e, retryable, "evaluation failed");
                let req = FailureRequest {
                    trial_id: lease.trial_id,
                    reason: one_line(&e.to_string()),
                    retryable,
                    infeasible,
                };
                return match self
                    .retry("failure", false, || {
                        self.client.failure(lease.lease_id, &req)
                    })
                    .await
                {
                    Some(Ok(_)) => TrialEnd::Delivered,
                    _ => TrialEnd::Refused,
                };
            }
        };
        let checkpoint_sha256 = self.upload_file(&ev.checkpoint).await;
        let metrics_sha256 = self.upload_file(&ev.metrics_file).await;
        let mut artifacts = std::collections::BTreeMap::new();
        for (kind, path) in &ev.extra {
            if let Some(sha) = self.upload_file(path).await {
                artifacts.insert(kind.clone(), sha);
            }
        }
        let req = ResultRequest {
            trial_id: lease.trial_id,
            j: ev.j,
            j_sem: ev.j_sem,
            metrics: Some(ev.metrics),
            checkpoint_sha256,
            metrics_sha256,
            artifacts,
        };
        match self
            .retry("result", false, || self.client.result(lease.lease_id, &req))
            .await
        {
            Some(Ok(r)) => {
                tracing::info!(
                    trial = lease.trial_id,
                    j = ev.j,
                    duplicate = r.duplicate,
                    "result delivered"
                );
                TrialEnd::Delivered
            }
            Some(Err(e)) => {
                tracing::warn!(trial = lease.trial_id, error = %e, "result refused");
                TrialEnd::Refused
            }
            None => TrialEnd::Refused,
        }
    }
}

/// Heartbeat every `heartbeat_ms` with the latest progress until stopped; raise `lost` when the
/// coordinator says the lease is gone or the study cancelled. An unreachable coordinator is not
/// a lost lease: the training goes on and the coordinator extends live leases when it restarts.
/// The newest checkpoint of a run folder that is due for upload (every `every` iterations,
/// after `last`), uploaded as the three artifacts of a [`CheckpointUpload`].
async fn upload_due_checkpoint(
    client: &Client,
    run_dir: &std::path::Path,
    every: u64,
    last: u64,
    from_iteration: u64,
) -> Result<Option<CheckpointUpload>, String> {
    let Ok((iteration, learner)) = skate_trainer::newest_checkpoint(run_dir) else {
        return Ok(None);
    };
    if iteration <= last || iteration <= from_iteration || iteration % every != 0 {
        return Ok(None);
    }
    let env = skate_trainer::run_dir::env_snapshot_path(&learner);
    let mut shas = Vec::new();
    let metrics = skate_trainer::run_dir::metrics_path(run_dir);
    for path in [learner.clone(), env, metrics] {
        let bytes = tokio::fs::read(&path)
            .await
            .map_err(|e| format!("reading {}: {e}", path.display()))?;
        shas.push(
            client
                .upload(bytes)
                .await
                .map_err(|e| format!("uploading {}: {e}", path.display()))?,
        );
    }
    let [learner_sha256, env_sha256, metrics_sha256]: [String; 3] =
        shas.try_into().map_err(|_| "three uploads".to_string())?;
    Ok(Some(CheckpointUpload {
        iteration,
        from_iteration,
        learner_sha256,
        env_sha256,
        metrics_sha256,
    }))
}

async fn heartbeat_loop(
    client: Client,
    lease: Lease,
    progress: Arc<Progress>,
    run_dir: PathBuf,
    mut stop: watch::Receiver<bool>,
    lost: watch::Sender<Option<LeaseStatus>>,
) {
    let period = Duration::from_millis(lease.heartbeat_ms.max(50));
    let every = lease.objective.upload_checkpoint_every().map(|n| n as u64);
    let mut last_progress = None;
    let mut uploaded = 0u64;
    loop {
        tokio::select! {
            _ = tokio::time::sleep(period) => {}
            _ = stop.wait_for(|s| *s) => return,
        }
        if let Some(p) = progress.take() {
            last_progress = Some(p);
        }
        let checkpoint = match every {
            Some(every) if !progress.is_finished() => {
                let from = progress.resumed_from();
                match upload_due_checkpoint(&client, &run_dir, every, uploaded, from).await {
                    Ok(c) => c,
                    Err(e) => {
                        tracing::warn!(trial = lease.trial_id, error = %e, "checkpoint upload failed; trying again at the next heartbeat");
                        None
                    }
                }
            }
            _ => None,
        };
        let req = HeartbeatRequest {
            trial_id: lease.trial_id,
            progress: last_progress.clone(),
            checkpoint: checkpoint.clone(),
        };
        match client.heartbeat(lease.lease_id, &req).await {
            Ok(r) if r.status == LeaseStatus::Ok => {
                if let Some(c) = checkpoint {
                    tracing::info!(
                        trial = lease.trial_id,
                        iteration = c.iteration,
                        "checkpoint uploaded"
                    );
                    uploaded = c.iteration;
                }
            }
            Ok(r) => {
                tracing::warn!(trial = lease.trial_id, status = ?r.status, message = %r.message, "heartbeat: lease gone");
                let _ = lost.send(Some(r.status));
                return;
            }
            Err(e) if e.is_retryable() => {
                tracing::debug!(error = %e, "heartbeat failed; will retry")
            }
            Err(e) => {
                tracing::warn!(trial = lease.trial_id, error = %e, "heartbeat refused: treating the lease as gone");
                let _ = lost.send(Some(LeaseStatus::LeaseLost));
                return;
            }
        }
    }
}

/// An evaluation whose J or SEM the coordinator would refuse
/// ([`skate_bo::optimizer::check_reported`]) becomes a permanent failure naming the value.
/// Posting it would get a 4xx, leave the trial to expire and hand the same design to the next
/// worker, which computes the same number again.
fn reportable(ev: Evaluation) -> Result<Evaluation, EvalError> {
    skate_bo::optimizer::check_reported(ev.j, ev.j_sem).map_err(|e| {
        EvalError::Permanent(format!("the training's result cannot be reported: {e}"))
    })?;
    Ok(ev)
}

/// A failure reason as the coordinator accepts it: control characters (line breaks of a
/// multi-line error, escapes) folded into spaces.
fn one_line(s: &str) -> String {
    s.chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ev(j: f64, j_sem: Option<f64>) -> Evaluation {
        Evaluation {
            j,
            j_sem,
            metrics: serde_json::Value::Null,
            checkpoint: "c".into(),
            metrics_file: "m".into(),
            extra: Vec::new(),
        }
    }

    #[test]
    fn unreportable_objectives_become_permanent_failures_naming_the_value() {
        for (j, sem, needle) in [
            (f64::INFINITY, None, "inf"),
            (f64::NAN, None, "NaN"),
            (1e308, None, "1e308"),
            (-2e12, None, "-2e12"),
            (1.0, Some(f64::NAN), "NaN"),
            (1.0, Some(1e300), "1e300"),
            (1.0, Some(-1.0), "-1e0"),
        ] {
            match reportable(ev(j, sem)) {
                Err(EvalError::Permanent(m)) => assert!(m.contains(needle), "{m}"),
                other => panic!("{j} / {sem:?}: {other:?}"),
            }
        }
        let ok = reportable(ev(12.5, Some(0.1))).unwrap();
        assert_eq!((ok.j, ok.j_sem), (12.5, Some(0.1)));
        assert!(
            reportable(ev(-1e12, Some(1e12))).is_ok(),
            "the limits themselves pass"
        );
    }

    #[test]
    fn failure_reasons_are_folded_onto_one_line() {
        assert_eq!(one_line("a\nb\r\tc\u{1b}[0m\0"), "a b  c [0m ");
    }
}
