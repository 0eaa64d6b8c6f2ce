//! The replay service: the [`Replay`] state on the network, and [`serve`], the whole service, which
//! `wsc-replay` calls with the options its flags build.
//!
//! Three receiving threads share the state behind one mutex: episodes (subscriber), sample requests
//! (queryable) and admission requests (queryable). Each decodes outside the lock, so a malformed or
//! oversized message costs the others nothing; it is counted, logged and dropped. The main thread
//! publishes stats and writes checkpoints, periodically and on SIGTERM.

use std::path::Path;
use std::sync::{Mutex, MutexGuard};
use std::thread;
use std::time::{Duration, Instant};

use anyhow::Context;
use wsc_node::declare::declared;
use wsc_node::log_limit::LogLimit;
use wsc_node::method::Method;
use wsc_node::network::Mode;
use wsc_node::periodic::PeriodicCheckpoint;
use wsc_node::shutdown::Shutdown;
use wsc_node::stats::StatsPublisher;
use wsc_proto::messages::{Episode, SampleReply, SampleRequest, Weights};
use wsc_proto::stats::RoleStats;
use wsc_proto::topics::{ProcessKey, Role, Topics};
use wsc_proto::WireMessage;
use wsc_tasks::Task;
use zenoh::{Session, Wait};

use crate::checkpoint::{self, Counters};
use crate::config::ReplayOptions;
use crate::online::{self, OnlineTraining};
use crate::replay::{Insert, Replay};

pub(crate) fn lock(replay: &Mutex<Replay>) -> MutexGuard<'_, Replay> {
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

/// Runs the replay server until `shutdown`: restores its checkpoint when there is one, serves, and
/// writes a final checkpoint.
pub fn serve(options: &ReplayOptions, shutdown: &Shutdown) -> anyhow::Result<()> {
    let task = Task::by_name(&options.task)?;
    let topics = Topics::new(&options.run)?;
    let mut replay = Replay::new(task, options.method, options.replay.clone())?;
    if options.method == Method::SkewFitDr {
        let alpha = options.skewfit_dr.vae_reward_weight(task.name);
        tracing::info!(
            alpha,
            "SkewFit+DR: reward -||e_I(s') - g_I|| - alpha ||z(s') - z_g||, goals from the replay"
        );
        replay.set_vae_reward_weight(alpha as f32);
    }
    match options.latent_dim {
        Some(latents) => replay.expect_latent_dim(latents),
        None => tracing::warn!(
            "no --latent-dim: episodes' observation latent size is not checked against the run's VAE"
        ),
    }
    tracing::info!(method = %options.method, task = task.name, "relabelling goals for");
    let dir = &options.state_dir;
    let online = match &options.online_vae {
        Some(vae) => {
            let Some(pretrained) = &vae.pretrained else {
                anyhow::bail!(
                    "[vae] online = true (the default) needs --vae DIR, the phase-1 VAE this server \
                     trains on; or set online = false in the run file"
                );
            };
            std::fs::create_dir_all(dir)
                .with_context(|| format!("creating the state folder {}", dir.display()))?;
            let mut training = OnlineTraining::start(
                pretrained,
                dir,
                &vae.config,
                online::family_schedule(task),
                options.replay.limiter.min_size,
                options.replay.seed,
            )?;
            if let Some(want) = options.latent_dim {
                if training.latents() != want as usize {
                    anyhow::bail!(
                        "the VAE in {} has {} latents, --latent-dim says {want}",
                        pretrained.display(),
                        training.latents()
                    );
                }
            }
            match (
                options.method.predicts_factors(),
                training.predicted_factors(),
            ) {
                (true, None) => anyhow::bail!(
                    "method {} trains a VAE with a factor head, and the VAE in {} has none: train \
                     it with `wsc vae --method {}`",
                    options.method,
                    pretrained.display(),
                    options.method
                ),
                (false, Some(factors)) => anyhow::bail!(
                    "method {} trains a VAE without a factor head, and the VAE in {} predicts {} \
                     (SkewFit+pred's): train one with `wsc vae --method {}`",
                    options.method,
                    pretrained.display(),
                    factors.join(", "),
                    options.method
                ),
                (true, Some(factors)) => tracing::info!(
                    factors = factors.join(", "),
                    "SkewFit+pred: the VAE's head goes on learning the labelled factors"
                ),
                (false, None) => {}
            }
            if options.method.skews_replay() {
                let family = online::scene_family(task);
                let settings = online::SkewSettings {
                    alpha: vae.skewfit.power(family),
                    start_epoch: vae.skewfit.skew_start_epoch,
                    samples: vae.skewfit.density_samples,
                    pool: vae.skewfit.density_pool,
                    likelihood: vae.skewfit.density_likelihood,
                };
                tracing::info!(
                    alpha = settings.alpha,
                    start_epoch = settings.start_epoch,
                    pool = settings.pool,
                    goals_from_replay = vae.skewfit.goals.from_replay(family),
                    "Skew-Fit: the VAE's images and replay goals are drawn with p(x)^alpha"
                );
                training.skew_images(settings);
                if vae.skewfit.goals.from_replay(family) {
                    replay.relabel_from_replay();
                }
            }
            let gate = training.gate(vae.config.max_behind_batches);
            replay.train_vae_online(training.served_version(), gate);
            Some(training)
        }
        None => None,
    };
    if replay.restore(dir)? {
        let c = replay.counters();
        tracing::info!(
            stored = replay.stored_transitions(),
            inserted = c.inserted_transitions,
            sampled = c.limiter.samples,
            "restored the replay checkpoint from {}",
            dir.display()
        );
    } else {
        tracing::info!("no checkpoint in {}: starting empty", dir.display());
    }
    let session = options.network.open(Mode::Client)?;
    let result = serve_on(
        &session,
        &topics,
        Mutex::new(replay),
        online,
        options,
        shutdown,
    );
    wsc_node::network::close(session);
    result
}

