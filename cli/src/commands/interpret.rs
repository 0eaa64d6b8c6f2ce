//! The paper's interpretability study ("Is the learned policy interpretable?") for Push tasks: sweep the
//! latent goal over a grid of `[z_min, z_max]` on the two dimensions of I (normalised `[0, 1]^2`), roll
//! out the deterministic policy from the same start state for every grid goal, and measure how well each
//! latent goal dimension predicts the final object coordinate (Pearson). `interpret.png` draws the
//! object trajectories over the first frame, coloured by grid goal.
//!
//! For the methods whose goals are VAE latents, the paper sweeps "the latent dimensions that have the
//! highest correlations with the true object XY positions". Here those are found on the evaluation goal
//! images (their VAE means against their true factors), each swept from the 5th to the 95th percentile
//! of its values there (the counterpart of `[z_min, z_max]`), oriented so that the sweep runs the way the
//! object's coordinate grows, with every other dimension held at the goal images' mean encoding (the
//! paper does not say; this is a goal the encoder actually produces).
//!
//! Trajectories are drawn in image coordinates through a table-plane homography fitted here from
//! rendered frames: the puck is placed at known positions with `Env::set_factors` and its blue pixels
//! located, so the drawing needs no knowledge of the camera model.

use std::path::Path;
use wsc_plots::{RgbView, Trajectory, TrajectoryFigure};

use anyhow::{bail, Context};
use serde::Serialize;
use wsc_actor::agent::Agent;
use wsc_actor::rollout::{episode_seed, run_episode, Goal};
use wsc_envs::{Env, Family};

const SIZE: usize = 48;
const SCALE: usize = 8;

#[derive(Debug, Serialize)]
pub struct Interpretability {
    pub grid: usize,
    pub seeds: usize,
    /// Pearson between goal dimension k (of I) and the final coordinate of factor I_k.
    pub pearson: Vec<(String, f64)>,
    /// VAE-space goals: the two swept latent dimensions and how they were chosen.
    pub vae_dimensions: Option<Vec<SweptDimension>>,
}

/// One latent dimension of a VAE-space sweep.
#[derive(Debug, Clone, Serialize)]
pub struct SweptDimension {
    pub factor: String,
    pub dimension: usize,
    /// Its Pearson with the factor on the goal images (the sweep runs along the sign).
    pub pearson_on_goal_images: f64,
    /// The sweep's ends: the 5th and 95th percentiles of the dimension on the goal images.
    pub low: f32,
    pub high: f32,
}

/// Where grid goals (normalised `[0, 1]^2`) lie in the goal space.
enum Sweep {
    /// WSC: the grid is the normalised goal space itself.
    Disentangled,
    /// VAE latents: the grid runs along two dimensions; the rest stay at `base`.
    Vae {
        base: Vec<f32>,
        dimensions: Vec<SweptDimension>,
    },
}

impl Sweep {
    fn goal(&self, g: [f32; 2]) -> Vec<f32> {
        match self {
            Self::Disentangled => g.to_vec(),
            Self::Vae { base, dimensions } => {
                let mut goal = base.clone();
                for (d, s) in dimensions.iter().enumerate() {
                    let t = if s.pearson_on_goal_images >= 0.0 {
                        g[d]
                    } else {
                        1.0 - g[d]
                    };
                    goal[s.dimension] = s.low + (s.high - s.low) * t;
                }
                goal
            }
        }
    }

