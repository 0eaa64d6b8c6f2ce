//! One question, one answer: a zenoh `get` that waits at most `timeout` for the first reply and decodes
//! it as a wire message. Used for sample requests, admissions and weight pulls alike.

use std::time::Duration;

use wsc_proto::WireMessage;
use zenoh::{Session, Wait};

/// What a query came back with.
#[derive(Debug)]
pub enum Answer<T> {
    Reply(T),
    /// A query that could not be sent, a reply that is not a valid `T`, or an error reply.
    Bad(BadAnswer),
    /// Nobody answered within the timeout.
    NoAnswer,
}

/// Why an answer is of no use.
#[derive(Debug, thiserror::Error)]
pub enum BadAnswer {
    #[error("query on {key}: {reason}")]
    Query { key: String, reason: String },
    #[error(transparent)]
    Decode(#[from] wsc_proto::DecodeError),
    #[error("error reply: {0}")]
    ErrorReply(String),
}

/// Sends a query on `key` (with `payload` as its body, if any) and decodes the first reply.
pub fn ask<T: WireMessage>(
    session: &Session,
    key: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Answer<T> {
    let mut get = session.get(key).timeout(timeout);
    if let Some(p) = payload {
        get = get.payload(p);
    }
    let replies = match get.wait() {
        Ok(r) => r,
        Err(e) => {
            return Answer::Bad(BadAnswer::Query {
                key: key.to_string(),
                reason: e.to_string(),
            })
        }
    };
    let Ok(reply) = replies.recv() else {
        return Answer::NoAnswer;
    };
    match reply.result() {
        Ok(sample) => match T::decode(&sample.payload().to_bytes()) {
            Ok(v) => Answer::Reply(v),
            Err(e) => Answer::Bad(e.into()),
        },
        Err(e) => Answer::Bad(BadAnswer::ErrorReply(
            String::from_utf8_lossy(&e.payload().to_bytes()).into_owned(),
        )),
    }
}
