//! The HTTP layer: thin axum handlers over the writer (commands) and the reader (queries).
//! Handlers authenticate, extract and validate, then delegate; every rejection, including
//! axum's own (bad JSON, bad path, body too large, unknown route), is turned into the stable
//! JSON error shape.

use std::sync::Arc;
use std::time::Instant;

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{
    DefaultBodyLimit, FromRequest, FromRequestParts, MatchedPath, Path, Query, Request, State,
};
use axum::http::request::Parts;
use axum::http::{StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post, put};
use axum::{Json, Router};
use serde::Deserialize;
use serde::de::DeserializeOwned;

use crate::api::*;
use crate::artifacts::ArtifactStore;
use crate::auth::{Auth, Role};
use crate::config::StudyConfig;
use crate::error::ApiError;
use crate::metrics::Metrics;
use crate::read::Reader;
use crate::writer::{Cmd, StudyAction, WriterHandle};

#[derive(Clone)]
pub struct AppState {
    pub writer: WriterHandle,
    pub reader: Reader,
    pub auth: Arc<Auth>,
    pub metrics: Arc<Metrics>,
    pub artifacts: Arc<ArtifactStore>,
}

// ------------------------------------------------------------------ extractors

/// JSON body whose rejections use the service's error shape.
pub struct ApiJson<T>(pub T);

/// Why the body is read as a [`serde_json::Value`] first: JSON Schema (and so the OpenAPI
/// document and its clients) counts `3.0` as an integer, serde does not. The value tree is
/// normalized ([`integral_floats_as_integers`]) and then deserialized, with the path of the
/// offending field in the error.
impl<S: Send + Sync, T: DeserializeOwned> FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;
    async fn from_request(req: Request, state: &S) -> Result<Self, ApiError> {
        if !json_content_type(req.headers()) {
            return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported_media_type",
                "send the body with 'Content-Type: application/json'",
            ));
        }
        let bytes = Bytes::from_request(req, state)
            .await
            .map_err(bytes_rejection)?;
        let mut value: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| {
            ApiError::bad_request("malformed_json", format!("the body is not valid JSON: {e}"))
        })?;
        if !value.is_object() {
            // serde would read a struct from an array of its fields in order; the API's bodies
            // are objects.
            return Err(ApiError::bad_request(
                "invalid_body",
                "the body must be a JSON object",
            ));
        }
        integral_floats_as_integers(&mut value);
        serde_path_to_error::deserialize(value)
            .map(ApiJson)
            .map_err(|e| {
                ApiError::bad_request(
                    "invalid_body",
                    format!("the body does not match the expected shape: {e}"),
                )
            })
    }
}

/// `application/json` or any `application/*+json`, parameters (charset) allowed.
fn json_content_type(headers: &axum::http::HeaderMap) -> bool {
    let Some(ct) = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
    else {
        return false;
    };
    let essence = ct
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    essence == "application/json"
        || essence
            .strip_prefix("application/")
            .is_some_and(|sub| sub.ends_with("+json"))
}

/// Rewrite every float with an integral value that fits an i64 (`3.0`, `-0.0`, `1e3`) as that
/// integer. Float fields read integers unchanged, so only integer fields see a difference.
pub fn integral_floats_as_integers(v: &mut serde_json::Value) {
    use serde_json::Value;
    match v {
        Value::Number(n) if n.is_f64() => {
            if let Some(f) = n.as_f64()
                && f.fract() == 0.0
                && f >= -9.223_372_036_854_775e18
                && f < 9.223_372_036_854_775e18
            {
                *v = Value::from(f as i64);
            }
        }
        Value::Array(a) => a.iter_mut().for_each(integral_floats_as_integers),
        Value::Object(o) => o.values_mut().for_each(integral_floats_as_integers),
        _ => {}
    }
}

fn bytes_rejection(e: BytesRejection) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        ApiError::too_large("the body is larger than this endpoint accepts")
    } else {
        ApiError::bad_request("invalid_body", e.body_text())
    }
}

/// Raw body with the error shape.
pub struct ApiBytes(pub Bytes);

impl<S: Send + Sync> FromRequest<S> for ApiBytes {
    type Rejection = ApiError;
    async fn from_request(req: Request, state: &S) -> Result<Self, ApiError> {
        Bytes::from_request(req, state)
            .await
            .map(ApiBytes)
            .map_err(bytes_rejection)
    }
}

