//! The replay server's state ([`Replay`]) and its zenoh service ([`serve`]).
//!
//! Three receiving threads share the state behind one mutex: episodes (subscriber), sample requests
//! (queryable) and admission requests (queryable). Each decodes outside the lock, so a malformed or
//! oversized message costs the others nothing; it is counted, logged and dropped. The main thread
//! publishes stats and writes checkpoints, periodically and on SIGTERM.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread;
use std::time::{Duration, Instant};

use anyhow::Context;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wsc_envs::Task;
use wsc_node::method::Method;
use wsc_node::shutdown::Shutdown;
use wsc_node::stats::StatsPublisher;
use wsc_proto::messages::{Admission, Episode, SampleReply, SampleRequest};
use wsc_proto::topics::{Role, Topics};
use wsc_proto::{WireMessage, PROTOCOL_VERSION};
use zenoh::{Session, Wait};

use crate::checkpoint::{self, Counters, Header};
use crate::config::ReplayConfig;
use crate::limiter::RateLimiter;
use crate::relabel::Relabeller;
use crate::store::EpisodeStore;

/// What happened to an offered episode.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Insert {
    Stored {
        evicted: u64,
    },
    /// Its policy was more than `max_policy_lag` updates behind the learner.
    Stale {
        lag: u64,
    },
    Refused(String),
}

pub struct Replay {
    task: &'static Task,
    method: Method,
    config: ReplayConfig,
    store: EpisodeStore,
    limiter: RateLimiter,
    relabeller: Relabeller,
    rng: ChaCha8Rng,
    counters: Counters,
    /// The newest learner version seen in a sample request.
    learner_version: u64,
    /// Latest policy version per actor, for lag stats.
    actor_versions: HashMap<String, u64>,
}

impl Replay {
    pub fn new(task: &'static Task, method: Method, config: ReplayConfig) -> anyhow::Result<Self> {
        let limiter = RateLimiter::new(&config.limiter, config.capacity, task.horizon() as u64)?;
        let relabeller =
            Relabeller::new(&config.relabel, task, method).map_err(anyhow::Error::msg)?;
        Ok(Self {
            task,
            method,
            store: EpisodeStore::new(config.capacity),
            limiter,
            relabeller,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            counters: Counters::default(),
            learner_version: 0,
            actor_versions: HashMap::new(),
            config,
        })
    }

    pub fn counters(&self) -> Counters {
        Counters {
            limiter: self.limiter.counters(),
            ..self.counters
        }
    }

    pub fn stored_transitions(&self) -> u64 {
        self.store.transitions()
    }

    pub fn count_bad_message(&mut self) {
        self.counters.bad_messages += 1;
    }

    /// Stores a decoded, validated episode unless it belongs elsewhere or is too stale.
    pub fn insert(&mut self, e: Episode) -> Insert {
        if e.task != self.task.name {
            self.counters.bad_messages += 1;
            return Insert::Refused(format!(
                "episode for task {} from {}, this replay serves {}",
                e.task, e.actor.id, self.task.name
            ));
        }
        // WSC goals have |I| numbers; RIG goals are VAE means, as long as the observation latents.
        let goal_dim = if self.method.goals_in_vae_space() {
            e.latent_dim as usize
        } else {
            self.task.interest().len()
        };
        if e.goal_dim as usize != goal_dim {
            self.counters.bad_messages += 1;
            return Insert::Refused(format!(
                "episode from {} has goals of {} numbers; a {} run on {} has {goal_dim} (is the \
                 actor configured with another method?)",
                e.actor.id, e.goal_dim, self.method, self.task.name
            ));
        }
        if e.chunks != 1 {
            self.counters.bad_messages += 1;
            return Insert::Refused(format!(
                "episode from {} comes in {} chunks; this server takes whole episodes",
                e.actor.id, e.chunks
            ));
        }
        let lag = self.learner_version.saturating_sub(e.policy_version);
        if lag > self.config.max_policy_lag {
            self.counters.stale_episodes += 1;
            return Insert::Stale { lag };
        }
        let steps = e.steps as u64;
        let actor = e.actor.id.clone();
        let version = e.policy_version;
        match self.store.insert(e) {
            Ok(evicted) => {
                self.limiter.record_insert(steps);
                self.counters.inserted_transitions += steps;
                self.counters.inserted_episodes += 1;
                self.counters.evicted_transitions += evicted;
                self.actor_versions.insert(actor, version);
                Insert::Stored { evicted }
            }
            Err(reason) => {
                self.counters.bad_messages += 1;
                Insert::Refused(reason)
            }
        }
    }

