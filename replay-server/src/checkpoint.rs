//! The replay checkpoint: one file holding every stored episode, the limiter counters, the drop
//! counters and the sampler's RNG position, so a restarted server continues as if it never stopped.
//!
//! Layout: `WSCREPL\x01`, a u32 LE header length, the JSON [`Header`], then per episode a u64 LE length
//! and the episode as its wire message (versioned and validated on read). Written to `.partial` and
//! renamed, so a crash mid-write leaves the previous checkpoint intact. A checkpoint written under
//! another task, method, capacity, limiter or relabelling configuration is refused, never silently
//! mixed.

use std::fs;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use wsc_node::method::Method;
use wsc_proto::messages::Episode;
use wsc_proto::WireMessage;

use crate::limiter::LimiterCounters;
use wsc_config::replay::{LimiterConfig, RelabelConfig, ReplayConfig};

const MAGIC: &[u8; 8] = b"WSCREPL\x01";
/// The file name inside the replay's state directory.
pub const FILE_NAME: &str = "replay.ckpt";

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} is not a replay checkpoint: {reason}")]
    Corrupt { path: PathBuf, reason: String },
    #[error(
        "{path} was written under a different configuration ({differences}); refusing to restore it \
         into this server. Start with the configuration it was written with, or move it away to \
         start empty"
    )]
    Mismatch { path: PathBuf, differences: String },
}

/// Counters that survive a restart.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Counters {
    pub limiter: LimiterCounters,
    /// Transitions accepted in total (the run's env steps).
    pub inserted_transitions: u64,
    pub inserted_episodes: u64,
    pub evicted_transitions: u64,
    pub bad_messages: u64,
    pub stale_episodes: u64,
    pub sampled_batches: u64,
    /// Goals relabelled from the rollout, the prior, the future.
    pub goal_sources: [u64; 3],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub protocol_version: u16,
    pub task: String,
    /// Absent in checkpoints written before RIG existed, which were all WSC.
    #[serde(default)]
    pub method: Method,
    pub capacity: u64,
    pub relabel: RelabelConfig,
    pub limiter: LimiterConfig,
    pub counters: Counters,
    pub rng_seed: [u8; 32],
    pub rng_word_pos: u128,
    pub episodes: u64,
}

impl Header {
    /// What differs between this checkpoint and a server about to restore it.
    pub fn differences(&self, task: &str, method: Method, config: &ReplayConfig) -> Vec<String> {
        let mut out = Vec::new();
        if self.task != task {
            out.push(format!("task {} vs {task}", self.task));
        }
        if self.method != method {
            out.push(format!("method {} vs {method}", self.method));
        }
        if self.capacity != config.capacity {
            out.push(format!("capacity {} vs {}", self.capacity, config.capacity));
        }
        if self.relabel != config.relabel {
            out.push(format!(
                "relabel {:?} vs {:?}",
                self.relabel, config.relabel
            ));
        }
        if self.limiter != config.limiter {
            out.push(format!(
                "limiter {:?} vs {:?}",
                self.limiter, config.limiter
            ));
        }
        out
    }
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `header` and the already-encoded `episodes` to `dir/replay.ckpt` atomically.
pub fn write(dir: &Path, header: &Header, episodes: &[Vec<u8>]) -> Result<u64, CheckpointError> {
    fs::create_dir_all(dir).map_err(io(dir))?;
    let path = dir.join(FILE_NAME);
    let partial = dir.join(format!("{FILE_NAME}.partial"));
    let file = fs::File::create(&partial).map_err(io(&partial))?;
    let mut w = BufWriter::with_capacity(1 << 20, file);
    let head = serde_json::to_vec(header).expect("the header is plain data");
    let mut bytes = 0u64;
    let mut put = |w: &mut BufWriter<fs::File>, b: &[u8]| -> Result<(), CheckpointError> {
        bytes += b.len() as u64;
        w.write_all(b).map_err(io(&partial))
    };
    put(&mut w, MAGIC)?;
    put(&mut w, &(head.len() as u32).to_le_bytes())?;
    put(&mut w, &head)?;
    for e in episodes {
        put(&mut w, &(e.len() as u64).to_le_bytes())?;
        put(&mut w, e)?;
    }
    let file = w.into_inner().map_err(|e| io(&partial)(e.into_error()))?;
    file.sync_all().map_err(io(&partial))?;
    fs::rename(&partial, &path).map_err(io(&path))?;
    Ok(bytes)
}

/// Reads `dir/replay.ckpt` if it exists, refusing one written under another configuration.
pub fn read(
    dir: &Path,
    task: &str,
    method: Method,
    config: &ReplayConfig,
) -> Result<Option<(Header, Vec<Episode>)>, CheckpointError> {
    let path = dir.join(FILE_NAME);
    if !path.exists() {
        return Ok(None);
    }
    let corrupt = |reason: String| CheckpointError::Corrupt {
        path: path.clone(),
        reason,
    };
    let mut r = BufReader::with_capacity(1 << 20, fs::File::open(&path).map_err(io(&path))?);
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic)
        .map_err(|e| corrupt(format!("reading the magic bytes: {e}")))?;
    if &magic != MAGIC {
        return Err(corrupt(format!("magic bytes {magic:02x?}")));
    }
    let mut len4 = [0u8; 4];
    r.read_exact(&mut len4)
        .map_err(|e| corrupt(format!("reading the header length: {e}")))?;
    let head_len = u32::from_le_bytes(len4) as usize;
    if head_len > 1 << 20 {
        return Err(corrupt(format!("header length {head_len} is implausible")));
    }
    let mut head = vec![0u8; head_len];
    r.read_exact(&mut head)
        .map_err(|e| corrupt(format!("reading the header: {e}")))?;
    let header: Header =
        serde_json::from_slice(&head).map_err(|e| corrupt(format!("header: {e}")))?;
    let differences = header.differences(task, method, config);
    if !differences.is_empty() {
        return Err(CheckpointError::Mismatch {
            path: path.clone(),
            differences: differences.join("; "),
        });
    }
    let mut episodes = Vec::with_capacity(header.episodes as usize);
    for i in 0..header.episodes {
        let mut len8 = [0u8; 8];
        r.read_exact(&mut len8)
            .map_err(|e| corrupt(format!("episode {i}: {e}")))?;
        let len = u64::from_le_bytes(len8);
        if len > Episode::MAX_BODY_BYTES + 64 {
            return Err(corrupt(format!("episode {i} claims {len} bytes")));
        }
        let mut bytes = vec![0u8; len as usize];
        r.read_exact(&mut bytes)
            .map_err(|e| corrupt(format!("episode {i}: {e}")))?;
        episodes.push(Episode::decode(&bytes).map_err(|e| corrupt(format!("episode {i}: {e}")))?);
    }
    Ok(Some((header, episodes)))
}