pub struct ApiPath<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned + Send> FromRequestParts<S> for ApiPath<T> {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        Path::<T>::from_request_parts(parts, state)
            .await
            .map(|Path(v)| ApiPath(v))
            .map_err(|e| {
                ApiError::bad_request(
                    "invalid_path",
                    format!("bad path parameter: {}", e.body_text()),
                )
            })
    }
}

pub struct ApiQuery<T>(pub T);

impl<S: Send + Sync, T: DeserializeOwned> FromRequestParts<S> for ApiQuery<T> {
    type Rejection = ApiError;
    async fn from_request_parts(parts: &mut Parts, state: &S) -> Result<Self, ApiError> {
        Query::<T>::from_request_parts(parts, state)
            .await
            .map(|Query(v)| ApiQuery(v))
            .map_err(|e| {
                ApiError::bad_request(
                    "invalid_query",
                    format!("bad query string: {}", e.body_text()),
                )
            })
    }
}

/// Auth guards: extracted before the body, so a caller without a token learns that first.
macro_rules! guard {
    ($name:ident, $role:expr) => {
        pub struct $name;
        impl FromRequestParts<AppState> for $name {
            type Rejection = ApiError;
            async fn from_request_parts(
                parts: &mut Parts,
                state: &AppState,
            ) -> Result<Self, ApiError> {
                state.auth.check(&parts.headers, $role).map(|_| $name)
            }
        }
    };
}
guard!(ReadAuth, Role::Read);
guard!(WorkerAuth, Role::Worker);
guard!(AdminAuth, Role::Admin);

// ------------------------------------------------------------------ router

/// Every route of the API (method, path): the OpenAPI document is checked against this list.
pub const ROUTES: &[(&str, &str)] = &[
    ("get", "/"),
    ("get", "/dashboard"),
    ("get", "/dashboard/app.js"),
    ("get", "/dashboard/style.css"),
    ("get", "/healthz"),
    ("get", "/metrics"),
    ("get", "/openapi.json"),
    ("get", "/v1/studies"),
    ("post", "/v1/studies"),
    ("get", "/v1/studies/{id}"),
    ("post", "/v1/studies/{id}/pause"),
    ("post", "/v1/studies/{id}/resume"),
    ("post", "/v1/studies/{id}/cancel"),
    ("get", "/v1/studies/{id}/trials"),
    ("post", "/v1/studies/{id}/trials"),
    ("post", "/v1/studies/{id}/confirm"),
    ("get", "/v1/studies/{id}/leaderboard"),
    ("get", "/v1/studies/{id}/posterior"),
    ("get", "/v1/studies/{id}/events"),
    ("get", "/v1/events"),
    ("get", "/v1/trials/{id}"),
    ("get", "/v1/trials/{id}/artifacts/{kind}"),
    ("post", "/v1/leases"),
    ("post", "/v1/leases/{lease_id}/heartbeat"),
    ("post", "/v1/leases/{lease_id}/result"),
    ("post", "/v1/leases/{lease_id}/failure"),
    ("post", "/v1/leases/{lease_id}/release"),
    ("put", "/v1/artifacts/{sha256}"),
    ("get", "/v1/artifacts/{sha256}"),
];

pub fn router(state: AppState, max_body: usize) -> Router {
    let max_artifact = state.artifacts.max_bytes;
    let artifacts = Router::new()
        .route(
            "/v1/artifacts/{sha256}",
            put(put_artifact).get(get_artifact),
        )
        .layer(DefaultBodyLimit::max(max_artifact.saturating_add(1)));
    let api = Router::new()
        .route("/", get(crate::dashboard::page))
        .route("/dashboard", get(crate::dashboard::page))
        .route("/dashboard/app.js", get(crate::dashboard::script))
        .route("/dashboard/style.css", get(crate::dashboard::style))
        .route("/healthz", get(healthz))
        .route("/metrics", get(metrics))
        .route("/openapi.json", get(openapi))
        .route("/v1/studies", get(list_studies).post(create_study))
        .route("/v1/studies/{id}", get(show_study))
        .route("/v1/studies/{id}/pause", post(pause_study))
        .route("/v1/studies/{id}/resume", post(resume_study))
        .route("/v1/studies/{id}/cancel", post(cancel_study))
        .route("/v1/studies/{id}/trials", get(list_trials).post(enqueue))
        .route("/v1/studies/{id}/confirm", post(confirm))
        .route("/v1/studies/{id}/leaderboard", get(leaderboard))
        .route("/v1/studies/{id}/posterior", get(posterior))
        .route("/v1/studies/{id}/events", get(study_events))
        .route("/v1/events", get(all_events))
        .route("/v1/trials/{id}", get(show_trial))
        .route("/v1/trials/{id}/artifacts/{kind}", get(trial_artifact))
        .route("/v1/leases", post(lease))
        .route("/v1/leases/{lease_id}/heartbeat", post(heartbeat))
        .route("/v1/leases/{lease_id}/result", post(result))
        .route("/v1/leases/{lease_id}/failure", post(failure))
        .route("/v1/leases/{lease_id}/release", post(release))
        .layer(DefaultBodyLimit::max(max_body));
    api.merge(artifacts)
        .route_layer(axum::middleware::from_fn_with_state(state.clone(), track))
        .fallback(|| async { ApiError::not_found("no such route (see /openapi.json)") })
        .method_not_allowed_fallback(|| async {
            ApiError::new(
                StatusCode::METHOD_NOT_ALLOWED,
                "method_not_allowed",
                "this route does not take that method",
            )
        })
        .with_state(state)
}

