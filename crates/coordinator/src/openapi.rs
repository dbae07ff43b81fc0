//! The OpenAPI 3.1 description served at `/openapi.json`, written by hand next to the routes
//! (a test checks that every route of [`crate::http::ROUTES`] is described).

use serde_json::{Value, json};

/// Printable text: no control characters (U+0000-001F, U+007F-009F), as
/// [`crate::config::check_text`] requires of notes and failure reasons.
const TEXT_PATTERN: &str = "^[^\\u0000-\\u001f\\u007f-\\u009f]*$";
/// A name ([`crate::config::check_name`]): printable and not only whitespace.
const NAME_PATTERN: &str = "^[^\\u0000-\\u001f\\u007f-\\u009f]*[^\\s\\u0000-\\u001f\\u007f-\\u009f][^\\u0000-\\u001f\\u007f-\\u009f]*$";
/// A content address: SHA-256 in lowercase hex.
const SHA_PATTERN: &str = "^[0-9a-f]{64}$";
/// Largest integer an id or count in a request is declared with (2^53 - 1: exact in every
/// JSON reader).
const MAX_INT: u64 = (1 << 53) - 1;

fn error_responses() -> Value {
    let err = json!({"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}});
    json!({
        "4XX": {"description": "client error: {error: {code, message}}", "content": err},
        "5XX": {"description": "server unavailable or database error (retry): {error: {code, message}}", "content": err},
    })
}

/// A static file of the dashboard (no auth: it holds no data; its script calls the API).
fn page(summary: &str, content_type: &str) -> Value {
    let mut responses = error_responses();
    responses["200"] = json!({"description": "success", "content": {content_type: {}}});
    json!({
        "summary": summary,
        "description": "Auth: none (the page reads the API with the token the user gives it).",
        "responses": responses
    })
}

/// A path parameter holding a database id: decimal digits (the server reads it as a 64-bit
/// integer; an id that names nothing is 404).
fn id_param(name: &str) -> Value {
    json!({"name": name, "in": "path", "required": true, "schema": {"type": "string", "pattern": "^[0-9]{1,18}$"}})
}

fn sha_param() -> Value {
    json!({"name": "sha256", "in": "path", "required": true, "schema": {"type": "string", "pattern": SHA_PATTERN}})
}

/// An optional integer query parameter in `[min, max]`.
fn query_int(name: &str, min: i64, max: i64, description: &str) -> Value {
    json!({"name": name, "in": "query", "required": false, "description": description, "schema": {"type": "integer", "minimum": min, "maximum": max}})
}

fn limit_param(default: u32) -> Value {
    query_int(
        "limit",
        0,
        u32::MAX as i64,
        &format!("most items to return (default {default}, capped at 10000)"),
    )
}

/// The path parameters a route template names.
fn path_params(path: &str) -> Vec<Value> {
    let mut v = Vec::new();
    for seg in path.split('/') {
        if let Some(name) = seg.strip_prefix('{').and_then(|s| s.strip_suffix('}')) {
            v.push(match name {
                "sha256" => sha_param(),
                "kind" => json!({"name": "kind", "in": "path", "required": true, "schema": {"type": "string", "pattern": "^[a-z0-9_-]{1,32}$"}}),
                _ => id_param(name),
            });
        }
    }
    v
}

/// One operation: JSON in (`body`, a component schema) and out (`ok` status), the error
/// responses, the path parameters of `path` and any `query` parameters.
fn op(
    path: &str,
    summary: &str,
    auth: &str,
    body: Option<&str>,
    ok: &str,
    query: Vec<Value>,
) -> Value {
    let mut responses = error_responses();
    responses[ok] = json!({"description": "success", "content": {"application/json": {}}});
    let mut o = json!({
        "summary": summary,
        "description": format!("Auth: {auth}."),
        "responses": responses,
    });
    if auth != "none" {
        o["security"] = json!([{"bearer": []}]);
    }
    let mut params = path_params(path);
    params.extend(query);
    if !params.is_empty() {
        o["parameters"] = Value::Array(params);
    }
    if let Some(b) = body {
        o["requestBody"] = json!({"required": true, "content": {"application/json": {"schema": {"$ref": format!("#/components/schemas/{b}")}}}});
    }
    o
}

fn schemas() -> Value {
    let id = json!({"type": "integer", "minimum": 0, "maximum": MAX_INT});
    let sha = json!({"type": "string", "pattern": SHA_PATTERN});
    let name = json!({"type": "string", "minLength": 1, "maxLength": crate::config::MAX_NAME_LEN, "pattern": NAME_PATTERN});
    let lim = skate_bo::optimizer::MAX_ABS_OBJECTIVE;
    let bound = skate_bo::space::MAX_ABS_BOUND;
    let coords = json!({"type": "array", "minItems": 1, "maxItems": skate_bo::sobol::MAX_DIM, "items": {"type": "number", "minimum": -bound, "maximum": bound}});
    json!({
        "Error": {"type": "object", "required": ["error"], "properties": {"error": {"type": "object", "required": ["code", "message"], "properties": {"code": {"type": "string"}, "message": {"type": "string"}}}}},
        "StudyConfig": {
            "type": "object", "required": ["name", "objective", "trial_budget"], "additionalProperties": false,
            "description": "A study as in configs/*.toml (TOML converted to JSON). Relations JSON Schema cannot state are checked on creation with a 422: design.lower < design.upper, heartbeat_seconds < lease_seconds, an RL trainer table that skate-train accepts, a warm start that was uploaded.",
            "properties": {
                "name": name,
                "objective": {"oneOf": [
                    {"type": "object", "required": ["kind", "function"], "additionalProperties": false, "properties": {
                        "kind": {"const": "analytic"},
                        "function": {"enum": ["forrester", "branin", "hartmann3", "hartmann6"]},
                        "delay_ms": {"type": "integer", "minimum": 0, "maximum": 3_600_000},
                        "noise_sd": {"type": "number", "minimum": 0, "maximum": lim}
                    }},
                    {"type": "object", "required": ["kind"], "additionalProperties": false, "properties": {
                        "kind": {"const": "rl"},
                        "trainer": {"type": "object", "description": "skate-train's config without design, seed and threads"},
                        "warm_start": {"type": "object", "additionalProperties": false, "properties": {"artifact": sha, "iteration": {"type": "integer", "minimum": 0, "maximum": MAX_INT}}},
                        "upload_checkpoint_every": {"type": "integer", "minimum": 0, "maximum": MAX_INT},
                        "require": {"type": "object", "additionalProperties": false, "properties": {"max_lin_vel_error": {"type": "number", "exclusiveMinimum": 0, "maximum": lim}, "max_fall_rate": {"type": "number", "exclusiveMinimum": 0, "maximum": lim}}}
                    }}
                ]},
                "design": {"type": "object", "additionalProperties": false, "properties": {"space": {"enum": ["1d", "2d", "4d"]}, "lower": coords, "upper": coords}},
                "trial_budget": {"type": "integer", "minimum": 1, "maximum": 1_000_000},
                "max_parallel": {"type": "integer", "minimum": 1, "maximum": 100_000, "default": 4},
                "confirmation": {"$ref": "#/components/schemas/ConfirmRequest"},
                "retries": {"type": "integer", "minimum": 0, "maximum": 100, "default": 2},
                "lease_seconds": {"type": "number", "minimum": 0.2, "maximum": 86_400, "default": 120},
                "heartbeat_seconds": {"type": "number", "minimum": 0.05, "maximum": 86_400},
                "optimizer": {"type": "object", "additionalProperties": false, "properties": {
                    "seed": {"type": "integer", "minimum": 0, "maximum": MAX_INT},
                    "n_initial": {"type": "integer", "minimum": 0, "maximum": 1000},
                    "kernel": {"enum": ["Matern52", "Rbf"]},
                    "schedule": {"type": "object", "required": ["explore_trials", "anneal_trials", "c0", "c_final", "r"], "additionalProperties": false, "properties": {
                        "explore_trials": {"type": "integer", "minimum": 0, "maximum": 1_000_000},
                        "anneal_trials": {"type": "integer", "minimum": 0, "maximum": 1_000_000},
                        "c0": {"type": "number", "minimum": 0, "maximum": 1e6},
                        "c_final": {"type": "number", "minimum": 0, "maximum": 1e6},
                        "r": {"type": "number", "minimum": 1, "maximum": 1e6},
                        "ei_xi": {"type": "number", "minimum": 0, "maximum": 1e6}
                    }},
                    "min_distance": {"type": "number", "minimum": 0, "maximum": 1},
                    "model_check": {"type": "boolean", "default": true},
                    "prefetch": {"type": "integer", "minimum": 0, "maximum": 64, "default": 1},
                    "max_model_points": {"type": "integer", "minimum": 1, "maximum": 20_000, "default": 3000}
                }}
            }
        },
        "EnqueueRequest": {
            "type": "object", "required": ["designs"], "additionalProperties": false,
            "description": "Each design must lie in the study's box (else 422).",
            "properties": {
                "designs": {"type": "array", "minItems": 1, "maxItems": 10_000, "items": coords},
                "note": {"type": "string", "maxLength": crate::config::MAX_NAME_LEN, "pattern": TEXT_PATTERN}
            }
        },
        "ConfirmRequest": {
            "type": "object", "required": ["top_k", "seeds"], "additionalProperties": false,
            "description": "Once per study, while it is active or paused (else 409); needs a completed trial (else 409).",
            "properties": {
                "top_k": {"type": "integer", "minimum": 1, "maximum": crate::api::MAX_CONFIRM},
                "seeds": {"type": "integer", "minimum": 1, "maximum": crate::api::MAX_CONFIRM}
            }
        },
        "LeaseRequest": {"type": "object", "required": ["worker", "kinds"], "additionalProperties": false, "properties": {
            "worker": name,
            "kinds": {"type": "array", "minItems": 1, "items": {"enum": ["rl", "analytic"]}}
        }},
        "CheckpointUpload": {
            "type": "object", "required": ["iteration", "from_iteration", "learner_sha256", "env_sha256", "metrics_sha256"], "additionalProperties": false,
            "description": "A training checkpoint uploaded since the last heartbeat (its three artifacts first; else 422); from_iteration <= iteration.",
            "properties": {"iteration": id, "from_iteration": id, "learner_sha256": sha, "env_sha256": sha, "metrics_sha256": sha}
        },
        "HeartbeatRequest": {"type": "object", "required": ["trial_id"], "additionalProperties": false, "properties": {
            "trial_id": id,
            "progress": {"type": "object", "description": "live metrics, at most 64 KiB of JSON"},
            "checkpoint": {"$ref": "#/components/schemas/CheckpointUpload"}
        }},
        "ResultRequest": {"type": "object", "required": ["trial_id", "j"], "additionalProperties": false, "properties": {
            "trial_id": id,
            "j": {"type": "number", "minimum": -lim, "maximum": lim},
            "j_sem": {"type": "number", "minimum": 0, "maximum": lim},
            "metrics": {"type": "object", "description": "summary metrics, at most 64 KiB of JSON"},
            "checkpoint_sha256": {"type": "string", "pattern": SHA_PATTERN, "description": "an uploaded artifact (else 422)"},
            "metrics_sha256": {"type": "string", "pattern": SHA_PATTERN, "description": "an uploaded artifact (else 422)"},
            "artifacts": {"type": "object", "description": "Further uploaded files of the trial by kind, e.g. {\"replay\": sha256, \"dircot\": sha256}; each address must be uploaded first (PUT /v1/artifacts/{sha256}, else 422); optional", "maxProperties": crate::api::MAX_TRIAL_ARTIFACTS, "propertyNames": {"pattern": "^[a-z0-9_-]{1,32}$", "not": {"enum": crate::api::RESERVED_ARTIFACT_KINDS}}, "additionalProperties": sha}
        }},
        "FailureRequest": {
            "type": "object", "required": ["trial_id", "reason"], "additionalProperties": false,
            "description": "A failure is retryable (a crash) or infeasible (the design is bad), not both.",
            "not": {"required": ["retryable", "infeasible"], "properties": {"retryable": {"const": true}, "infeasible": {"const": true}}},
            "properties": {
                "trial_id": id,
                "reason": {"type": "string", "maxLength": crate::config::MAX_REASON_LEN, "pattern": TEXT_PATTERN},
                "retryable": {"type": "boolean"},
                "infeasible": {"type": "boolean"}
            }
        },
        "ReleaseRequest": {"type": "object", "required": ["trial_id"], "additionalProperties": false, "properties": {"trial_id": id}}
    })
}

pub fn document() -> Value {
    let read = "read token (worker or admin) unless the coordinator runs with --public-reads";
    let events_q = || {
        vec![
            query_int("after", i64::MIN, i64::MAX, "only events with a larger id"),
            limit_param(1000),
        ]
    };
    let mut artifact_get = op(
        "/v1/artifacts/{sha256}",
        "Download an artifact by address",
        read,
        None,
        "200",
        vec![],
    );
    artifact_get["responses"]["200"] =
        json!({"description": "the file", "content": {"application/octet-stream": {}}});
    let mut artifact_put = op(
        "/v1/artifacts/{sha256}",
        "Upload an artifact (raw body); the address must be its SHA-256 (else 400)",
        "worker",
        None,
        "201",
        vec![],
    );
    artifact_put["requestBody"] = json!({"required": true, "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}});
    let mut trial_artifact = op(
        "/v1/trials/{id}/artifacts/{kind}",
        "Download a trial's artifact: kind = checkpoint (alias policy) | metrics | any kind of the result's artifacts map (e.g. replay, dircot); the trial view lists them",
        read,
        None,
        "200",
        vec![],
    );
    trial_artifact["description"] = json!(format!(
        "Auth: {read}. Content-Type by kind: replay text/html; charset=utf-8, dircot image/svg+xml, metrics application/x-ndjson, others application/octet-stream. Served with Content-Security-Policy: sandbox allow-scripts (uploaded HTML/SVG runs in an opaque origin). A kind the trial does not have is 404."
    ));
    trial_artifact["responses"]["200"] = json!({"description": "the file", "content": {"text/html": {}, "image/svg+xml": {}, "application/x-ndjson": {}, "application/octet-stream": {}}});
    let mut metrics = op(
        "/metrics",
        "Prometheus metrics (text format)",
        read,
        None,
        "200",
        vec![],
    );
    metrics["responses"]["200"] = json!({"description": "Prometheus text exposition format 0.0.4", "content": {"text/plain": {}}});
    let states = json!({"name": "state", "in": "query", "required": false, "schema": {"enum": ["queued", "running", "succeeded", "failed", "infeasible", "cancelled"]}});
    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "skate coordinator",
            "version": env!("CARGO_PKG_VERSION"),
            "description": "Studies, trials, leases and the GP model of the skating co-design. Errors are always {\"error\": {\"code\", \"message\"}}. A result is fenced by its lease id: a stale lease gets 409 and the same result posted twice is recorded once. Request bodies are JSON; integral numbers written as floats (3.0) are read as integers."
        },
        "paths": {
            "/": {"get": page("The dashboard (same page as /dashboard)", "text/html")},
            "/dashboard": {"get": page("The dashboard: studies, leaderboard, convergence, GP posterior, training curves, artifact links; polls the API every 3 s", "text/html")},
            "/dashboard/app.js": {"get": page("The dashboard's script", "text/javascript")},
            "/dashboard/style.css": {"get": page("The dashboard's style sheet", "text/css")},
            "/healthz": {"get": op("/healthz", "Liveness and database check", "none", None, "200", vec![])},
            "/metrics": {"get": metrics},
            "/openapi.json": {"get": op("/openapi.json", "This document", "none", None, "200", vec![])},
            "/v1/studies": {
                "get": op("/v1/studies", "List studies with trial counts", read, None, "200", vec![]),
                "post": op("/v1/studies", "Create a study from a config (TOML converted to JSON)", "admin", Some("StudyConfig"), "201", vec![])
            },
            "/v1/studies/{id}": {"get": op("/v1/studies/{id}", "A study: config, counts, best observed", read, None, "200", vec![])},
            "/v1/studies/{id}/pause": {"post": op("/v1/studies/{id}/pause", "Pause: no new leases; running trials finish", "admin", None, "200", vec![])},
            "/v1/studies/{id}/resume": {"post": op("/v1/studies/{id}/resume", "Resume a paused study", "admin", None, "200", vec![])},
            "/v1/studies/{id}/cancel": {"post": op("/v1/studies/{id}/cancel", "Cancel: queued and running trials are cancelled, workers told at their next heartbeat", "admin", None, "200", vec![])},
            "/v1/studies/{id}/trials": {
                "get": op("/v1/studies/{id}/trials", "Trials of a study", read, None, "200", vec![
                    states,
                    limit_param(1000),
                    query_int("offset", 0, u32::MAX as i64, "trials to skip"),
                ]),
                "post": op("/v1/studies/{id}/trials", "Enqueue hand-chosen designs (run before the optimizer's)", "admin", Some("EnqueueRequest"), "201", vec![])
            },
            "/v1/studies/{id}/confirm": {"post": op("/v1/studies/{id}/confirm", "Start the confirmation phase: the top_k best evaluated designs by the GP's posterior mean, each enqueued seeds more times", "admin", Some("ConfirmRequest"), "201", vec![])},
            "/v1/studies/{id}/leaderboard": {"get": op("/v1/studies/{id}/leaderboard", "Ranking by observed J and by the GP's predicted J, with artifact links", read, None, "200", vec![limit_param(20)])},
            "/v1/studies/{id}/posterior": {"get": op("/v1/studies/{id}/posterior", "GP posterior mean/std on a grid (1D/2D) or axis slices through the predicted best", read, None, "200", vec![
                query_int("points", 0, u32::MAX as i64, "grid points per axis (default 50; clamped to 2..=1000 in 1D, 2..=100 otherwise)"),
            ])},
            "/v1/studies/{id}/events": {"get": op("/v1/studies/{id}/events", "Event log of a study", read, None, "200", events_q())},
            "/v1/events": {"get": op("/v1/events", "Event log of all studies", read, None, "200", events_q())},
            "/v1/trials/{id}": {"get": op("/v1/trials/{id}", "One trial", read, None, "200", vec![])},
            "/v1/trials/{id}/artifacts/{kind}": {"get": trial_artifact},
            "/v1/leases": {"post": op("/v1/leases", "Lease a trial (atomic claim) or get {no_work: {reason, retry_after_ms}}", "worker", Some("LeaseRequest"), "200", vec![])},
            "/v1/leases/{lease_id}/heartbeat": {"post": op("/v1/leases/{lease_id}/heartbeat", "Extend the lease, report progress, name an uploaded checkpoint; answer says ok, lease_lost or cancelled", "worker", Some("HeartbeatRequest"), "200", vec![])},
            "/v1/leases/{lease_id}/result": {"post": op("/v1/leases/{lease_id}/result", "Post J (idempotent, fenced: 409 on a stale lease)", "worker", Some("ResultRequest"), "200", vec![])},
            "/v1/leases/{lease_id}/failure": {"post": op("/v1/leases/{lease_id}/failure", "Report a crash (retryable or not) or an infeasible design", "worker", Some("FailureRequest"), "200", vec![])},
            "/v1/leases/{lease_id}/release": {"post": op("/v1/leases/{lease_id}/release", "Hand the trial back (shutdown); no attempt consumed", "worker", Some("ReleaseRequest"), "200", vec![])},
            "/v1/artifacts/{sha256}": {"put": artifact_put, "get": artifact_get}
        },
        "components": {
            "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"}},
            "schemas": schemas()
        }
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_route_is_documented() {
        let doc = super::document();
        for (method, path) in crate::http::ROUTES {
            let o = &doc["paths"][path][method];
            assert!(
                o.is_object(),
                "{method} {path} missing from the OpenAPI document"
            );
            // every path parameter of the template is declared
            for seg in path.split('/') {
                if let Some(name) = seg.strip_prefix('{').and_then(|s| s.strip_suffix('}')) {
                    let declared = o["parameters"].as_array().is_some_and(|ps| {
                        ps.iter().any(|p| p["name"] == name && p["in"] == "path")
                    });
                    assert!(
                        declared,
                        "{method} {path}: path parameter {name} not declared"
                    );
                }
            }
        }
    }
}
