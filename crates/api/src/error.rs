//! The error of a value a client sent that the API refuses.

/// A study config, a name, a note or a design that the API refuses, with a message a person can
/// act on (it names the field). The coordinator answers it as 422 `invalid_value`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct ConfigError {
    pub message: String,
}

impl ConfigError {
    pub fn new(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
        }
    }
}
