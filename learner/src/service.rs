//! The learner service: pulls relabelled batches from the replay server, runs SAC updates, and broadcasts
//! the policy (pushed on `wsc/<run>/weights` every `publish_every` updates, and answered on the same key
//! for actors that join later). Checkpoints periodically and on shutdown; resumes from its checkpoint.
//! [`serve`] is the whole service: `wsc-learner` parses flags into [`LearnerOptions`] and calls it.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use wsc_models::sac::Sac;
use wsc_node::declare::declared;
use wsc_node::network::Mode;
use wsc_node::periodic::PeriodicCheckpoint;
use wsc_node::shutdown::Shutdown;
use wsc_node::stats::{StatsPublisher, StatsWatcher};
use wsc_node::waiting::WaitLog;
use wsc_proto::messages::SampleRequest;
use wsc_proto::stats::{LearnerStats, Losses, RoleStats};
use wsc_proto::topics::{Role, Topics};
use wsc_proto::WireMessage;
use wsc_tasks::Task;
use wsc_tensorboard::EventWriter;
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

use crate::checkpoint::{self, State};
use wsc_config::learner::LearnerConfig;

use crate::config::LearnerOptions;
use crate::prefetch::{Fetched, Prefetcher};
use crate::progress::{self, Progress};

/// Runs the learner until its budget is reached or `shutdown` is requested, checkpointing on the way
/// out.
pub fn serve(options: &LearnerOptions, shutdown: &Shutdown) -> anyhow::Result<()> {
    let config = &options.learner;
    config.validate()?;
    let task = Task::by_name(&options.task)?;
    let topics = Topics::new(&options.run)?;
    let (vae_info, _, _) = wsc_models::vae::load(&options.vae)
        .with_context(|| format!("reading the observation VAE in {}", options.vae.display()))?;
    let method = options.method;
    // The policy's part of the goal: SkewFit+DR's batches carry only the VAE part.
    let goal_dim =
        wsc_node::method::GoalLayout::new(method, task.interest().len(), vae_info.latents)
            .policy_dim();
    let input_dim = (vae_info.latents + goal_dim) as i64;
    tracing::info!(%method, input_dim, "policy input: VAE latents and goal");
    let action_dim = task.action_dim() as i64;
    std::fs::create_dir_all(&options.out)
        .with_context(|| format!("creating {}", options.out.display()))?;

    let device = wsc_models::device::resolve(config.device, "device in [learner]")?;
    set_torch_threads(config, device, input_dim, action_dim, &options.sac)?;
    let mut sac = Sac::on(
        device,
        input_dim,
        action_dim,
        options.sac.clone(),
        config.seed,
    )?;
    let mut state = State {
        updates: 0,
        version: 0,
        env_steps: 0,
        task: task.name.to_string(),
        method,
        input_dim,
        action_dim,
        sac: options.sac.clone(),
        precision: Some(sac.precision()),
    };
    match checkpoint::restore(&options.out, &mut sac, &state)? {
        Some(saved) => {
            tracing::info!(
                updates = saved.updates,
                version = saved.version,
                "resumed from {}",
                checkpoint::path(&options.out).display()
            );
            // This session's arithmetic, which may differ from the one that wrote the checkpoint.
            state = State {
                sac: state.sac.clone(),
                precision: state.precision,
                ..saved
            };
        }
        None => tracing::info!("no checkpoint in {}: starting fresh", options.out.display()),
    }

    let session = options.network.open(Mode::Client)?;
    let result = serve_on(&session, options, &topics, &mut sac, &mut state, shutdown);
    wsc_node::network::close(session);
    result
}

/// Sets the updates' intra-op threads: `[learner] torch_threads` when it names a count, else the
/// count [`crate::threads::choose`] times as best (on a GPU, libtorch's default).
fn set_torch_threads(
    config: &LearnerConfig,
    device: tch::Device,
    input_dim: i64,
    action_dim: i64,
    sac: &wsc_config::sac::SacConfig,
) -> anyhow::Result<()> {
    let openmp_wait = wsc_models::openmp::wait_policy();
    if config.torch_threads > 0 {
        tch::set_num_threads(config.torch_threads);
        tracing::info!(threads = config.torch_threads, %openmp_wait, "torch threads as configured");
    } else if device.is_cuda() {
        tracing::info!(threads = tch::get_num_threads(), %openmp_wait, "torch threads");
    } else {
        let all = wsc_models::openmp::default_intra_op_threads();
        if all > 1 {
            tracing::info!("timing the update on 1 and {all} threads to choose the team");
        }
        let choice = crate::threads::choose(input_dim, action_dim, sac, config.batch_size, all)
            .context("timing the update to choose torch threads")?;
        if choice.all <= 1 {
            tracing::info!(%openmp_wait, "torch threads: 1, the only core (nothing to time)");
            return Ok(());
        }
        tracing::info!(
            threads = choice.threads,
            one_thread_ms = format!("{:.2}", choice.one_ms),
            all_threads_ms = format!("{:.2}", choice.all_ms),
            speedup = format!("{:.2}", choice.speedup()),
            min_speedup = crate::threads::MIN_SPEEDUP,
            %openmp_wait,
            "torch threads chosen by timing (torch_threads = 0; set it in [learner] to fix a count)"
        );
    }
    Ok(())
}

