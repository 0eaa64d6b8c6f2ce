//! The observation VAE trained online (reference section 4.4), on a thread of the replay server,
//! beside the images it trains on: a training batch never crosses the network, and re-encoding the
//! store with a new version reads the frames where they lie.
//!
//! One thread does all of it, in this order of priority:
//! 1. encode what the store lacks: episodes that arrived encoded by an old version (at the served
//!    version), then, while a new version is being filled in, every episode at that version;
//! 2. serve the new version once every episode has it ([`crate::store::EpisodeStore::try_swap`]),
//!    broadcast its weights to the actors and checkpoint it;
//! 3. for Skew-Fit, once its skew has started: score a subset of the store with the served version
//!    (log p(x) of each next image), and then every transition stored since, into the pool its
//!    training images and replay goals are drawn from ([`crate::skew_pool`]);
//! 4. train the batches the schedule owes (rlkit's `custom_schedule` / `custom_schedule_2`, counted in
//!    epochs of inserted env steps after the warm-up), in short chunks so new episodes are encoded
//!    between them; when nothing more is owed the round ends and its weights become the next version.
//!
//! The sampler's lock is held only to take jobs, fill results and copy training frames, so no SAC
//! batch waits for the VAE.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use wsc_config::vae::{epochs_completed, OnlineVaeConfig, VaeSchedule};
use wsc_models::online_vae::{FrozenVae, OnlineVae, OnlineVaeError};
use wsc_node::shutdown::Shutdown;
use wsc_proto::messages::Weights;
use wsc_proto::messages::IMAGE_BYTES;
use wsc_proto::stats::{OnlineVaeStats, VaeRound};

use crate::replay::Replay;
use crate::service::lock;
use crate::skew_pool::SkewPool;

/// Where the online VAE's checkpoint lives in the replay's state folder. It is a VAE folder like
/// `wsc vae`'s (so `wsc eval` and actors load it as such) plus the optimiser and the counters.
pub const DIR_NAME: &str = "online-vae";

