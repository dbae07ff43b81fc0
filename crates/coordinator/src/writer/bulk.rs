//! The bulk paths of a batch: plain results and same-kind lease requests, written with a few
//! calls to SQLite for all of them instead of a few per command.

use std::collections::BTreeMap;

use super::results::check_result_fields;
use super::{Cmd, Reply, Writer, json_string};
use crate::api::*;
use crate::config;
use crate::db::now_ms;
use crate::error::ApiError;

impl Writer {
    /// The lease requests of one batch that ask for the same objective kinds, served together:
    /// two calls to SQLite for all of them instead of one each (see [`Self::bulk_results`] for
    /// why calls are what costs). The first call picks up to one queued trial per request in
    /// the claim order of [`Self::claim`] (priority, study, number), keeping each study under
    /// its `max_parallel`; the second claims them and writes their leases, with consecutive
    /// lease ids in request order. Requests left without a trial (queue empty, a study at
    /// `max_parallel`, other kinds) take the one-by-one path, which may claim elsewhere,
    /// propose inline, or answer "no work" with its reason.
    pub(super) async fn bulk_leases(
        &mut self,
        batch: Vec<Cmd>,
        deferred: &mut Vec<Box<dyn FnOnce(bool) + Send>>,
    ) -> Vec<Cmd> {
        // Each request's kinds, once; the first plain request's kinds pick the group.
        let keys: Vec<Option<String>> = batch
            .iter()
            .map(|c| match c {
                Cmd::Lease { req, .. } if is_plain_lease(req) => Some(json_string(&req.kinds)),
                _ => None,
            })
            .collect();
        let Some(kinds_json) = keys.iter().flatten().next().cloned() else {
            return batch;
        };
        let same: Vec<bool> = keys
            .iter()
            .map(|k| k.as_deref() == Some(kinds_json.as_str()))
            .collect();
        if same.iter().filter(|&&m| m).count() < 2 {
            return batch;
        }
        let mut rest = Vec::with_capacity(batch.len());
        let mut bulk = Vec::new();
        for (cmd, same) in batch.into_iter().zip(same) {
            match cmd {
                Cmd::Lease { req, reply } if same => bulk.push((req, reply)),
                other => rest.push(other),
            }
        }
        let first_lease = self.next_lease_id;
        match self.write_bulk_leases(&bulk, &kinds_json).await {
            Ok(rows) => {
                let mut rows = rows.into_iter().peekable();
                for (k, (req, reply)) in bulk.into_iter().enumerate() {
                    let lease_id = first_lease + k as i64;
                    match rows.next_if(|r| r.5 == lease_id) {
                        Some((trial_id, study_id, number, design_json, attempt, _)) => {
                            let r = self
                                .granted(
                                    lease_id,
                                    trial_id,
                                    study_id,
                                    number,
                                    &design_json,
                                    attempt,
                                )
                                .await;
                            deferred.push(self.defer(reply, r));
                        }
                        None => rest.push(Cmd::Lease { req, reply }),
                    }
                }
            }
            Err(e) => {
                self.poison(e);
                for (_, reply) in bulk {
                    let err = ApiError::unavailable("database error; nothing was changed, retry");
                    deferred.push(self.defer(reply, Err(err.into())));
                }
            }
        }
        rest
    }

