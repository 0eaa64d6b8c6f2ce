//! The run's method, `method = "wsc"` (the default) or `method = "rig"` at the top of a run
//! configuration file, and what it decides about goals. Every process of a run reads the same file:
//!
//! | | WSC | RIG |
//! |---|---|---|
//! | goal and achieved goal | `e_I(s)` normalised by the z range, `|I|` numbers | the VAE mean of `s` |
//! | prior p(z_g) for exploration and relabelling | Uniform[0, 1]^`|I|` | N(0, I) (the VAE prior) |
//! | reward | `-||e_I(s') - z_g||` | `-||z(s') - z_g||` |
//!
//! Everything else (replay, relabelling fractions, SAC, the policy's VAE observation) is shared, so a
//! WSC and a RIG run at the same budget differ only in the goal space.

use std::path::Path;

use rand::Rng;

use crate::config_file::{self, ConfigError};
pub use wsc_proto::messages::SampleKind as Method;

/// The methods this build can train.
pub const SUPPORTED: [Method; 2] = [Method::Wsc, Method::Rig];

/// Reads `method` from the run configuration file (WSC without a file or without the key), refusing
/// a method this build cannot train.
pub fn load(path: Option<&Path>) -> Result<Method, ConfigError> {
    let method: Method = config_file::load_section(path, "method")?;
    check(method).map_err(|e| ConfigError::Parse {
        path: path.map(Path::to_path_buf).unwrap_or_default(),
        reason: e.to_string(),
    })?;
    Ok(method)
}

/// A method this build cannot train.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("method {method} is not implemented; the supported methods are {}", SUPPORTED.map(Method::name).join(", "))]
pub struct UnsupportedMethod {
    pub method: Method,
}

/// `Ok` for a method this build trains.
pub fn check(method: Method) -> Result<(), UnsupportedMethod> {
    if SUPPORTED.contains(&method) {
        Ok(())
    } else {
        Err(UnsupportedMethod { method })
    }
}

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
    fn read_from_the_top_of_a_run_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("run.toml");
        std::fs::write(&p, "[learner]\nbatch_size = 3\n").unwrap();
        assert_eq!(load(Some(&p)).unwrap(), Method::Wsc);
        assert_eq!(load(None).unwrap(), Method::Wsc);
        std::fs::write(&p, "method = \"rig\"\n[learner]\nbatch_size = 3\n").unwrap();
        assert_eq!(load(Some(&p)).unwrap(), Method::Rig);
        std::fs::write(&p, "method = \"skewfit\"\n").unwrap();
        let err = load(Some(&p)).unwrap_err().to_string();
        assert!(
            err.contains("skewfit is not implemented") && err.contains("wsc, rig"),
            "{err}"
        );
        std::fs::write(&p, "method = \"rgi\"\n").unwrap();
        let err = load(Some(&p)).unwrap_err().to_string();
        assert!(err.contains("rgi") && err.contains("run.toml"), "{err}");
    }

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