#[derive(Debug, thiserror::Error)]
pub enum OnlineError {
    #[error("the online VAE: {0}")]
    Vae(#[from] OnlineVaeError),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("Skew-Fit's pool: {0}")]
    Skew(#[from] crate::skew::SkewError),
    #[error("the store asks for latents of VAE version {asked}, but this thread holds {served} (served) and {trained} (trained)")]
    Version {
        asked: u64,
        served: u64,
        trained: u64,
    },
}

/// Training batches between looks at the store for new episodes to encode.
const CHUNK: u64 = 10;
/// Images scored between looks at the store.
const SCORE_CHUNK: usize = 256;
const IDLE: Duration = Duration::from_millis(200);
/// How often the thread refreshes its numbers in the replay's stats.
const STATS_EVERY: Duration = Duration::from_secs(1);

/// Skew-Fit's weighting of the replay images (`[skewfit]`, with the family's power resolved).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkewSettings {
    pub alpha: f64,
    /// Images are weighted once more than this many epochs are done (rlkit's `start_skew_epoch`).
    pub start_epoch: u64,
    /// Latent draws per image in the density estimate.
    pub samples: u32,
    /// Stored transitions scored with each version; 0: all of them.
    pub pool: u64,
    /// p(x | z) in the density estimate.
    pub likelihood: wsc_config::baselines::Likelihood,
}

/// The scoring half of the thread, for Skew-Fit.
struct Scoring {
    settings: SkewSettings,
    /// The pool being scored with the served version, to replace the replay's when whole.
    pending: Option<PendingPool>,
    /// Images and seconds of scoring since the last pool was installed, and the rate then.
    work: (u64, f64),
    frames_per_s: Option<f64>,
}

struct PendingPool {
    version: u64,
    /// Sorted running indices, and the scores of the first ones (`None`: evicted before scored).
    transitions: Vec<u64>,
    scores: Vec<Option<f64>>,
    scored_until: u64,
}

pub struct OnlineTraining {
    trainer: OnlineVae,
    served: FrozenVae,
    schedule: VaeSchedule,
    warmup_env_steps: u64,
    epoch_env_steps: u64,
    batch_size: usize,
    rng: ChaCha8Rng,
    checkpoint_dir: PathBuf,
    round: RoundSums,
    /// The batch count at which the round in progress ends: what the schedule owed when it began.
    round_ends_at: Option<u64>,
    last_round: Option<VaeRound>,
    encoded_frames: u64,
    /// Frames and seconds of the re-encoding in progress, for its rate.
    reencode: (u64, f64),
    encode_frames_per_s: Option<f64>,
    /// Set when training failed (a diverged loss): the last good version stays served.
    stopped: bool,
    skew: Option<Scoring>,
}

#[derive(Debug, Default)]
struct RoundSums {
    batches: u64,
    loss: f64,
    reconstruction: f64,
    kl: f64,
    /// The factor head's error and the batches that had it.
    factor_mse: f64,
    predicted: u64,
    started: Option<Instant>,
}

impl OnlineTraining {
    /// The phase-1 VAE in `pretrained` as version 0, or the checkpoint in `state_dir` when there is
    /// one (then training resumes from its batch count and version).
    pub fn start(
        pretrained: &Path,
        state_dir: &Path,
        config: &OnlineVaeConfig,
        schedule: VaeSchedule,
        warmup_env_steps: u64,
        seed: u64,
    ) -> Result<Self, OnlineError> {
        let beta = match config.beta {
            Some(beta) => beta,
            None => {
                wsc_models::vae::read_info(pretrained)
                    .map_err(OnlineVaeError::from)?
                    .config
                    .beta
            }
        };
        let mut trainer = OnlineVae::from_pretrained(pretrained, config.lr, beta)?;
        let checkpoint_dir = state_dir.join(DIR_NAME);
        let restored = readable(&checkpoint_dir).or_else(|| readable(&previous(&checkpoint_dir)));
        if let Some(dir) = &restored {
            trainer.load(dir)?;
            tracing::info!(
                version = trainer.version(),
                batches = trainer.batches(),
                "online VAE restored from {}",
                dir.display()
            );
        }
        let served = trainer.frozen()?;
        let training = Self {
            trainer,
            served,
            schedule,
            warmup_env_steps,
            epoch_env_steps: config.epoch_env_steps,
            batch_size: config.batch_size as usize,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x0076_6165),
            checkpoint_dir,
            round: RoundSums::default(),
            round_ends_at: None,
            last_round: None,
            encoded_frames: 0,
            reencode: (0, 0.0),
            encode_frames_per_s: None,
            stopped: false,
            skew: None,
        };
        if restored.is_none() {
            // Version 0 on disk from the start, so evaluation always finds the VAE the run serves.
            training.checkpoint()?;
        }
        tracing::info!(
            schedule = schedule.name(),
            beta,
            lr = config.lr,
            batch = config.batch_size,
            epoch_env_steps = config.epoch_env_steps,
            threads = wsc_models::openmp::intra_op_threads(),
            openmp_wait = %wsc_models::openmp::wait_policy(),
            "training the observation VAE online"
        );
        Ok(training)
    }

    /// Weights the replay images as Skew-Fit does once its skew starts.
    pub fn skew_images(&mut self, settings: SkewSettings) {
        self.skew = Some(Scoring {
            settings,
            pending: None,
            work: (0, 0.0),
            frames_per_s: None,
        });
    }

    pub fn served_version(&self) -> u64 {
        self.served.version()
    }

    /// The admission gate for this VAE: inserts wait while it owes more than `max_behind` batches.
    pub fn gate(&self, max_behind: u64) -> crate::replay::VaeGate {
        crate::replay::VaeGate {
            schedule: self.schedule,
            warmup_env_steps: self.warmup_env_steps,
            epoch_env_steps: self.epoch_env_steps,
            max_behind,
            trained: self.trainer.batches(),
        }
    }

