//! The actor service: rolls out the goal-conditioned policy in MuJoCo and publishes each episode to the
//! replay server. Between episodes it installs the newest policy weights and asks the replay's rate
//! limiter for admission; every few episodes it runs a deterministic evaluation episode on a held-out
//! goal image and reports the true goal distance in its stats. [`serve`] is the whole service:
//! `wsc-actor` parses flags into [`ActorOptions`] and calls it.

use std::collections::VecDeque;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use rand::Rng;
use wsc_envs::{Env, Task};
use wsc_node::declare::declared;
use wsc_node::network::Mode;
use wsc_node::query::{ask, Answer, BadAnswer};
use wsc_node::shutdown::Shutdown;
use wsc_node::stats::StatsPublisher;
use wsc_node::waiting::WaitLog;
use wsc_proto::messages::{ActorId, Admission, Episode, Weights};
use wsc_proto::stats::{ActorStats, EvalTotals, RoleStats};
use wsc_proto::topics::{Role, Topics};
use wsc_proto::WireMessage;
use zenoh::handlers::RingChannel;
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

use crate::agent::Agent;
use wsc_config::actor::ActorConfig;

use crate::config::ActorOptions;
use crate::rollout::{choice_rng, episode_seed, run_episode, Goal, Rollout};

/// Runs the actor until `shutdown` is requested or `max_episodes` exploration episodes are done.
pub fn serve(options: &ActorOptions, shutdown: &Shutdown) -> anyhow::Result<()> {
    let config = &options.actor;
    options.sac.validate()?;
    let task = Task::by_name(&options.task)?;
    let topics = Topics::new(&options.run)?;
    let episodes_key = topics.episodes(&options.id)?;
    tch::set_num_threads(config.torch_threads);

    let exploration_images = exploration_images(options)?;
    let method = options.method;
    let mut agent = Agent::load(
        task,
        method,
        options.disentangle.as_deref(),
        &options.vae,
        &options.sac,
    )?;
    let goal_images = GoalImages::load(&options.goals, task)?;
    let mut env = Env::new(task)?;
    let epoch = next_epoch(&options.state_dir, &options.id)?;
    tracing::info!(id = options.id, epoch, task = task.name, %method, "actor starting");

    let session = options.network.open(Mode::Client)?;
    let result = serve_on(
        &session,
        options,
        &topics,
        &episodes_key,
        epoch,
        &mut agent,
        &goal_images,
        exploration_images.as_ref(),
        &mut env,
        shutdown,
    );
    wsc_node::network::close(session);
    result
}

/// Reads, increments and writes `<dir>/<id>.epoch`.
fn next_epoch(dir: &Path, id: &str) -> anyhow::Result<u32> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join(format!("{id}.epoch"));
    let epoch = match std::fs::read_to_string(&path) {
        Ok(text) => text
            .trim()
            .parse::<u32>()
            .with_context(|| format!("{} does not hold an epoch number", path.display()))?
            .wrapping_add(1),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => 0,
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    std::fs::write(&path, format!("{epoch}\n"))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(epoch)
}

/// The images exploration goals are drawn from when `image_goal_fraction` asks for some: a training
/// set, never the evaluation images (a policy would be evaluated on goals it trained on).
fn exploration_images(options: &ActorOptions) -> anyhow::Result<Option<Vec<u8>>> {
    let fraction = options.actor.image_goal_fraction;
    if fraction <= 0.0 {
        return Ok(None);
    }
    let Some(path) = &options.exploration_goals else {
        bail!(
            "[actor] image_goal_fraction = {fraction} needs --exploration-goals FILE.npz (a dataset's \
             train.npz): exploration goals are never drawn from the evaluation images"
        );
    };
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    };
    if same(path, &options.goals) {
        bail!(
            "--exploration-goals and --goals are both {}: exploration goals must come from other \
             images than the evaluation's (a dataset's train.npz)",
            path.display()
        );
    }
    let d = wsc_envs::dataset::load(path)?;
    if d.is_empty() {
        bail!("{} holds no images", path.display());
    }
    tracing::info!(
        images = d.len(),
        fraction,
        "exploration goal images from {}",
        path.display()
    );
    Ok(Some(d.images))
}

struct GoalImages {
    images: Vec<u8>,
    factors: Vec<f32>,
    k: usize,
}

