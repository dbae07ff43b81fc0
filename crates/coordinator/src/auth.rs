//! Bearer tokens. Workers and admins carry different tokens (an admin token also works for
//! worker calls); read-only queries are open or need either token, as configured. Tokens come
//! from the environment or a file (never from the command line, where `ps` would show them).

use axum::http::HeaderMap;

use crate::error::ApiError;

/// What a call needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Read,
    Worker,
    Admin,
}

#[derive(Debug, Clone, Default)]
pub struct Auth {
    pub worker_token: Option<String>,
    pub admin_token: Option<String>,
    /// Read-only queries need no token.
    pub public_reads: bool,
    /// No token checks at all (local development only; must be asked for explicitly).
    pub disabled: bool,
}

/// Comparison whose time does not depend on where the strings differ.
fn ct_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl Auth {
    pub fn check(&self, headers: &HeaderMap, role: Role) -> Result<(), ApiError> {
        if self.disabled || (role == Role::Read && self.public_reads) {
            return Ok(());
        }
        let Some(value) = headers.get(axum::http::header::AUTHORIZATION) else {
            return Err(ApiError::unauthorized(
                "missing 'Authorization: Bearer <token>' header",
            ));
        };
        let token = value
            .to_str()
            .ok()
            .and_then(|v| v.strip_prefix("Bearer "))
            .map(str::trim)
            .ok_or_else(|| {
                ApiError::unauthorized("the Authorization header must be 'Bearer <token>'")
            })?;
        let is = |t: &Option<String>| {
            t.as_deref()
                .is_some_and(|t| ct_eq(t.as_bytes(), token.as_bytes()))
        };
        let admin = is(&self.admin_token);
        let worker = is(&self.worker_token);
        match role {
            Role::Admin if admin => Ok(()),
            Role::Admin if worker => Err(ApiError::forbidden(
                "this call needs the admin token; a worker token was given",
            )),
            Role::Worker | Role::Read if admin || worker => Ok(()),
            _ => Err(ApiError::unauthorized("wrong token")),
        }
    }
}

/// Read a token from a file (trimmed), or the environment variable, in that order.
pub fn load_token(file: Option<&std::path::Path>, env: &str) -> Result<Option<String>, String> {
    if let Some(f) = file {
        let t = std::fs::read_to_string(f)
            .map_err(|e| format!("cannot read token file {}: {e}", f.display()))?;
        let t = t.trim().to_string();
        if t.len() < 8 {
            return Err(format!(
                "token in {} is shorter than 8 characters",
                f.display()
            ));
        }
        return Ok(Some(t));
    }
    match std::env::var(env) {
        Ok(t) if !t.trim().is_empty() => Ok(Some(t.trim().to_string())),
        _ => Ok(None),
    }
}