    /// The factors the VAE's head predicts (SkewFit+pred); `None` without a head.
    pub fn predicted_factors(&self) -> Option<&[String]> {
        self.trainer.predicted_factors()
    }

    pub fn latents(&self) -> usize {
        self.served.latents()
    }

    /// The served version's weights, for the actors.
    pub fn served_weights(&self) -> Result<Weights, OnlineError> {
        Ok(self.served.weights()?)
    }

    /// Runs until `shutdown`. `publish` gets each newly served version's weights.
    pub fn run(
        &mut self,
        replay: &Mutex<Replay>,
        shutdown: &Shutdown,
        mut publish: impl FnMut(&Weights),
    ) {
        // At once: actors that hold a version this server lost in a crash go back to the served one.
        match self.served.weights() {
            Ok(w) => publish(&w),
            Err(e) => tracing::warn!("could not publish the served VAE: {e}"),
        }
        let mut errors = wsc_node::log_limit::LogLimit::new("online VAE errors");
        let mut stats_at = Instant::now();
        let mut stats_versions = None;
        while !shutdown.requested() {
            let mut idle = false;
            match self.step(replay, &mut publish) {
                Ok(true) => {}
                Ok(false) => idle = true,
                Err(e) => {
                    // Training stops; encoding for the served version goes on, so no stored
                    // episode is left unsampled.
                    errors.warn(format_args!(
                        "{e}; the online VAE stops training and version {} stays served",
                        self.served.version()
                    ));
                    self.stopped = true;
                    idle = true;
                }
            }
            // At once when a version was served or trained, so no record pairs a new served version
            // with the batch count of the one before.
            let versions = Some((self.served.version(), self.trainer.version()));
            if idle || versions != stats_versions || stats_at.elapsed() >= STATS_EVERY {
                stats_at = Instant::now();
                stats_versions = versions;
                // Computed before the lock is taken: `stats` takes it itself.
                let stats = self.stats(replay);
                let mut r = lock(replay);
                r.set_vae_stats(stats);
                r.set_vae_trained(self.trainer.batches(), self.stopped);
            }
            if idle {
                shutdown.sleep(IDLE);
            }
        }
    }

