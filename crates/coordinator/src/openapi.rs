//! The OpenAPI 3.1 description served at `/openapi.json`, written by hand next to the routes
//! (a test checks that every route of [`crate::http::ROUTES`] is described).

use serde_json::{Value, json};

/// A static file of the dashboard (no auth: it holds no data; its script calls the API).
fn page(summary: &str, content_type: &str) -> Value {
    json!({
        "summary": summary,
        "description": "Auth: none (the page reads the API with the token the user gives it).",
        "responses": {"200": {"description": "success", "content": {content_type: {}}}}
    })
}

fn op(summary: &str, auth: &str, body: Option<&str>, ok: &str) -> Value {
    let mut o = json!({
        "summary": summary,
        "description": format!("Auth: {auth}."),
        "responses": {
            ok: {"description": "success", "content": {"application/json": {}}},
            "4XX": {"description": "client error", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}},
        }
    });
    if auth != "none" {
        o["security"] = json!([{"bearer": []}]);
    }
    if let Some(b) = body {
        o["requestBody"] = json!({"required": true, "content": {"application/json": {"schema": {"$ref": format!("#/components/schemas/{b}")}}}});
    }
    o
}

pub fn document() -> Value {
    let read = "read token (worker or admin) unless the coordinator runs with --public-reads";
    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "skate coordinator",
            "version": env!("CARGO_PKG_VERSION"),
            "description": "Studies, trials, leases and the GP model of the skating co-design. Errors are always {\"error\": {\"code\", \"message\"}}. A result is fenced by its lease id: a stale lease gets 409 and the same result posted twice is recorded once."
        },
        "paths": {
            "/": {"get": page("The dashboard (same page as /dashboard)", "text/html")},
            "/dashboard": {"get": page("The dashboard: studies, leaderboard, convergence, GP posterior, training curves, artifact links; polls the API every 3 s", "text/html")},
            "/dashboard/app.js": {"get": page("The dashboard's script", "text/javascript")},
            "/dashboard/style.css": {"get": page("The dashboard's style sheet", "text/css")},
            "/healthz": {"get": op("Liveness and database check", "none", None, "200")},
            "/metrics": {"get": op("Prometheus metrics (text format)", read, None, "200")},
            "/openapi.json": {"get": op("This document", "none", None, "200")},
            "/v1/studies": {
                "get": op("List studies with trial counts", read, None, "200"),
                "post": op("Create a study from a config (TOML converted to JSON)", "admin", Some("StudyConfig"), "201")
            },
            "/v1/studies/{id}": {"get": op("A study: config, counts, best observed", read, None, "200")},
            "/v1/studies/{id}/pause": {"post": op("Pause: no new leases; running trials finish", "admin", None, "200")},
            "/v1/studies/{id}/resume": {"post": op("Resume a paused study", "admin", None, "200")},
            "/v1/studies/{id}/cancel": {"post": op("Cancel: queued and running trials are cancelled, workers told at their next heartbeat", "admin", None, "200")},
            "/v1/studies/{id}/trials": {
                "get": op("Trials of a study (?state=&limit=&offset=)", read, None, "200"),
                "post": op("Enqueue hand-chosen designs (run before the optimizer's)", "admin", Some("EnqueueRequest"), "201")
            },
            "/v1/studies/{id}/leaderboard": {"get": op("Ranking by observed J and by the GP's predicted J, with artifact links (?limit=)", read, None, "200")},
            "/v1/studies/{id}/posterior": {"get": op("GP posterior mean/std on a grid (1D/2D) or axis slices through the predicted best (?points=)", read, None, "200")},
            "/v1/studies/{id}/events": {"get": op("Event log of a study (?after=&limit=)", read, None, "200")},
            "/v1/events": {"get": op("Event log of all studies (?after=&limit=)", read, None, "200")},
            "/v1/trials/{id}": {"get": op("One trial", read, None, "200")},
            "/v1/trials/{id}/artifacts/{kind}": {"get": {
                "summary": "Download a trial's artifact: kind = checkpoint (alias policy) | metrics | any kind of the result's artifacts map (e.g. replay, dircot); the trial view lists them",
                "description": format!("Auth: {read}. Content-Type by kind: replay text/html; charset=utf-8, dircot image/svg+xml, metrics application/x-ndjson, others application/octet-stream. Served with Content-Security-Policy: sandbox allow-scripts (uploaded HTML/SVG runs in an opaque origin). A kind that is not [a-z0-9_-]{{1,32}} is 400 invalid_path; a kind the trial does not have is 404."),
                "security": [{"bearer": []}],
                "parameters": [
                    {"name": "id", "in": "path", "required": true, "schema": {"type": "integer"}},
                    {"name": "kind", "in": "path", "required": true, "schema": {"type": "string", "pattern": "^[a-z0-9_-]{1,32}$"}}
                ],
                "responses": {
                    "200": {"description": "the file", "content": {"text/html": {}, "image/svg+xml": {}, "application/x-ndjson": {}, "application/octet-stream": {}}},
                    "4XX": {"description": "client error", "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}}}
                }
            }},
            "/v1/leases": {"post": op("Lease a trial (atomic claim) or get {no_work: {reason, retry_after_ms}}", "worker", Some("LeaseRequest"), "200")},
            "/v1/leases/{lease_id}/heartbeat": {"post": op("Extend the lease, report progress; answer says ok, lease_lost or cancelled", "worker", Some("HeartbeatRequest"), "200")},
            "/v1/leases/{lease_id}/result": {"post": op("Post J (idempotent, fenced: 409 on a stale lease)", "worker", Some("ResultRequest"), "200")},
            "/v1/leases/{lease_id}/failure": {"post": op("Report a crash (retryable or not) or an infeasible design", "worker", Some("FailureRequest"), "200")},
            "/v1/leases/{lease_id}/release": {"post": op("Hand the trial back (shutdown); no attempt consumed", "worker", Some("ReleaseRequest"), "200")},
            "/v1/artifacts/{sha256}": {
                "put": op("Upload an artifact (raw body); the address must be its SHA-256", "worker", None, "201"),
                "get": op("Download an artifact by address", read, None, "200")
            }
        },
        "components": {
            "securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"}},
            "schemas": {
                "Error": {"type": "object", "required": ["error"], "properties": {"error": {"type": "object", "required": ["code", "message"], "properties": {"code": {"type": "string"}, "message": {"type": "string"}}}}},
                "StudyConfig": {"type": "object", "required": ["name", "objective", "trial_budget"], "additionalProperties": false, "properties": {
                    "name": {"type": "string", "maxLength": 128},
                    "objective": {"type": "object", "description": "{kind: rl, trainer: {...}} (default kind) or {kind: analytic, function: forrester|branin|hartmann3|hartmann6, delay_ms, noise_sd}"},
                    "design": {"type": "object", "properties": {"space": {"enum": ["1d", "2d", "4d"]}, "lower": {"type": "array"}, "upper": {"type": "array"}}},
                    "trial_budget": {"type": "integer", "minimum": 1},
                    "max_parallel": {"type": "integer", "minimum": 1, "default": 4},
                    "retries": {"type": "integer", "default": 2},
                    "lease_seconds": {"type": "number", "default": 120},
                    "heartbeat_seconds": {"type": "number"},
                    "optimizer": {"type": "object", "properties": {"seed": {}, "n_initial": {}, "kernel": {"enum": ["Matern52", "Rbf"]}, "schedule": {}, "min_distance": {}, "prefetch": {"default": 1}, "max_model_points": {"default": 3000}}}
                }},
                "EnqueueRequest": {"type": "object", "required": ["designs"], "additionalProperties": false, "properties": {"designs": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}, "note": {"type": "string"}}},
                "LeaseRequest": {"type": "object", "required": ["worker", "kinds"], "additionalProperties": false, "properties": {"worker": {"type": "string"}, "kinds": {"type": "array", "items": {"enum": ["rl", "analytic"]}}}},
                "HeartbeatRequest": {"type": "object", "required": ["trial_id"], "additionalProperties": false, "properties": {"trial_id": {"type": "integer"}, "progress": {"type": "object"}}},
                "ResultRequest": {"type": "object", "required": ["trial_id", "j"], "additionalProperties": false, "properties": {"trial_id": {"type": "integer"}, "j": {"type": "number"}, "j_sem": {"type": "number", "minimum": 0}, "metrics": {"type": "object"}, "checkpoint_sha256": {"type": "string"}, "metrics_sha256": {"type": "string"}, "artifacts": {"type": "object", "description": "Further uploaded files of the trial by kind, e.g. {\"replay\": sha256, \"dircot\": sha256}; each address must be uploaded first (PUT /v1/artifacts/{sha256}); checkpoint, metrics and policy are reserved; optional", "maxProperties": crate::api::MAX_TRIAL_ARTIFACTS, "propertyNames": {"pattern": "^[a-z0-9_-]{1,32}$"}, "additionalProperties": {"type": "string", "pattern": "^[0-9a-f]{64}$"}}}},
                "FailureRequest": {"type": "object", "required": ["trial_id", "reason"], "additionalProperties": false, "properties": {"trial_id": {"type": "integer"}, "reason": {"type": "string"}, "retryable": {"type": "boolean"}, "infeasible": {"type": "boolean"}}},
                "ReleaseRequest": {"type": "object", "required": ["trial_id"], "additionalProperties": false, "properties": {"trial_id": {"type": "integer"}}}
            }
        }
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_route_is_documented() {
        let doc = super::document();
        for (method, path) in crate::http::ROUTES {
            assert!(
                doc["paths"][path][method].is_object(),
                "{method} {path} missing from the OpenAPI document"
            );
        }
    }
}