/// Request latency by route for /metrics.
async fn track(State(st): State<AppState>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|m| m.as_str().to_string())
        .unwrap_or_else(|| "unmatched".into());
    let method = req.method().to_string();
    let t0 = Instant::now();
    let resp = next.run(req).await;
    st.metrics.observe_request(
        &route,
        &method,
        resp.status().as_u16(),
        t0.elapsed().as_secs_f64(),
    );
    resp
}

type ApiResult<T> = Result<T, ApiError>;

// ------------------------------------------------------------------ handlers

async fn healthz(State(st): State<AppState>) -> ApiResult<Json<serde_json::Value>> {
    st.reader.health().await?;
    Ok(Json(
        serde_json::json!({"status": "ok", "version": env!("CARGO_PKG_VERSION")}),
    ))
}

async fn metrics(State(st): State<AppState>, _a: ReadAuth) -> ApiResult<Response> {
    let (trials, leases) = st.reader.metric_counts().await?;
    let body = st.metrics.render(&trials, leases);
    Ok(([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], body).into_response())
}

async fn openapi() -> Json<serde_json::Value> {
    Json(crate::openapi::document())
}

async fn list_studies(
    State(st): State<AppState>,
    _a: ReadAuth,
) -> ApiResult<Json<Vec<StudySummary>>> {
    Ok(Json(st.reader.list_studies().await?))
}

async fn create_study(
    State(st): State<AppState>,
    _a: AdminAuth,
    ApiJson(cfg): ApiJson<StudyConfig>,
) -> ApiResult<(StatusCode, Json<StudyDetail>)> {
    let v = cfg.validate()?;
    if let Some(sha) = v
        .config
        .objective
        .warm_start()
        .and_then(|w| w.artifact.as_deref())
    {
        // the study-level artifact must be stored before any worker can be told to fetch it
        if !st.reader.artifact_known(sha).await? {
            return Err(ApiError::validation(format!(
                "objective.warm_start.artifact {sha} is not in the artifact store: upload the policy first (PUT /v1/artifacts/{sha}; `coordinator create` does it)"
            )));
        }
    }
    let id = st
        .writer
        .call(|reply| Cmd::CreateStudy {
            study: Box::new(v),
            reply,
        })
        .await?;
    Ok((StatusCode::CREATED, Json(st.reader.study(id).await?)))
}