    /// One piece of work; `false` when there was none.
    pub fn step(
        &mut self,
        replay: &Mutex<Replay>,
        publish: &mut impl FnMut(&Weights),
    ) -> Result<bool, OnlineError> {
        let job = lock(replay).store().next_job();
        if let Some(job) = job {
            let started = Instant::now();
            // The store asks only for the served version or the one this thread made next.
            let latents = if job.version == self.served.version() {
                self.served.encode(&job.episode.frames)?
            } else if job.version == self.trainer.version() {
                self.trainer.encode(&job.episode.frames)?
            } else {
                return Err(OnlineError::Version {
                    asked: job.version,
                    served: self.served.version(),
                    trained: self.trainer.version(),
                });
            };
            let frames = job.episode.steps as u64 + 1;
            self.encoded_frames += frames;
            self.reencode.0 += frames;
            self.reencode.1 += started.elapsed().as_secs_f64();
            lock(replay)
                .store_mut()
                .fill(job.start, job.version, latents);
            return Ok(true);
        }
        if lock(replay).store_mut().try_swap() {
            self.served = self.trainer.frozen()?;
            if self.reencode.1 > 0.0 {
                self.encode_frames_per_s = Some(self.reencode.0 as f64 / self.reencode.1);
            }
            self.reencode = (0, 0.0);
            publish(&self.served.weights()?);
            self.checkpoint()?;
            tracing::info!(
                version = self.served.version(),
                batches = self.trainer.batches(),
                frames_per_s = self.encode_frames_per_s,
                "serving a new observation VAE version"
            );
            return Ok(true);
        }
        if self.score(replay)? {
            return Ok(true);
        }
        if self.stopped {
            return Ok(false);
        }
        let ends_at = match self.round_ends_at {
            Some(at) => at,
            None => {
                let owed = self.owed(replay);
                if owed == 0 {
                    return Ok(false);
                }
                let at = self.trainer.batches() + owed;
                self.round_ends_at = Some(at);
                self.round.started = Some(Instant::now());
                at
            }
        };
        for _ in 0..ends_at.saturating_sub(self.trainer.batches()).min(CHUNK) {
            let frames = lock(replay).vae_training_frames(self.batch_size, &mut self.rng);
            let step = self.trainer.train_batch(&frames)?;
            self.round.batches += 1;
            self.round.loss += step.loss;
            self.round.reconstruction += step.reconstruction;
            self.round.kl += step.kl;
            if let Some(mse) = step.prediction {
                self.round.factor_mse += mse;
                self.round.predicted += 1;
            }
        }
        lock(replay).set_vae_trained(self.trainer.batches(), false);
        if self.trainer.batches() >= ends_at {
            self.round_ends_at = None;
            let version = self.trainer.finish_round();
            let sums = std::mem::take(&mut self.round);
            let n = sums.batches.max(1) as f64;
            self.last_round = Some(VaeRound {
                batches: sums.batches,
                loss: sums.loss / n,
                reconstruction: sums.reconstruction / n,
                kl: sums.kl / n,
                factor_mse: (sums.predicted > 0).then(|| sums.factor_mse / sums.predicted as f64),
                seconds: sums.started.map_or(0.0, |t| t.elapsed().as_secs_f64()),
            });
            lock(replay).store_mut().begin_next(version);
            tracing::info!(
                version,
                batches = sums.batches,
                loss = sums.loss / n,
                kl = sums.kl / n,
                factor_mse = self.last_round.and_then(|r| r.factor_mse),
                "online VAE round done; re-encoding the store with it"
            );
        }
        Ok(true)
    }

