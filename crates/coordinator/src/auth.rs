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

/// Shortest token `serve` accepts: 16 characters (a 64-bit random token in hex). Shorter ones
/// can be guessed against a service that answers every try.
pub const MIN_TOKEN_LEN: usize = 16;

/// Check a token's form: at least [`MIN_TOKEN_LEN`] characters, no whitespace or control
/// characters (which a `Bearer` header cannot carry intact). `source` names where it came from.
pub fn check_token(source: &str, t: &str) -> Result<(), String> {
    if t.chars().count() < MIN_TOKEN_LEN {
        return Err(format!(
            "the token from {source} has {} characters; use at least {MIN_TOKEN_LEN} (e.g. `openssl rand -hex 24`)",
            t.chars().count()
        ));
    }
    if t.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err(format!(
            "the token from {source} contains whitespace or control characters; use printable characters only"
        ));
    }
    Ok(())
}

/// Check the pair `serve` runs with: a worker token equal to the admin token would give every
/// worker admin rights (create, cancel, enqueue), so it is refused.
pub fn check_token_pair(worker: Option<&str>, admin: Option<&str>) -> Result<(), String> {
    match (worker, admin) {
        (Some(w), Some(a)) if ct_eq(w.as_bytes(), a.as_bytes()) => Err(
            "the worker token equals the admin token: give workers and admins different tokens"
                .into(),
        ),
        _ => Ok(()),
    }
}

/// Read a token from a file (trimmed), or the environment variable, in that order, and check
/// its form ([`check_token`]).
pub fn load_token(file: Option<&std::path::Path>, env: &str) -> Result<Option<String>, String> {
    if let Some(f) = file {
        let t = std::fs::read_to_string(f)
            .map_err(|e| format!("cannot read token file {}: {e}", f.display()))?;
        let t = t.trim().to_string();
        check_token(&format!("file {}", f.display()), &t)?;
        return Ok(Some(t));
    }
    match std::env::var(env) {
        Ok(t) if !t.trim().is_empty() => {
            let t = t.trim().to_string();
            check_token(&format!("${env}"), &t)?;
            Ok(Some(t))
        }
        _ => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_spaced_or_control_tokens_are_refused() {
        assert!(check_token("x", "a").unwrap_err().contains("1 characters"));
        assert!(
            check_token("x", "0123456789abcde").is_err(),
            "15 characters"
        );
        check_token("x", "0123456789abcdef").unwrap();
        assert!(
            check_token("x", "0123456789 abcdef")
                .unwrap_err()
                .contains("whitespace")
        );
        assert!(check_token("x", "0123456789\u{0}abcdef").is_err());
        assert!(check_token("x", "0123456789\u{1b}abcdef").is_err());
    }

    #[test]
    fn equal_worker_and_admin_tokens_are_refused() {
        let t = "0123456789abcdef";
        assert!(
            check_token_pair(Some(t), Some(t))
                .unwrap_err()
                .contains("different")
        );
        check_token_pair(Some(t), Some("fedcba9876543210")).unwrap();
        check_token_pair(Some(t), None).unwrap();
    }

    #[test]
    fn tokens_from_a_file_are_trimmed_and_checked() {
        let dir = std::env::temp_dir().join(format!("skate-auth-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("t");
        std::fs::write(&f, "short\n").unwrap();
        assert!(
            load_token(Some(&f), "UNUSED")
                .unwrap_err()
                .contains("at least 16")
        );
        std::fs::write(&f, "  0123456789abcdef0123\n").unwrap();
        assert_eq!(
            load_token(Some(&f), "UNUSED").unwrap().as_deref(),
            Some("0123456789abcdef0123")
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
