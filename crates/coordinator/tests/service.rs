//! Tests against a real `coordinator serve` process (real SQLite file, real HTTP on
//! loopback): fencing, bad input, load with simulated workers.

mod common;

use std::collections::HashSet;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::*;
use skate_coordinator::api::*;
use skate_coordinator::{Client, ClientError};

async fn lease_one(w: &Client, name: &str) -> Lease {
    let req = LeaseRequest {
        worker: name.into(),
        kinds: vec![ObjectiveKind::Analytic],
    };
    wait_for("a lease", Duration::from_secs(20), || async {
        match w.lease(&req).await {
            Ok(LeaseResponse::Lease(l)) => Some(l),
            _ => None,
        }
    })
    .await
}

fn forrester(x: &[f64]) -> f64 {
    skate_bo::testfns::forrester(x)
}

/// A result on an expired lease is refused with 409 and adds nothing; the same result
/// posted twice on a live lease is recorded once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fencing_refuses_stale_leases_and_dedups_results() {
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let (a, w) = (admin(&coord.url()), worker_client(&coord.url()));
    let study = a
        .create_study(&analytic_study("fence", 3, 2, 0, 0.5, 0.1, ""))
        .await
        .unwrap()
        .summary
        .id;

    let stale = lease_one(&w, "slow").await;
    tokio::time::sleep(Duration::from_millis(900)).await; // > lease_seconds, no heartbeat
    let j = forrester(&stale.design);
    let post = ResultRequest {
        trial_id: stale.trial_id,
        j,
        j_sem: None,
        metrics: None,
        checkpoint_sha256: None,
        metrics_sha256: None,
        artifacts: Default::default(),
    };
    let e = w.result(stale.lease_id, &post).await.unwrap_err();
    assert_eq!(e.status(), Some(409), "{e}");
    let hb = w
        .heartbeat(
            stale.lease_id,
            &HeartbeatRequest {
                trial_id: stale.trial_id,
                progress: None,
                checkpoint: None,
            },
        )
        .await
        .unwrap();
    assert_eq!(hb.status, LeaseStatus::LeaseLost);
    let pool = db(&coord.db).await;
    assert_eq!(count(&pool, "SELECT COUNT(*) FROM observations").await, 0);

    // The trial goes back to the queue (after the reaper) and is leased again under a new id.
    let fresh = wait_for(
        "the expired trial to be leased again",
        Duration::from_secs(10),
        || async {
            let l = lease_one(&w, "fast").await;
            if l.trial_id == stale.trial_id {
                Some(l)
            } else {
                None
            }
        },
    )
    .await;
    assert!(
        fresh.lease_id > stale.lease_id && fresh.attempt == 2,
        "{fresh:?}"
    );
    let post = ResultRequest {
        trial_id: fresh.trial_id,
        ..post
    };
    let r1 = w.result(fresh.lease_id, &post).await.unwrap();
    let r2 = w.result(fresh.lease_id, &post).await.unwrap();
    assert!(!r1.duplicate && r2.duplicate);
    // A different J on the same lease is a conflict, the stale lease is still refused.
    let e = w
        .result(
            fresh.lease_id,
            &ResultRequest {
                j: j + 1.0,
                ..post.clone()
            },
        )
        .await
        .unwrap_err();
    assert_eq!(e.status(), Some(409));
    let e = w.result(stale.lease_id, &post).await.unwrap_err();
    assert_eq!(e.status(), Some(409));
    assert_eq!(count(&pool, "SELECT COUNT(*) FROM observations").await, 1);
    assert_eq!(
        count(
            &pool,
            &format!(
                "SELECT COUNT(*) FROM trials WHERE study_id = {study} AND state = 'succeeded'"
            )
        )
        .await,
        1
    );
    let t = a.trial(fresh.trial_id).await.unwrap();
    assert_eq!(
        (t.state, t.j, t.attempts, t.failures),
        (TrialState::Succeeded, Some(j), 2, 1)
    );
    let lb = a.leaderboard(study, 10).await.unwrap();
    assert_eq!(lb.by_observed.len(), 1);
}