impl GoalImages {
    fn load(path: &Path, task: &Task) -> anyhow::Result<Self> {
        let d = wsc_envs::dataset::load(path)?;
        let k = task.factors().len();
        if d.factor_names.len() != k {
            bail!(
                "{} has {} factors, task {} has {k}",
                path.display(),
                d.factor_names.len(),
                task.name
            );
        }
        Ok(Self {
            images: d.images,
            factors: d.factors.with_context(|| {
                format!(
                    "{} has no true factor values (imported images): goals need them",
                    path.display()
                )
            })?,
            k,
        })
    }

    fn len(&self) -> usize {
        self.factors.len() / self.k
    }

    fn goal(&self, agent: &Agent, i: usize) -> Goal {
        Goal {
            latent: encoded_goal(agent, &self.images, i),
            factors: Some(self.factors[i * self.k..(i + 1) * self.k].to_vec()),
        }
    }
}

/// Image `i` of `images` (48 x 48 x 3 bytes each) in the goal space.
fn encoded_goal(agent: &Agent, images: &[u8], i: usize) -> Vec<f32> {
    let n = wsc_proto::messages::IMAGE_BYTES;
    agent.observe(&images[i * n..(i + 1) * n]).1
}

/// Running totals for the stats record.
#[derive(Default)]
struct Totals {
    env_steps: u64,
    episodes: u64,
    eval: EvalTotals,
    last_eval_final_distance: Option<f32>,
    recent_latent_distance: VecDeque<f32>,
    bad_messages: u64,
    /// When a refusal of weights was last logged (a mismatched actor is refused every broadcast).
    refusal_logged: Option<Instant>,
    weights_updates: u64,
    /// VAE versions installed from the replay server.
    vae_updates: u64,
    /// Exploration episodes whose goal the replay drew (Skew-Fit on Pickup and Door).
    replay_goals: u64,
}

/// How often a run of refused weights repeats its warning.
const REFUSAL_LOG_EVERY: Duration = Duration::from_secs(10);

fn install(agent: &mut Agent, totals: &mut Totals, w: Result<Weights, BadAnswer>) {
    match w {
        Ok(w) if agent.policy_version().is_none_or(|v| w.version > v) => {
            let version = w.version;
            match agent.load_policy(&w) {
                Ok(()) => {
                    totals.weights_updates += 1;
                    tracing::debug!(version, "installed policy weights");
                }
                Err(e) => {
                    totals.bad_messages += 1;
                    if totals
                        .refusal_logged
                        .is_none_or(|t| t.elapsed() >= REFUSAL_LOG_EVERY)
                    {
                        totals.refusal_logged = Some(Instant::now());
                        tracing::warn!(
                            "refused policy weights version {version} ({} refused so far): {e} \
                             (this actor runs method {} with its [sac]; the learner's must be the \
                             same)",
                            totals.bad_messages,
                            agent.method()
                        );
                    }
                }
            }
        }
        Ok(_) => {}
        Err(e) => {
            totals.bad_messages += 1;
            tracing::warn!("dropped a bad weights message: {e}");
        }
    }
}

