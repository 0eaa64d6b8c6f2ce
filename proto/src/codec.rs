//! Framing and bounded decoding.
//!
//! Every binary message is `magic (4 bytes) | protocol version (u16 LE) | kind (u8) | bincode body`.
//! The header lets a receiver say exactly what is wrong with a message before it touches the body: not
//! ours at all, another protocol version, or a message of another kind on this topic. The body is read
//! with a byte limit per kind, so a corrupt or hostile length field can never make us allocate more than
//! that limit.

use bincode::Options;
use serde::{de::DeserializeOwned, Serialize};

/// Bumped whenever any message type changes shape. Receivers refuse other versions outright.
pub const PROTOCOL_VERSION: u16 = 7;

/// The first bytes of every wsc binary message.
pub const MAGIC: [u8; 4] = *b"WSC\x01";

/// Length of the fixed header in front of every body.
pub const HEADER_LEN: usize = MAGIC.len() + 2 + 1;

/// What kind of message a frame carries; the byte in the header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum MessageKind {
    Episode = 1,
    SampleRequest = 2,
    SampleReply = 3,
    Weights = 4,
    Admission = 5,
}

impl MessageKind {
    fn from_byte(byte: u8) -> Option<Self> {
        Some(match byte {
            1 => Self::Episode,
            2 => Self::SampleRequest,
            3 => Self::SampleReply,
            4 => Self::Weights,
            5 => Self::Admission,
            _ => return None,
        })
    }

    /// The name used in errors and logs.
    pub fn name(self) -> &'static str {
        match self {
            Self::Episode => "episode",
            Self::SampleRequest => "sample request",
            Self::SampleReply => "sample reply",
            Self::Weights => "weights",
            Self::Admission => "admission",
        }
    }
}

/// Why a received message was refused. Each variant names the problem and carries the values that explain
/// it, so a counter in stats and a log line are enough to debug a misbehaving peer.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DecodeError {
    #[error("message truncated: {got} bytes received, at least {needed} needed for the header")]
    Truncated { needed: usize, got: usize },
    #[error("not a wsc message: magic bytes {found:02x?}, expected {MAGIC:02x?}")]
    BadMagic { found: [u8; 4] },
    #[error("protocol version {received} received, {expected} expected")]
    VersionMismatch { received: u16, expected: u16 },
    #[error("unknown message kind byte {0}")]
    UnknownKind(u8),
    #[error("{found} message received where a {expected} message was expected")]
    WrongKind {
        expected: &'static str,
        found: &'static str,
    },
    #[error("{kind} message of {len} bytes exceeds the limit of {limit} bytes")]
    TooLarge {
        kind: &'static str,
        len: usize,
        limit: u64,
    },
    #[error("malformed {kind} body: {reason}")]
    Malformed { kind: &'static str, reason: String },
    #[error("invalid {kind}: {reason}")]
    Invalid {
        kind: &'static str,
        reason: crate::messages::Invalid,
    },
    #[error("stats schema version {got}, but this build reads {expected}")]
    StatsSchema { got: u16, expected: u16 },
}

/// A message type that travels as a framed bincode body.
pub trait WireMessage: Serialize + DeserializeOwned {
    /// The header byte for this type.
    const KIND: MessageKind;
    /// Largest body accepted on receive, in bytes. Larger frames are refused before decoding.
    const MAX_BODY_BYTES: u64;

    /// Checks invariants that the type system cannot (consistent lengths and so on). Called by
    /// [`WireMessage::decode`] so a receiver never sees an inconsistent value.
    fn validate(&self) -> Result<(), crate::messages::Invalid> {
        Ok(())
    }

    /// Frames and serialises `self`.
    fn encode(&self) -> Vec<u8> {
        let body_len = options(u64::MAX).serialized_size(self).unwrap_or(0) as usize;
        let mut out = Vec::with_capacity(HEADER_LEN + body_len);
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&PROTOCOL_VERSION.to_le_bytes());
        out.push(Self::KIND as u8);
        // Serialising plain data into a Vec cannot fail: no I/O, no size limit, no non-string map keys.
        options(u64::MAX)
            .serialize_into(&mut out, self)
            .expect("serialising a wsc message into memory");
        out
    }

    /// Checks the header, then decodes the body with a byte limit of [`WireMessage::MAX_BODY_BYTES`].
    fn decode(bytes: &[u8]) -> Result<Self, DecodeError> {
        let body = check_header(bytes, Self::KIND)?;
        if body.len() as u64 > Self::MAX_BODY_BYTES {
            return Err(DecodeError::TooLarge {
                kind: Self::KIND.name(),
                len: body.len(),
                limit: Self::MAX_BODY_BYTES,
            });
        }
        let value: Self = options(Self::MAX_BODY_BYTES)
            .deserialize(body)
            .map_err(|e| DecodeError::Malformed {
                kind: Self::KIND.name(),
                reason: e.to_string(),
            })?;
        value.validate().map_err(|reason| DecodeError::Invalid {
            kind: Self::KIND.name(),
            reason,
        })?;
        Ok(value)
    }
}

/// Validates magic, version and kind; returns the body.
pub fn check_header(bytes: &[u8], expected: MessageKind) -> Result<&[u8], DecodeError> {
    if bytes.len() < HEADER_LEN {
        return Err(DecodeError::Truncated {
            needed: HEADER_LEN,
            got: bytes.len(),
        });
    }
    let found: [u8; 4] = [bytes[0], bytes[1], bytes[2], bytes[3]];
    if found != MAGIC {
        return Err(DecodeError::BadMagic { found });
    }
    let received = u16::from_le_bytes([bytes[4], bytes[5]]);
    if received != PROTOCOL_VERSION {
        return Err(DecodeError::VersionMismatch {
            received,
            expected: PROTOCOL_VERSION,
        });
    }
    let kind = MessageKind::from_byte(bytes[6]).ok_or(DecodeError::UnknownKind(bytes[6]))?;
    if kind != expected {
        return Err(DecodeError::WrongKind {
            expected: expected.name(),
            found: kind.name(),
        });
    }
    Ok(&bytes[HEADER_LEN..])
}

/// Fixed-width little-endian integers (predictable sizes for the limits), a hard byte limit, and no
/// trailing garbage.
fn options(limit: u64) -> impl Options {
    bincode::DefaultOptions::new()
        .with_fixint_encoding()
        .with_little_endian()
        .with_limit(limit)
        .reject_trailing_bytes()
}
