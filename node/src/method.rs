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
//! Everything else (replay, SAC, the policy's VAE observation) is shared, so runs of two methods at
//! the same budget differ only in the goal space and the relabelling mix.

use rand::Rng;

pub use wsc_proto::messages::SampleKind as Method;

/// The goal dimension: `|I|` for WSC, the VAE latent size for the VAE-space methods.
pub fn goal_dim(method: Method, interest: usize, vae_latents: usize) -> usize {
    if method.goals_in_vae_space() {
        vae_latents
    } else {
        interest
    }
}

/// One goal of dimension `dim` from the method's prior.
pub fn prior_goal(method: Method, dim: usize, rng: &mut impl Rng) -> Vec<f32> {
    let mut goal = Vec::with_capacity(dim);
    extend_with_prior_goal(method, dim, rng, &mut goal);
    goal
}

/// Appends one prior goal to `out` (the replay's batches are built in place).
pub fn extend_with_prior_goal(method: Method, dim: usize, rng: &mut impl Rng, out: &mut Vec<f32>) {
    if method.goals_in_vae_space() {
        out.extend((0..dim).map(|_| standard_normal(rng)));
    } else {
        out.extend((0..dim).map(|_| rng.gen::<f32>()));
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
        let wsc = prior_goal(Method::Wsc, n, &mut rng);
        assert!(wsc.iter().all(|x| (0.0..1.0).contains(x)));
        let rig = prior_goal(Method::Rig, n, &mut rng);
        let mean = rig.iter().sum::<f32>() / n as f32;
        let var = rig.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / n as f32;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
        assert!(rig.iter().all(|x| x.is_finite()));
        assert_eq!(goal_dim(Method::Wsc, 2, 256), 2);
        assert_eq!(goal_dim(Method::Rig, 2, 256), 256);
    }
}