/// Installs a VAE version from the replay server (the only one allowed to publish it, and the
/// authority on which version is served: after its restart that can be an older one). Returns
/// whether the agent now holds a VAE version the server sent.
fn install_vae(agent: &mut Agent, totals: &mut Totals, w: Result<Weights, BadAnswer>) -> bool {
    match w {
        Ok(w) if w.version == agent.vae_version() && totals.vae_updates > 0 => true,
        Ok(w) => match agent.load_vae(&w) {
            Ok(()) => {
                totals.vae_updates += 1;
                tracing::info!(version = w.version, "observation VAE installed");
                true
            }
            Err(e) => {
                totals.bad_messages += 1;
                tracing::warn!("dropped VAE weights: {e}");
                totals.vae_updates > 0
            }
        },
        Err(e) => {
            totals.bad_messages += 1;
            tracing::warn!("dropped a bad VAE weights message: {e}");
            totals.vae_updates > 0
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn serve_on(
    session: &Session,
    options: &ActorOptions,
    topics: &Topics,
    episodes_key: &str,
    epoch: u32,
    agent: &mut Agent,
    goal_images: &GoalImages,
    exploration_images: Option<&Vec<u8>>,
    env: &mut Env,
    shutdown: &Shutdown,
) -> anyhow::Result<()> {
    let config: &ActorConfig = &options.actor;
    let task = env.task();
    let publisher = declared(
        "the episode publisher",
        episodes_key,
        session
            .declare_publisher(episodes_key.to_string())
            .congestion_control(CongestionControl::Block)
            .wait(),
    )?;
    // Latest-wins: a slow actor never holds up the learner's broadcast.
    let weights = declared(
        "the weights subscriber",
        &topics.weights(),
        session
            .declare_subscriber(topics.weights())
            .with(RingChannel::new(1))
            .wait(),
    )?;
    // The online VAE's versions, latest-wins like the policy's; none when the run keeps its VAE.
    let vae_weights = if options.online_vae {
        Some(declared(
            "the VAE weights subscriber",
            &topics.vae(),
            session
                .declare_subscriber(topics.vae())
                .with(RingChannel::new(1))
                .wait(),
        )?)
    } else {
        None
    };
    let mut vae_ready = !options.online_vae;
    let mut vae_wait = WaitLog::new(
        format!("VAE weights on {}", topics.vae()),
        config.wait_log_every_s,
    );
    let mut stats = StatsPublisher::declare(
        session,
        topics,
        Role::Actor,
        &options.id,
        config.stats_every_s,
    )?;
    let timeout = config.answer_timeout_s;
    let log_every = config.wait_log_every_s;
    let mut weights_wait =
        WaitLog::new(format!("policy weights on {}", topics.weights()), log_every);
    let mut admission_wait = WaitLog::new(format!("admission on {}", topics.admit()), log_every);
    let mut totals = Totals::default();
    let mut index = 0u64;
    let started = Instant::now();

    while !shutdown.requested() && options.max_episodes.is_none_or(|m| totals.episodes < m) {
        // At the top, so an actor that waits (for weights or admission) still reports.
        if stats.due() {
            stats.publish(actor_stats(&totals, agent, epoch, started));
        }
        while let Ok(Some(sample)) = weights.try_recv() {
            let w = Weights::decode(&sample.payload().to_bytes()).map_err(BadAnswer::from);
            install(agent, &mut totals, w);
        }
        if let Some(vae_weights) = &vae_weights {
            while let Ok(Some(sample)) = vae_weights.try_recv() {
                let w = Weights::decode(&sample.payload().to_bytes()).map_err(BadAnswer::from);
                vae_ready |= install_vae(agent, &mut totals, w);
            }
            if !vae_ready {
                match ask::<Weights>(session, &topics.vae(), None, timeout) {
                    Answer::Reply(w) => vae_ready = install_vae(agent, &mut totals, Ok(w)),
                    Answer::Bad(e) => vae_ready = install_vae(agent, &mut totals, Err(e)),
                    Answer::NoAnswer => vae_wait.tick("the replay server has not answered yet"),
                }
                if !vae_ready {
                    shutdown.sleep(Duration::from_millis(200));
                    continue;
                }
                vae_wait.reset();
            }
        }
        if agent.policy_version().is_none() {
            match ask::<Weights>(session, &topics.weights(), None, timeout) {
                Answer::Reply(w) => install(agent, &mut totals, Ok(w)),
                Answer::Bad(e) => install(agent, &mut totals, Err(e)),
                Answer::NoAnswer => weights_wait.tick("no learner has answered yet"),
            }
            if agent.policy_version().is_none() {
                shutdown.sleep(Duration::from_millis(200));
                continue;
            }
            weights_wait.reset();
        }
        let replay_goal = match ask::<Admission>(session, &topics.admit(), None, timeout) {
            Answer::Reply(a) if a.admitted => {
                admission_wait.reset();
                a.replay_goal
            }
            Answer::Reply(a) => {
                admission_wait.tick(&a.reason);
                shutdown.sleep(Duration::from_millis(100));
                continue;
            }
            Answer::Bad(e) => {
                admission_wait.tick(&format!("bad answer: {e}"));
                shutdown.sleep(Duration::from_millis(500));
                continue;
            }
            Answer::NoAnswer => {
                admission_wait.tick("no replay server answers");
                continue;
            }
        };
        // A goal of another size than the policy's is the replay's mistake or a forgery: counted,
        // and the prior stands in.
        let replay_goal = replay_goal.filter(|g| {
            let fits = g.len() == agent.goal_dim();
            if !fits {
                totals.bad_messages += 1;
            }
            fits
        });

        let seed = episode_seed(config.seed, &options.id, epoch, index);
        let mut rng = choice_rng(seed);
        let image_goal =
            exploration_images.filter(|_| rng.gen::<f64>() < config.image_goal_fraction);
        let goal = if let Some(latent) = replay_goal {
            if totals.replay_goals == 0 {
                tracing::info!("exploring with goals the replay draws from its images");
            }
            totals.replay_goals += 1;
            Goal {
                latent,
                factors: None,
            }
        } else if let Some(images) = image_goal {
            let i = rng.gen_range(0..images.len() / wsc_proto::messages::IMAGE_BYTES);
            Goal {
                latent: encoded_goal(agent, images, i),
                factors: None,
            }
        } else {
            Goal {
                latent: agent.prior_goal(&mut rng),
                factors: None,
            }
        };
        let version = agent.policy_version().unwrap_or(0);
        let Some(rollout) = run_episode(env, agent, seed, goal, false, || !shutdown.requested())?
        else {
            tracing::info!("episode abandoned for shutdown");
            break;
        };
        let (steps, latent_distance) = (rollout.steps, rollout.final_latent_distance);
        let episode = to_message(rollout, task, &options.id, epoch, index, version, agent);
        if let Err(e) = publisher.put(episode.encode()).wait() {
            tracing::warn!("could not publish episode {index}: {e}");
        }
        index += 1;
        totals.episodes += 1;
        totals.env_steps += steps as u64;
        totals.recent_latent_distance.push_back(latent_distance);
        if totals.recent_latent_distance.len() > 20 {
            totals.recent_latent_distance.pop_front();
        }

        if config.eval_every > 0 && totals.episodes % config.eval_every == 0 {
            let i = (rng.gen::<u64>() % goal_images.len() as u64) as usize;
            let goal = goal_images.goal(agent, i);
            if let Some(r) = run_episode(env, agent, seed ^ 0xe7a1, goal, true, || {
                !shutdown.requested()
            })? {
                let (last, mean) = (r.final_goal_distance, r.mean_goal_distance);
                if let (Some(last), Some(mean)) = (last, mean) {
                    totals.eval.episodes += 1;
                    totals.eval.final_distance_sum += f64::from(last);
                    totals.eval.mean_distance_sum += f64::from(mean);
                    totals.last_eval_final_distance = Some(last);
                }
            }
        }
    }
    stats.publish(actor_stats(&totals, agent, epoch, started));
    tracing::info!(
        episodes = totals.episodes,
        env_steps = totals.env_steps,
        "actor stopping"
    );
    Ok(())
}

fn to_message(
    r: Rollout,
    task: &Task,
    id: &str,
    epoch: u32,
    index: u64,
    version: u64,
    agent: &Agent,
) -> Episode {
    Episode {
        actor: ActorId {
            id: id.to_string(),
            epoch,
        },
        episode_index: index,
        seed: r.seed,
        task: task.name.to_string(),
        policy_version: version,
        steps: r.steps as u32,
        action_dim: task.action_dim() as u32,
        goal_dim: agent.goal_dim() as u32,
        factor_dim: task.factors().len() as u32,
        latent_dim: agent.latent_dim() as u32,
        vae_version: agent.vae_version(),
        frames: r.frames,
        actions: r.actions,
        goal: r.goal.latent,
        achieved: r.achieved,
        factors: r.factors,
        observation_latents: r.observation_latents,
    }
}

fn actor_stats(t: &Totals, agent: &Agent, epoch: u32, started: Instant) -> RoleStats {
    let elapsed = started.elapsed().as_secs_f64().max(1e-3);
    let recent = &t.recent_latent_distance;
    RoleStats::Actor(ActorStats {
        epoch,
        env_steps: t.env_steps,
        episodes: t.episodes,
        env_steps_per_s: t.env_steps as f64 / elapsed,
        policy_version: agent.policy_version(),
        weights_updates: t.weights_updates,
        bad_messages: t.bad_messages,
        eval: t.eval,
        last_eval_final_distance: t.last_eval_final_distance.map(f64::from),
        latent_distance_final: (!recent.is_empty())
            .then(|| f64::from(recent.iter().sum::<f32>()) / recent.len() as f64),
        vae_version: agent.vae_version(),
        replay_goals: t.replay_goals,
    })
}
