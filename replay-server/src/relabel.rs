//! Goal relabelling at sample time (DESIGN section 8, reference section 4.2). Each sampled transition
//! `(s_t, a_t, s_{t+1})` gets one of three goals:
//! * with probability `rollout_goal_fraction`, the goal it was collected with;
//! * with probability `prior_goal_fraction`, a fresh goal from the method's prior: for WSC
//!   Uniform(z_min, z_max) on I, which is `[0, 1]^|I|` in the normalised goal space (the paper's
//!   p(Z_I)); for HER and RIG the VAE prior N(0, I); for Skew-Fit N(0, I) on Push and, on Pickup and
//!   Door, the latent of a replay image drawn from the skewed distribution (uniformly before the skew
//!   starts);
//! * otherwise a future achieved goal of the same episode: `e_I(s_k)` (RIG: the VAE mean) with k
//!   uniform in `t+1..=T` (rlkit draws among the next-observations from t to the end, which is the
//!   same set).
//!
//! The reward is recomputed for that goal from the stored achieved goals:
//! `r = -||e_I(s_{t+1}) - z_g||_2` (RIG: the VAE means).

use rand::Rng;
use wsc_config::method::{self as supported, UnsupportedMethod};
use wsc_config::replay::RelabelConfig;
use wsc_node::method::{GoalLayout, Method};
use wsc_proto::messages::{TransitionBatch, IMAGE_BYTES};
use wsc_tasks::Task;

use crate::skew_pool::SkewPool;
use crate::store::{EpisodeStore, Located};

/// Where a relabelled goal came from (counted in stats and checked by tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalSource {
    Rollout,
    Prior,
    Future,
}

