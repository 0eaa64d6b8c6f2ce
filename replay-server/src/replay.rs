//! The replay server's state: the episode store, the rate limiter, the relabeller and the counters, with
//! no I/O of its own. [`crate::service`] puts it on the network.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wsc_node::method::{GoalLayout, Method};
use wsc_proto::messages::{Admission, Episode, SampleReply, SampleRequest};
use wsc_proto::stats::{GoalSourceFractions, OnlineVaeStats, PolicyLag, ReplayStats};
use wsc_proto::PROTOCOL_VERSION;
use wsc_tasks::Task;

use crate::checkpoint::{self, Counters, Header};
use crate::limiter::{NotNow, RateLimiter};
use crate::relabel::Relabeller;
use crate::skew_pool::SkewPool;
use crate::store::EpisodeStore;
use wsc_config::replay::ReplayConfig;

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
    /// The newest policy version the learner has published: its weights are authenticated (only the
    /// learner may publish them), a sample request's fields are not trusted with the stale window.
    learner_version: u64,
    /// What the replay keeps per actor, at most [`MAX_TRACKED_ACTORS`] of them.
    actors: HashMap<String, ActorRecord>,
    /// Counts inserts, to tell which actor was seen least recently.
    clock: u64,
    /// The observation VAE's latent size, when the run names it: episodes of another are refused.
    latent_dim: Option<u32>,
    /// Whether the VAE trains online (then episodes of any VAE version are taken and re-encoded;
    /// otherwise only the phase-1 VAE's, version 0), and the online VAE thread's latest numbers.
    online_vae: bool,
    vae_stats: Option<OnlineVaeStats>,
    /// Inserts wait while the online VAE is too far behind its schedule.
    vae_gate: Option<VaeGate>,
    /// Skew-Fit's scored transitions, once its skew has started: its VAE's training images and (where
    /// the relabeller takes goals from the replay) its prior goals are drawn from them.
    skew_pool: Option<SkewPool>,
}

/// What the schedule owes the online VAE at a count of inserted env steps, against what it trained:
/// counted here at each admission, so no actor runs ahead while the VAE thread's numbers lag.
#[derive(Debug, Clone)]
pub struct VaeGate {
    pub schedule: wsc_config::vae::VaeSchedule,
    pub warmup_env_steps: u64,
    pub epoch_env_steps: u64,
    pub max_behind: u64,
    pub trained: u64,
}

impl VaeGate {
    pub fn owed(&self, inserted: u64) -> u64 {
        let epochs = wsc_config::vae::epochs_completed(
            inserted,
            self.warmup_env_steps,
            self.epoch_env_steps,
        );
        self.schedule
            .batches_through(epochs)
            .saturating_sub(self.trained)
    }
}

/// Actors tracked at once; beyond it, the one seen least recently is forgotten (an id that floods
/// the replay with new names cannot grow its memory).
pub const MAX_TRACKED_ACTORS: usize = 4096;

#[derive(Debug, Clone, Copy)]
struct ActorRecord {
    /// The (epoch, episode index) of its newest episode stored: an actor numbers its episodes in
    /// order, so one at or below it is a duplicated or replayed message.
    newest: (u32, u64),
    /// Its latest policy version, for the lag stats.
    version: u64,
    last_seen: u64,
}

impl Replay {
    pub fn new(task: &'static Task, method: Method, config: ReplayConfig) -> anyhow::Result<Self> {
        let limiter = RateLimiter::new(&config.limiter, config.capacity, task.horizon() as u64)?;
        let relabeller = Relabeller::new(&config.relabel, task, method)?;
        Ok(Self {
            task,
            method,
            store: EpisodeStore::new(config.capacity),
            limiter,
            relabeller,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            counters: Counters::default(),
            learner_version: 0,
            actors: HashMap::new(),
            clock: 0,
            latent_dim: None,
            online_vae: false,
            vae_stats: None,
            vae_gate: None,
            skew_pool: None,
            config,
        })
    }

    /// Prior goals become latents of replay images (Skew-Fit on Pickup and Door): drawn from the
    /// skewed distribution once there is one, uniformly before, as rlkit does before its first
    /// refresh.
    pub fn relabel_from_replay(&mut self) {
        self.relabeller.take_prior_goals_from_replay();
    }