    /// The VAE sweep from the goal images' encodings (`achieved`, M x `dim`) and true factors
    /// (M x `k`) for the factors `interest`; the second factor takes the best dimension the first did
    /// not. Why there is none when no dimension varies with a factor.
    fn vae(
        achieved: &[f32],
        dim: usize,
        factors: &[f32],
        k: usize,
        interest: [usize; 2],
        names: [&str; 2],
    ) -> Result<Self, String> {
        let m = achieved.len() / dim.max(1);
        if m < 3 || dim < 2 {
            return Err(
                "a VAE-space sweep needs at least 3 goal images and 2 latent dimensions".into(),
            );
        }
        let column = |j: usize, width: usize, values: &[f32]| -> Vec<f32> {
            values.iter().skip(j).step_by(width).copied().collect()
        };
        let mut dimensions = Vec::new();
        for (factor, name) in interest.into_iter().zip(names) {
            let target: Vec<f64> = column(factor, k, factors)
                .iter()
                .map(|&v| f64::from(v))
                .collect();
            let (dimension, r) = (0..dim)
                .filter(|d| {
                    dimensions
                        .iter()
                        .all(|s: &SweptDimension| s.dimension != *d)
                })
                .map(|d| {
                    let x: Vec<f64> = column(d, dim, achieved)
                        .iter()
                        .map(|&v| f64::from(v))
                        .collect();
                    (d, pearson(&x, &target))
                })
                .filter(|(_, r)| r.is_finite())
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .ok_or_else(|| {
                    let spread = |values: &[f32]| {
                        let (lo, hi) = values
                            .iter()
                            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &v| {
                                (lo.min(v), hi.max(v))
                            });
                        hi - lo
                    };
                    let latent_spreads: Vec<f32> = (0..dim)
                        .map(|d| spread(&column(d, dim, achieved)))
                        .collect();
                    format!(
                        "no latent dimension varies with {name} on the {m} goal images \
                         ({name} spans {}; the latents span {latent_spreads:?})",
                        spread(&column(factor, k, factors))
                    )
                })?;
            let mut values = column(dimension, dim, achieved);
            values.sort_by(f32::total_cmp);
            let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
            dimensions.push(SweptDimension {
                factor: name.to_string(),
                dimension,
                pearson_on_goal_images: r,
                low: at(0.05),
                high: at(0.95),
            });
        }
        let base = (0..dim)
            .map(|d| column(d, dim, achieved).iter().sum::<f32>() / m as f32)
            .collect();
        Ok(Self::Vae { base, dimensions })
    }
}

fn pearson(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx).powi(2);
        syy += (b - my).powi(2);
    }
    sxy / (sxx * syy).sqrt()
}

/// Centroid of the target puck's blue pixels, if enough are visible.
fn blue_centroid(image: &[u8]) -> Option<(f64, f64)> {
    let (mut n, mut su, mut sv) = (0.0, 0.0, 0.0);
    for (i, p) in image.chunks_exact(3).enumerate() {
        let (r, g, b) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        if b > 150.0 && b > r + 80.0 && b > g + 30.0 {
            n += 1.0;
            su += (i % SIZE) as f64 + 0.5;
            sv += (i / SIZE) as f64 + 0.5;
        }
    }
    (n >= 4.0).then(|| (su / n, sv / n))
}

/// A table-plane point (x, y) and the pixel (u, v) it appears at.
type Correspondence = ((f64, f64), (f64, f64));

/// Solves the 8x8 normal equations of the direct linear transform (h33 = 1).
fn fit_homography(points: &[Correspondence]) -> Option<[f64; 8]> {
    let mut a = [[0.0f64; 9]; 8];
    for &((x, y), (u, v)) in points {
        for row in [
            [x, y, 1.0, 0.0, 0.0, 0.0, -x * u, -y * u, u],
            [0.0, 0.0, 0.0, x, y, 1.0, -x * v, -y * v, v],
        ] {
            for i in 0..8 {
                for j in 0..9 {
                    a[i][j] += row[i] * row[j];
                }
            }
        }
    }
    // Gaussian elimination with partial pivoting.
    for c in 0..8 {
        let p = (c..8).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-12 {
            return None;
        }
        a.swap(c, p);
        let pivot = a[c];
        for (r, row) in a.iter_mut().enumerate() {
            if r != c {
                let f = row[c] / pivot[c];
                for (x, p) in row.iter_mut().zip(pivot).skip(c) {
                    *x -= f * p;
                }
            }
        }
    }
    let mut h = [0.0; 8];
    for i in 0..8 {
        h[i] = a[i][8] / a[i][i];
    }
    Some(h)
}

fn project(h: &[f64; 8], (x, y): (f64, f64)) -> (f64, f64) {
    let w = h[6] * x + h[7] * y + 1.0;
    (
        (h[0] * x + h[1] * y + h[2]) / w,
        (h[3] * x + h[4] * y + h[5]) / w,
    )
}

