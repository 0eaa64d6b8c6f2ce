//! One question, one answer: a zenoh `get` that waits at most `timeout` for the first reply and decodes
//! it as a wire message. Used for sample requests, admissions and weight pulls alike.

use std::time::Duration;

use wsc_proto::WireMessage;
use zenoh::{Session, Wait};

/// What a query came back with.
#[derive(Debug)]
pub enum Answer<T> {
    Reply(T),
    /// A reply that is not a valid `T`, or an error reply; the text says which.
    Bad(String),
    /// Nobody answered within the timeout.
    NoAnswer,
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
        Err(e) => return Answer::Bad(format!("query on {key}: {e}")),
    };
    let Ok(reply) = replies.recv() else {
        return Answer::NoAnswer;
    };
    match reply.result() {
        Ok(sample) => match T::decode(&sample.payload().to_bytes()) {
            Ok(v) => Answer::Reply(v),
            Err(e) => Answer::Bad(e.to_string()),
        },
        Err(e) => Answer::Bad(format!(
            "error reply: {}",
            String::from_utf8_lossy(&e.payload().to_bytes())
        )),
    }
}