    /// One chunk of Skew-Fit's scoring, once its skew has started: a new pool for a newly served
    /// version, else the transitions stored since the pool was scored. `false` when there was none.
    fn score(&mut self, replay: &Mutex<Replay>) -> Result<bool, OnlineError> {
        let Some(scoring) = &mut self.skew else {
            return Ok(false);
        };
        let settings = scoring.settings;
        let (inserted, first, end, pool) = {
            let r = lock(replay);
            let pool = r.skew_pool().map(|p| (p.version(), p.scored_until()));
            let store = r.store();
            let c = r.counters();
            (
                c.inserted_transitions,
                store.first_transition(),
                store.end_transition(),
                pool,
            )
        };
        let epochs = epochs_completed(inserted, self.warmup_env_steps, self.epoch_env_steps);
        if epochs <= settings.start_epoch || end == first {
            return Ok(false);
        }
        let served = self.served.version();
        if scoring
            .pending
            .as_ref()
            .is_some_and(|p| p.version != served)
        {
            // A newer version came while scoring: its pool replaces this one.
            scoring.pending = None;
        }
        if scoring.pending.is_none() && pool.is_none_or(|(version, _)| version != served) {
            let stored = (end - first) as usize;
            let size = match settings.pool {
                0 => stored,
                cap => stored.min(cap as usize),
            };
            let mut transitions: Vec<u64> = rand::seq::index::sample(&mut self.rng, stored, size)
                .into_iter()
                .map(|i| first + i as u64)
                .collect();
            transitions.sort_unstable();
            scoring.pending = Some(PendingPool {
                version: served,
                scores: Vec::with_capacity(size),
                transitions,
                scored_until: end,
            });
        }
        let started = Instant::now();
        let (chunk, frames) = {
            let r = lock(replay);
            let store = r.store();
            let chunk: Vec<u64> = match &scoring.pending {
                Some(p) => p.transitions[p.scores.len()..]
                    .iter()
                    .take(SCORE_CHUNK)
                    .copied()
                    .collect(),
                None => {
                    let from = pool.map_or(first, |(_, until)| until).max(first);
                    (from..end).take(SCORE_CHUNK).collect()
                }
            };
            let mut frames = Vec::with_capacity(chunk.len() * IMAGE_BYTES);
            let present: Vec<bool> = chunk
                .iter()
                .map(|&g| match store.next_frame(g) {
                    Some(frame) => {
                        frames.extend_from_slice(frame);
                        true
                    }
                    None => false,
                })
                .collect();
            (chunk.into_iter().zip(present).collect::<Vec<_>>(), frames)
        };
        if chunk.is_empty() {
            return Ok(false);
        }
        let log_p = if frames.is_empty() {
            Vec::new()
        } else {
            self.served
                .log_densities(&frames, i64::from(settings.samples), settings.likelihood)?
        };
        scoring.work.0 += log_p.len() as u64;
        scoring.work.1 += started.elapsed().as_secs_f64();
        let mut scores = log_p.into_iter();
        let scored: Vec<(u64, Option<f64>)> = chunk
            .into_iter()
            .map(|(g, present)| (g, if present { scores.next() } else { None }))
            .collect();
        let mut r = lock(replay);
        match &mut scoring.pending {
            Some(pending) => {
                pending.scores.extend(scored.iter().map(|&(_, s)| s));
                if pending.scores.len() == pending.transitions.len() {
                    let pending = scoring.pending.take().expect("pending");
                    let (transitions, scores): (Vec<u64>, Vec<f64>) = pending
                        .transitions
                        .into_iter()
                        .zip(pending.scores)
                        .filter_map(|(g, s)| Some((g, s?)))
                        .unzip();
                    let size = transitions.len();
                    let mut pool = SkewPool::new(
                        settings.alpha,
                        pending.version,
                        transitions,
                        scores,
                        pending.scored_until,
                    )?;
                    // Nothing below the pool's first transition is evicted yet: this only builds
                    // the distribution, so that the log line carries its entropy.
                    pool.refresh(0);
                    let skew = pool.stats(None);
                    r.install_skew_pool(pool);
                    if scoring.work.1 > 0.0 {
                        scoring.frames_per_s = Some(scoring.work.0 as f64 / scoring.work.1);
                    }
                    scoring.work = (0, 0.0);
                    tracing::info!(
                        version = pending.version,
                        transitions = size,
                        frames_per_s = scoring.frames_per_s,
                        entropy_nats = skew.map(|s| s.entropy),
                        normalized_entropy = skew.map(|s| s.normalized_entropy),
                        max_probability = skew.map(|s| s.max_probability),
                        "Skew-Fit's pool scored"
                    );
                }
            }
            None => {
                let until = scored.last().map_or(end, |&(g, _)| g + 1);
                let (transitions, scores): (Vec<u64>, Vec<f64>) = scored
                    .into_iter()
                    .filter_map(|(g, s)| Some((g, s?)))
                    .unzip();
                if let Some(pool) = r.skew_pool_mut() {
                    pool.extend(&transitions, &scores, until);
                }
            }
        }
        Ok(true)
    }

    /// Batches the schedule owes by now (none while nothing is stored to train on).
    fn owed(&self, replay: &Mutex<Replay>) -> u64 {
        let r = lock(replay);
        if r.stored_transitions() == 0 {
            return 0;
        }
        self.gate(0).owed(r.counters().inserted_transitions)
    }

    fn stats(&self, replay: &Mutex<Replay>) -> OnlineVaeStats {
        let owed = self.owed(replay);
        let r = lock(replay);
        OnlineVaeStats {
            served_version: r.store().served_version(),
            newest_version: self.trainer.version(),
            trained_batches: self.trainer.batches(),
            owed_batches: if self.stopped { 0 } else { owed },
            last_round: self.last_round,
            unencoded_transitions: r.store().unencoded_transitions(),
            reencode_remaining: r.store().reencode_remaining(),
            encoded_frames: self.encoded_frames,
            encode_frames_per_s: self.encode_frames_per_s,
            skew: r
                .skew_pool()
                .and_then(|p| p.stats(self.skew.as_ref().and_then(|s| s.frames_per_s))),
        }
    }