fn serve_on(
    session: &Session,
    topics: &Topics,
    replay: Mutex<Replay>,
    online: Option<OnlineTraining>,
    options: &ReplayOptions,
    shutdown: &Shutdown,
) -> anyhow::Result<()> {
    let episodes = declared(
        "the episode subscriber",
        &topics.all_episodes(),
        session.declare_subscriber(topics.all_episodes()).wait(),
    )?;
    let samples = declared(
        "the sample queryable",
        &topics.sample(),
        session.declare_queryable(topics.sample()).wait(),
    )?;
    let admissions = declared(
        "the admission queryable",
        &topics.admit(),
        session.declare_queryable(topics.admit()).wait(),
    )?;
    // The learner's versions, for the stale window: only the learner may publish here. Only the
    // newest message matters (the reference version only rises), so one waits and older ones go
    // undecoded.
    let weights = declared(
        "the weights subscriber",
        &topics.weights(),
        session
            .declare_subscriber(topics.weights())
            .with(zenoh::handlers::RingChannel::new(1))
            .wait(),
    )?;
    let actors_alive = declared(
        "a liveliness subscriber",
        &topics.alive_of(Role::Actor),
        session
            .liveliness()
            .declare_subscriber(topics.alive_of(Role::Actor))
            .wait(),
    )?;
    let mut stats = StatsPublisher::declare(
        session,
        topics,
        Role::Replay,
        &options.id,
        options.replay.stats_every_s,
    )?;
    tracing::info!(
        "serving {} (episodes), {} and {}",
        topics.all_episodes(),
        topics.sample(),
        topics.admit()
    );

    // The served VAE version's weights, encoded once per version, for actors that ask.
    let served_vae: Mutex<Option<Vec<u8>>> = Mutex::new(None);
    let vae_endpoints = match &online {
        Some(training) => {
            *served_vae.lock().unwrap_or_else(|p| p.into_inner()) =
                Some(training.served_weights()?.encode());
            let publisher = declared(
                "the VAE weights publisher",
                &topics.vae(),
                session.declare_publisher(topics.vae()).wait(),
            )?;
            let queryable = declared(
                "the VAE weights queryable",
                &topics.vae(),
                session.declare_queryable(topics.vae()).wait(),
            )?;
            tracing::info!("serving the online VAE's weights on {}", topics.vae());
            Some((publisher, queryable))
        }
        None => None,
    };

    thread::scope(|scope| -> anyhow::Result<()> {
        if let (Some(mut training), Some((publisher, queryable))) = (online, vae_endpoints.as_ref())
        {
            let (replay, served_vae) = (&replay, &served_vae);
            scope.spawn(move || {
                training.run(replay, shutdown, |weights| {
                    let bytes = weights.encode();
                    if let Err(e) = publisher.put(bytes.clone()).wait() {
                        tracing::warn!("could not publish VAE version {}: {e}", weights.version);
                    }
                    *served_vae.lock().unwrap_or_else(|p| p.into_inner()) = Some(bytes);
                })
            });
            scope.spawn(move || {
                while !shutdown.requested() {
                    let Ok(Some(query)) = queryable.recv_timeout(POLL) else {
                        continue;
                    };
                    let bytes = served_vae.lock().unwrap_or_else(|p| p.into_inner()).clone();
                    if let Some(bytes) = bytes {
                        if let Err(e) = query.reply(query.key_expr().clone(), bytes).wait() {
                            tracing::warn!("could not answer a VAE weights request: {e}");
                        }
                    }
                }
            });
        }
        scope.spawn(|| {
            let mut bad_log = LogLimit::new("dropped episodes");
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
                            Insert::Stale { lag } => bad_log.warn(format_args!(
                                "dropped episode {from}: its policy is {lag} updates behind the learner"
                            )),
                            Insert::Refused(reason) => {
                                bad_log.warn(format_args!("dropped episode on {key}: {reason}"))
                            }
                        }
                    }
                    Err(e) => {
                        lock(&replay).count_bad_message();
                        bad_log.warn(format_args!(
                            "dropped a bad message on {key} ({} bytes): {e}",
                            bytes.len()
                        ));
                    }
                }
            }
        });
        scope.spawn(|| {
            let mut bad_log = LogLimit::new("bad sample requests");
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
                        bad_log.warn(format_args!("refused a bad sample request: {e}"));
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
                let answer = lock(&replay).admit();
                if let Err(e) = query
                    .reply(query.key_expr().clone(), answer.encode())
                    .wait()
                {
                    tracing::warn!("could not answer an admission request: {e}");
                }
            }
        });

        let every = options
            .replay
            .checkpoint_every_s
            .max(Duration::from_secs(1));
        let mut checkpoints = PeriodicCheckpoint::new(every);
        let mut previous: Option<(Instant, Counters)> = None;
        let mut bad_weights_log = LogLimit::new("bad weights messages");
        while !shutdown.requested() {
            while let Ok(Some(sample)) = weights.try_recv() {
                match Weights::decode(&sample.payload().to_bytes()) {
                    Ok(w) if w.network == Weights::POLICY => {
                        lock(&replay).learner_published(w.version)
                    }
                    Ok(_) => {}
                    Err(e) => {
                        lock(&replay).count_bad_message();
                        bad_weights_log.warn(format_args!("dropped a bad weights message: {e}"));
                    }
                }
            }
            // An actor whose liveliness token went: what the replay kept about it goes too.
            while let Ok(Some(sample)) = actors_alive.try_recv() {
                if sample.kind() == zenoh::sample::SampleKind::Delete {
                    let key = sample.key_expr().as_str();
                    if let Some(process) = ProcessKey::parse(key, "alive") {
                        lock(&replay).forget_actor(&process.id);
                        tracing::info!("actor {} is gone (its liveliness ended)", process.id);
                    }
                }
            }
            if stats.due() {
                let (mut values, counters) = {
                    let r = lock(&replay);
                    (r.stats(), r.counters())
                };
                if let Some((t, before)) = previous {
                    let dt = t.elapsed().as_secs_f64().max(1e-3);
                    let per_s = |now: u64, then: u64| Some(now.saturating_sub(then) as f64 / dt);
                    values.inserts_per_s =
                        per_s(counters.inserted_transitions, before.inserted_transitions);
                    values.samples_per_s = per_s(counters.limiter.samples, before.limiter.samples);
                }
                previous = Some((Instant::now(), counters));
                stats.publish(RoleStats::Replay(values));
            }
            checkpoints.when_due(|| write_checkpoint(&replay, &options.state_dir));
            shutdown.sleep(POLL);
        }
        Ok(())
    })?;
    tracing::info!("shutting down: writing the final checkpoint");
    write_checkpoint(&replay, &options.state_dir).context("final checkpoint")
}