    /// SkewFit+DR's alpha.
    pub fn set_vae_reward_weight(&mut self, alpha: f32) {
        self.relabeller.set_vae_reward_weight(alpha);
    }

    pub(crate) fn skew_pool(&self) -> Option<&SkewPool> {
        self.skew_pool.as_ref()
    }

    pub(crate) fn skew_pool_mut(&mut self) -> Option<&mut SkewPool> {
        self.skew_pool.as_mut()
    }

    /// Draws come from `pool` from now on.
    pub(crate) fn install_skew_pool(&mut self, pool: SkewPool) {
        self.skew_pool = Some(pool);
    }

    /// `n` next-observation frames for the VAE's training: from the skewed distribution when there
    /// is one, else uniform.
    pub(crate) fn vae_training_frames(&mut self, n: usize, rng: &mut impl rand::Rng) -> Vec<u8> {
        let Some(pool) = refreshed(&mut self.skew_pool, &self.store) else {
            return self.store.random_frames(n, rng);
        };
        let mut out = Vec::with_capacity(n * wsc_proto::messages::IMAGE_BYTES);
        for _ in 0..n {
            // A pool whose draws all miss (evicted since the refresh) gives way to a uniform draw.
            let frame = crate::relabel::skewed_transition(pool, &self.store, rng)
                .map(|at| at.next_frame())
                .or_else(|| {
                    let g = self.store.random_transition(rng)?;
                    self.store.next_frame(g)
                });
            match frame {
                Some(f) => out.extend_from_slice(f),
                None => break,
            }
        }
        out
    }

    /// The VAE trains online and version `served` is the one batches are encoded with: call before
    /// [`Replay::restore`], so restored episodes of other versions are re-encoded. Inserts wait while
    /// the VAE owes more than `gate.max_behind` batches.
    pub fn train_vae_online(&mut self, served: u64, gate: VaeGate) {
        self.online_vae = true;
        self.vae_gate = Some(gate);
        self.store = EpisodeStore::at_version(self.config.capacity, served);
    }

    pub(crate) fn store(&self) -> &EpisodeStore {
        &self.store
    }

    pub(crate) fn store_mut(&mut self) -> &mut EpisodeStore {
        &mut self.store
    }

    pub(crate) fn set_vae_stats(&mut self, stats: OnlineVaeStats) {
        self.vae_stats = Some(stats);
    }

