//! Batch prefetching: a thread keeps up to `prefetch` batches waiting, so an update never waits for the
//! network round trip when the replay server has data to give.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use wsc_node::shutdown::Shutdown;
use wsc_node::waiting::WaitLog;
use wsc_proto::messages::{SampleKind, SampleReply, SampleRequest, TransitionBatch};
use wsc_proto::WireMessage;
use zenoh::{Session, Wait};

/// What the prefetcher hands to the update loop.
pub enum Fetched {
    Batch(TransitionBatch),
    /// The replay server refused the request itself (a configuration problem, not a transient one).
    Refused(String),
}

pub struct Prefetcher {
    pub batches: Receiver<Fetched>,
    /// The learner's current version, sent with each request (the replay's policy-lag filter).
    pub version: Arc<AtomicU64>,
    pub bad_replies: Arc<AtomicU64>,
    stop: Shutdown,
    handle: Option<JoinHandle<()>>,
}

impl Prefetcher {
    pub fn start(
        session: Session,
        key: String,
        batch_size: u32,
        depth: usize,
        timeout: Duration,
        log_every: Duration,
        shutdown: Shutdown,
    ) -> Self {
        let (tx, rx) = sync_channel(depth);
        let version = Arc::new(AtomicU64::new(0));
        let bad = Arc::new(AtomicU64::new(0));
        let (v, b) = (version.clone(), bad.clone());
        let stop = Shutdown::manual();
        let stopping = stop.clone();
        let handle = std::thread::Builder::new()
            .name("prefetch".into())
            .spawn(move || {
                let mut wait = WaitLog::new(format!("batches from {key}"), log_every);
                while !shutdown.requested() && !stopping.requested() {
                    let request = SampleRequest {
                        batch_size,
                        kind: SampleKind::Wsc,
                        with_images: false,
                        learner_version: v.load(Ordering::Relaxed),
                    };
                    let fetched = match ask(&session, &key, &request, timeout) {
                        Ok(SampleReply::Batch(batch)) => {
                            wait.reset();
                            Fetched::Batch(batch)
                        }
                        Ok(SampleReply::NotReady { reason, .. }) => {
                            wait.tick(&reason);
                            stopping.sleep(Duration::from_millis(50));
                            continue;
                        }
                        Ok(SampleReply::Refused { reason }) => Fetched::Refused(reason),
                        Err(Problem::NoAnswer) => {
                            wait.tick("no replay server answers; retrying");
                            stopping.sleep(Duration::from_millis(500));
                            continue;
                        }
                        Err(Problem::Bad(e)) => {
                            b.fetch_add(1, Ordering::Relaxed);
                            tracing::warn!("dropped a bad sample reply: {e}");
                            stopping.sleep(Duration::from_millis(500));
                            continue;
                        }
                    };
                    // Blocks while `depth` batches wait; ends when the update loop goes away.
                    if tx.send(fetched).is_err() {
                        break;
                    }
                }
            })
            .expect("spawning the prefetch thread");
        Self {
            batches: rx,
            version,
            bad_replies: bad,
            stop,
            handle: Some(handle),
        }
    }

    /// Stops the thread and waits for it (at most one request timeout).
    pub fn stop(mut self) {
        self.stop.request();
        // Dropping the receiver makes a blocked send fail.
        drop(std::mem::replace(&mut self.batches, sync_channel(1).1));
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

enum Problem {
    NoAnswer,
    Bad(String),
}

fn ask(
    session: &Session,
    key: &str,
    request: &SampleRequest,
    timeout: Duration,
) -> Result<SampleReply, Problem> {
    let replies = session
        .get(key)
        .payload(request.encode())
        .timeout(timeout)
        .wait()
        .map_err(|e| Problem::Bad(e.to_string()))?;
    let reply = replies.recv().map_err(|_| Problem::NoAnswer)?;
    match reply.result() {
        Ok(sample) => SampleReply::decode(&sample.payload().to_bytes())
            .map_err(|e| Problem::Bad(e.to_string())),
        Err(e) => Err(Problem::Bad(
            String::from_utf8_lossy(&e.payload().to_bytes()).into_owned(),
        )),
    }
}
