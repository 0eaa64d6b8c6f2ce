//! The replay checkpoint: one file holding every stored episode, the limiter counters, the drop
//! counters and the sampler's RNG position, so a restarted server continues as if it never stopped.
//!
//! Layout: `WSCREPL\x02`, a u32 LE header length, the JSON [`Header`], then per episode a u64 LE length
//! and the episode as its wire message (versioned and validated on read), then the CRC-32 of
//! everything before it (u32 LE). Written with [`wsc_node::durable::write_file`]: at every instant
//! `replay.ckpt` is a complete checkpoint, and the one before it stays as `replay.ckpt.prev`. A
//! damaged or truncated checkpoint is reported by name and the previous one restored. A checkpoint
//! written under another task, method, capacity, limiter or relabelling configuration is refused,
//! never silently mixed. Version 1 files (no checksum) are still read.

use std::fs;
use std::io::{BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};
use wsc_node::durable::{self, Checksummed, ChecksummedReader, DurableError};
use wsc_node::method::Method;
use wsc_proto::messages::Episode;
use wsc_proto::WireMessage;

use crate::limiter::LimiterCounters;
use wsc_config::replay::{LimiterConfig, RelabelConfig, ReplayConfig};

const MAGIC: &[u8; 8] = b"WSCREPL\x02";
/// The version before the checksum.
const MAGIC_V1: &[u8; 8] = b"WSCREPL\x01";
/// The file name inside the replay's state directory.
pub const FILE_NAME: &str = "replay.ckpt";

/// Where the checkpoint before the newest is kept.
pub fn previous_path(dir: &Path) -> PathBuf {
    durable::previous(&dir.join(FILE_NAME))
}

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
        if self.protocol_version != wsc_proto::PROTOCOL_VERSION {
            out.push(format!(
                "protocol version {} vs this build's {} (its episodes cannot be read)",
                self.protocol_version,
                wsc_proto::PROTOCOL_VERSION
            ));
        }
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

/// Writes `header` and `episodes` to `dir/replay.ckpt` atomically, encoding one episode at a time;
/// returns the bytes written.
pub fn write(
    dir: &Path,
    header: &Header,
    episodes: &[Arc<Episode>],
) -> Result<u64, CheckpointError> {
    let path = dir.join(FILE_NAME);
    let head = serde_json::to_vec(header).expect("the header is plain data");
    let mut bytes = 0u64;
    durable::write_file(&path, |w| {
        let mut c = Checksummed::new(w);
        c.write_all(MAGIC)?;
        c.write_all(&(head.len() as u32).to_le_bytes())?;
        c.write_all(&head)?;
        bytes = (MAGIC.len() + 4 + head.len() + 4) as u64;
        for e in episodes {
            let encoded = e.encode();
            c.write_all(&(encoded.len() as u64).to_le_bytes())?;
            c.write_all(&encoded)?;
            bytes += 8 + encoded.len() as u64;
        }
        let crc = c.crc();
        c.into_inner().write_all(&crc.to_le_bytes())?;
        Ok(())
    })
    .map_err(|e| match e {
        DurableError::Io { path, source } => CheckpointError::Io { path, source },
        DurableError::Damaged { path, reason } => CheckpointError::Corrupt { path, reason },
    })?;
    Ok(bytes)
}

/// Reads `dir/replay.ckpt` if it exists, refusing one written under another configuration. A damaged
/// one is reported and `replay.ckpt.prev` read instead; if both are damaged, the error names both.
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
    match read_file(&path, task, method, config) {
        Err(CheckpointError::Corrupt { path, reason }) => {
            let prev = durable::previous(&path);
            if !prev.exists() {
                return Err(CheckpointError::Corrupt { path, reason });
            }
            tracing::error!(
                "{} is damaged ({reason}); restoring the previous checkpoint {} instead",
                path.display(),
                prev.display()
            );
            read_file(&prev, task, method, config)
                .map(Some)
                .map_err(|e| match e {
                    CheckpointError::Corrupt {
                        reason: prev_reason,
                        ..
                    } => CheckpointError::Corrupt {
                        path: path.clone(),
                        reason: format!(
                            "{reason}; and the previous one, {}: {prev_reason}",
                            prev.display()
                        ),
                    },
                    other => other,
                })
        }
        other => other.map(Some),
    }
}

fn read_file(
    path: &Path,
    task: &str,
    method: Method,
    config: &ReplayConfig,
) -> Result<(Header, Vec<Episode>), CheckpointError> {
    let path = path.to_path_buf();
    let corrupt = |reason: String| CheckpointError::Corrupt {
        path: path.clone(),
        reason,
    };
    let file = BufReader::with_capacity(1 << 20, fs::File::open(&path).map_err(io(&path))?);
    let mut r = ChecksummedReader::new(file);
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic)
        .map_err(|e| corrupt(format!("reading the magic bytes: {e}")))?;
    let checksummed = match &magic {
        m if m == MAGIC => true,
        m if m == MAGIC_V1 => false,
        _ => return Err(corrupt(format!("magic bytes {magic:02x?}"))),
    };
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
    if checksummed {
        let computed = r.crc();
        let mut file = r.into_inner();
        let mut crc4 = [0u8; 4];
        file.read_exact(&mut crc4)
            .map_err(|e| corrupt(format!("reading the checksum: {e}")))?;
        let stored = u32::from_le_bytes(crc4);
        if stored != computed {
            return Err(corrupt(format!(
                "CRC-32 {computed:08x} of the contents, {stored:08x} stored"
            )));
        }
    }
    Ok((header, episodes))
}