    pub fn admission(&self) -> Admission {
        match self.limiter.may_insert(self.task.horizon() as u64) {
            Ok(()) => Admission {
                admitted: true,
                reason: String::new(),
            },
            Err(reason) => Admission {
                admitted: false,
                reason,
            },
        }
    }

    pub fn sample(&mut self, request: &SampleRequest) -> SampleReply {
        if request.kind != self.method {
            return SampleReply::Refused {
                reason: format!(
                    "this replay relabels for method {}, the request asks for {}; start the learner \
                     and the replay with the same run configuration",
                    self.method, request.kind
                ),
            };
        }
        self.learner_version = self.learner_version.max(request.learner_version);
        let stored = self.store.transitions();
        if let Err(reason) = self.limiter.may_sample(stored, request.batch_size) {
            if request.batch_size > self.limiter.max_batch() {
                return SampleReply::Refused { reason };
            }
            return SampleReply::NotReady {
                reason,
                stored_transitions: stored,
            };
        }
        let mut batch = self.relabeller.sample(
            &self.store,
            request.batch_size,
            request.with_images,
            &mut self.rng,
            &mut self.counters.goal_sources,
        );
        batch.inserted_transitions = self.counters.inserted_transitions;
        self.limiter.record_sample(request.batch_size as u64);
        self.counters.sampled_batches += 1;
        SampleReply::Batch(batch)
    }

    /// The checkpoint header and encoded episodes (taken under the lock; written outside it).
    pub fn snapshot(&self) -> (Header, Vec<Vec<u8>>) {
        let episodes: Vec<Vec<u8>> = self.store.episodes().map(|e| e.encode()).collect();
        let header = Header {
            protocol_version: PROTOCOL_VERSION,
            task: self.task.name.to_string(),
            method: self.method,
            capacity: self.config.capacity,
            relabel: self.config.relabel.clone(),
            limiter: self.config.limiter.clone(),
            counters: self.counters(),
            rng_seed: self.rng.get_seed(),
            rng_word_pos: self.rng.get_word_pos(),
            episodes: episodes.len() as u64,
        };
        (header, episodes)
    }

    /// Restores from `dir` if it holds a checkpoint; returns whether it did.
    pub fn restore(&mut self, dir: &Path) -> Result<bool, checkpoint::CheckpointError> {
        let Some((header, episodes)) =
            checkpoint::read(dir, self.task.name, self.method, &self.config)?
        else {
            return Ok(false);
        };
        let mut store = EpisodeStore::new(self.config.capacity);
        for e in episodes {
            self.actor_versions
                .insert(e.actor.id.clone(), e.policy_version);
            store
                .insert(e)
                .map_err(|reason| checkpoint::CheckpointError::Corrupt {
                    path: dir.join(checkpoint::FILE_NAME),
                    reason,
                })?;
        }
        self.store = store;
        self.limiter.restore(header.counters.limiter);
        self.counters = header.counters;
        self.rng = ChaCha8Rng::from_seed(header.rng_seed);
        self.rng.set_word_pos(header.rng_word_pos);
        Ok(true)
    }

