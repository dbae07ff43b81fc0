//! Content-addressed artifact storage beside the database: `<db>.artifacts/<aa>/<sha256>`.
//!
//! A worker uploads a file to `PUT /v1/artifacts/{sha256}`; the coordinator recomputes the hash
//! and refuses a mismatch, so a truncated or corrupted upload can never be referenced by a
//! result. Writes go to a temporary file renamed into place, so a crash never leaves a partial
//! file under a valid address. Identical files are stored once.

use std::path::{Path, PathBuf};

pub use skate_api::sha::{sha256_hex, valid_sha};

use crate::error::ApiError;

#[derive(Debug, Clone)]
pub struct ArtifactStore {
    root: PathBuf,
    pub max_bytes: usize,
}

impl ArtifactStore {
    /// The store for a database file: a folder named after it, beside it.
    pub fn beside(db: &Path, max_bytes: usize) -> std::io::Result<Self> {
        let mut name = db
            .file_name()
            .map(|n| n.to_os_string())
            .unwrap_or_else(|| "coordinator.db".into());
        name.push(".artifacts");
        let root = db.with_file_name(name);
        std::fs::create_dir_all(&root)?;
        Ok(Self { root, max_bytes })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    fn path_of(&self, sha: &str) -> PathBuf {
        self.root.join(&sha[..2]).join(sha)
    }

    /// Verify and store an upload; returns its size.
    pub async fn put(&self, sha: &str, data: &[u8]) -> Result<u64, ApiError> {
        if !valid_sha(sha) {
            return Err(ApiError::bad_request(
                "invalid_address",
                format!("{sha:?} is not a SHA-256 address (64 lowercase hex digits)"),
            ));
        }
        if data.len() > self.max_bytes {
            return Err(ApiError::too_large(format!(
                "artifact of {} bytes exceeds the limit of {} bytes",
                data.len(),
                self.max_bytes
            )));
        }
        let actual = sha256_hex(data);
        if actual != sha {
            return Err(ApiError::bad_request(
                "checksum_mismatch",
                format!("the body hashes to {actual}, not to the address {sha}: upload corrupted?"),
            ));
        }
        let path = self.path_of(sha);
        if tokio::fs::try_exists(&path).await.unwrap_or(false) {
            return Ok(data.len() as u64);
        }
        let dir = path.parent().expect("two-level path");
        tokio::fs::create_dir_all(dir).await.map_err(io_err)?;
        let tmp = dir.join(format!(".{sha}.{}.tmp", rand::random::<u64>()));
        tokio::fs::write(&tmp, data).await.map_err(io_err)?;
        tokio::fs::rename(&tmp, &path).await.map_err(io_err)?;
        Ok(data.len() as u64)
    }

    pub async fn get(&self, sha: &str) -> Result<Vec<u8>, ApiError> {
        if !valid_sha(sha) {
            return Err(ApiError::bad_request(
                "invalid_address",
                format!("{sha:?} is not a SHA-256 address"),
            ));
        }
        match tokio::fs::read(self.path_of(sha)).await {
            Ok(d) => Ok(d),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                Err(ApiError::not_found(format!("no artifact {sha}")))
            }
            Err(e) => Err(io_err(e)),
        }
    }
}

fn io_err(e: std::io::Error) -> ApiError {
    tracing::error!(error = %e, "artifact store I/O error");
    ApiError::internal(format!("artifact store: {e}"))
}