    /// The online VAE has trained `batches` in all; `stopped`: it trains no more (nothing is owed).
    pub(crate) fn set_vae_trained(&mut self, batches: u64, stopped: bool) {
        if let Some(gate) = &mut self.vae_gate {
            gate.trained = if stopped { u64::MAX } else { batches };
        }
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
        // WSC goals have |I| numbers; RIG goals are VAE means, as long as the observation latents;
        // SkewFit+DR's are both.
        let goal_dim = GoalLayout::new(
            self.method,
            self.task.interest().len(),
            e.latent_dim as usize,
        )
        .dim();
        if e.goal_dim as usize != goal_dim {
            self.counters.bad_messages += 1;
            return Insert::Refused(format!(
                "episode from {} has goals of {} numbers; a {} run on {} has {goal_dim} (is the \
                 actor configured with another method?)",
                e.actor.id, e.goal_dim, self.method, self.task.name
            ));
        }
        if let Some(reason) = self.against_the_task(&e) {
            self.counters.bad_messages += 1;
            return Insert::Refused(format!("episode from {}: {reason}", e.actor.id));
        }
        if !self.online_vae && e.vae_version != 0 {
            self.counters.bad_messages += 1;
            return Insert::Refused(format!(
                "episode from {} was encoded by VAE version {}; this run keeps its phase-1 VAE \
                 (version 0, [vae] online = false)",
                e.actor.id, e.vae_version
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
        let position = (e.actor.epoch, e.episode_index);
        if let Some(newest) = self.actors.get(&actor).map(|a| a.newest) {
            if position <= newest {
                self.counters.bad_messages += 1;
                return Insert::Refused(format!(
                    "episode {} of {actor} (epoch {}) is not newer than its newest stored one (episode \
                     {} of epoch {}): a duplicated or replayed message",
                    position.1, position.0, newest.1, newest.0
                ));
            }
        }
        match self.store.insert(e) {
            Ok(evicted) => {
                self.track(actor, position, version);
                self.limiter.record_insert(steps);
                self.counters.inserted_transitions += steps;
                self.counters.inserted_episodes += 1;
                self.counters.evicted_transitions += evicted;
                Insert::Stored { evicted }
            }
            Err(mismatch) => {
                self.counters.bad_messages += 1;
                Insert::Refused(mismatch.to_string())
            }
        }
    }

    /// Refuses episodes whose observation latents are not `latents` numbers (the run's VAE).
    pub fn expect_latent_dim(&mut self, latents: u32) {
        self.latent_dim = Some(latents);
    }

    /// What in `e`'s shapes the run rules out: its action and factor sizes are the task's, no episode
    /// is longer than the task's horizon, and its latents are the run's VAE's when that is known (the
    /// first episode never decides them).
    fn against_the_task(&self, e: &Episode) -> Option<String> {
        if let Some(latents) = self.latent_dim.filter(|&n| n != e.latent_dim) {
            return Some(format!(
                "observation latents of {} numbers; this run's VAE has {latents}",
                e.latent_dim
            ));
        }
        let (actions, factors, horizon) = (
            self.task.action_dim(),
            self.task.factors().len(),
            self.task.horizon(),
        );
        if e.action_dim as usize != actions {
            return Some(format!(
                "actions of {} numbers; {} has {actions}",
                e.action_dim, self.task.name
            ));
        }
        if e.factor_dim as usize != factors {
            return Some(format!(
                "{} factors; {} has {factors}",
                e.factor_dim, self.task.name
            ));
        }
        if e.steps as usize > horizon {
            return Some(format!(
                "{} steps; {} episodes have at most {horizon}",
                e.steps, self.task.name
            ));
        }
        None
    }

    fn track(&mut self, actor: String, newest: (u32, u64), version: u64) {
        self.clock += 1;
        self.actors.insert(
            actor,
            ActorRecord {
                newest,
                version,
                last_seen: self.clock,
            },
        );
        if self.actors.len() > MAX_TRACKED_ACTORS {
            let oldest = self
                .actors
                .iter()
                .min_by_key(|(_, a)| a.last_seen)
                .map(|(id, _)| id.clone());
            if let Some(id) = oldest {
                self.actors.remove(&id);
            }
        }
    }

    /// Forgets what is kept about actor `id` (its liveliness ended).
    pub fn forget_actor(&mut self, id: &str) {
        self.actors.remove(id);
    }

    /// Actors tracked now.
    pub fn tracked_actors(&self) -> usize {
        self.actors.len()
    }

    /// [`Replay::admission`], with the episode's exploration goal where the run draws them from the
    /// replay.
    pub fn admit(&mut self) -> Admission {
        let mut admission = self.admission();
        let stored = self.store.transitions();
        let encoded = stored > 0 && self.store.unencoded_transitions() * 2 <= stored;
        if admission.admitted && self.relabeller.goals_from_replay() && encoded {
            let skew = refreshed(&mut self.skew_pool, &self.store);
            let mut goal = Vec::new();
            self.relabeller
                .extend_with_replay_goal(&self.store, skew, &mut self.rng, &mut goal);
            admission.replay_goal = Some(goal);
        }
        admission
    }

    pub fn admission(&self) -> Admission {
        if let Some(gate) = &self.vae_gate {
            let owed = gate.owed(self.counters.inserted_transitions);
            if owed > gate.max_behind {
                return Admission {
                    replay_goal: None,
                    admitted: false,
                    reason: format!(
                        "the online VAE is {owed} batches behind its schedule (at most {} are let \
                         through)",
                        gate.max_behind
                    ),
                };
            }
        }
        match self.limiter.may_insert(self.task.horizon() as u64) {
            Ok(()) => Admission {
                replay_goal: None,
                admitted: true,
                reason: String::new(),
            },
            Err(reason) => Admission {
                replay_goal: None,
                admitted: false,
                reason: reason.to_string(),
            },
        }
    }

    /// The learner published policy `version`: episodes more than `max_policy_lag` behind it are
    /// stale from now on.
    pub fn learner_published(&mut self, version: u64) {
        self.learner_version = self.learner_version.max(version);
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
        let stored = self.store.transitions();
        let unencoded = self.store.unencoded_transitions();
        if stored > 0 && unencoded * 2 > stored {
            return SampleReply::NotReady {
                reason: format!(
                    "{unencoded} of {stored} stored transitions wait to be encoded by VAE version {}",
                    self.store.served_version()
                ),
                stored_transitions: stored,
            };
        }
        if let Err(not_now) = self.limiter.may_sample(stored, request.batch_size) {
            let reason = not_now.to_string();
            if let NotNow::BatchTooLarge { .. } = not_now {
                return SampleReply::Refused { reason };
            }
            return SampleReply::NotReady {
                reason,
                stored_transitions: stored,
            };
        }
        let skew = refreshed(&mut self.skew_pool, &self.store);
        let mut batch = self.relabeller.sample(
            &self.store,
            skew,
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

    /// The checkpoint header and the stored episodes, shared (taken under the lock, cheaply: encoded
    /// and written outside it, one at a time, so a checkpoint never holds a second copy of the store).
    pub fn snapshot(&self) -> (Header, Vec<Arc<Episode>>) {
        let episodes: Vec<Arc<Episode>> = self.store.episodes().cloned().collect();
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
        let mut store = EpisodeStore::at_version(self.config.capacity, self.store.served_version());
        for e in episodes {
            self.track(
                e.actor.id.clone(),
                (e.actor.epoch, e.episode_index),
                e.policy_version,
            );
            store
                .insert(e)
                .map_err(|reason| checkpoint::CheckpointError::Corrupt {
                    path: dir.join(checkpoint::FILE_NAME),
                    reason: reason.to_string(),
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
    /// The stats record's values; the rates are the service's to add, as it knows the period.
    pub fn stats(&self) -> ReplayStats {
        let c = self.counters();
        let lags: Vec<u64> = self
            .actors
            .values()
            .map(|a| self.learner_version.saturating_sub(a.version))
            .collect();
        let goals: u64 = c.goal_sources.iter().sum();
        let fraction = |n: u64| n as f64 / goals as f64;
        ReplayStats {
            stored_transitions: self.store.transitions(),
            stored_episodes: self.store.episode_count() as u64,
            capacity: self.config.capacity,
            inserted_transitions: c.inserted_transitions,
            inserted_episodes: c.inserted_episodes,
            evicted_transitions: c.evicted_transitions,
            sampled_transitions: c.limiter.samples,
            sampled_batches: c.sampled_batches,
            bad_messages: c.bad_messages,
            stale_episodes: c.stale_episodes,
            learner_version: self.learner_version,
            limiter_diff: self.limiter.diff(),
            inserts_blocked: !self.admission().admitted,
            samples_blocked: self
                .limiter
                .may_sample(self.store.transitions(), self.limiter.max_batch())
                .is_err(),
            inserts_per_s: None,
            samples_per_s: None,
            episode_policy_version_max: self.actors.values().map(|a| a.version).max(),
            policy_lag: (!lags.is_empty()).then(|| PolicyLag {
                min: lags.iter().copied().min().unwrap_or(0),
                max: lags.iter().copied().max().unwrap_or(0),
                // Summed in f64: a version from the network can be near u64::MAX, and a u64 sum of such
                // lags would overflow.
                mean: lags.iter().map(|&l| l as f64).sum::<f64>() / lags.len() as f64,
            }),
            goal_sources: (goals > 0).then(|| GoalSourceFractions {
                rollout: fraction(c.goal_sources[0]),
                prior: fraction(c.goal_sources[1]),
                future: fraction(c.goal_sources[2]),
            }),
            vae: self.vae_stats.map(|v| {
                Box::new(OnlineVaeStats {
                    served_version: self.store.served_version(),
                    unencoded_transitions: self.store.unencoded_transitions(),
                    reencode_remaining: self.store.reencode_remaining(),
                    ..v
                })
            }),
        }
    }
}

/// The skew pool, with the transitions evicted since its last refresh dropped, ready to draw from.
fn refreshed<'a>(pool: &'a mut Option<SkewPool>, store: &EpisodeStore) -> Option<&'a SkewPool> {
    let pool = pool.as_mut()?;
    pool.refresh(store.first_transition());
    Some(pool)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::tests::episode;
    use wsc_config::replay::LimiterConfig;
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

    fn request(batch: u32) -> SampleRequest {
        SampleRequest {
            batch_size: batch,
            kind: SampleKind::Wsc,
            with_images: false,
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
        assert!(matches!(a.sample(&request(32)), SampleReply::Batch(_)));
        let (h, e) = a.snapshot();
        checkpoint::write(dir.path(), &h, &e).unwrap();

        let mut b = Replay::new(task, Method::Wsc, small()).unwrap();
        assert!(b.restore(dir.path()).unwrap());
        assert_eq!(b.counters(), a.counters());
        assert_eq!(b.stored_transitions(), 300);
        // The sampler continues where it was: both draw the same next batch.
        let (SampleReply::Batch(x), SampleReply::Batch(y)) =
            (a.sample(&request(32)), b.sample(&request(32)))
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
    fn a_damaged_checkpoint_is_named_and_the_previous_one_restored() {
        let task = Task::by_name("push1").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let mut a = Replay::new(task, Method::Wsc, small()).unwrap();
        for i in 0..2 {
            a.insert(episode(i, 50));
        }
        let (h, e) = a.snapshot();
        checkpoint::write(dir.path(), &h, &e).unwrap();
        for i in 2..4 {
            a.insert(episode(i, 50));
        }
        let (h, e) = a.snapshot();
        checkpoint::write(dir.path(), &h, &e).unwrap();
        let path = dir.path().join(checkpoint::FILE_NAME);
        let good = std::fs::read(&path).unwrap();

        // One flipped bit in an episode's frames: the checksum finds it; the previous one (100
        // transitions) is restored.
        let mut flipped = good.clone();
        let at = flipped.len() - 1000;
        flipped[at] ^= 0x10;
        std::fs::write(&path, &flipped).unwrap();
        let mut b = Replay::new(task, Method::Wsc, small()).unwrap();
        assert!(b.restore(dir.path()).unwrap());
        assert_eq!(b.stored_transitions(), 100);

        // Torn in the middle (a crash before the rename cannot do this; a disk can).
        std::fs::write(&path, &good[..good.len() / 2]).unwrap();
        let mut c = Replay::new(task, Method::Wsc, small()).unwrap();
        assert!(c.restore(dir.path()).unwrap());
        assert_eq!(c.stored_transitions(), 100);

        // Both damaged: an error naming both, nothing restored.
        std::fs::write(checkpoint::previous_path(dir.path()), b"WSCREPL\x02junk").unwrap();
        let mut d = Replay::new(task, Method::Wsc, small()).unwrap();
        let err = d.restore(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains("replay.ckpt.prev") && err.contains("replay.ckpt"),
            "{err}"
        );
        assert_eq!(d.stored_transitions(), 0);

        // Intact again: the newest is restored.
        std::fs::write(&path, &good).unwrap();
        let mut f = Replay::new(task, Method::Wsc, small()).unwrap();
        assert!(f.restore(dir.path()).unwrap());
        assert_eq!(f.stored_transitions(), 200);
    }

    #[test]
    fn shapes_come_from_the_task_not_from_the_first_episode() {
        let task = Task::by_name("push1").unwrap();
        let mut r = Replay::new(task, Method::Wsc, small()).unwrap();
        let mut wide = episode(0, 50);
        wide.action_dim = 3;
        let mut many = episode(1, 50);
        many.factor_dim = 5;
        let long = episode(2, 51);
        for (e, says) in [
            (wide, "actions of 3 numbers; push1 has 2"),
            (many, "5 factors; push1 has 4"),
            (long, "51 steps; push1 episodes have at most 50"),
        ] {
            match r.insert(e) {
                Insert::Refused(reason) => assert!(reason.contains(says), "{reason}"),
                other => panic!("{says}: {other:?}"),
            }
        }
        assert_eq!(r.stored_transitions(), 0);
        assert!(matches!(r.insert(episode(3, 50)), Insert::Stored { .. }));

        // With the run's VAE named, its latent size too (the test episodes have 3).
        let mut named = Replay::new(task, Method::Wsc, small()).unwrap();
        named.expect_latent_dim(16);
        match named.insert(episode(0, 50)) {
            Insert::Refused(reason) => assert!(
                reason.contains("latents of 3 numbers; this run's VAE has 16"),
                "{reason}"
            ),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn actors_are_forgotten_when_they_go_and_never_more_than_the_cap_are_kept() {
        let task = Task::by_name("push1").unwrap();
        let mut r = Replay::new(task, Method::Wsc, small()).unwrap();
        for i in 0..=MAX_TRACKED_ACTORS as u64 {
            let mut e = episode(i, 1);
            e.actor.id = format!("a{i}");
            assert!(matches!(r.insert(e), Insert::Stored { .. }));
        }
        assert_eq!(r.tracked_actors(), MAX_TRACKED_ACTORS);
        // The first one, seen least recently, was forgotten: its next episode is new to the replay.
        r.forget_actor("a5");
        assert_eq!(r.tracked_actors(), MAX_TRACKED_ACTORS - 1);
        let mut again = episode(9, 1);
        again.actor.id = "a5".into();
        assert!(matches!(r.insert(again.clone()), Insert::Stored { .. }));
        assert!(
            matches!(r.insert(again), Insert::Refused(_)),
            "a replay of it is still refused"
        );
    }

    #[test]
    fn stale_foreign_and_early_requests() {
        let task = Task::by_name("push1").unwrap();
        let mut config = small();
        config.max_policy_lag = 10;
        let mut r = Replay::new(task, Method::Wsc, config).unwrap();
        let SampleReply::NotReady { reason, .. } = r.sample(&request(16)) else {
            panic!("nothing is stored yet");
        };
        assert!(reason.contains("warming up"), "{reason}");
        r.learner_published(100);
        r.learner_published(40);
        // The learner is at version 100 (an older publication arriving late changes nothing); an
        // episode from policy 5 is 95 behind.
        let mut old = episode(0, 50);
        old.policy_version = 5;
        assert_eq!(r.insert(old), Insert::Stale { lag: 95 });
        let mut foreign = episode(1, 50);
        foreign.task = "door".into();
        assert!(matches!(r.insert(foreign), Insert::Refused(_)));
        assert_eq!(r.counters().stale_episodes, 1);
        assert_eq!(r.counters().bad_messages, 1);
        assert!(matches!(
            r.sample(&request(65)),
            SampleReply::Refused { .. }
        ));
        let mut rig_request = request(16);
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
    fn duplicated_and_replayed_episodes_are_dropped() {
        let task = Task::by_name("push1").unwrap();
        let mut r = Replay::new(task, Method::Wsc, small()).unwrap();
        let first = episode(3, 50);
        assert!(matches!(r.insert(first.clone()), Insert::Stored { .. }));
        let mut older = episode(2, 50);
        older.actor = first.actor.clone();
        for again in [first.clone(), older] {
            let Insert::Refused(reason) = r.insert(again) else {
                panic!("a duplicate must be refused");
            };
            assert!(reason.contains("duplicated or replayed"), "{reason}");
        }
        assert_eq!(r.counters().bad_messages, 2);
        assert_eq!(r.stored_transitions(), 50, "nothing stored twice");
        // The next episode, and a restarted actor's first (a new epoch counts from zero), are stored.
        let mut next = episode(4, 50);
        next.actor = first.actor.clone();
        assert!(matches!(r.insert(next), Insert::Stored { .. }));
        let mut restarted = episode(0, 50);
        restarted.actor.epoch = first.actor.epoch + 1;
        assert!(matches!(r.insert(restarted), Insert::Stored { .. }));
    }

    #[test]
    fn stats_survive_versions_near_the_top_of_u64() {
        let task = Task::by_name("push1").unwrap();
        let mut r = Replay::new(task, Method::Wsc, small()).unwrap();
        for (actor, version) in [("a", 0), ("b", 1)] {
            let mut e = episode(version, 50);
            e.actor.id = actor.into();
            e.policy_version = version;
            assert!(matches!(r.insert(e), Insert::Stored { .. }));
        }
        r.learner_published(u64::MAX);
        let lag = r.stats().policy_lag.expect("two actors");
        assert_eq!((lag.min, lag.max), (u64::MAX - 1, u64::MAX));
        assert!(lag.mean > 1.8e19, "{}", lag.mean);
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