    /// Numbers for the stats topic.
    pub fn stats(&self) -> BTreeMap<String, f64> {
        let c = self.counters();
        let mut v = BTreeMap::new();
        let mut put = |k: &str, x: f64| {
            v.insert(k.to_string(), x);
        };
        put("stored_transitions", self.store.transitions() as f64);
        put("stored_episodes", self.store.episode_count() as f64);
        put("capacity", self.config.capacity as f64);
        put("inserted_transitions", c.inserted_transitions as f64);
        put("inserted_episodes", c.inserted_episodes as f64);
        put("evicted_transitions", c.evicted_transitions as f64);
        put("sampled_transitions", c.limiter.samples as f64);
        put("sampled_batches", c.sampled_batches as f64);
        put("bad_messages", c.bad_messages as f64);
        put("stale_episodes", c.stale_episodes as f64);
        put("learner_version", self.learner_version as f64);
        put("limiter_diff", self.limiter.diff());
        put(
            "limiter_insert_blocked",
            f64::from(u8::from(!self.admission().admitted)),
        );
        put(
            "limiter_sample_blocked",
            f64::from(u8::from(
                self.limiter
                    .may_sample(self.store.transitions(), self.limiter.max_batch())
                    .is_err(),
            )),
        );
        if let Some(newest) = self.actor_versions.values().max() {
            put("episode_policy_version_max", *newest as f64);
        }
        let lags: Vec<u64> = self
            .actor_versions
            .values()
            .map(|&p| self.learner_version.saturating_sub(p))
            .collect();
        if !lags.is_empty() {
            put("policy_lag_min", *lags.iter().min().unwrap_or(&0) as f64);
            put("policy_lag_max", *lags.iter().max().unwrap_or(&0) as f64);
            put(
                "policy_lag_mean",
                lags.iter().sum::<u64>() as f64 / lags.len() as f64,
            );
        }
        let total: u64 = c.goal_sources.iter().sum();
        if total > 0 {
            for (name, n) in ["goal_rollout", "goal_prior", "goal_future"]
                .iter()
                .zip(c.goal_sources)
            {
                put(&format!("{name}_fraction"), n as f64 / total as f64);
            }
        }
        v
    }
}

/// Where and how the service runs.
pub struct ServeOptions {
    pub topics: Topics,
    pub id: String,
    pub state_dir: PathBuf,
}

fn lock(replay: &Mutex<Replay>) -> MutexGuard<'_, Replay> {
    // A panic in one receiving thread must not take the stored data with it.
    replay.lock().unwrap_or_else(|p| p.into_inner())
}

/// Writes a checkpoint, logging how long it took.
pub fn write_checkpoint(replay: &Mutex<Replay>, dir: &Path) -> anyhow::Result<()> {
    let started = Instant::now();
    let (header, episodes) = lock(replay).snapshot();
    let bytes = checkpoint::write(dir, &header, &episodes)?;
    tracing::info!(
        episodes = header.episodes,
        transitions = header.counters.inserted_transitions,
        mb = bytes as f64 / 1e6,
        seconds = started.elapsed().as_secs_f64(),
        "replay checkpoint written to {}",
        dir.join(checkpoint::FILE_NAME).display()
    );
    Ok(())
}

const POLL: Duration = Duration::from_millis(200);