async fn expect_status(
    r: Result<reqwest::Response, ClientError>,
    status: u16,
    code: &str,
) -> String {
    let resp = r.expect("request sent");
    assert_eq!(resp.status().as_u16(), status);
    let body: ErrorBody = resp.json().await.expect("JSON error body");
    assert_eq!(body.error.code, code, "{}", body.error.message);
    assert!(!body.error.message.is_empty());
    body.error.message
}

fn api_err(r: Result<impl std::fmt::Debug, ClientError>, status: u16) -> String {
    match r {
        Err(ClientError::Api {
            status: s,
            code,
            message,
        }) => {
            assert_eq!(s, status, "{code}: {message}");
            message
        }
        other => panic!("expected HTTP {status}, got {other:?}"),
    }
}

/// Send raw bytes on a fresh connection and read the answer to its end: (head, body).
async fn raw_exchange(port: u16, request: &[u8]) -> (String, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(("127.0.0.1", port))
        .await
        .expect("connect");
    // The server may answer and close before it has read everything; a failed write is fine.
    let _ = s.write_all(request).await;
    let mut out = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(10), s.read_to_end(&mut out)).await;
    let text = String::from_utf8_lossy(&out).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    (head.to_string(), body.to_string())
}

/// One J a million times the others (finite, in range) is accepted, and the model keeps
/// proposing: the posterior stays finite and the leaderboard keeps its predictions.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_huge_outlier_does_not_stop_the_model() {
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let url = coord.url();
    let (a, w) = (admin(&url), worker_client(&url));
    let study = a
        .create_study(&analytic_study(
            "outlier",
            14,
            1,
            0,
            30.0,
            5.0,
            "[optimizer]\nseed = 3\nn_initial = 4",
        ))
        .await
        .unwrap()
        .summary
        .id;
    for i in 0..14 {
        let l = lease_one(&w, "w").await;
        if i >= 6 {
            let t = a.trial(l.trial_id).await.unwrap();
            let p = t.proposal.expect("a proposal");
            assert!(p.get("Model").is_some(), "trial {i} after the outlier: {p}");
        }
        let j = if i == 5 { 1e7 } else { forrester(&l.design) };
        w.result(l.lease_id, &plain_result(l.trial_id, j))
            .await
            .unwrap();
    }
    // The posterior is served (a poisoned model answers 409) and finite everywhere (the client
    // would fail to read a NaN, which JSON writes as null, into an f64).
    let post = a.posterior(study, 50).await.unwrap();
    assert_eq!(post.n_observations, 14);
    let slice = &post.slices[0];
    assert!(!slice.mean.is_empty());
    assert!(slice.mean.iter().chain(&slice.std).all(|v| v.is_finite()));
    let lb = a.leaderboard(study, 20).await.unwrap();
    assert!(
        !lb.by_predicted.is_empty(),
        "the model's predictions are shown"
    );
}

