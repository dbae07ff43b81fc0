//! A typed HTTP client of the API, used by the CLI, the worker, the tests and the benchmark.

use std::time::Duration;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::config::StudyConfig;
use crate::wire::*;

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// No answer (connection refused, reset, timeout): worth retrying.
    #[error("cannot reach the coordinator: {0}")]
    Transport(String),
    /// The coordinator answered with an error.
    #[error("HTTP {status} {code}: {message}")]
    Api {
        status: u16,
        code: String,
        message: String,
    },
    #[error("unexpected response: {0}")]
    Decode(String),
}

impl ClientError {
    /// Transport errors and 5xx/429 answers may succeed later; 4xx answers will not.
    pub fn is_retryable(&self) -> bool {
        match self {
            ClientError::Transport(_) => true,
            ClientError::Api { status, .. } => *status >= 500 || *status == 429,
            ClientError::Decode(_) => false,
        }
    }
    pub fn status(&self) -> Option<u16> {
        match self {
            ClientError::Api { status, .. } => Some(*status),
            _ => None,
        }
    }
}

#[derive(Clone)]
pub struct Client {
    http: reqwest::Client,
    base: String,
    token: Option<String>,
}

impl Client {
    pub fn new(base: &str, token: Option<String>) -> Result<Self, ClientError> {
        let http = reqwest::Client::builder()
            .connect_timeout(Duration::from_secs(5))
            .timeout(Duration::from_secs(120))
            .pool_idle_timeout(Duration::from_secs(30))
            .build()
            .map_err(|e| ClientError::Transport(e.to_string()))?;
        Ok(Self {
            http,
            base: base.trim_end_matches('/').to_string(),
            token,
        })
    }

    pub fn base(&self) -> &str {
        &self.base
    }

    fn req(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let r = self.http.request(method, format!("{}{path}", self.base));
        match &self.token {
            Some(t) => r.bearer_auth(t),
            None => r,
        }
    }

    async fn send(&self, rb: reqwest::RequestBuilder) -> Result<reqwest::Response, ClientError> {
        let resp = rb
            .send()
            .await
            .map_err(|e| ClientError::Transport(format!("{e}")))?;
        if resp.status().is_success() {
            return Ok(resp);
        }
        let status = resp.status().as_u16();
        let text = resp.text().await.unwrap_or_default();
        match serde_json::from_str::<ErrorBody>(&text) {
            Ok(b) => Err(ClientError::Api {
                status,
                code: b.error.code,
                message: b.error.message,
            }),
            Err(_) => Err(ClientError::Api {
                status,
                code: "unknown".into(),
                message: text,
            }),
        }
    }

    async fn json<T: DeserializeOwned>(
        &self,
        rb: reqwest::RequestBuilder,
    ) -> Result<T, ClientError> {
        let resp = self.send(rb).await?;
        let bytes = resp
            .bytes()
            .await
            .map_err(|e| ClientError::Transport(e.to_string()))?;
        serde_json::from_slice(&bytes).map_err(|e| {
            ClientError::Decode(format!(
                "{e}: {}",
                String::from_utf8_lossy(&bytes[..bytes.len().min(200)])
            ))
        })
    }

    pub async fn get<T: DeserializeOwned>(&self, path: &str) -> Result<T, ClientError> {
        self.json(self.req(reqwest::Method::GET, path)).await
    }

    pub async fn post<B: Serialize, T: DeserializeOwned>(
        &self,
        path: &str,
        body: &B,
    ) -> Result<T, ClientError> {
        self.json(self.req(reqwest::Method::POST, path).json(body))
            .await
    }

    /// POST a raw body (tests of malformed input).
    pub async fn post_raw(
        &self,
        path: &str,
        body: Vec<u8>,
        content_type: &str,
    ) -> Result<reqwest::Response, ClientError> {
        self.req(reqwest::Method::POST, path)
            .header("content-type", content_type)
            .body(body)
            .send()
            .await
            .map_err(|e| ClientError::Transport(e.to_string()))
    }

    pub async fn get_bytes(&self, path: &str) -> Result<Vec<u8>, ClientError> {
        let resp = self.send(self.req(reqwest::Method::GET, path)).await?;
        Ok(resp
            .bytes()
            .await
            .map_err(|e| ClientError::Transport(e.to_string()))?
            .to_vec())
    }

