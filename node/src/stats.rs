//! Stats (JSON on `wsc/<run>/stats/<role>/<id>`, best effort), the liveliness token on
//! `wsc/<run>/alive/<role>/<id>` that tells `wsc monitor` and the other processes who is up, and the one
//! watcher that every reader of stats uses (the learner, `wsc monitor`, `wsc bench e2e`, the tests).

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use wsc_proto::stats::{RoleStats, StatsRecord};
use wsc_proto::topics::{KeyError, ProcessKey, Role, Topics};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

use crate::declare::{declared, DeclareError};

#[derive(Debug, thiserror::Error)]
pub enum StatsError {
    #[error(transparent)]
    Key(#[from] KeyError),
    #[error(transparent)]
    Declare(#[from] DeclareError),
}

/// Publishes one process's stats at most once per `period`.
pub struct StatsPublisher {
    publisher: Publisher<'static>,
    id: String,
    period: Duration,
    last: Option<Instant>,
    _alive: LivelinessToken,
}

impl StatsPublisher {
    pub fn declare(
        session: &Session,
        topics: &Topics,
        role: Role,
        id: &str,
        period: Duration,
    ) -> Result<Self, StatsError> {
        let key = topics.stats(role, id)?;
        let publisher = declared(
            "the stats publisher",
            &key,
            session
                .declare_publisher(key.clone())
                .congestion_control(CongestionControl::Drop)
                .wait(),
        )?;
        let alive_key = topics.alive(role, id)?;
        let alive = declared(
            "the liveliness token",
            &alive_key,
            session.liveliness().declare_token(alive_key.clone()).wait(),
        )?;
        Ok(Self {
            publisher,
            id: id.to_string(),
            period,
            last: None,
            _alive: alive,
        })
    }

    /// True when a record is due.
    pub fn due(&self) -> bool {
        self.last.is_none_or(|t| t.elapsed() >= self.period)
    }

    /// Publishes `stats` now.
    pub fn publish(&mut self, stats: RoleStats) {
        let record = StatsRecord::new(&self.id, crate::unix_time(), stats);
        if let Err(e) = self.publisher.put(record.to_json()).wait() {
            tracing::debug!("stats not published: {e}");
        }
        self.last = Some(Instant::now());
    }
}

/// A record and when this process received it.
#[derive(Debug, Clone)]
pub struct Seen {
    pub received: Instant,
    pub record: StatsRecord,
}

type Latest = Arc<Mutex<BTreeMap<ProcessKey, Seen>>>;

/// The latest stats record of every process of one run (or of every run), kept by a zenoh subscriber.
/// A record that does not decode, or whose role or id differs from the key it came on, is counted and
/// dropped.
pub struct StatsWatcher {
    latest: Latest,
    bad_records: Arc<AtomicU64>,
    _subscriber: Subscriber<()>,
}

impl StatsWatcher {
    /// Watches the stats of `run`, or of every run when `None`.
    pub fn subscribe(session: &Session, run: Option<&Topics>) -> Result<Self, DeclareError> {
        let key = run.map_or_else(|| "wsc/*/stats/**".to_string(), Topics::all_stats);
        let latest: Latest = Arc::default();
        let bad_records = Arc::new(AtomicU64::new(0));
        let (sink, bad) = (latest.clone(), bad_records.clone());
        let subscriber = session
            .declare_subscriber(key.clone())
            .callback(move |sample| {
                let from = ProcessKey::parse(sample.key_expr().as_str(), "stats");
                match (from, StatsRecord::from_json(&sample.payload().to_bytes())) {
                    (Some(from), Ok(record))
                        if from.role == record.role() && from.id == record.id =>
                    {
                        let seen = Seen {
                            received: Instant::now(),
                            record,
                        };
                        sink.lock()
                            .unwrap_or_else(PoisonError::into_inner)
                            .insert(from, seen);
                    }
                    (_, Err(e)) => {
                        bad.fetch_add(1, Ordering::Relaxed);
                        tracing::debug!("dropped a stats record on {}: {e}", sample.key_expr());
                    }
                    _ => {
                        bad.fetch_add(1, Ordering::Relaxed);
                        tracing::debug!(
                            "dropped a stats record on {}: its role or id differ from the key",
                            sample.key_expr()
                        );
                    }
                }
            })
            .wait();
        Ok(Self {
            latest,
            bad_records,
            _subscriber: declared("the stats subscriber", &key, subscriber)?,
        })
    }

    /// Every process's latest record.
    pub fn snapshot(&self) -> BTreeMap<ProcessKey, Seen> {
        self.lock().clone()
    }

    /// Calls `read` on every process's latest record in place, without copying them (the learner
    /// reads them between every two updates). `read` runs under the watcher's lock, so it must not
    /// block.
    pub fn for_each(&self, mut read: impl FnMut(&StatsRecord)) {
        for seen in self.lock().values() {
            read(&seen.record);
        }
    }

    /// The latest record of `role`/`id` in any watched run.
    pub fn latest(&self, role: Role, id: &str) -> Option<StatsRecord> {
        self.lock()
            .iter()
            .find(|(k, _)| k.role == role && k.id == id)
            .map(|(_, seen)| seen.record.clone())
    }

    /// Forgets `role`/`id`, so that the next [`StatsWatcher::latest`] is a record sent after this call.
    pub fn forget(&self, role: Role, id: &str) {
        self.lock().retain(|k, _| !(k.role == role && k.id == id));
    }

    /// Records dropped because they did not decode or did not match their key.
    pub fn bad_records(&self) -> u64 {
        self.bad_records.load(Ordering::Relaxed)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, BTreeMap<ProcessKey, Seen>> {
        self.latest.lock().unwrap_or_else(PoisonError::into_inner)
    }
}