/// The latest encoded weights, shared with the queryable that answers late joiners.
type Latest = Arc<Mutex<Arc<Vec<u8>>>>;

fn serve_on(
    session: &Session,
    options: &LearnerOptions,
    topics: &Topics,
    sac: &mut Sac,
    state: &mut State,
    shutdown: &Shutdown,
) -> anyhow::Result<()> {
    let config: &LearnerConfig = &options.learner;
    let weights_key = topics.weights();
    let publisher = declared(
        "the weights publisher",
        &weights_key,
        session
            .declare_publisher(weights_key.clone())
            .congestion_control(CongestionControl::Block)
            .wait(),
    )?;
    let latest: Latest = Arc::new(Mutex::new(Arc::new(Vec::new())));
    let answer = latest.clone();
    let weights_queryable = session
        .declare_queryable(weights_key.clone())
        .callback(move |query| {
            // Cheap: an Arc clone under the lock, the reply outside it.
            let bytes = answer.lock().map(|b| b.clone()).unwrap_or_default();
            if !bytes.is_empty() {
                let _ = query
                    .reply(query.key_expr().clone(), bytes.as_slice())
                    .wait();
            }
        })
        .wait();
    let _weights_queryable = declared("the weights queryable", &weights_key, weights_queryable)?;
    let others = StatsWatcher::subscribe(session, Some(topics))?;
    let mut stats = StatsPublisher::declare(
        session,
        topics,
        Role::Learner,
        &options.id,
        config.stats_every_s,
    )?;

    let publish = |sac: &Sac, state: &mut State| -> anyhow::Result<()> {
        let w = sac.policy_weights(sac.updates())?;
        let bytes = Arc::new(w.encode());
        if let Ok(mut l) = latest.lock() {
            *l = bytes.clone();
        }
        publisher
            .put(bytes.as_slice())
            .wait()
            .map_err(|e| anyhow::anyhow!("publishing weights: {e}"))?;
        state.version = w.version;
        Ok(())
    };
    publish(sac, state)?;
    tracing::info!(version = state.version, "published the initial policy");

    let prefetcher = Prefetcher::start(
        session.clone(),
        topics.sample(),
        SampleRequest {
            batch_size: config.batch_size,
            kind: state.method,
            with_images: false,
        },
        config.prefetch,
        config.request_timeout_s,
        config.wait_log_every_s,
        shutdown.clone(),
    );
    let metrics_path = options.out.join("metrics.jsonl");
    let mut tensorboard = Tensorboard::create(&options.out);
    let mut progress = Progress::starting_at(state.env_steps);
    let started = Instant::now();
    let mut last_line = (Instant::now(), sac.updates());
    let mut checkpoints = PeriodicCheckpoint::new(config.checkpoint_every_s);
    let mut rate_mark = (Instant::now(), sac.updates());
    let mut last_stats: Option<wsc_models::sac::UpdateStats> = None;
    // The latest batch's VAE version and how many versions behind the newest trained it was.
    let mut batch_vae: Option<(u64, u64)> = None;
    let mut idle = WaitLog::new("the first batch", config.wait_log_every_s);
    let log_every = config.log_every_s;
    let mut stop_reason = "shutdown requested";

    let outcome: anyhow::Result<()> = loop {
        if shutdown.requested() {
            break Ok(());
        }
        others.for_each(|record| progress.observe(record));
        if options.budget.is_some_and(|b| progress.env_steps >= b) {
            stop_reason = "env-step budget reached";
            break Ok(());
        }
        if options.max_updates.is_some_and(|m| sac.updates() >= m) {
            stop_reason = "update budget reached";
            break Ok(());
        }
        match prefetcher.batches.recv_timeout(Duration::from_millis(200)) {
            Ok(Fetched::Batch(batch)) => {
                idle.reset();
                progress.env_steps = progress.env_steps.max(batch.inserted_transitions);
                batch_vae = Some((
                    batch.vae_version,
                    batch.vae_newest.saturating_sub(batch.vae_version),
                ));
                let tensors = crate::batch::to_tensors(&batch);
                match sac.update(&tensors) {
                    Ok(s) => {
                        progress.record_update(s);
                        last_stats = Some(s);
                    }
                    Err(e) => {
                        break Err(anyhow::anyhow!(
                            "stopping the learner: {e}. The last good checkpoint in {} is kept",
                            checkpoint::path(&options.out).display()
                        ))
                    }
                }
                if sac.updates().is_multiple_of(config.publish_every) {
                    if let Err(e) = publish(sac, state) {
                        tracing::warn!("{}", wsc_node::error_chain(&e));
                    }
                }
            }
            Ok(Fetched::Refused(reason)) => {
                break Err(anyhow::anyhow!(
                    "the replay server refused the learner's sample request: {reason}"
                ));
            }
            Err(_) => {
                if sac.updates() == state.updates {
                    idle.tick("the replay server is warming up or unreachable");
                }
            }
        }
        if last_line.0.elapsed() >= log_every {
            let dt = last_line.0.elapsed().as_secs_f64();
            let rate = (sac.updates() - last_line.1) as f64 / dt;
            let line = progress.line(started.elapsed().as_secs_f64(), sac.updates(), rate);
            if let Err(e) = progress::append(&metrics_path, &line) {
                tracing::warn!("writing {}: {e}", metrics_path.display());
            }
            tensorboard.write(&line);
            tracing::info!(
                updates = line.updates,
                env_steps = line.env_steps,
                updates_per_s = format!("{rate:.1}"),
                q1_loss = line.q1_loss.map(|v| format!("{v:.4}")),
                alpha = line.alpha.map(|v| format!("{v:.4}")),
                eval_final_distance = line.eval_final_distance.map(|v| format!("{v:.4}")),
                batch_vae_version = batch_vae.map(|v| v.0),
                "progress"
            );
            last_line = (Instant::now(), sac.updates());
        }
        if stats.due() {
            let bad = prefetcher
                .bad_replies
                .load(std::sync::atomic::Ordering::Relaxed);
            let dt = rate_mark.0.elapsed().as_secs_f64().max(1e-3);
            let rate = (sac.updates() - rate_mark.1) as f64 / dt;
            stats.publish(learner_stats(
                sac,
                state,
                &progress,
                last_stats,
                bad,
                Some(rate),
                batch_vae,
            ));
            rate_mark = (Instant::now(), sac.updates());
        }
        checkpoints.when_due(|| save(options, sac, state, &progress));
    };
    let bad = prefetcher
        .bad_replies
        .load(std::sync::atomic::Ordering::Relaxed);
    prefetcher.stop();
    outcome?;
    tracing::info!("{stop_reason}: writing the final checkpoint");
    if sac.updates() > state.version {
        publish(sac, state)?;
    }
    let rate = (sac.updates() - last_line.1) as f64 / last_line.0.elapsed().as_secs_f64().max(1e-3);
    let line = progress.line(started.elapsed().as_secs_f64(), sac.updates(), rate);
    progress::append(&metrics_path, &line)?;
    tensorboard.write(&line);
    save(options, sac, state, &progress)?;
    stats.publish(learner_stats(
        sac, state, &progress, last_stats, bad, None, batch_vae,
    ));
    Ok(())
}