/// A `[replay.relabel]` setting, or a method, that relabelling cannot work with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RelabelError {
    #[error(transparent)]
    Method(#[from] UnsupportedMethod),
    #[error("relabel.{what} is {value}; it must lie in [0, 1]")]
    Fraction { what: &'static str, value: f32 },
    #[error("relabel fractions add up to {} (rollout {rollout} + prior {prior}); at most 1", rollout + prior)]
    Sum { rollout: f32, prior: f32 },
}

/// The prior-goal fraction a method relabels with when the run file does not set one.
pub fn default_prior_fraction(method: Method, task: &Task) -> f32 {
    match method {
        // The reference's per-task p(Z_I) fraction (reference section 4.2).
        Method::Wsc => task.goal_fraction(),
        // rlkit's HER mix: 0.2 rollout, 0.8 future, no prior goals ("equal to k = 4 in HER paper",
        // examples/her/her_sac_gym_fetch_reach.py).
        Method::Her => 0.0,
        // rlkit's Skew-Fit examples relabel half the batch with env goals (fraction_goals_env_goals
        // 0.5), and rlkit's RIG is Skew-Fit at skew power 0 with goals from the VAE prior.
        Method::Rig | Method::SkewFit | Method::SkewFitPred | Method::SkewFitDr => 0.5,
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Relabeller {
    method: Method,
    rollout: f32,
    prior: f32,
    /// Prior goals are latents of replay images instead of draws from the method's prior.
    prior_from_replay: bool,
    /// SkewFit+DR's alpha, the VAE distance's weight in its reward.
    vae_reward_weight: f32,
}

impl Relabeller {
    pub fn new(config: &RelabelConfig, task: &Task, method: Method) -> Result<Self, RelabelError> {
        supported::check(method)?;
        let rollout = config.rollout_goal_fraction;
        let prior = config
            .prior_goal_fraction
            .unwrap_or_else(|| default_prior_fraction(method, task));
        for (what, v) in [
            ("rollout_goal_fraction", rollout),
            ("prior_goal_fraction", prior),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(RelabelError::Fraction { what, value: v });
            }
        }
        if rollout + prior > 1.0 + 1e-6 {
            return Err(RelabelError::Sum { rollout, prior });
        }
        Ok(Self {
            method,
            rollout,
            prior,
            // A SkewFit+DR goal needs both encodings of one image, which only the replay has.
            prior_from_replay: method == Method::SkewFitDr,
            vae_reward_weight: 1.0,
        })
    }

    /// SkewFit+DR's alpha (`[skewfit-dr] vae_reward_weight`); the other methods' rewards have no
    /// such weight.
    pub fn set_vae_reward_weight(&mut self, alpha: f32) {
        self.vae_reward_weight = alpha;
    }

    /// Prior goals become next-observation latents of stored transitions: drawn from `skew` when
    /// [`Relabeller::sample`] gets one, uniformly otherwise.
    pub fn take_prior_goals_from_replay(&mut self) {
        self.prior_from_replay = true;
    }

    /// The future-goal fraction is what the other two leave.
    pub fn fractions(&self) -> (f32, f32, f32) {
        (
            self.rollout,
            self.prior,
            (1.0 - self.rollout - self.prior).max(0.0),
        )
    }

    fn source(&self, rng: &mut impl Rng) -> GoalSource {
        let u: f32 = rng.gen();
        if u < self.rollout {
            GoalSource::Rollout
        } else if u < self.rollout + self.prior {
            GoalSource::Prior
        } else {
            GoalSource::Future
        }
    }

    /// Whether prior goals (and the actors' exploration goals) come from the replay.
    pub fn goals_from_replay(&self) -> bool {
        self.prior_from_replay
    }

    /// The achieved goal of a stored next observation drawn from `skew` (uniformly without one): the
    /// image the transition reached, as the served VAE encodes it, appended to `out`. `store` must
    /// not be empty.
    pub fn extend_with_replay_goal(
        &self,
        store: &EpisodeStore,
        skew: Option<&SkewPool>,
        rng: &mut impl Rng,
        out: &mut Vec<f32>,
    ) {
        let at = skew
            .and_then(|pool| skewed_transition(pool, store, rng))
            .unwrap_or_else(|| ready(store, store.transitions(), rng));
        self.extend_with_achieved(&at, at.step + 1, out);
    }

    /// The achieved goal of step `k` of `at`'s episode, appended to `out`: the served VAE's latents
    /// for the VAE part, the actor's e_I for the disentangled part ([`GoalLayout`]).
    fn extend_with_achieved(&self, at: &Located, k: usize, out: &mut Vec<f32>) {
        let e = at.episode;
        let (g, l) = (e.goal_dim as usize, e.latent_dim as usize);
        let layout = GoalLayout::of_stored(self.method, g, l);
        out.extend_from_slice(&at.latents[k * l..k * l + layout.vae]);
        out.extend_from_slice(&e.achieved[(k + 1) * g - layout.disentangled..(k + 1) * g]);
    }

    /// Draws `batch` transitions uniformly from `store` (which must not be empty) and relabels them;
    /// replay goals come from `skew` (refreshed) when there is one. `counts` accumulates how many
    /// goals came from each source.
    pub fn sample(
        &self,
        store: &EpisodeStore,
        skew: Option<&SkewPool>,
        batch: u32,
        with_images: bool,
        rng: &mut impl Rng,
        counts: &mut [u64; 3],
    ) -> TransitionBatch {
        let shapes = store.shapes().expect("sampling needs at least one episode");
        let (n, a, l) = (
            batch as usize,
            shapes.action_dim as usize,
            shapes.latent_dim as usize,
        );
        let layout = GoalLayout::of_stored(self.method, shapes.goal_dim as usize, l);
        // The batch's goals are the policy's part of each goal; the reward sees all of it.
        let g = layout.policy_dim();
        let image_bytes = if with_images { n * IMAGE_BYTES } else { 0 };
        let mut out = TransitionBatch {
            batch_size: batch,
            action_dim: a as u32,
            goal_dim: g as u32,
            latent_dim: l as u32,
            observations: Vec::with_capacity(image_bytes),
            next_observations: Vec::with_capacity(image_bytes),
            observation_latents: Vec::with_capacity(n * l),
            next_observation_latents: Vec::with_capacity(n * l),
            actions: Vec::with_capacity(n * a),
            goals: Vec::with_capacity(n * g),
            rewards: Vec::with_capacity(n),
            oldest_policy_version: u64::MAX,
            inserted_transitions: 0,
            vae_version: store.served_version(),
            vae_newest: store.next_version().unwrap_or(store.served_version()),
        };
        let total = store.transitions();
        let (mut goal, mut achieved_next) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let at = ready(store, total, rng);
            let (e, latents, t) = (at.episode, at.latents, at.step);
            let steps = e.steps as usize;
            let source = self.source(rng);
            counts[source as usize] += 1;
            goal.clear();
            match source {
                GoalSource::Rollout => goal.extend_from_slice(&e.goal),
                GoalSource::Prior if self.prior_from_replay => {
                    self.extend_with_replay_goal(store, skew, rng, &mut goal);
                }
                GoalSource::Prior => layout.extend_with_prior_goal(rng, &mut goal),
                GoalSource::Future => {
                    let k = rng.gen_range(t + 1..=steps);
                    self.extend_with_achieved(&at, k, &mut goal);
                }
            }
            achieved_next.clear();
            self.extend_with_achieved(&at, t + 1, &mut achieved_next);
            out.rewards
                .push(layout.reward(&goal, &achieved_next, self.vae_reward_weight));
            out.goals.extend_from_slice(&goal[..g]);
            out.actions
                .extend_from_slice(&e.actions[t * a..(t + 1) * a]);
            out.observation_latents
                .extend_from_slice(&latents[t * l..(t + 1) * l]);
            out.next_observation_latents
                .extend_from_slice(&latents[(t + 1) * l..(t + 2) * l]);
            if with_images {
                out.observations
                    .extend_from_slice(&e.frames[t * IMAGE_BYTES..(t + 1) * IMAGE_BYTES]);
                out.next_observations
                    .extend_from_slice(&e.frames[(t + 1) * IMAGE_BYTES..(t + 2) * IMAGE_BYTES]);
            }
            out.oldest_policy_version = out.oldest_policy_version.min(e.policy_version);
        }
        out
    }
}

/// A uniformly drawn transition whose episode has its served latents. The caller has checked that at
/// most half the stored transitions lack them ([`crate::replay::Replay::sample`]), so a draw rarely
/// needs a second try; after [`MAX_DRAWS`] misses the oldest ready transition stands in.
fn ready<'a>(store: &'a EpisodeStore, total: u64, rng: &mut impl Rng) -> Located<'a> {
    for _ in 0..MAX_DRAWS {
        if let Some(at) = store.locate(rng.gen_range(0..total)) {
            return at;
        }
    }
    (0..total)
        .find_map(|k| store.locate(k))
        .expect("sampling needs a transition whose latents are encoded")
}