    /// The rows of [`Self::bulk_leases`]: (trial id, study id, number, design, attempt, lease
    /// id) of each claim, in lease-id order.
    #[allow(clippy::type_complexity)]
    async fn write_bulk_leases(
        &mut self,
        bulk: &[(LeaseRequest, Reply<LeaseResponse>)],
        kinds_json: &str,
    ) -> Result<Vec<(i64, i64, i64, String, i64, i64)>, sqlx::Error> {
        let picked: Vec<(i64,)> = sqlx::query_as(
            "WITH c AS (
                 SELECT t.id, t.study_id, t.priority, t.number, s.max_parallel
                 FROM trials t JOIN studies s ON s.id = t.study_id
                 WHERE t.state = 'queued' AND s.state = 'active'
                   AND s.objective_kind IN (SELECT value FROM json_each(?1))
                 ORDER BY t.priority DESC, t.study_id, t.number
                 LIMIT ?2),
             r AS (
                 SELECT c.id, c.priority, c.study_id, c.number,
                        ROW_NUMBER() OVER (PARTITION BY c.study_id ORDER BY c.priority DESC, c.number) AS nth
                 FROM c),
             f AS (
                 SELECT c.study_id, MAX(c.max_parallel) - (SELECT COUNT(*) FROM trials x WHERE x.study_id = c.study_id AND x.state = 'running') AS free
                 FROM c GROUP BY c.study_id)
             SELECT r.id FROM r JOIN f ON f.study_id = r.study_id WHERE r.nth <= f.free
             ORDER BY r.priority DESC, r.study_id, r.number",
        )
        .bind(kinds_json)
        .bind(bulk.len() as i64)
        .fetch_all(&mut self.conn)
        .await?;
        if picked.is_empty() {
            return Ok(Vec::new());
        }
        let now = now_ms();
        let first = self.next_lease_id;
        let last = first + picked.len() as i64 - 1;
        // ?1 the time, ?2 / ?3 the first and last lease id, then three parameters per claim.
        let values = numbered_rows(picked.len(), 4, 3, "");
        let sql = format!(
            "WITH a (tid, lid, worker) AS (VALUES {})
             UPDATE trials SET state = 'running', attempts = attempts + 1, lease_id = a.lid, worker = a.worker,
                 lease_expires_ms = ?1 + (SELECT s.lease_ms FROM studies s WHERE s.id = trials.study_id),
                 started_ms = COALESCE(started_ms, ?1), progress_json = NULL
             FROM a WHERE trials.id = a.tid AND trials.state = 'queued'
             RETURNING id, study_id, number, design_json, attempts, lease_id;
             INSERT INTO leases (id, trial_id, attempt, worker, started_ms)
                 SELECT lease_id, id, attempts, worker, ?1 FROM trials
                 WHERE lease_id BETWEEN ?2 AND ?3 AND state = 'running'",
            values
        );
        // Not kept in sqlx's statement cache (one text per batch size).
        let mut q = sqlx::query_as::<_, (i64, i64, i64, String, i64, i64)>(&sql)
            .persistent(false)
            .bind(now)
            .bind(first)
            .bind(last);
        for (k, (tid,)) in picked.iter().enumerate() {
            q = q.bind(*tid).bind(first + k as i64).bind(&bulk[k].0.worker);
        }
        let mut rows = q.fetch_all(&mut self.conn).await?;
        // The ids are taken even if a claim missed (it cannot: one writer, same transaction),
        // so they stay unique; a rolled-back batch reloads the counter from the table.
        self.next_lease_id = last + 1;
        rows.sort_by_key(|r| r.5);
        Ok(rows)
    }

    /// The results of one batch that carry no artifact addresses (nothing to look up), written
    /// together: two calls to SQLite for all of them instead of two each. Each call is a hop
    /// between the writer task and sqlx's SQLite thread, and under load those hops, not the
    /// statements, were the writer's time (perf: futex and flume wake-ups; sqlite3VdbeExec 3 %).
    ///
    /// The same fenced update as [`Self::result`], one row per result. Results whose update
    /// missed (expired or foreign lease, a duplicate post, a second result for the same trial in
    /// this batch) are handed back and take the one-by-one path, which finds out why and
    /// answers as it always does. The batch's commands were all in flight at once, so writing
    /// these before the rest is one valid order of them: a heartbeat or release racing its own
    /// result sees the result first.
    pub(super) async fn bulk_results(
        &mut self,
        batch: Vec<Cmd>,
        deferred: &mut Vec<Box<dyn FnOnce(bool) + Send>>,
    ) -> Vec<Cmd> {
        // Each command is checked once (the checks serialize the metrics to measure them).
        let plain: Vec<bool> = batch
            .iter()
            .map(|c| matches!(c, Cmd::Result { req, .. } if is_plain_result(req)))
            .collect();
        if plain.iter().filter(|&&p| p).count() < 2 {
            return batch;
        }
        let mut rest = Vec::with_capacity(batch.len());
        let mut bulk = Vec::new();
        let mut seen = std::collections::BTreeSet::new();
        for (cmd, plain) in batch.into_iter().zip(plain) {
            match cmd {
                Cmd::Result {
                    lease_id,
                    req,
                    reply,
                } if plain && seen.insert(req.trial_id) => bulk.push((lease_id, req, reply)),
                other => rest.push(other),
            }
        }
        match self.write_bulk_results(&bulk).await {
            Ok(hits) => {
                for (lease_id, req, reply) in bulk {
                    if let Some(&(study_id, number)) = hits.get(&req.trial_id) {
                        self.accepted(study_id, number, req.j, req.j_sem.map(|s| s * s));
                        let ok = ResultResponse {
                            duplicate: false,
                            trial_state: TrialState::Succeeded,
                        };
                        deferred.push(self.defer(reply, Ok(ok)));
                    } else {
                        rest.push(Cmd::Result {
                            lease_id,
                            req,
                            reply,
                        });
                    }
                }
            }
            Err(e) => {
                self.poison(e);
                for (_, _, reply) in bulk {
                    let err = ApiError::unavailable("database error; nothing was changed, retry");
                    deferred.push(self.defer(reply, Err(err.into())));
                }
            }
        }
        rest
    }

    /// The rows of [`Self::bulk_results`]; returns trial id -> (study id, number) of the hits.
    async fn write_bulk_results(
        &mut self,
        bulk: &[(i64, ResultRequest, Reply<ResultResponse>)],
    ) -> Result<BTreeMap<i64, (i64, i64)>, sqlx::Error> {
        let now = now_ms();
        // ?1 is the time; each result binds six numbered parameters after it.
        let values = numbered_rows(bulk.len(), 2, 6, "");
        let sql = format!(
            "WITH r (tid, lid, j, sem, nv, res) AS (VALUES {})
             UPDATE trials SET state = 'succeeded', j = r.j, j_sem = r.sem, noise_var = r.nv, result_json = r.res,
                 checkpoint_sha = NULL, metrics_sha = NULL, finished_ms = ?1, lease_expires_ms = NULL
             FROM r WHERE trials.id = r.tid AND trials.state = 'running' AND trials.lease_id = r.lid AND trials.lease_expires_ms >= ?1
             RETURNING id, study_id, number",
            values
        );
        // Not kept in sqlx's statement cache: one text per batch size would push the hot
        // statements out of it.
        let mut q = sqlx::query_as::<_, (i64, i64, i64)>(&sql)
            .persistent(false)
            .bind(now);
        for (lease_id, req, _) in bulk {
            q = q
                .bind(req.trial_id)
                .bind(*lease_id)
                .bind(req.j)
                .bind(req.j_sem)
                .bind(req.j_sem.map(|s| s * s))
                .bind(req.metrics.as_ref().map(json_string));
        }
        let rows = q.fetch_all(&mut self.conn).await?;
        let hits: BTreeMap<i64, (i64, i64)> = rows
            .into_iter()
            .map(|(id, study_id, number)| (id, (study_id, number)))
            .collect();
        if hits.is_empty() {
            return Ok(hits);
        }
        // The observations and the ended leases of the hits, in one call: ?1 is the time, ?2
        // the lease ids as a JSON array, then five parameters per observation.
        let won: Vec<&(i64, ResultRequest, Reply<ResultResponse>)> = bulk
            .iter()
            .filter(|(_, req, _)| hits.contains_key(&req.trial_id))
            .collect();
        let values = numbered_rows(won.len(), 3, 5, ", ?1");
        let sql = format!(
            "INSERT INTO observations (trial_id, study_id, lease_id, j, j_sem, created_ms) VALUES {};
             UPDATE leases SET ended_ms = ?1, outcome = 'succeeded' WHERE id IN (SELECT value FROM json_each(?2))",
            values
        );
        let lease_ids: Vec<i64> = won.iter().map(|(l, _, _)| *l).collect();
        let mut q = sqlx::query(&sql)
            .persistent(false)
            .bind(now)
            .bind(json_string(&lease_ids));
        for (lease_id, req, _) in &won {
            q = q
                .bind(req.trial_id)
                .bind(hits[&req.trial_id].0)
                .bind(*lease_id)
                .bind(req.j)
                .bind(req.j_sem);
        }
        q.execute(&mut self.conn).await?;
        Ok(hits)
    }
}

