//! What the run's method (`method` at the top of the run file, `wsc_config::RunConfig`) decides about
//! goals. Every process of a run reads the same file:
//!
//! | | WSC | HER, RIG, Skew-Fit |
//! |---|---|---|
//! | goal and achieved goal | `e_I(s)` normalised by the z range, `|I|` numbers | the VAE mean of `s` |
//! | prior p(z_g) for exploration | Uniform[0, 1]^`|I|` | N(0, I) (the VAE prior); Skew-Fit on Pickup and Door: replay images, skewed |
//! | relabelling with prior goals (default) | the task's fraction | HER none, RIG and Skew-Fit half |
//! | reward | `-||e_I(s') - z_g||` | `-||z(s') - z_g||` |
//!
//! SkewFit+DR is Skew-Fit whose goals carry both: the VAE mean, which the policy is conditioned on,
//! then e_I of the same image, and whose reward is `-||e_I(s') - g_I|| - alpha ||z(s') - z_g||`
//! ([`GoalLayout`]).
//!
//! Everything else (replay, SAC, the policy's VAE observation) is shared, so runs of two methods at
//! the same budget differ only in the goal space and the relabelling mix.

use rand::Rng;

pub use wsc_proto::messages::SampleKind as Method;

/// How a method's goal vectors are laid out on the wire (episodes' goals and achieved goals, replay
/// goals): `vae` observation-VAE latents, then `disentangled` normalised e_I numbers. WSC has only
/// the second part, HER, RIG, SkewFit and SkewFit+pred only the first, SkewFit+DR both: its policy
/// is conditioned on the VAE part and rewarded mostly in the other.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GoalLayout {
    pub vae: usize,
    pub disentangled: usize,
}

impl GoalLayout {
    /// The layout of `method` for `interest` = |I| and a VAE of `vae_latents`.
    pub fn new(method: Method, interest: usize, vae_latents: usize) -> Self {
        Self {
            vae: if method.goals_in_vae_space() {
                vae_latents
            } else {
                0
            },
            disentangled: if method.uses_disentangled_space() {
                interest
            } else {
                0
            },
        }
    }

    /// The layout of stored goals of `goal_dim` numbers beside observation latents of `latent_dim`.
    pub fn of_stored(method: Method, goal_dim: usize, latent_dim: usize) -> Self {
        match (
            method.goals_in_vae_space(),
            method.uses_disentangled_space(),
        ) {
            (true, true) => Self {
                vae: latent_dim,
                disentangled: goal_dim.saturating_sub(latent_dim),
            },
            (true, false) => Self {
                vae: goal_dim,
                disentangled: 0,
            },
            _ => Self {
                vae: 0,
                disentangled: goal_dim,
            },
        }
    }

    /// Numbers per goal on the wire.
    pub fn dim(&self) -> usize {
        self.vae + self.disentangled
    }

    /// Numbers of the goal the policy is conditioned on: its first `policy_dim` (the VAE part where
    /// there is one).
    pub fn policy_dim(&self) -> usize {
        if self.vae > 0 {
            self.vae
        } else {
            self.disentangled
        }
    }

    /// One goal from the method's prior: N(0, I) for the VAE part, Uniform[0, 1] for e_I, appended
    /// to `out` (the replay's batches are built in place).
    pub fn extend_with_prior_goal(&self, rng: &mut impl Rng, out: &mut Vec<f32>) {
        out.extend((0..self.vae).map(|_| standard_normal(rng)));
        out.extend((0..self.disentangled).map(|_| rng.gen::<f32>()));
    }

    /// One goal from the method's prior.
    pub fn prior_goal(&self, rng: &mut impl Rng) -> Vec<f32> {
        let mut goal = Vec::with_capacity(self.dim());
        self.extend_with_prior_goal(rng, &mut goal);
        goal
    }