    pub async fn healthz(&self) -> Result<serde_json::Value, ClientError> {
        self.get("/healthz").await
    }
    pub async fn create_study(&self, cfg: &StudyConfig) -> Result<StudyDetail, ClientError> {
        self.post("/v1/studies", cfg).await
    }
    pub async fn list_studies(&self) -> Result<Vec<StudySummary>, ClientError> {
        self.get("/v1/studies").await
    }
    pub async fn study(&self, id: i64) -> Result<StudyDetail, ClientError> {
        self.get(&format!("/v1/studies/{id}")).await
    }
    /// `action` is pause, resume or cancel.
    pub async fn study_action(&self, id: i64, action: &str) -> Result<StudyDetail, ClientError> {
        self.post(
            &format!("/v1/studies/{id}/{action}"),
            &serde_json::json!({}),
        )
        .await
    }
    pub async fn enqueue(
        &self,
        id: i64,
        designs: Vec<Vec<f64>>,
        note: Option<String>,
    ) -> Result<EnqueueResponse, ClientError> {
        self.post(
            &format!("/v1/studies/{id}/trials"),
            &EnqueueRequest { designs, note },
        )
        .await
    }
    /// Start the study's confirmation phase (admin).
    pub async fn confirm(
        &self,
        id: i64,
        top_k: u32,
        seeds: u32,
    ) -> Result<Confirmation, ClientError> {
        self.post(
            &format!("/v1/studies/{id}/confirm"),
            &ConfirmRequest { top_k, seeds },
        )
        .await
    }
    pub async fn trials(&self, id: i64) -> Result<TrialList, ClientError> {
        self.get(&format!("/v1/studies/{id}/trials?limit=10000"))
            .await
    }
    pub async fn trial(&self, id: i64) -> Result<TrialView, ClientError> {
        self.get(&format!("/v1/trials/{id}")).await
    }
    pub async fn leaderboard(&self, id: i64, limit: u32) -> Result<Leaderboard, ClientError> {
        self.get(&format!("/v1/studies/{id}/leaderboard?limit={limit}"))
            .await
    }
    pub async fn posterior(&self, id: i64, points: usize) -> Result<PosteriorView, ClientError> {
        self.get(&format!("/v1/studies/{id}/posterior?points={points}"))
            .await
    }
    pub async fn events(&self, id: i64) -> Result<Vec<EventView>, ClientError> {
        self.get(&format!("/v1/studies/{id}/events?limit=10000"))
            .await
    }
    pub async fn trial_artifact(&self, trial: i64, kind: &str) -> Result<Vec<u8>, ClientError> {
        self.get_bytes(&format!("/v1/trials/{trial}/artifacts/{kind}"))
            .await
    }
    pub async fn lease(&self, req: &LeaseRequest) -> Result<LeaseResponse, ClientError> {
        self.post("/v1/leases", req).await
    }
    pub async fn heartbeat(
        &self,
        lease: i64,
        req: &HeartbeatRequest,
    ) -> Result<HeartbeatResponse, ClientError> {
        self.post(&format!("/v1/leases/{lease}/heartbeat"), req)
            .await
    }
    pub async fn result(
        &self,
        lease: i64,
        req: &ResultRequest,
    ) -> Result<ResultResponse, ClientError> {
        self.post(&format!("/v1/leases/{lease}/result"), req).await
    }
    pub async fn failure(
        &self,
        lease: i64,
        req: &FailureRequest,
    ) -> Result<TrialStateResponse, ClientError> {
        self.post(&format!("/v1/leases/{lease}/failure"), req).await
    }
    pub async fn release(
        &self,
        lease: i64,
        req: &ReleaseRequest,
    ) -> Result<TrialStateResponse, ClientError> {
        self.post(&format!("/v1/leases/{lease}/release"), req).await
    }
    /// Upload bytes under their SHA-256; returns the address.
    pub async fn upload(&self, data: Vec<u8>) -> Result<String, ClientError> {
        let sha = crate::sha::sha256_hex(&data);
        let rb = self
            .req(reqwest::Method::PUT, &format!("/v1/artifacts/{sha}"))
            .header("content-type", "application/octet-stream")
            .body(data);
        let _: ArtifactInfo = self.json(rb).await?;
        Ok(sha)
    }
}
