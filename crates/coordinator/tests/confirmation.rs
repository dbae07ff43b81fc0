//! The confirmation phase against a real `coordinator serve` process: a study that ends by
//! retraining its best designs with more seeds, and the admin request that starts one.

mod common;

use std::time::Duration;

use common::*;
use skate_coordinator::Client;
use skate_coordinator::api::*;

/// J of an analytic trial here: Forrester plus a seed-dependent draw, so the runs of one design
/// disagree as trainings with other seeds do.
fn noisy_j(trial_id: i64, x: &[f64]) -> f64 {
    skate_bo::testfns::forrester(x) + 0.3 * ((trial_id as f64) * 1.7).sin()
}

/// Leases and finishes trials until the study is completed (or `stop_after` trials finished).
async fn work(w: &Client, study: i64, stop_after: usize) -> usize {
    let req = LeaseRequest {
        worker: "sim".into(),
        kinds: vec![ObjectiveKind::Analytic],
    };
    let done = std::cell::Cell::new(0usize);
    let (done_ref, req_ref) = (&done, &req);
    wait_for(
        "the study to complete",
        Duration::from_secs(60),
        || async move {
            if done_ref.get() >= stop_after {
                return Some(());
            }
            match w.lease(req_ref).await {
                Ok(LeaseResponse::Lease(l)) => {
                    let j = noisy_j(l.trial_id, &l.design);
                    w.result(l.lease_id, &plain_result(l.trial_id, j))
                        .await
                        .expect("result accepted");
                    done_ref.set(done_ref.get() + 1);
                    None
                }
                _ => {
                    let s = w.study(study).await.expect("study readable");
                    (s.summary.state == StudyState::Completed).then_some(())
                }
            }
        },
    )
    .await;
    done.get()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_with_a_confirmation_table_retrains_its_best_designs_then_completes() {
    let dir = tempfile::tempdir().unwrap();
    let mut coord = Coord::start(dir.path(), &[]);
    let (a, w) = (admin(&coord.url()), worker_client(&coord.url()));
    let cfg = analytic_study(
        "confirmed",
        6,
        1,
        0,
        30.0,
        5.0,
        "[confirmation]\ntop_k = 2\nseeds = 2\n",
    );
    let study = a.create_study(&cfg).await.unwrap().summary.id;
    let done = work(&w, study, usize::MAX).await;
    assert_eq!(done, 6 + 2 * 2, "the budget, then two designs x two seeds");

    let lb = a.leaderboard(study, 100).await.unwrap();
    let c = lb.confirmation.clone().expect("the confirmation phase ran");
    assert_eq!(
        (c.top_k, c.seeds, c.designs.len(), c.trial_ids.len()),
        (2, 2, 2, 4)
    );
    // The confirmed designs are the two best by the GP's posterior mean among the first six,
    // ranked as the leaderboard ranked them when the phase started (the later runs of the same
    // designs only sharpen those two).
    let first_six: Vec<&LeaderboardEntry> =
        lb.by_observed.iter().filter(|e| e.number < 6).collect();
    for d in &c.designs {
        assert!(
            first_six.iter().any(|e| &e.design == d),
            "{d:?} was evaluated"
        );
    }
    assert_eq!(lb.replicated.len(), 2, "{:?}", lb.replicated);
    for r in &lb.replicated {
        assert!(c.designs.contains(&r.design));
        assert_eq!(r.trial_numbers.len(), 3, "the original run and two seeds");
        assert!(r.seed_std > 0.0, "the runs disagree");
        assert!(r.ci_low < r.mean_j && r.mean_j < r.ci_high, "{r:?}");
        let runs: Vec<f64> = lb
            .by_observed
            .iter()
            .filter(|e| e.design == r.design)
            .map(|e| e.j)
            .collect();
        let mean = runs.iter().sum::<f64>() / runs.len() as f64;
        assert!((mean - r.mean_j).abs() < 1e-12);
        assert!(r.predicted_j.is_some());
    }
    let s = a.study(study).await.unwrap();
    assert_eq!(s.summary.state, StudyState::Completed);
    assert_eq!(s.summary.counts.succeeded, 10);
    let events = a.events(study).await.unwrap();
    assert_eq!(
        events
            .iter()
            .filter(|e| e.kind == "confirmation_started")
            .count(),
        1
    );

    // A restart keeps the phase and does not start a second one.
    coord.restart();
    let a = admin(&coord.url());
    let lb = a.leaderboard(study, 100).await.unwrap();
    assert_eq!(lb.confirmation, Some(c));
    tokio::time::sleep(Duration::from_millis(600)).await;
    let s = a.study(study).await.unwrap();
    assert_eq!(
        (s.summary.state, s.summary.counts.succeeded),
        (StudyState::Completed, 10)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn confirm_refuses_bad_input_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let (a, w) = (admin(&coord.url()), worker_client(&coord.url()));
    let study = a
        .create_study(&analytic_study("manual", 5, 1, 0, 30.0, 5.0, ""))
        .await
        .unwrap()
        .summary
        .id;
    let pool = db(&coord.db).await;
    let trials = |p: sqlx::SqlitePool| async move {
        count(
            &p,
            &format!("SELECT COUNT(*) FROM trials WHERE study_id = {study}"),
        )
        .await
    };

    // Nothing completed yet: no model to rank designs by.
    let e = a.confirm(study, 2, 2).await.unwrap_err();
    assert_eq!(e.status(), Some(409), "{e}");
    for (k, s) in [(0, 2), (2, 0), (MAX_CONFIRM + 1, 1), (1, MAX_CONFIRM + 1)] {
        let e = a.confirm(study, k, s).await.unwrap_err();
        assert_eq!(e.status(), Some(422), "top_k {k}, seeds {s}: {e}");
    }
    assert_eq!(a.confirm(9999, 1, 1).await.unwrap_err().status(), Some(404));
    let e = w.confirm(study, 1, 1).await.unwrap_err();
    assert!(matches!(e.status(), Some(401 | 403)), "worker token: {e}");
    let http = reqwest::Client::new();
    let r = http
        .post(format!("{}/v1/studies/{study}/confirm", coord.url()))
        .bearer_auth(ADMIN_TOKEN)
        .header("content-type", "application/json")
        .body("{\"top_k\": 1, \"seeds\":")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    let before = trials(pool.clone()).await;

    // Two results, then a manual phase of the best design with three seeds.
    work(&w, study, 2).await;
    let before_confirm = trials(pool.clone()).await;
    assert!(before_confirm >= before);
    let c = a.confirm(study, 1, 3).await.unwrap();
    assert_eq!((c.designs.len(), c.trial_ids.len()), (1, 3));
    let rec = a.leaderboard(study, 10).await.unwrap().by_predicted[0]
        .design
        .clone();
    assert_eq!(c.designs[0], rec, "the design the GP ranks first");
    assert_eq!(trials(pool.clone()).await, before_confirm + 3);
    let e = a.confirm(study, 1, 1).await.unwrap_err();
    assert_eq!(e.status(), Some(409), "once per study: {e}");
    assert_eq!(trials(pool.clone()).await, before_confirm + 3);

    // A finished study has no phase to start.
    a.study_action(study, "cancel").await.unwrap();
    let other = a
        .create_study(&analytic_study("other", 2, 1, 0, 30.0, 5.0, ""))
        .await
        .unwrap()
        .summary
        .id;
    a.study_action(other, "cancel").await.unwrap();
    let e = a.confirm(other, 1, 1).await.unwrap_err();
    assert_eq!(e.status(), Some(409), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn promote_enqueues_a_studys_best_designs_into_another_study() {
    let dir = tempfile::tempdir().unwrap();
    let coord = Coord::start(dir.path(), &[]);
    let (a, w) = (admin(&coord.url()), worker_client(&coord.url()));
    // the cheap study, run to completion; the full one waits (paused) for the promoted designs
    let cheap = a
        .create_study(&analytic_study("cheap", 6, 1, 0, 30.0, 5.0, ""))
        .await
        .unwrap()
        .summary
        .id;
    work(&w, cheap, usize::MAX).await;
    let full = a
        .create_study(&analytic_study("full", 2, 1, 0, 30.0, 5.0, ""))
        .await
        .unwrap()
        .summary
        .id;
    a.study_action(full, "pause").await.unwrap();
    let before = a.trials(full).await.unwrap().trials.len();

    let (designs, r) = skate_coordinator::cli::promote(&a, cheap, full, 2, 3)
        .await
        .unwrap();
    // the two best by the GP's posterior mean, as the cheap study's leaderboard ranks them
    let lb = a.leaderboard(cheap, 100).await.unwrap();
    let mut want: Vec<Vec<f64>> = Vec::new();
    for e in &lb.by_predicted {
        if !want.contains(&e.design) && want.len() < 2 {
            want.push(e.design.clone());
        }
    }
    assert_eq!(designs, want);
    assert_eq!(r.trial_ids.len(), 2 * 3);
    let trials = a.trials(full).await.unwrap().trials;
    assert_eq!(trials.len(), before + 6);
    for id in &r.trial_ids {
        let t = trials
            .iter()
            .find(|t| t.id == *id)
            .expect("promoted trial listed");
        assert_eq!(t.state, TrialState::Queued);
        assert!(want.contains(&t.design), "{:?}", t.design);
    }
    // the cheap study is unchanged
    assert_eq!(a.trials(cheap).await.unwrap().trials.len(), 6);

    // bad input: the same study, bad counts, unknown studies; nothing is enqueued
    for (f, t, k, s) in [
        (cheap, cheap, 2, 2),
        (cheap, full, 0, 2),
        (cheap, full, 2, 21),
        (99, full, 1, 1),
        (cheap, 99, 1, 1),
    ] {
        assert!(
            skate_coordinator::cli::promote(&a, f, t, k, s)
                .await
                .is_err(),
            "{f} -> {t} x {k} x {s} accepted"
        );
    }
    assert_eq!(a.trials(full).await.unwrap().trials.len(), before + 6);
}