    /// The reward of reaching `achieved` for `goal` (both laid out as this layout says): the
    /// negative distance in the one space there is, and with both SkewFit+DR's
    /// -||a_I - g_I|| - `vae_weight` ||a_VAE - g_VAE||.
    pub fn reward(&self, goal: &[f32], achieved: &[f32], vae_weight: f32) -> f32 {
        let distance = |range: std::ops::Range<usize>| {
            goal[range.clone()]
                .iter()
                .zip(&achieved[range])
                .map(|(g, a)| (g - a) * (g - a))
                .sum::<f32>()
                .sqrt()
        };
        let vae = distance(0..self.vae);
        if self.disentangled == 0 {
            return -vae;
        }
        let disentangled = distance(self.vae..self.dim());
        if self.vae == 0 {
            -disentangled
        } else {
            -disentangled - vae_weight * vae
        }
    }
}

/// A standard normal draw (Box-Muller; one of the pair is dropped, which costs little at these
/// batch sizes and keeps the draw stateless).
fn standard_normal(rng: &mut impl Rng) -> f32 {
    // 1 - u lies in (0, 1], so the logarithm is finite.
    let u1: f64 = 1.0 - rng.gen::<f64>();
    let u2: f64 = rng.gen();
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn priors_have_the_right_distribution() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let n = 20_000;
        let wsc = GoalLayout::new(Method::Wsc, n, 7).prior_goal(&mut rng);
        assert!(wsc.iter().all(|x| (0.0..1.0).contains(x)));
        let rig = GoalLayout::new(Method::Rig, 3, n).prior_goal(&mut rng);
        let mean = rig.iter().sum::<f32>() / n as f32;
        let var = rig.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / n as f32;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
        assert!(rig.iter().all(|x| x.is_finite()));
        let dr = GoalLayout::new(Method::SkewFitDr, 2, 4);
        let goal = dr.prior_goal(&mut rng);
        assert_eq!(goal.len(), 6);
        assert!(goal[4..].iter().all(|x| (0.0..1.0).contains(x)));
    }

    #[test]
    fn layouts_put_the_vae_part_first_and_the_policy_sees_it() {
        let layout = |m| GoalLayout::new(m, 2, 256);
        assert_eq!(
            (layout(Method::Wsc).dim(), layout(Method::Wsc).policy_dim()),
            (2, 2)
        );
        assert_eq!(
            (layout(Method::Rig).dim(), layout(Method::Rig).policy_dim()),
            (256, 256)
        );
        let dr = layout(Method::SkewFitDr);
        assert_eq!((dr.dim(), dr.policy_dim()), (258, 256));
        for m in Method::ALL {
            assert_eq!(
                GoalLayout::of_stored(m, layout(m).dim(), 256),
                layout(m),
                "{m}"
            );
        }
    }

    /// Each method's reward against the formula written out with other arithmetic (f64).
    #[test]
    fn rewards_are_the_distances_of_each_space() {
        let goal = [0.5f32, -1.0, 2.0, 0.25, 0.75];
        let achieved = [1.5f32, 1.0, 0.0, 0.5, 0.25];
        let norm = |a: &[f32], b: &[f32]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (f64::from(*x) - f64::from(*y)).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let (v, i) = (
            norm(&goal[..3], &achieved[..3]),
            norm(&goal[3..], &achieved[3..]),
        );
        let dr = GoalLayout::new(Method::SkewFitDr, 2, 3);
        for alpha in [0.0f32, 1.0, 0.3] {
            let r = dr.reward(&goal, &achieved, alpha);
            assert!(
                (f64::from(r) + i + f64::from(alpha) * v).abs() < 1e-6,
                "{alpha}"
            );
        }
        let rig = GoalLayout::new(Method::Rig, 2, 5);
        assert!(
            (f64::from(rig.reward(&goal, &achieved, 0.0)) + norm(&goal, &achieved)).abs() < 1e-6
        );
        let wsc = GoalLayout::new(Method::Wsc, 5, 3);
        assert!(
            (f64::from(wsc.reward(&goal, &achieved, 0.0)) + norm(&goal, &achieved)).abs() < 1e-6
        );
    }
}