    /// Writes the served version (which is the trainer's at a swap) into a fresh folder and puts it
    /// in place of the previous checkpoint, which is kept as `online-vae.prev`.
    fn checkpoint(&self) -> Result<(), OnlineError> {
        let dir = &self.checkpoint_dir;
        let staging = dir.with_extension("tmp");
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| OnlineError::Io { path, source }
        };
        let _ = std::fs::remove_dir_all(&staging);
        std::fs::create_dir_all(&staging).map_err(io(&staging))?;
        // Called at a swap (and at the start), when the trainer's weights are the served ones.
        self.trainer.save(&staging)?;
        let prev = previous(dir);
        if dir.exists() {
            let _ = std::fs::remove_dir_all(&prev);
            std::fs::rename(dir, &prev).map_err(io(dir))?;
        }
        std::fs::rename(&staging, dir).map_err(io(dir))?;
        Ok(())
    }
}

fn previous(dir: &Path) -> PathBuf {
    dir.with_extension("prev")
}

/// `dir` when it holds a whole checkpoint.
fn readable(dir: &Path) -> Option<PathBuf> {
    let whole = [
        "model.json",
        wsc_models::online_vae::WEIGHTS_FILE,
        wsc_models::online_vae::ADAM_FILE,
    ]
    .iter()
    .all(|f| dir.join(f).is_file());
    whole.then(|| dir.to_path_buf())
}

/// The family as the baselines' settings tell them apart.
pub fn scene_family(task: &wsc_tasks::Task) -> wsc_config::baselines::SceneFamily {
    use wsc_config::baselines::SceneFamily;
    match task.family {
        wsc_tasks::Family::Push { .. } => SceneFamily::Push,
        wsc_tasks::Family::Pickup => SceneFamily::Pickup,
        wsc_tasks::Family::Door => SceneFamily::Door,
    }
}