/// `metrics.jsonl` again as TensorBoard scalars in `<out>/tensorboard/`, against env steps. Best effort:
/// the JSON lines are the record, so a failing event file is logged once and given up.
struct Tensorboard(Option<EventWriter>);

impl Tensorboard {
    fn create(out: &std::path::Path) -> Self {
        let dir = out.join("tensorboard");
        match EventWriter::create(&dir) {
            Ok(w) => Self(Some(w)),
            Err(e) => {
                tracing::warn!("no TensorBoard events for this session: {e}");
                Self(None)
            }
        }
    }

    fn write(&mut self, line: &progress::Line) {
        let Some(w) = &mut self.0 else { return };
        let step = i64::try_from(line.env_steps).unwrap_or(i64::MAX);
        let written = w
            .add_scalars(step, wsc_node::unix_time(), &line.scalars())
            .and_then(|()| w.flush());
        if let Err(e) = written {
            tracing::warn!("TensorBoard events stopped: {e}");
            self.0 = None;
        }
    }
}

fn save(
    options: &LearnerOptions,
    sac: &mut Sac,
    state: &mut State,
    progress: &Progress,
) -> anyhow::Result<()> {
    state.updates = sac.updates();
    state.env_steps = progress.env_steps;
    let t = Instant::now();
    checkpoint::write(&options.out, sac, state)
        .with_context(|| format!("writing the checkpoint in {}", options.out.display()))?;
    tracing::info!(
        updates = state.updates,
        seconds = format!("{:.2}", t.elapsed().as_secs_f64()),
        "checkpoint written"
    );
    Ok(())
}

fn learner_stats(
    sac: &Sac,
    state: &State,
    progress: &Progress,
    last: Option<wsc_models::sac::UpdateStats>,
    bad_messages: u64,
    updates_per_s: Option<f64>,
    batch_vae: Option<(u64, u64)>,
) -> RoleStats {
    RoleStats::Learner(LearnerStats {
        updates: sac.updates(),
        updates_per_s,
        policy_version: state.version,
        env_steps: progress.env_steps,
        alpha: sac.alpha(),
        losses: last.map(|s| Losses {
            q1: s.q1_loss,
            q2: s.q2_loss,
            policy: s.policy_loss,
            mean_q: s.mean_q,
        }),
        bad_messages,
        batch_vae_version: batch_vae.map(|v| v.0),
        batch_vae_age: batch_vae.map(|v| v.1),
    })
}