/// Malformed JSON, unknown fields, NaN or infinite J, designs out of bounds, unknown
/// ids, an oversized body, missing or wrong tokens: each a 4xx with a clear message, and the
/// database unchanged.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_is_refused_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let url = coord.url();
    let (a, w) = (admin(&url), worker_client(&url));
    let study = a
        .create_study(&analytic_study("bad", 5, 2, 0, 30.0, 5.0, ""))
        .await
        .unwrap()
        .summary
        .id;
    let lease = lease_one(&w, "w").await;
    let uploaded = w.upload(b"<svg/>".to_vec()).await.unwrap();
    // Let the background proposer refill its one prefetched trial, then snapshot.
    tokio::time::sleep(Duration::from_millis(600)).await;
    let before = dump(&coord.db).await;
    let result_path = format!("/v1/leases/{}/result", lease.lease_id);

    let m = expect_status(
        w.post_raw(
            &result_path,
            b"{\"trial_id\": 1, \"j\": ".to_vec(),
            "application/json",
        )
        .await,
        400,
        "malformed_json",
    )
    .await;
    assert!(m.contains("JSON"), "{m}");
    let m = expect_status(
        w.post_raw(
            &result_path,
            format!(
                "{{\"trial_id\": {}, \"j\": 1.0, \"jay\": 2}}",
                lease.trial_id
            )
            .into_bytes(),
            "application/json",
        )
        .await,
        400,
        "invalid_body",
    )
    .await;
    assert!(m.contains("unknown field `jay`"), "{m}");
    for j in ["NaN", "Infinity", "1e999", "\"nan\""] {
        let body = format!("{{\"trial_id\": {}, \"j\": {j}}}", lease.trial_id).into_bytes();
        let r = w
            .post_raw(&result_path, body, "application/json")
            .await
            .unwrap();
        assert!(r.status().is_client_error(), "j = {j} gave {}", r.status());
    }
    let m = api_err(
        w.result(
            lease.lease_id,
            &ResultRequest {
                trial_id: lease.trial_id,
                j: 1.0,
                j_sem: Some(-1.0),
                metrics: None,
                checkpoint_sha256: None,
                metrics_sha256: None,
                artifacts: Default::default(),
            },
        )
        .await,
        422,
    );
    assert!(m.contains("j_sem"), "{m}");
    let m = api_err(
        w.result(
            lease.lease_id,
            &ResultRequest {
                trial_id: lease.trial_id,
                j: 1.0,
                j_sem: None,
                metrics: None,
                checkpoint_sha256: Some("ab".repeat(32)),
                metrics_sha256: None,
                artifacts: Default::default(),
            },
        )
        .await,
        422,
    );
    assert!(m.contains("not uploaded"), "{m}");
    // The extra artifacts map: bad kind names, reserved kinds, bad or unknown addresses, too
    // many entries, wrong JSON type.
    let with = |pairs: Vec<(String, String)>| ResultRequest {
        trial_id: lease.trial_id,
        j: 1.0,
        j_sem: None,
        metrics: None,
        checkpoint_sha256: None,
        metrics_sha256: None,
        artifacts: pairs.into_iter().collect(),
    };
    for (pairs, needle) in [
        (
            vec![("Replay".to_string(), uploaded.clone())],
            "is not 1 to 32",
        ),
        (vec![("r".repeat(33), uploaded.clone())], "is not 1 to 32"),
        (vec![(String::new(), uploaded.clone())], "is not 1 to 32"),
        (vec![("re play".into(), uploaded.clone())], "is not 1 to 32"),
        (vec![("checkpoint".into(), uploaded.clone())], "reserved"),
        (vec![("policy".into(), uploaded.clone())], "reserved"),
        (vec![("replay".into(), "xyz".into())], "64 lowercase hex"),
        (
            vec![("replay".into(), uploaded.to_uppercase())],
            "64 lowercase hex",
        ),
        (
            vec![
                ("dircot".into(), uploaded.clone()),
                ("replay".into(), "cd".repeat(32)),
            ],
            "not uploaded",
        ),
        (
            (0..17)
                .map(|i| (format!("k{i}"), uploaded.clone()))
                .collect(),
            "more than 16",
        ),
    ] {
        let m = api_err(w.result(lease.lease_id, &with(pairs)).await, 422);
        assert!(m.contains(needle), "{needle}: {m}");
    }
    for body in [
        format!(
            "{{\"trial_id\": {}, \"j\": 1.0, \"artifacts\": [\"x\"]}}",
            lease.trial_id
        ),
        format!(
            "{{\"trial_id\": {}, \"j\": 1.0, \"artifacts\": {{\"replay\": 7}}}}",
            lease.trial_id
        ),
    ] {
        expect_status(
            w.post_raw(&result_path, body.into_bytes(), "application/json")
                .await,
            400,
            "invalid_body",
        )
        .await;
    }
    // Trial artifact downloads: bad kind name, unknown kind, unknown trial.
    api_err(
        a.get_bytes(&format!("/v1/trials/{}/artifacts/Bad!", lease.trial_id))
            .await,
        400,
    );
    api_err(
        a.get_bytes(&format!("/v1/trials/{}/artifacts/replay", lease.trial_id))
            .await,
        404,
    );
    api_err(a.get_bytes("/v1/trials/9999/artifacts/replay").await, 404);
    expect_status(
        w.post_raw(&result_path, b"{}".to_vec(), "text/plain").await,
        415,
        "unsupported_media_type",
    )
    .await;
    // Designs out of bounds / wrong length / non-finite.
    let m = api_err(a.enqueue(study, vec![vec![1.5]], None).await, 422);
    assert!(m.contains("outside"), "{m}");
    api_err(a.enqueue(study, vec![vec![0.5, 0.5]], None).await, 422);
    api_err(a.enqueue(study, vec![], None).await, 422);
    // Unknown ids.
    api_err(a.study(9999).await, 404);
    api_err(a.enqueue(9999, vec![vec![0.5]], None).await, 404);
    api_err(
        w.result(lease.lease_id, &plain_result(9999, 1.0)).await,
        404,
    );
    let m = api_err(
        w.result(lease.lease_id + 100, &plain_result(lease.trial_id, 1.0))
            .await,
        409,
    );
    assert!(m.contains("not the live lease"), "{m}");
    api_err(a.get::<serde_json::Value>("/v1/studies/abc").await, 400);
    api_err(a.get::<serde_json::Value>("/v1/nowhere").await, 404);
    api_err(
        a.get::<serde_json::Value>("/v1/studies/1/trials?bogus=1")
            .await,
        400,
    );
    // Oversized body (limit 1 MiB).
    let big = format!(
        "{{\"designs\": [[0.5]], \"note\": \"{}\"}}",
        "x".repeat(2 << 20)
    )
    .into_bytes();
    expect_status(
        a.post_raw(
            &format!("/v1/studies/{study}/trials"),
            big,
            "application/json",
        )
        .await,
        413,
        "payload_too_large",
    )
    .await;
    // The server answers 413 without reading the rest of the body and closes that connection;
    // a fresh client keeps the next request off the closed pooled connection.
    let a = admin(&coord.url());
    // Strings over their limits.
    api_err(
        a.enqueue(study, vec![vec![0.5]], Some("n".repeat(1000)))
            .await,
        422,
    );
    api_err(
        w.lease(&LeaseRequest {
            worker: "w".repeat(500),
            kinds: vec![ObjectiveKind::Analytic],
        })
        .await,
        422,
    );
    // Bad study configs.
    let mut cfg = analytic_study("c", 5, 2, 0, 30.0, 5.0, "");
    cfg.trial_budget = 0;
    api_err(a.create_study(&cfg).await, 422);
    let raw = br#"{"name": "x", "trial_budget": 3, "objective": {"kind": "analytic", "function": "forrester"}, "colour": "red"}"#.to_vec();
    expect_status(
        a.post_raw("/v1/studies", raw, "application/json").await,
        400,
        "invalid_body",
    )
    .await;
    // Artifact with a wrong checksum.
    let bad = reqwest::Client::new()
        .put(format!("{url}/v1/artifacts/{}", "0".repeat(64)))
        .bearer_auth(WORKER_TOKEN)
        .body("hello")
        .send()
        .await
        .unwrap();
    assert_eq!(bad.status().as_u16(), 400);
    // Tokens: missing, wrong, worker token on an admin call.
    let anon = Client::new(&url, None).unwrap();
    api_err(anon.list_studies().await, 401);
    api_err(
        anon.lease(&LeaseRequest {
            worker: "w".into(),
            kinds: vec![ObjectiveKind::Analytic],
        })
        .await,
        401,
    );
    let wrong = Client::new(&url, Some("not-the-token".into())).unwrap();
    api_err(
        wrong
            .lease(&LeaseRequest {
                worker: "w".into(),
                kinds: vec![ObjectiveKind::Analytic],
            })
            .await,
        401,
    );
    api_err(w.enqueue(study, vec![vec![0.5]], None).await, 403);
    api_err(w.study_action(study, "cancel").await, 403);
    let none = reqwest::Client::new()
        .post(format!("{url}/v1/studies/{study}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(none.status().as_u16(), 401);

    // Numbers that would break the model: J beyond +-1e12 (1e308 is finite), an SEM of 1e300.
    for (j, sem) in [
        (1e308, None),
        (-1e308, None),
        (1.5e12, None),
        (1.0, Some(1e300)),
    ] {
        let mut r = plain_result(lease.trial_id, j);
        r.j_sem = sem;
        let m = api_err(w.result(lease.lease_id, &r).await, 422);
        assert!(m.contains("1e12"), "{j:e} / {sem:?}: {m}");
    }
    // Study boxes that are infinite in effect, or too narrow to hold distinct designs; an
    // analytic noise beyond the objective's range.
    for (extra, needle) in [
        ("[design]\nlower = [-1e308]\nupper = [1e308]", "magnitude"),
        (
            "[design]\nlower = [0.5]\nupper = [0.500000000001]",
            "narrower",
        ),
    ] {
        let m = api_err(
            a.create_study(&analytic_study("box", 5, 2, 0, 30.0, 5.0, extra))
                .await,
            422,
        );
        assert!(m.contains(needle), "{extra}: {m}");
    }
    let raw = br#"{"name": "noisy", "trial_budget": 3, "objective": {"kind": "analytic", "function": "forrester", "noise_sd": 1e13}}"#.to_vec();
    let m = expect_status(
        a.post_raw("/v1/studies", raw, "application/json").await,
        422,
        "invalid_value",
    )
    .await;
    assert!(m.contains("noise_sd"), "{m}");
    // Control characters in free text: notes and failure reasons, like names.
    for note in ["a\u{0}b", "line\nbreak", "\u{1b}[31mred"] {
        let m = api_err(
            a.enqueue(study, vec![vec![0.5]], Some(note.into())).await,
            422,
        );
        assert!(m.contains("control character"), "{m}");
        let m = api_err(
            w.failure(
                lease.lease_id,
                &FailureRequest {
                    trial_id: lease.trial_id,
                    reason: note.into(),
                    retryable: true,
                    infeasible: false,
                },
            )
            .await,
            422,
        );
        assert!(m.contains("control character"), "{m}");
    }
    // Requests hyper refuses before any handler (a 100 kB URI, a 600 kB header) get the same
    // JSON error body as every other error.
    for (request, status, code) in [
        (
            format!(
                "GET /v1/studies?x={} HTTP/1.1\r\nhost: c\r\n\r\n",
                "a".repeat(100_000)
            ),
            414,
            "uri_too_long",
        ),
        (
            format!(
                "GET /v1/studies HTTP/1.1\r\nhost: c\r\nx-big: {}\r\n\r\n",
                "b".repeat(600_000)
            ),
            431,
            "headers_too_large",
        ),
    ] {
        let (head, body) = raw_exchange(coord.port, request.as_bytes()).await;
        assert!(head.starts_with(&format!("HTTP/1.1 {status} ")), "{head}");
        assert!(
            head.to_ascii_lowercase()
                .contains("content-type: application/json"),
            "{head}"
        );
        let v: ErrorBody = serde_json::from_str(&body).unwrap_or_else(|e| panic!("{e}: {body}"));
        assert_eq!(v.error.code, code);
        assert!(!v.error.message.is_empty());
    }

    assert_eq!(
        dump(&coord.db).await,
        before,
        "a refused request changed the database"
    );
    // The lease is still good after all that. Its id written as a float with an integral
    // value is an integer, as JSON Schema has it.
    let body = format!(
        "{{\"trial_id\": {}.0, \"j\": {:?}}}",
        lease.trial_id,
        forrester(&lease.design)
    );
    let resp = w
        .post_raw(&result_path, body.into_bytes(), "application/json")
        .await
        .unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    let ok: ResultResponse = resp.json().await.unwrap();
    assert!(!ok.duplicate);
    assert_eq!(ok.trial_state, TrialState::Succeeded);
    // Health, metrics and the OpenAPI document are served.
    assert_eq!(a.healthz().await.unwrap()["status"], "ok");
    let metrics = String::from_utf8(a.get_bytes("/metrics").await.unwrap()).unwrap();
    assert!(
        metrics.contains("skate_trials{") && metrics.contains("skate_http_request_seconds_bucket"),
        "{metrics}"
    );
    let doc: serde_json::Value = anon.get("/openapi.json").await.unwrap();
    assert!(doc["paths"]["/v1/leases"]["post"].is_object());
}

/// Simulated workers as fast as they can: lease, post J, repeat, for `secs`. Checks that no
/// trial is ever leased to two live workers and no result is lost.
async fn load(workers: usize, secs: f64) {
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let url = coord.url();
    let a = admin(&url);
    let n_designs: usize = 60_000;
    let study = a
        .create_study(&analytic_study(
            "load",
            n_designs as u64,
            100_000,
            0,
            60.0,
            15.0,
            "",
        ))
        .await
        .unwrap()
        .summary
        .id;
    // Proposals excluded: the queue is filled with designs up front (the budget equals them).
    for chunk in 0..n_designs / 10_000 {
        let designs = (0..10_000)
            .map(|i| vec![((chunk * 10_000 + i) as f64 + 0.5) / n_designs as f64])
            .collect();
        a.enqueue(study, designs, None).await.unwrap();
    }
    // The study may have one optimizer proposal queued before the enqueue: drain it too.
    let leased: Arc<Mutex<HashSet<i64>>> = Arc::default();
    let accepted = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let latencies: Arc<Mutex<Vec<f64>>> = Arc::default();
    let deadline = Instant::now() + Duration::from_secs_f64(secs);
    let mut tasks = Vec::new();
    for k in 0..workers {
        let (url, leased, accepted, latencies) = (
            url.clone(),
            leased.clone(),
            accepted.clone(),
            latencies.clone(),
        );
        tasks.push(tokio::spawn(async move {
            let w = worker_client(&url);
            let req = LeaseRequest {
                worker: format!("sim-{k}"),
                kinds: vec![ObjectiveKind::Analytic],
            };
            let mut lat = Vec::new();
            while Instant::now() < deadline {
                let t0 = Instant::now();
                let l = match w.lease(&req).await.expect("lease call") {
                    LeaseResponse::Lease(l) => l,
                    LeaseResponse::NoWork { retry_after_ms, .. } => {
                        tokio::time::sleep(Duration::from_millis(retry_after_ms.min(50))).await;
                        continue;
                    }
                };
                assert!(
                    leased.lock().unwrap().insert(l.trial_id),
                    "trial {} leased twice",
                    l.trial_id
                );
                let r = w
                    .result(l.lease_id, &plain_result(l.trial_id, forrester(&l.design)))
                    .await
                    .expect("result accepted");
                assert!(!r.duplicate);
                accepted.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                lat.push(t0.elapsed().as_secs_f64());
            }
            latencies.lock().unwrap().extend(lat);
        }));
    }
    for t in tasks {
        t.await.expect("simulated worker panicked");
    }
    let n = accepted.load(std::sync::atomic::Ordering::Relaxed) as i64;
    let mut lat = latencies.lock().unwrap().clone();
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| {
        lat.get(((lat.len() as f64 * p) as usize).min(lat.len().saturating_sub(1)))
            .copied()
            .unwrap_or(0.0)
            * 1e3
    };
    eprintln!(
        "{workers} workers, {secs} s: {n} round trips ({:.0}/s), p50 {:.2} ms, p99 {:.2} ms",
        n as f64 / secs,
        q(0.5),
        q(0.99)
    );
    assert!(n > 0);
    let pool = db(&coord.db).await;
    assert_eq!(count(&pool, "SELECT COUNT(*) FROM observations").await, n);
    assert_eq!(
        count(
            &pool,
            "SELECT COUNT(*) FROM trials WHERE state = 'succeeded'"
        )
        .await,
        n
    );
    assert_eq!(
        count(&pool, "SELECT COUNT(*) FROM trials WHERE state = 'running'").await,
        0
    );
    assert_eq!(
        count(&pool, "SELECT COUNT(*) FROM leases").await,
        n,
        "every lease was a distinct, finished trial"
    );
    assert_eq!(count(&pool, "SELECT COUNT(*) FROM (SELECT trial_id FROM leases GROUP BY trial_id HAVING COUNT(*) > 1)").await, 0);
    assert_eq!(
        count(&pool, "SELECT COUNT(*) FROM trials WHERE state = 'failed'").await,
        0
    );
    assert_rows_agree(&pool, n).await;
}

/// Every succeeded trial's row, observation and lease agree with each other, and the stored J
/// is bit for bit the objective of the stored design (results written together in one
/// statement must not mix up their parameters).
async fn assert_rows_agree(pool: &sqlx::SqlitePool, succeeded: i64) {
    assert_eq!(
        count(pool, "SELECT COUNT(*) FROM observations o JOIN trials t ON t.id = o.trial_id WHERE t.state = 'succeeded' AND o.j = t.j AND o.lease_id = t.lease_id AND o.study_id = t.study_id AND o.j_sem IS t.j_sem").await,
        succeeded
    );
    assert_eq!(
        count(pool, "SELECT COUNT(*) FROM leases l JOIN trials t ON t.lease_id = l.id WHERE t.state = 'succeeded' AND l.outcome = 'succeeded' AND l.ended_ms = t.finished_ms AND l.trial_id = t.id").await,
        succeeded
    );
    let rows: Vec<(String, f64)> =
        sqlx::query_as("SELECT design_json, j FROM trials WHERE state = 'succeeded'")
            .fetch_all(pool)
            .await
            .unwrap();
    for (design, j) in rows {
        let x: Vec<f64> = serde_json::from_str(&design).unwrap();
        assert_eq!(forrester(&x).to_bits(), j.to_bits(), "design {design}");
    }
}

/// Results that reach the writer together: for each of 60 live leases the right result twice
/// and one under another trial's lease, all at once. Each trial gets exactly one observation;
/// the repeat is answered as a duplicate (or, if it came first, the original is), the foreign
/// lease with 409; a result with a NaN J in the same burst is a 400.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_results_are_fenced_and_counted_once() {
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let (a, w) = (admin(&coord.url()), worker_client(&coord.url()));
    let n = 60;
    let study = a
        .create_study(&analytic_study("burst", n, n, 0, 60.0, 15.0, ""))
        .await
        .unwrap()
        .summary
        .id;
    let designs = (0..n).map(|i| vec![(i as f64 + 0.5) / n as f64]).collect();
    a.enqueue(study, designs, None).await.unwrap();
    let mut leases = Vec::new();
    for k in 0..n {
        leases.push(lease_one(&w, &format!("w{k}")).await);
    }
    let post = |l: &Lease, j: f64| ResultRequest {
        trial_id: l.trial_id,
        j,
        j_sem: Some(0.01),
        metrics: Some(serde_json::json!({"k": l.number})),
        checkpoint_sha256: None,
        metrics_sha256: None,
        artifacts: Default::default(),
    };
    let mut calls = Vec::new();
    for (i, l) in leases.iter().enumerate() {
        let other = &leases[(i + 1) % leases.len()];
        let j = forrester(&l.design);
        for (lease_id, req, kind) in [
            (l.lease_id, post(l, j), "right"),
            (l.lease_id, post(l, j), "right"),
            (other.lease_id, post(l, j), "foreign"),
            (l.lease_id, post(l, f64::NAN), "nan"),
        ] {
            let w = w.clone();
            calls.push(tokio::spawn(async move {
                (kind, req.trial_id, w.result(lease_id, &req).await)
            }));
        }
    }
    let mut firsts = HashSet::new();
    let mut duplicates = 0;
    for c in calls {
        let (kind, trial, r) = c.await.unwrap();
        match (kind, r) {
            ("right", Ok(r)) if r.duplicate => duplicates += 1,
            ("right", Ok(_)) => assert!(firsts.insert(trial), "trial {trial} accepted twice"),
            ("foreign", Err(e)) => assert_eq!(e.status(), Some(409), "{e}"),
            ("nan", Err(e)) => assert_eq!(e.status(), Some(400), "{e}"),
            (kind, r) => panic!("{kind} result for trial {trial}: {r:?}"),
        }
    }
    assert_eq!((firsts.len(), duplicates), (n as usize, n as usize));
    let pool = db(&coord.db).await;
    assert_eq!(
        count(&pool, "SELECT COUNT(*) FROM observations").await,
        n as i64
    );
    // (The study may hold one optimizer proposal from before the enqueue, left queued.)
    assert_eq!(
        count(
            &pool,
            "SELECT COUNT(*) FROM trials WHERE state = 'succeeded'"
        )
        .await,
        n as i64
    );
    assert_rows_agree(&pool, n as i64).await;
}