/// The reference's schedule for a task's scene family: Push `custom_schedule_2`, Pickup and Door
/// `custom_schedule` (reference section 4.4).
pub fn family_schedule(task: &wsc_tasks::Task) -> VaeSchedule {
    match task.family {
        wsc_tasks::Family::Push { .. } => VaeSchedule::CustomSchedule2,
        _ => VaeSchedule::CustomSchedule,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::tests::episode;
    use wsc_config::replay::{LimiterConfig, ReplayConfig};
    use wsc_models::vae::VaeConfig;
    use wsc_node::method::Method;
    use wsc_proto::messages::{SampleKind, SampleReply, SampleRequest};

    /// A phase-1 VAE of 3 latents (the test episodes' size), barely trained.
    fn pretrained(dir: &Path) {
        let images: Vec<u8> = (0..8 * IMAGE_BYTES).map(|i| (i % 251) as u8).collect();
        let config = VaeConfig {
            latents: 3,
            beta: 1.0,
            batch: 4,
            epochs: 1,
            batches_per_epoch: 1,
            test_fraction: 0.0,
            ..Default::default()
        };
        wsc_models::vae::train(&config, &images, None, tch::Device::Cpu, dir, |_| {}).unwrap();
    }

    /// A temporary folder holding a phase-1 VAE, from which each test starts its online training.
    struct Phase1 {
        dir: tempfile::TempDir,
    }

    impl Phase1 {
        fn new() -> Self {
            let dir = tempfile::tempdir().unwrap();
            pretrained(&dir.path().join("phase1"));
            Self { dir }
        }

        /// Online training from the phase-1 VAE, its checkpoints in `state`, after `warmup` env steps.
        fn start(
            &self,
            state: &Path,
            config: &OnlineVaeConfig,
            schedule: VaeSchedule,
            warmup: u64,
        ) -> OnlineTraining {
            std::fs::create_dir_all(state).unwrap();
            let phase1 = self.dir.path().join("phase1");
            OnlineTraining::start(&phase1, state, config, schedule, warmup, 0).unwrap()
        }
    }

    /// Epochs of 10 env steps and batches of 4, so a test reaches versions in a few steps.
    fn short_epochs() -> OnlineVaeConfig {
        OnlineVaeConfig {
            epoch_env_steps: 10,
            batch_size: 4,
            ..Default::default()
        }
    }

    fn replay() -> Mutex<Replay> {
        let task = wsc_tasks::Task::by_name("push1").unwrap();
        let config = ReplayConfig {
            capacity: 1000,
            limiter: LimiterConfig {
                samples_per_insert: 1000.0,
                min_size: 20,
                tolerance_steps: 1e9,
                max_batch: 64,
            },
            ..Default::default()
        };
        Mutex::new(Replay::new(task, Method::Wsc, config).unwrap())
    }

    #[test]
    fn a_round_trains_what_is_owed_and_every_latent_is_then_the_new_versions() {
        let phase1 = Phase1::new();
        let state = phase1.dir.path().join("state");
        let config = short_epochs();
        let replay = replay();
        let mut online = phase1.start(&state, &config, VaeSchedule::CustomSchedule2, 20);
        let gate = online.gate(500);
        lock(&replay).train_vae_online(online.served_version(), gate);
        // 30 transitions: the warm-up (20) and one epoch of 10, so version 1 is 1000 batches.
        for i in 0..3 {
            assert!(matches!(
                lock(&replay).insert(episode(i, 10)),
                crate::replay::Insert::Stored { .. }
            ));
        }
        // 1000 batches owed, 500 let through: actors wait for the VAE as the reference's loop does.
        let admission = lock(&replay).admission();
        assert!(
            !admission.admitted && admission.reason.contains("1000 batches behind"),
            "{admission:?}"
        );
        let mut published = Vec::new();
        let mut steps = 0;
        while published.is_empty() {
            assert!(online
                .step(&replay, &mut |w: &Weights| published.push(w.version))
                .unwrap());
            steps += 1;
            assert!(steps < 200, "no version after {steps} steps");
        }
        assert_eq!(published, [1]);
        assert_eq!(online.trainer.batches(), 1000);
        assert_eq!(online.served_version(), 1);
        // Nothing more is owed until the next epoch.
        assert!(!online.step(&replay, &mut |_: &Weights| {}).unwrap());
        assert!(lock(&replay).admission().admitted);

        // Every stored episode's served latents are version 1's encoding of its frames, and a batch
        // says so.
        let r = lock(&replay);
        for k in 0..30 {
            let at = r.store().locate(k).unwrap();
            let want = online.served.encode(&at.episode.frames).unwrap();
            assert_eq!(at.latents, &want[..], "transition {k}");
            assert_ne!(at.latents, &at.episode.observation_latents[..]);
        }
        drop(r);
        let reply = lock(&replay).sample(&SampleRequest {
            batch_size: 8,
            kind: SampleKind::Wsc,
            with_images: false,
        });
        let SampleReply::Batch(batch) = reply else {
            panic!("{reply:?}")
        };
        assert_eq!((batch.vae_version, batch.vae_newest), (1, 1));

        // A restart goes on from version 1 and its 1000 batches, with the same weights.
        let again = phase1.start(&state, &config, VaeSchedule::CustomSchedule2, 20);
        assert_eq!((again.served_version(), again.trainer.batches()), (1, 1000));
        let frames = &lock(&replay)
            .store()
            .episodes()
            .next()
            .unwrap()
            .frames
            .clone();
        assert_eq!(
            again.served.encode(frames).unwrap(),
            online.served.encode(frames).unwrap()
        );
        // And the checkpoint is a VAE folder `wsc eval` loads.
        wsc_models::vae::load(&state.join(DIR_NAME)).unwrap();
    }

    #[test]
    fn skewfit_scores_a_pool_with_the_served_version_then_each_new_transition() {
        let phase1 = Phase1::new();
        let replay = replay();
        let mut online = phase1.start(
            phase1.dir.path(),
            &short_epochs(),
            VaeSchedule::CustomSchedule2,
            20,
        );
        online.skew_images(SkewSettings {
            alpha: -1.0,
            start_epoch: 0,
            samples: 2,
            pool: 20,
            likelihood: wsc_config::baselines::Likelihood::Gaussian,
        });
        lock(&replay).train_vae_online(online.served_version(), online.gate(u64::MAX));
        // The warm-up (20) and one epoch (10): the skew starts, and version 1 is 1000 batches.
        for i in 0..3 {
            lock(&replay).insert(episode(i, 10));
        }
        let mut published = Vec::new();
        for _ in 0..400 {
            online
                .step(&replay, &mut |w: &Weights| published.push(w.version))
                .unwrap();
            let r = lock(&replay);
            if r.skew_pool().is_some_and(|p| p.version() == 1) {
                break;
            }
        }
        let (len, version, until) = {
            let r = lock(&replay);
            let pool = r.skew_pool().expect("a pool once the skew started");
            (pool.len(), pool.version(), pool.scored_until())
        };
        assert_eq!(
            (len, version, until),
            (20, 1, 30),
            "a subset of 20 of 30, by version 1"
        );
        assert_eq!(published, [1]);
        // A new episode's transitions are scored on arrival, by the served version.
        lock(&replay).insert(episode(3, 10));
        for _ in 0..5 {
            online.step(&replay, &mut |_: &Weights| {}).unwrap();
        }
        let mut r = lock(&replay);
        let pool = r.skew_pool_mut().unwrap();
        assert_eq!((pool.len(), pool.scored_until()), (30, 40));
        pool.refresh(0);
        let stats = pool.stats(Some(1.0)).unwrap();
        assert!(stats.normalized_entropy > 0.0 && stats.normalized_entropy <= 1.0 + 1e-12);
        assert!(stats.log_density_min.is_finite() && stats.log_density_max.is_finite());
        assert_eq!(stats.dropped_scores, 0);
        // The VAE's training images now come from the pool.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(r.vae_training_frames(16, &mut rng).len(), 16 * IMAGE_BYTES);
        drop(r);
        assert!(online.stats(&replay).skew.is_some());
    }

    #[test]
    fn episodes_of_another_version_are_held_back_until_encoded() {
        let phase1 = Phase1::new();
        let replay = replay();
        let mut online = phase1.start(
            phase1.dir.path(),
            &OnlineVaeConfig::default(),
            VaeSchedule::CustomSchedule,
            1_000_000,
        );
        let gate = online.gate(u64::MAX);
        lock(&replay).train_vae_online(online.served_version(), gate);
        // Encoded by a version this server does not serve (an actor that kept one a crash lost).
        for i in 0..3 {
            let mut e = episode(i, 10);
            e.vae_version = 2;
            lock(&replay).insert(e);
        }
        let request = SampleRequest {
            batch_size: 8,
            kind: SampleKind::Wsc,
            with_images: false,
        };
        let reply = lock(&replay).sample(&request);
        assert!(
            matches!(&reply, SampleReply::NotReady { reason, .. } if reason.contains("VAE version 0")),
            "{reply:?}"
        );
        for _ in 0..3 {
            assert!(online.step(&replay, &mut |_: &Weights| {}).unwrap());
        }
        assert_eq!(lock(&replay).store().unencoded_transitions(), 0);
        let reply = lock(&replay).sample(&request);
        let SampleReply::Batch(batch) = reply else {
            panic!("{reply:?}")
        };
        assert_eq!(batch.vae_version, 0);
        // Nothing is owed before the warm-up ends.
        assert!(!online.step(&replay, &mut |_: &Weights| {}).unwrap());
    }
}