/// Table-plane xy of the target puck -> pixel coordinates of the 48x48 frame.
fn calibrate(env: &mut Env) -> anyhow::Result<[f64; 8]> {
    let task = env.task();
    let specs = task.factors();
    let interest = task.interest();
    let (ix, iy) = (interest[0], interest[1]);
    let mut points = Vec::new();
    for a in 0..4 {
        for b in 0..4 {
            env.reset(0)?;
            // Every factor at the middle of its range, except the puck on a 4x4 grid and the hand in the
            // far corner, so it does not hide the puck.
            let mut f: Vec<f32> = specs.iter().map(|s| (s.low + s.high) / 2.0).collect();
            let t = |k: usize, s: f32| specs[k].low + (specs[k].high - specs[k].low) * s;
            f[ix] = t(ix, 0.1 + 0.8 * a as f32 / 3.0);
            f[iy] = t(iy, 0.1 + 0.8 * b as f32 / 3.0);
            f[0] = if a < 2 { specs[0].high } else { specs[0].low };
            f[1] = if b < 2 { specs[1].high } else { specs[1].low };
            let Ok(achieved) = env.set_factors(&f) else {
                continue;
            };
            if let Some(px) = blue_centroid(&env.render()?) {
                points.push(((f64::from(achieved[ix]), f64::from(achieved[iy])), px));
            }
        }
    }
    if points.len() < 6 {
        bail!(
            "only {} puck positions were visible for calibration",
            points.len()
        );
    }
    fit_homography(&points).context("calibration points are degenerate")
}

/// The evaluation goal images and their true factors (row-major M x K), from which a VAE-space sweep
/// chooses its dimensions.
pub struct GoalImages<'a> {
    pub images: &'a [u8],
    pub factors: &'a [f32],
}

/// What the study found for one run.
pub enum Study {
    /// Not a Push task with two factors of interest.
    NotApplicable,
    /// A VAE goal space with nothing to sweep along (too few goal images or latents, or no latent
    /// with a finite Pearson with a factor, as a collapsed encoder gives): why.
    NothingToSweep(String),
    Measured(Interpretability),
}