/// 200 concurrent simulated workers for 10 s.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn load_200_workers_short() {
    load(200, 10.0).await;
}

/// The same load for 60 s: `cargo test --release -p skate-coordinator --test service -- --ignored`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "60 s load test; run explicitly"]
async fn load_200_workers_60s() {
    load(200, 60.0).await;
}

/// A client command whose output goes into a pipe the reader closed early (`coordinator
/// trials 1 | head -1`) ends with status 0 and no panic.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cli_output_into_a_closed_pipe_ends_quietly() {
    use std::io::{BufRead, BufReader};
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let a = admin(&coord.url());
    let n = 3000;
    let study = a
        .create_study(&analytic_study("pipe", n, 1, 0, 60.0, 15.0, ""))
        .await
        .unwrap()
        .summary
        .id;
    let designs = (0..n).map(|i| vec![(i as f64 + 0.5) / n as f64]).collect();
    a.enqueue(study, designs, None).await.unwrap();
    // About 200 kB of listing: more than a pipe holds, so the command is still writing when
    // the reader goes away.
    let mut child = std::process::Command::new(coordinator_bin())
        .args(["trials", &study.to_string(), "--url", &coord.url()])
        .env("SKATE_ADMIN_TOKEN", ADMIN_TOKEN)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.contains("design"), "{first}");
    // The reader is dropped here: the pipe is closed.
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    assert!(!stderr.contains("panicked"), "{stderr}");
}

