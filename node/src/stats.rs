//! Stats (JSON on `wsc/<run>/stats/<role>/<id>`, best effort) and the liveliness token on
//! `wsc/<run>/alive/<role>/<id>` that tells `wsc monitor` and the other processes who is up.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use wsc_proto::stats::StatsRecord;
use wsc_proto::topics::{Role, Topics};
use wsc_proto::PROTOCOL_VERSION;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

/// Publishes one process's stats at most once per `period`.
pub struct StatsPublisher {
    publisher: Publisher<'static>,
    role: Role,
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
    ) -> anyhow::Result<Self> {
        let key = topics.stats(role, id)?;
        let publisher = session
            .declare_publisher(key)
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|e| anyhow::anyhow!("declaring the stats publisher: {e}"))?;
        let alive = session
            .liveliness()
            .declare_token(topics.alive(role, id)?)
            .wait()
            .map_err(|e| anyhow::anyhow!("declaring the liveliness token: {e}"))?;
        Ok(Self {
            publisher,
            role,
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

    /// Publishes `values` now.
    pub fn publish(&mut self, values: BTreeMap<String, f64>) {
        let record = StatsRecord {
            role: self.role.to_string(),
            id: self.id.clone(),
            protocol_version: PROTOCOL_VERSION,
            unix_time: crate::unix_time(),
            values,
        };
        if let Err(e) = self.publisher.put(record.to_json()).wait() {
            tracing::debug!("stats not published: {e}");
        }
        self.last = Some(Instant::now());
    }
}
