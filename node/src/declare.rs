//! Zenoh declarations (publishers, subscribers, queryables, tokens) fail with zenoh's boxed error, which
//! says neither what was declared nor on which key; every service wraps them the same way here.

/// A declaration zenoh refused.
#[derive(Debug, thiserror::Error)]
#[error("declaring {what} on {key}: {reason}")]
pub struct DeclareError {
    pub what: &'static str,
    pub key: String,
    pub reason: String,
}

/// `result` of declaring `what` on `key`, its error naming both.
pub fn declared<T>(
    what: &'static str,
    key: &str,
    result: zenoh::Result<T>,
) -> Result<T, DeclareError> {
    result.map_err(|e| DeclareError {
        what,
        key: key.to_string(),
        reason: e.to_string(),
    })
}