async fn show_study(
    State(st): State<AppState>,
    _a: ReadAuth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<StudyDetail>> {
    Ok(Json(st.reader.study(id).await?))
}

async fn study_action(st: AppState, id: i64, action: StudyAction) -> ApiResult<Json<StudyDetail>> {
    st.writer
        .call(|reply| Cmd::StudyAction {
            study_id: id,
            action,
            reply,
        })
        .await?;
    Ok(Json(st.reader.study(id).await?))
}
async fn pause_study(
    State(st): State<AppState>,
    _a: AdminAuth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<StudyDetail>> {
    study_action(st, id, StudyAction::Pause).await
}
async fn resume_study(
    State(st): State<AppState>,
    _a: AdminAuth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<StudyDetail>> {
    study_action(st, id, StudyAction::Resume).await
}
async fn cancel_study(
    State(st): State<AppState>,
    _a: AdminAuth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<StudyDetail>> {
    study_action(st, id, StudyAction::Cancel).await
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TrialsQuery {
    state: Option<TrialState>,
    limit: Option<u32>,
    offset: Option<u32>,
}

async fn list_trials(
    State(st): State<AppState>,
    _a: ReadAuth,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<TrialsQuery>,
) -> ApiResult<Json<TrialList>> {
    let limit = q.limit.unwrap_or(1000).min(10_000);
    Ok(Json(
        st.reader
            .trials(id, q.state, limit, q.offset.unwrap_or(0))
            .await?,
    ))
}

async fn enqueue(
    State(st): State<AppState>,
    _a: AdminAuth,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<EnqueueRequest>,
) -> ApiResult<(StatusCode, Json<EnqueueResponse>)> {
    let r = st
        .writer
        .call(|reply| Cmd::Enqueue {
            study_id: id,
            req,
            reply,
        })
        .await?;
    Ok((StatusCode::CREATED, Json(r)))
}

async fn confirm(
    State(st): State<AppState>,
    _a: AdminAuth,
    ApiPath(id): ApiPath<i64>,
    ApiJson(req): ApiJson<ConfirmRequest>,
) -> ApiResult<(StatusCode, Json<Confirmation>)> {
    let r = st
        .writer
        .call(|reply| Cmd::Confirm {
            study_id: id,
            req,
            reply,
        })
        .await?;
    Ok((StatusCode::CREATED, Json(r)))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LimitQuery {
    limit: Option<u32>,
}

async fn leaderboard(
    State(st): State<AppState>,
    _a: ReadAuth,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<LimitQuery>,
) -> ApiResult<Json<Leaderboard>> {
    Ok(Json(
        st.reader
            .leaderboard(id, q.limit.unwrap_or(20).min(10_000))
            .await?,
    ))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PosteriorQuery {
    points: Option<usize>,
}

async fn posterior(
    State(st): State<AppState>,
    _a: ReadAuth,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<PosteriorQuery>,
) -> ApiResult<Json<PosteriorView>> {
    Ok(Json(st.reader.posterior(id, q.points.unwrap_or(50)).await?))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct EventsQuery {
    after: Option<i64>,
    limit: Option<u32>,
}

async fn study_events(
    State(st): State<AppState>,
    _a: ReadAuth,
    ApiPath(id): ApiPath<i64>,
    ApiQuery(q): ApiQuery<EventsQuery>,
) -> ApiResult<Json<Vec<EventView>>> {
    Ok(Json(
        st.reader
            .events(
                Some(id),
                q.after.unwrap_or(0),
                q.limit.unwrap_or(1000).min(10_000),
            )
            .await?,
    ))
}

async fn all_events(
    State(st): State<AppState>,
    _a: ReadAuth,
    ApiQuery(q): ApiQuery<EventsQuery>,
) -> ApiResult<Json<Vec<EventView>>> {
    Ok(Json(
        st.reader
            .events(
                None,
                q.after.unwrap_or(0),
                q.limit.unwrap_or(1000).min(10_000),
            )
            .await?,
    ))
}

async fn show_trial(
    State(st): State<AppState>,
    _a: ReadAuth,
    ApiPath(id): ApiPath<i64>,
) -> ApiResult<Json<TrialView>> {
    Ok(Json(st.reader.trial(id).await?))
}

async fn trial_artifact(
    State(st): State<AppState>,
    _a: ReadAuth,
    ApiPath((id, kind)): ApiPath<(i64, String)>,
) -> ApiResult<Response> {
    let sha = st.reader.trial_artifact(id, &kind).await?;
    let data = st.artifacts.get(&sha).await?;
    let content_type = artifact_content_type(&kind);
    let disposition = if content_type == "application/octet-stream" {
        format!("attachment; filename=\"trial-{id}-{kind}\"")
    } else {
        "inline".to_string()
    };
    Ok((
        [
            (header::CONTENT_TYPE, content_type.to_string()),
            (header::ETAG, format!("\"{sha}\"")),
            (header::CONTENT_DISPOSITION, disposition),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff".to_string()),
            // Uploaded HTML/SVG runs in an opaque origin: its scripts cannot read the
            // dashboard's stored token or call the API with the reader's credentials.
            (
                header::CONTENT_SECURITY_POLICY,
                "sandbox allow-scripts".to_string(),
            ),
        ],
        data,
    )
        .into_response())
}

async fn artifact_response(st: &AppState, sha: &str) -> ApiResult<Response> {
    let data = st.artifacts.get(sha).await?;
    Ok((
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_string()),
            (header::ETAG, format!("\"{sha}\"")),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff".to_string()),
        ],
        data,
    )
        .into_response())
}

async fn lease(
    State(st): State<AppState>,
    _a: WorkerAuth,
    ApiJson(req): ApiJson<LeaseRequest>,
) -> ApiResult<Json<LeaseResponse>> {
    Ok(Json(
        st.writer.call(|reply| Cmd::Lease { req, reply }).await?,
    ))
}

async fn heartbeat(
    State(st): State<AppState>,
    _a: WorkerAuth,
    ApiPath(lease_id): ApiPath<i64>,
    ApiJson(req): ApiJson<HeartbeatRequest>,
) -> ApiResult<Json<HeartbeatResponse>> {
    Ok(Json(
        st.writer
            .call(|reply| Cmd::Heartbeat {
                lease_id,
                req,
                reply,
            })
            .await?,
    ))
}

async fn result(
    State(st): State<AppState>,
    _a: WorkerAuth,
    ApiPath(lease_id): ApiPath<i64>,
    ApiJson(req): ApiJson<ResultRequest>,
) -> ApiResult<Json<ResultResponse>> {
    Ok(Json(
        st.writer
            .call(|reply| Cmd::Result {
                lease_id,
                req,
                reply,
            })
            .await?,
    ))
}

async fn failure(
    State(st): State<AppState>,
    _a: WorkerAuth,
    ApiPath(lease_id): ApiPath<i64>,
    ApiJson(req): ApiJson<FailureRequest>,
) -> ApiResult<Json<TrialStateResponse>> {
    Ok(Json(
        st.writer
            .call(|reply| Cmd::Failure {
                lease_id,
                req,
                reply,
            })
            .await?,
    ))
}

async fn release(
    State(st): State<AppState>,
    _a: WorkerAuth,
    ApiPath(lease_id): ApiPath<i64>,
    ApiJson(req): ApiJson<ReleaseRequest>,
) -> ApiResult<Json<TrialStateResponse>> {
    Ok(Json(
        st.writer
            .call(|reply| Cmd::Release {
                lease_id,
                req,
                reply,
            })
            .await?,
    ))
}

async fn put_artifact(
    State(st): State<AppState>,
    _a: WorkerAuth,
    ApiPath(sha): ApiPath<String>,
    ApiBytes(body): ApiBytes,
) -> ApiResult<(StatusCode, Json<ArtifactInfo>)> {
    let size = st.artifacts.put(&sha, &body).await?;
    let sha2 = sha.clone();
    st.writer
        .call(|reply| Cmd::Artifact {
            sha256: sha2,
            size,
            reply,
        })
        .await?;
    Ok((
        StatusCode::CREATED,
        Json(ArtifactInfo { sha256: sha, size }),
    ))
}

async fn get_artifact(
    State(st): State<AppState>,
    _a: ReadAuth,
    ApiPath(sha): ApiPath<String>,
) -> ApiResult<Response> {
    if !crate::artifacts::valid_sha(&sha) {
        return Err(ApiError::bad_request(
            "invalid_address",
            format!("{sha:?} is not a SHA-256 address"),
        ));
    }
    if !st.reader.artifact_known(&sha).await? {
        return Err(ApiError::not_found(format!("no artifact {sha}")));
    }
    artifact_response(&st, &sha).await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integral_floats_become_integers_and_others_stay() {
        let mut v: serde_json::Value = serde_json::from_str(
            r#"{"a": 3.0, "b": [1e3, -0.0, 2.5, 1e300], "c": {"d": 7}, "e": "4.0"}"#,
        )
        .unwrap();
        integral_floats_as_integers(&mut v);
        assert_eq!(v["a"], serde_json::json!(3));
        assert!(v["a"].is_i64());
        assert_eq!(v["b"], serde_json::json!([1000, 0, 2.5, 1e300]));
        assert!(v["b"][3].is_f64(), "beyond i64: stays a float");
        assert_eq!(v["c"]["d"], 7);
        assert_eq!(v["e"], "4.0");
        let r: ReleaseRequest = serde_json::from_value(v["a"].clone())
            .map(|id| ReleaseRequest { trial_id: id })
            .unwrap();
        assert_eq!(r.trial_id, 3);
    }

    #[test]
    fn json_content_types() {
        let h = |ct: &str| {
            let mut m = axum::http::HeaderMap::new();
            m.insert(header::CONTENT_TYPE, ct.parse().unwrap());
            json_content_type(&m)
        };
        assert!(h("application/json"));
        assert!(h("application/json; charset=utf-8"));
        assert!(h("application/problem+json"));
        assert!(!h("text/plain"));
        assert!(!h("application/jsonx"));
        assert!(!json_content_type(&axum::http::HeaderMap::new()));
    }
}