/// Lease requests that reach the writer together: 40 at once on a study with max_parallel 5
/// and 30 queued designs give exactly 5 leases on distinct trials (the rest "no work", saying
/// why); after their results, the next 40 give the next 5, in queue order.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_leases_respect_max_parallel() {
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let (a, w) = (admin(&coord.url()), worker_client(&coord.url()));
    let study = a
        .create_study(&analytic_study("par", 30, 5, 0, 60.0, 15.0, ""))
        .await
        .unwrap()
        .summary
        .id;
    let designs = (0..30).map(|i| vec![(i as f64 + 0.5) / 30.0]).collect();
    a.enqueue(study, designs, None).await.unwrap();
    let pool = db(&coord.db).await;
    let mut seen = HashSet::new();
    for round in 0..2 {
        let calls: Vec<_> = (0..40)
            .map(|k| {
                let w = w.clone();
                tokio::spawn(async move {
                    let req = LeaseRequest {
                        worker: format!("r{round}-w{k}"),
                        kinds: vec![ObjectiveKind::Analytic],
                    };
                    w.lease(&req).await.expect("lease call")
                })
            })
            .collect();
        let mut got = Vec::new();
        for c in calls {
            match c.await.unwrap() {
                LeaseResponse::Lease(l) => got.push(l),
                LeaseResponse::NoWork { reason, .. } => {
                    assert!(reason.contains("max_parallel"), "{reason}")
                }
            }
        }
        assert_eq!(got.len(), 5, "round {round}: {got:?}");
        let mut ids: Vec<i64> = got.iter().map(|l| l.lease_id).collect();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), 5);
        for l in &got {
            assert!(seen.insert(l.trial_id), "trial {} leased twice", l.trial_id);
        }
        assert_eq!(
            count(&pool, "SELECT COUNT(*) FROM trials WHERE state = 'running'").await,
            5
        );
        assert_eq!(
            count(&pool, "SELECT COUNT(*) FROM leases l JOIN trials t ON t.lease_id = l.id WHERE t.state = 'running' AND l.trial_id = t.id AND l.worker = t.worker AND l.attempt = t.attempts AND l.ended_ms IS NULL").await,
            5
        );
        for l in got {
            let r = plain_result(l.trial_id, forrester(&l.design));
            w.result(l.lease_id, &r).await.unwrap();
        }
    }
    // The queue is served in order: the first ten enqueued designs (after a possible
    // optimizer proposal made before the enqueue, which has a lower number).
    let (max_number,): (i64,) =
        sqlx::query_as("SELECT MAX(number) FROM trials WHERE state = 'succeeded'")
            .fetch_one(&pool)
            .await
            .unwrap();
    assert!(max_number <= 10, "{max_number}");
    assert_rows_agree(&pool, 10).await;
}