const MAX_DRAWS: usize = 64;

/// A transition drawn from `pool` that is still stored with its served latents; `None` after
/// [`MAX_DRAWS`] misses (the pool's transitions evicted since its refresh, or not yet encoded).
pub(crate) fn skewed_transition<'a>(
    pool: &SkewPool,
    store: &'a EpisodeStore,
    rng: &mut impl Rng,
) -> Option<Located<'a>> {
    (0..MAX_DRAWS)
        .filter_map(|_| pool.sample(rng))
        .find_map(|k| store.locate_running(k))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::tests::episode;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use wsc_proto::WireMessage;

    #[test]
    fn goals_follow_the_fractions_and_rewards_the_stored_latents() {
        let task = Task::by_name("push1").unwrap();
        let r = Relabeller::new(&RelabelConfig::default(), task, Method::Wsc).unwrap();
        let (rollout, prior, future) = r.fractions();
        assert_eq!((rollout, prior), (0.2, 0.2));
        assert!((future - 0.6).abs() < 1e-6, "{future}");
        let mut store = EpisodeStore::new(10_000);
        for i in 0..20 {
            store.insert(episode(i, 50)).unwrap();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut counts = [0; 3];
        let b = r.sample(&store, None, 4000, true, &mut rng, &mut counts);
        let mut seen = [0u64; 3];
        for i in 0..4000 {
            // Test episodes encode the step in the latents and images: next = this + 1.
            let t = b.observation_latents[i * 3];
            assert_eq!(b.next_observation_latents[i * 3], t + 1.0);
            assert_eq!(b.observations[i * IMAGE_BYTES] as f32, t);
            assert_eq!(b.next_observations[i * IMAGE_BYTES] as f32, t + 1.0);
            assert_eq!(b.actions[i * 2], t / 1000.0);
            let goal = [b.goals[i * 2], b.goals[i * 2 + 1]];
            let source = if goal[1] == -1.0 {
                GoalSource::Rollout
            } else if goal[1] == 0.0 {
                // A future achieved goal: step k > t of the same episode.
                assert!(goal[0] > t && goal[0] <= 50.0, "{goal:?} at t={t}");
                GoalSource::Future
            } else {
                assert!((0.0..1.0).contains(&goal[0]) && (0.0..1.0).contains(&goal[1]));
                GoalSource::Prior
            };
            seen[source as usize] += 1;
            // Achieved at t+1 is (t + 1, 0).
            let expected = -((goal[0] - (t + 1.0)).powi(2) + goal[1].powi(2)).sqrt();
            assert!((b.rewards[i] - expected).abs() < 1e-5);
        }
        assert_eq!(seen, counts);
        for (got, p) in seen.iter().zip([0.2, 0.2, 0.6]) {
            let share = *got as f64 / 4000.0;
            assert!((share - p).abs() < 0.03, "{seen:?}");
        }
        assert_eq!(b.oldest_policy_version, 0);
        // The batch is a valid wire message.
        let mut reply = wsc_proto::messages::SampleReply::Batch(b);
        assert!(reply.validate().is_ok());
        if let wsc_proto::messages::SampleReply::Batch(b) = &mut reply {
            b.observations.clear();
            b.next_observations.clear();
        }
        assert!(reply.validate().is_ok());
    }

    /// A VAE-method episode: goals and achieved goals are the observation latents (3 numbers).
    fn vae_episode(index: u64, steps: u32, rng: &mut impl Rng) -> wsc_proto::messages::Episode {
        let mut e = episode(index, steps);
        e.observation_latents = (0..e.observation_latents.len())
            .map(|_| rng.gen_range(-2.0..2.0))
            .collect();
        e.achieved = e.observation_latents.clone();
        e.goal_dim = 3;
        e.goal = (0..3).map(|_| rng.gen_range(-2.0..2.0)).collect();
        e
    }

    #[test]
    fn each_method_relabels_with_its_own_mix_and_its_rewards_agree_with_numpy() {
        let task = Task::by_name("push1").unwrap();
        let wsc = Relabeller::new(&RelabelConfig::default(), task, Method::Wsc).unwrap();
        assert_eq!(wsc.fractions().1, task.goal_fraction());
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for (method, prior) in [
            (Method::Her, 0.0f32),
            (Method::Rig, 0.5),
            (Method::SkewFit, 0.5),
            (Method::SkewFitPred, 0.5),
        ] {
            let r = Relabeller::new(&RelabelConfig::default(), task, method).unwrap();
            let (rollout, p, future) = r.fractions();
            assert_eq!((rollout, p), (0.2, prior), "{method}");
            assert!((future - (0.8 - prior)).abs() < 1e-6, "{method}");
            let mut store = EpisodeStore::new(10_000);
            for i in 0..8 {
                store.insert(vae_episode(i, 50, &mut rng)).unwrap();
            }
            let mut counts = [0u64; 3];
            let n = 4000;
            let b = r.sample(&store, None, n, false, &mut rng, &mut counts);
            for (source, (&count, want)) in counts.iter().zip([rollout, p, future]).enumerate() {
                let want = f64::from(want);
                let sd = (f64::from(n) * want * (1.0 - want)).sqrt();
                assert!(
                    (count as f64 - f64::from(n) * want).abs() <= 5.0 * sd + 1.0,
                    "{method}, source {source}: {count} of {n}, want {want}"
                );
            }
            // The reward of each transition from the batch alone: -||z(s') - z_g||.
            let script = r#"
import json, sys
import numpy as np
d = json.load(sys.stdin)
z_next = np.array(d["next"], dtype=np.float64).reshape(-1, 3)
goals = np.array(d["goals"], dtype=np.float64).reshape(-1, 3)
print(json.dumps([float(x) for x in -np.linalg.norm(z_next - goals, axis=1)]))
"#;
            let input = serde_json::json!({"next": b.next_observation_latents, "goals": b.goals});
            let want = crate::numpy_check::floats(&crate::numpy_check::run(script, &input));
            assert_eq!(want.len(), b.rewards.len());
            for (i, (&got, &want)) in b.rewards.iter().zip(&want).enumerate() {
                assert!(
                    (f64::from(got) - want).abs() < 1e-5,
                    "{method}, transition {i}: reward {got}, numpy {want}"
                );
            }
        }
    }

    /// SkewFit+DR: the batch carries the VAE part of each goal, and the reward is
    /// -||e_I(s') - g_I|| - alpha ||z(s') - z_g|| on the whole goal, which the test finds again from
    /// its VAE part (every stored latent is a distinct random draw) and hands to NumPy.
    #[test]
    fn skewfit_dr_rewards_both_spaces_and_its_goals_are_replay_images() {
        let task = Task::by_name("push1").unwrap();
        let mut r = Relabeller::new(&RelabelConfig::default(), task, Method::SkewFitDr).unwrap();
        assert_eq!(r.fractions(), (0.2, 0.5, 0.3));
        assert!(
            r.goals_from_replay(),
            "a DR goal needs both encodings of one image"
        );
        r.set_vae_reward_weight(0.5);
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let mut store = EpisodeStore::new(10_000);
        // Full rows [z (3) ; e_I (2)] by their VAE part.
        let mut full: Vec<Vec<f32>> = Vec::new();
        for i in 0..6 {
            let mut e = vae_episode(i, 20, &mut rng);
            e.goal_dim = 5;
            e.goal = (0..5).map(|_| rng.gen_range(-2.0..2.0)).collect();
            full.push(e.goal.clone());
            e.achieved = e
                .observation_latents
                .chunks(3)
                .flat_map(|z| {
                    let e_i = [rng.gen::<f32>(), rng.gen::<f32>()];
                    full.push([z, &e_i[..]].concat());
                    // The actor's own VAE part is stale once the replay re-encodes; the replay
                    // must use its served latents, so the stored copy here is wrong on purpose.
                    [z[0] + 9.0, z[1] + 9.0, z[2] + 9.0, e_i[0], e_i[1]]
                })
                .collect();
            store.insert(e).unwrap();
        }
        let find = |vae: &[f32]| -> Vec<f32> {
            full.iter()
                .find(|row| row[..3] == vae[..])
                .unwrap_or_else(|| panic!("{vae:?} is no stored latent or rollout goal"))
                .clone()
        };
        let b = r.sample(&store, None, 3000, false, &mut rng, &mut [0; 3]);
        assert_eq!((b.goal_dim, b.goals.len()), (3, 3000 * 3));
        let goals: Vec<f32> = b.goals.chunks(3).flat_map(find).collect();
        let achieved: Vec<f32> = b
            .next_observation_latents
            .chunks(3)
            .flat_map(find)
            .collect();
        let script = r#"
import json, sys
import numpy as np
d = json.load(sys.stdin)
g = np.array(d["goals"], dtype=np.float64).reshape(-1, 5)
a = np.array(d["achieved"], dtype=np.float64).reshape(-1, 5)
r = -np.linalg.norm(a[:, 3:] - g[:, 3:], axis=1) - 0.5 * np.linalg.norm(a[:, :3] - g[:, :3], axis=1)
print(json.dumps([float(x) for x in r]))
"#;
        let input = serde_json::json!({"goals": goals, "achieved": achieved});
        let want = crate::numpy_check::floats(&crate::numpy_check::run(script, &input));
        for (i, (&got, &want)) in b.rewards.iter().zip(&want).enumerate() {
            assert!(
                (f64::from(got) - want).abs() < 1e-5,
                "transition {i}: reward {got}, numpy {want}"
            );
        }
        // Replay goals for the actors carry both parts of one stored image.
        let mut goal = Vec::new();
        r.extend_with_replay_goal(&store, None, &mut rng, &mut goal);
        assert_eq!(goal, find(&goal[..3]));
    }

    #[test]
    fn rig_prior_goals_come_from_the_vae_prior() {
        let task = Task::by_name("push1").unwrap();
        let config = RelabelConfig {
            rollout_goal_fraction: 0.0,
            prior_goal_fraction: Some(1.0),
        };
        let r = Relabeller::new(&config, task, Method::Rig).unwrap();
        let mut store = EpisodeStore::new(10_000);
        for i in 0..5 {
            store.insert(episode(i, 50)).unwrap();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let b = r.sample(&store, None, 2000, false, &mut rng, &mut [0; 3]);
        let n = b.goals.len() as f32;
        let mean = b.goals.iter().sum::<f32>() / n;
        let var = b.goals.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / n;
        // Uniform[0, 1] would give mean 0.5 and variance 1/12.
        assert!(mean.abs() < 0.05 && (var - 1.0).abs() < 0.1, "{mean} {var}");
    }

    #[test]
    fn skewfit_replay_goals_follow_the_skewed_weights_and_rewards_agree_with_numpy() {
        let task = Task::by_name("pickup").unwrap();
        let config = RelabelConfig {
            rollout_goal_fraction: 0.0,
            prior_goal_fraction: Some(1.0),
        };
        let mut r = Relabeller::new(&config, task, Method::SkewFit).unwrap();
        r.take_prior_goals_from_replay();
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut store = EpisodeStore::new(10_000);
        for i in 0..4 {
            store.insert(vae_episode(i, 10, &mut rng)).unwrap();
        }
        // Before there is a skewed pool, goals are stored next observations drawn uniformly.
        let uniform = r.sample(&store, None, 200, false, &mut rng, &mut [0; 3]);
        let next_latents = |k: u64| {
            let at = store.locate(k).unwrap();
            at.latents[(at.step + 1) * 3..(at.step + 2) * 3].to_vec()
        };
        let stored: Vec<Vec<f32>> = (0..40).map(next_latents).collect();
        let which = |goal: &[f32]| stored.iter().position(|z| z[..] == goal[..]);
        assert!(uniform.goals.chunks(3).all(|g| which(g).is_some()));

        let log_density: Vec<f64> = (0..40).map(|_| rng.gen_range(-3.0..0.0)).collect();
        let mut pool = SkewPool::new(-1.0, 0, (0..40).collect(), log_density.clone(), 40).unwrap();
        pool.refresh(store.first_transition());
        let n = 40_000u32;
        let b = r.sample(&store, Some(&pool), n, false, &mut rng, &mut [0; 3]);
        let mut counts = [0f64; 40];
        for goal in b.goals.chunks(3) {
            counts[which(goal).expect("a goal is a stored next observation")] += 1.0;
        }
        // rlkit's weights in NumPy, and the rewards from the batch alone.
        let script = r#"
import json, sys
import numpy as np
d = json.load(sys.stdin)
lp = -1.0 * np.array(d["log_density"], dtype=np.float64)
w = np.exp(lp - np.mean(lp))
z_next = np.array(d["next"], dtype=np.float64).reshape(-1, 3)
goals = np.array(d["goals"], dtype=np.float64).reshape(-1, 3)
print(json.dumps({"p": [float(x) for x in w / np.sum(w)],
                  "rewards": [float(x) for x in -np.linalg.norm(z_next - goals, axis=1)]}))
"#;
        let input = serde_json::json!({
            "log_density": log_density,
            "next": b.next_observation_latents,
            "goals": b.goals,
        });
        let v = crate::numpy_check::run(script, &input);
        let p = crate::numpy_check::floats(&v["p"]);
        // Total variation against NumPy's weights, within twice what 40,000 draws leave by chance.
        let tv: f64 = counts
            .iter()
            .zip(&p)
            .map(|(c, p)| (c / f64::from(n) - p).abs())
            .sum::<f64>()
            / 2.0;
        let chance: f64 = p
            .iter()
            .map(|p| (p * (1.0 - p) / f64::from(n)).sqrt() * (2.0 / std::f64::consts::PI).sqrt())
            .sum::<f64>()
            / 2.0;
        assert!(tv < 2.0 * chance, "total variation {tv}, chance {chance}");
        let (rare, common) = (argmin(&log_density), argmax(&log_density));
        assert!(counts[rare] > 5.0 * counts[common], "{counts:?}");
        for (i, (&got, want)) in b
            .rewards
            .iter()
            .zip(crate::numpy_check::floats(&v["rewards"]))
            .enumerate()
        {
            assert!(
                (f64::from(got) - want).abs() < 1e-5,
                "transition {i}: reward {got}, numpy {want}"
            );
        }
    }

    fn argmin(v: &[f64]) -> usize {
        (0..v.len()).min_by(|&a, &b| v[a].total_cmp(&v[b])).unwrap()
    }

    fn argmax(v: &[f64]) -> usize {
        (0..v.len()).max_by(|&a, &b| v[a].total_cmp(&v[b])).unwrap()
    }

    #[test]
    fn task_table_and_bad_fractions() {
        let push3 = Task::by_name("push3").unwrap();
        let r = Relabeller::new(&RelabelConfig::default(), push3, Method::Wsc).unwrap();
        assert_eq!(r.fractions().1, push3.goal_fraction());
        let bad = RelabelConfig {
            rollout_goal_fraction: 0.7,
            prior_goal_fraction: Some(0.5),
        };
        assert!(matches!(
            Relabeller::new(&bad, push3, Method::Wsc),
            Err(RelabelError::Sum { .. })
        ));
    }
}