/// Runs the service until `shutdown`, then writes a final checkpoint.
pub fn serve(
    session: &Session,
    replay: Arc<Mutex<Replay>>,
    options: &ServeOptions,
    shutdown: &Shutdown,
) -> anyhow::Result<()> {
    let topics = &options.topics;
    let episodes = session
        .declare_subscriber(topics.all_episodes())
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing to {}: {e}", topics.all_episodes()))?;
    let samples = session
        .declare_queryable(topics.sample())
        .wait()
        .map_err(|e| anyhow::anyhow!("declaring {}: {e}", topics.sample()))?;
    let admissions = session
        .declare_queryable(topics.admit())
        .wait()
        .map_err(|e| anyhow::anyhow!("declaring {}: {e}", topics.admit()))?;
    let mut stats = StatsPublisher::declare(
        session,
        topics,
        Role::Replay,
        &options.id,
        Duration::from_secs_f64(lock(&replay).config.stats_every_s),
    )?;
    tracing::info!(
        "serving {} (episodes), {} and {}",
        topics.all_episodes(),
        topics.sample(),
        topics.admit()
    );

    thread::scope(|scope| -> anyhow::Result<()> {
        scope.spawn(|| {
            while !shutdown.requested() {
                let Ok(Some(sample)) = episodes.recv_timeout(POLL) else {
                    continue;
                };
                let bytes = sample.payload().to_bytes();
                let key = sample.key_expr().as_str().to_string();
                match Episode::decode(&bytes) {
                    Ok(e) => {
                        let from = format!("{} epoch {} #{}", e.actor.id, e.actor.epoch, e.episode_index);
                        match lock(&replay).insert(e) {
                            Insert::Stored { .. } => tracing::debug!("stored episode {from}"),
                            Insert::Stale { lag } => tracing::warn!(
                                "dropped episode {from}: its policy is {lag} updates behind the learner"
                            ),
                            Insert::Refused(reason) => {
                                tracing::warn!("dropped episode on {key}: {reason}")
                            }
                        }
                    }
                    Err(e) => {
                        lock(&replay).count_bad_message();
                        tracing::warn!("dropped a bad message on {key} ({} bytes): {e}", bytes.len());
                    }
                }
            }
        });
        scope.spawn(|| {
            while !shutdown.requested() {
                let Ok(Some(query)) = samples.recv_timeout(POLL) else {
                    continue;
                };
                let reply = match query
                    .payload()
                    .map(|p| SampleRequest::decode(&p.to_bytes()))
                {
                    Some(Ok(request)) => lock(&replay).sample(&request),
                    Some(Err(e)) => {
                        lock(&replay).count_bad_message();
                        tracing::warn!("refused a bad sample request: {e}");
                        SampleReply::Refused {
                            reason: e.to_string(),
                        }
                    }
                    None => SampleReply::Refused {
                        reason: "a sample request needs a SampleRequest payload".into(),
                    },
                };
                if let Err(e) = query.reply(query.key_expr().clone(), reply.encode()).wait() {
                    tracing::warn!("could not answer a sample request: {e}");
                }
                // Dropping the query here sends the final reply marker at once.
            }
        });
        scope.spawn(|| {
            while !shutdown.requested() {
                let Ok(Some(query)) = admissions.recv_timeout(POLL) else {
                    continue;
                };
                let answer = lock(&replay).admission();
                if let Err(e) = query
                    .reply(query.key_expr().clone(), answer.encode())
                    .wait()
                {
                    tracing::warn!("could not answer an admission request: {e}");
                }
            }
        });

        let every = Duration::from_secs_f64(lock(&replay).config.checkpoint_every_s.max(1.0));
        let mut last_checkpoint = Instant::now();
        let mut previous: Option<(Instant, Counters)> = None;
        while !shutdown.requested() {
            if stats.due() {
                let (mut values, counters) = {
                    let r = lock(&replay);
                    (r.stats(), r.counters())
                };
                if let Some((t, before)) = previous {
                    let dt = t.elapsed().as_secs_f64().max(1e-3);
                    values.insert(
                        "inserts_per_s".into(),
                        (counters.inserted_transitions - before.inserted_transitions) as f64 / dt,
                    );
                    values.insert(
                        "samples_per_s".into(),
                        (counters.limiter.samples - before.limiter.samples) as f64 / dt,
                    );
                }
                previous = Some((Instant::now(), counters));
                stats.publish(values);
            }
            if last_checkpoint.elapsed() >= every {
                if let Err(e) = write_checkpoint(&replay, &options.state_dir) {
                    tracing::error!(
                        "periodic checkpoint failed (will retry): {}",
                        wsc_node::error_chain(&e)
                    );
                }
                last_checkpoint = Instant::now();
            }
            shutdown.sleep(POLL);
        }
        Ok(())
    })?;
    tracing::info!("shutting down: writing the final checkpoint");
    write_checkpoint(&replay, &options.state_dir).context("final checkpoint")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::LimiterConfig;
    use crate::store::tests::episode;
    use wsc_proto::messages::SampleKind;

    fn small() -> ReplayConfig {
        ReplayConfig {
            capacity: 1000,
            limiter: LimiterConfig {
                samples_per_insert: 2.0,
                min_size: 100,
                tolerance_steps: 200.0,
                max_batch: 64,
            },
            ..Default::default()
        }
    }

    fn request(batch: u32, version: u64) -> SampleRequest {
        SampleRequest {
            batch_size: batch,
            kind: SampleKind::Wsc,
            with_images: false,
            learner_version: version,
        }
    }

    #[test]
    fn checkpoint_round_trip_keeps_data_counters_and_sampler() {
        let task = Task::by_name("push1").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let mut a = Replay::new(task, Method::Wsc, small()).unwrap();
        for i in 0..6 {
            assert!(matches!(a.insert(episode(i, 50)), Insert::Stored { .. }));
        }
        assert!(matches!(a.sample(&request(32, 3)), SampleReply::Batch(_)));
        let (h, e) = a.snapshot();
        checkpoint::write(dir.path(), &h, &e).unwrap();

        let mut b = Replay::new(task, Method::Wsc, small()).unwrap();
        assert!(b.restore(dir.path()).unwrap());
        assert_eq!(b.counters(), a.counters());
        assert_eq!(b.stored_transitions(), 300);
        // The sampler continues where it was: both draw the same next batch.
        let (SampleReply::Batch(x), SampleReply::Batch(y)) =
            (a.sample(&request(32, 3)), b.sample(&request(32, 3)))
        else {
            panic!("expected batches");
        };
        assert_eq!(x, y);

        // A server with another limiter refuses the checkpoint and says what differs.
        let mut other = small();
        other.limiter.samples_per_insert = 4.0;
        let mut c = Replay::new(task, Method::Wsc, other).unwrap();
        let err = c.restore(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains("different configuration") && err.contains("samples_per_insert"),
            "{err}"
        );
        let door = Task::by_name("door").unwrap();
        let mut d = Replay::new(door, Method::Wsc, small()).unwrap();
        let err = d.restore(dir.path()).unwrap_err().to_string();
        assert!(err.contains("task push1 vs door"), "{err}");
        let mut e = Replay::new(task, Method::Rig, small()).unwrap();
        let err = e.restore(dir.path()).unwrap_err().to_string();
        assert!(err.contains("method wsc vs rig"), "{err}");
    }

    #[test]
    fn stale_foreign_and_early_requests() {
        let task = Task::by_name("push1").unwrap();
        let mut config = small();
        config.max_policy_lag = 10;
        let mut r = Replay::new(task, Method::Wsc, config).unwrap();
        let SampleReply::NotReady { reason, .. } = r.sample(&request(16, 100)) else {
            panic!("nothing is stored yet");
        };
        assert!(reason.contains("warming up"), "{reason}");
        // The learner is at version 100 now; an episode from policy 5 is 95 behind.
        let mut old = episode(0, 50);
        old.policy_version = 5;
        assert_eq!(r.insert(old), Insert::Stale { lag: 95 });
        let mut foreign = episode(1, 50);
        foreign.task = "door".into();
        assert!(matches!(r.insert(foreign), Insert::Refused(_)));
        assert_eq!(r.counters().stale_episodes, 1);
        assert_eq!(r.counters().bad_messages, 1);
        assert!(matches!(
            r.sample(&request(65, 100)),
            SampleReply::Refused { .. }
        ));
        let mut rig_request = request(16, 100);
        rig_request.kind = SampleKind::Rig;
        let SampleReply::Refused { reason } = r.sample(&rig_request) else {
            panic!("a RIG request to a WSC replay must be refused");
        };
        assert!(
            reason.contains("method wsc") && reason.contains("asks for rig"),
            "{reason}"
        );
    }

    #[test]
    fn goals_must_match_the_method() {
        let task = Task::by_name("push1").unwrap();
        let mut rig = Replay::new(task, Method::Rig, small()).unwrap();
        // A WSC-shaped episode: 2 goal numbers, 3 observation latents.
        let Insert::Refused(reason) = rig.insert(episode(0, 50)) else {
            panic!("a WSC episode in a RIG replay must be refused");
        };
        assert!(
            reason.contains("2 numbers") && reason.contains("has 3"),
            "{reason}"
        );
        let mut e = episode(1, 50);
        e.goal_dim = 3;
        e.goal = vec![0.0; 3];
        e.achieved = e.observation_latents.clone();
        assert!(matches!(rig.insert(e), Insert::Stored { .. }));
        assert_eq!(rig.counters().bad_messages, 1);
    }
}