/// `rows` rows of a `VALUES` list with numbered parameters, `width` per row from `?first` on,
/// each followed by `tail`: `numbered_rows(2, 3, 2, "")` is `"(?3, ?4), (?5, ?6)"`. Numbered,
/// not `?`, so the statements that follow can reuse `?1`.
fn numbered_rows(rows: usize, first: usize, width: usize, tail: &str) -> String {
    (0..rows)
        .map(|r| {
            let params: Vec<String> = (0..width)
                .map(|c| format!("?{}", first + r * width + c))
                .collect();
            format!("({}{tail})", params.join(", "))
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// A lease request the one-by-one path would not refuse outright: [`Writer::bulk_leases`] can
/// serve it.
fn is_plain_lease(req: &LeaseRequest) -> bool {
    !req.kinds.is_empty() && config::check_name("worker", &req.worker).is_ok()
}

/// A valid result that names no artifacts: [`Writer::bulk_results`] can write it.
fn is_plain_result(req: &ResultRequest) -> bool {
    req.checkpoint_sha256.is_none()
        && req.metrics_sha256.is_none()
        && req.artifacts.is_empty()
        && check_result_fields(req).is_ok()
}

#[cfg(test)]
mod tests {
    #[test]
    fn numbered_rows_number_their_parameters_in_order() {
        assert_eq!(super::numbered_rows(2, 3, 2, ""), "(?3, ?4), (?5, ?6)");
        assert_eq!(super::numbered_rows(1, 3, 2, ", ?1"), "(?3, ?4, ?1)");
    }
}