/// Runs the study for a Push task with two factors of interest, writing `interpret.png` into
/// `out_dir`.
pub fn study(
    env: &mut Env,
    agent: &Agent,
    grid: usize,
    seeds: usize,
    goal_images: GoalImages<'_>,
    out_dir: &Path,
) -> anyhow::Result<Study> {
    let task = env.task();
    if !matches!(task.family, Family::Push { .. }) || task.interest().len() != 2 {
        return Ok(Study::NotApplicable);
    }
    let homography = calibrate(env)?;
    let interest = task.interest();
    let specs = task.factors();
    let k = specs.len();
    let sweep = if agent.method().goals_in_vae_space() {
        // The VAE means, the policy's goal space (SkewFit+DR's goals carry e_I after them, unseen).
        let (latents, _) = agent.observe_many(goal_images.images);
        match Sweep::vae(
            &latents,
            agent.latent_dim(),
            goal_images.factors,
            k,
            [interest[0], interest[1]],
            [&specs[interest[0]].name, &specs[interest[1]].name],
        ) {
            Ok(sweep) => sweep,
            Err(why) => return Ok(Study::NothingToSweep(why)),
        }
    } else {
        Sweep::Disentangled
    };
    let (mut goals, mut finals) = (vec![Vec::new(); 2], vec![Vec::new(); 2]);
    let mut first_frame = Vec::new();
    let mut trajectories = Vec::new();
    for seed in 0..seeds {
        for gi in 0..grid {
            for gj in 0..grid {
                let g = [gi as f32 / (grid - 1) as f32, gj as f32 / (grid - 1) as f32];
                let goal = Goal {
                    latent: sweep.goal(g),
                    factors: None,
                };
                let r = run_episode(
                    env,
                    agent,
                    episode_seed(1, "interpret", 0, seed as u64),
                    goal,
                    true,
                    || true,
                )?
                .expect("interpretability episodes are never abandoned");
                let path: Vec<(f64, f64)> = r
                    .factors
                    .chunks_exact(k)
                    .map(|f| (f64::from(f[interest[0]]), f64::from(f[interest[1]])))
                    .collect();
                let last = *path.last().expect("an episode has states");
                for d in 0..2 {
                    goals[d].push(f64::from(g[d]));
                    finals[d].push(if d == 0 { last.0 } else { last.1 });
                }
                if seed == 0 {
                    if first_frame.is_empty() {
                        first_frame = r.frames[..SIZE * SIZE * 3].to_vec();
                    }
                    trajectories.push((g, path));
                }
            }
        }
    }
    let pearson = (0..2)
        .map(|d| {
            (
                format!("goal {d} vs final {}", specs[interest[d]].name),
                pearson(&goals[d], &finals[d]),
            )
        })
        .collect();

    // The first frame, enlarged, with every seed-0 trajectory of the goal's factors projected into
    // it: red grows along goal dimension 0 and blue along goal dimension 1.
    let trajectories = trajectories
        .iter()
        .map(|(g, path)| Trajectory {
            points: path.iter().map(|&p| project(&homography, p)).collect(),
            colour: [(g[0] * 255.0) as u8, 60, (g[1] * 255.0) as u8],
        })
        .collect();
    let names = [&specs[interest[0]].name, &specs[interest[1]].name];
    let axes = match &sweep {
        Sweep::Disentangled => format!(
            "colour: red = goal dimension 0 ({}), blue = goal dimension 1 ({})",
            names[0], names[1]
        ),
        Sweep::Vae { dimensions, .. } => format!(
            "colour: red = VAE dimension {} (most correlated with {}), blue = VAE dimension {} ({})",
            dimensions[0].dimension, names[0], dimensions[1].dimension, names[1]
        ),
    };
    let figure = TrajectoryFigure {
        title: format!("{}: where the policy takes the goal factors", task.name),
        background: RgbView::new(SIZE as u32, SIZE as u32, &first_frame),
        zoom: SCALE as u32,
        trajectories,
        caption: vec![
            format!(
                "{} goals on a {grid} x {grid} grid of the goal space, one episode each",
                grid * grid
            ),
            axes,
        ],
    };
    wsc_plots::write_trajectory_figure(&figure, &out_dir.join("interpret.png"))?;
    Ok(Study::Measured(Interpretability {
        grid,
        seeds,
        pearson,
        vae_dimensions: match sweep {
            Sweep::Disentangled => None,
            Sweep::Vae { dimensions, .. } => Some(dimensions),
        },
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homography_recovers_a_projective_map() {
        let h = [30.0, 2.0, 24.0, -1.0, 25.0, 20.0, 0.1, -0.2];
        let points: Vec<_> = [
            (-0.2, 0.5),
            (0.2, 0.5),
            (0.0, 0.6),
            (-0.1, 0.7),
            (0.15, 0.65),
            (0.05, 0.45),
        ]
        .into_iter()
        .map(|p| (p, project(&h, p)))
        .collect();
        let fit = fit_homography(&points).unwrap();
        for (p, q) in &points {
            let r = project(&fit, *p);
            assert!((r.0 - q.0).abs() < 1e-6 && (r.1 - q.1).abs() < 1e-6);
        }
        assert!((pearson(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.5]) - 0.9988).abs() < 1e-3);
    }

    #[test]
    fn a_vae_sweep_runs_along_the_dimensions_most_correlated_with_the_factors() {
        // Goal images with factors (a, b) and 3 latent dimensions: noise, -a, and b + a / 10.
        let (mut achieved, mut factors) = (Vec::new(), Vec::new());
        for i in 0..21 {
            let (a, b) = (i as f32 / 20.0, ((i * 7) % 21) as f32 / 20.0);
            factors.extend([a, b, 0.5]);
            achieved.extend([((i * 13) % 5) as f32, -a, b + a / 10.0]);
        }
        let sweep = Sweep::vae(&achieved, 3, &factors, 3, [0, 1], ["a", "b"]).unwrap();
        let Sweep::Vae { base, dimensions } = &sweep else {
            panic!("a VAE sweep");
        };
        assert_eq!((dimensions[0].dimension, dimensions[1].dimension), (1, 2));
        assert!(dimensions[0].pearson_on_goal_images < -0.99);
        assert!(dimensions[1].pearson_on_goal_images > 0.9);
        assert_eq!((dimensions[0].low, dimensions[0].high), (-0.95, -0.05));
        // Growing grid coordinates move the goal the way the factors grow: dimension 1 is -a, so it
        // falls; the untouched dimension stays at the mean encoding.
        let (g0, g1) = (sweep.goal([0.0, 0.0]), sweep.goal([1.0, 1.0]));
        assert!(
            (g0[1] + 0.05).abs() < 1e-6 && (g1[1] + 0.95).abs() < 1e-6,
            "{g0:?} {g1:?}"
        );
        assert!(g1[2] > g0[2]);
        assert_eq!((g0[0], g1[0]), (base[0], base[0]));
        assert_eq!(Sweep::Disentangled.goal([0.25, 0.5]), vec![0.25, 0.5]);
        // Nothing to sweep along when no dimension varies.
        let Err(why) = Sweep::vae(&[1.0; 63], 3, &factors, 3, [0, 1], ["a", "b"]) else {
            panic!("a sweep along constant latents");
        };
        assert!(
            why.contains("no latent dimension varies with a on the 21 goal images")
                && why.contains("the latents span [0.0, 0.0, 0.0]"),
            "{why}"
        );
    }
}
