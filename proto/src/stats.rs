//! Stats are JSON (not bincode) so that any zenoh client, the Python `eclipse-zenoh` package included,
//! can read them without our types.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// One stats sample from one process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatsRecord {
    /// "actor", "replay", "learner".
    pub role: String,
    pub id: String,
    pub protocol_version: u16,
    /// Seconds since the Unix epoch when the record was made.
    pub unix_time: f64,
    /// Named numeric values: rates, versions, lag, losses, goal distances, dropped-message counts.
    pub values: BTreeMap<String, f64>,
}

impl StatsRecord {
    /// Largest stats payload accepted; stats are small and a monitor should not be made to parse more.
    pub const MAX_BYTES: usize = 64 * 1024;

    pub fn to_json(&self) -> Vec<u8> {
        // A struct of strings and finite-or-not floats always serialises (non-finite become null).
        serde_json::to_vec(self).unwrap_or_default()
    }

    pub fn from_json(bytes: &[u8]) -> Result<Self, crate::DecodeError> {
        if bytes.len() > Self::MAX_BYTES {
            return Err(crate::DecodeError::TooLarge {
                kind: "stats",
                len: bytes.len(),
                limit: Self::MAX_BYTES as u64,
            });
        }
        serde_json::from_slice(bytes).map_err(|e| crate::DecodeError::Malformed {
            kind: "stats",
            reason: e.to_string(),
        })
    }
}
