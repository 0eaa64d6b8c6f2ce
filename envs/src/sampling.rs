//! Factor vectors for datasets: each factor uniform in its range, then corrected to be physically
//! feasible, as the paper does before rendering. Corrections are rejection sampling (draw again until the
//! configuration is possible), so accepted samples are uniform over the feasible set instead of piling
//! up on a boundary:
//!
//! * Push: pucks at least 8 cm apart (they cannot interpenetrate) unless [`PuckSpacing::MayOverlap`]
//!   asks otherwise, and clear of the hand unless [`HandPlacement::Independent`] asks for the
//!   reference's independent hand.
//! * Pickup: the object is on the table with probability 0.8, else held in the hand; a hand low enough
//!   to reach the table keeps its fingers out of a resting object.
//! * Door: the hand stays on the handle side of the door, clear of the panel and the handle.

use rand::Rng;

use crate::scene;
use crate::task::{Family, Task, LIGHT_RANGE, OBJECT_COLORS, TABLE_COLORS};
use crate::EnvError;

/// Door angles in datasets and at reset (reference `sample_goals`: U(0, 0.83) rad).
pub const DOOR_ANGLE_RANGE: (f32, f32) = (0.0, 0.83);
/// Probability that a Pickup sample holds the object in the hand.
pub const PICKUP_IN_HAND_PROBABILITY: f64 = 0.2;
/// Rejection sampling gives up after this many tries (none of the tasks comes close).
pub const MAX_ATTEMPTS: usize = 10_000;

fn uniform(rng: &mut impl Rng, range: [f64; 2]) -> f64 {
    if range[0] == range[1] {
        range[0]
    } else {
        rng.gen_range(range[0]..=range[1])
    }
}

/// How a Push sample places the hand relative to the pucks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandPlacement {
    /// Clear of every puck, so the scene is physically possible. This makes hand and puck positions
    /// dependent (on push1 hand_x and obj_x correlate at about -0.15), which independent latents
    /// cannot represent exactly. The only placement of the other tasks, whose samples are always
    /// made physically possible.
    ClearOfPucks,
    /// Independent of the pucks, as the reference samples (section 1.4): the hand may pass through a
    /// puck, so such samples must be posed with [`crate::Env::pose_factors`], not simulated.
    Independent,
}

impl HandPlacement {
    /// `wsc dataset`'s default: independent on Push tasks, where it trained the rank-pairing model to the
    /// paper's Pearson numbers and keeping the hand clear did not (results/representation.md).
    pub fn default_for(task: &Task) -> Self {
        match task.family {
            Family::Push { .. } => HandPlacement::Independent,
            Family::Pickup | Family::Door => HandPlacement::ClearOfPucks,
        }
    }

    /// The name stored in a dataset's `hand_placement` array.
    pub fn name(self) -> &'static str {
        match self {
            HandPlacement::ClearOfPucks => "clear_of_pucks",
            HandPlacement::Independent => "independent",
        }
    }
}

/// How a Push sample places the pucks relative to one another.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PuckSpacing {
    /// At least 8 cm apart, as physics requires (the reference separates them too). This makes the
    /// pucks' positions dependent (on push3 obj1_x and obj2_x correlate at about -0.2).
    Apart,
    /// Each puck independent of the others, so pucks may interpenetrate: such samples must be posed
    /// with [`crate::Env::pose_factors`], not simulated.
    MayOverlap,
}

impl PuckSpacing {
    /// The name stored in a dataset's `puck_spacing` array.
    pub fn name(self) -> &'static str {
        match self {
            PuckSpacing::Apart => "apart",
            PuckSpacing::MayOverlap => "may_overlap",
        }
    }
}

/// Draws one factor vector in raw units (the task's factor order), feasible unless `hand` is
/// [`HandPlacement::Independent`] or `pucks` is [`PuckSpacing::MayOverlap`].
pub fn sample_factors(
    task: &Task,
    rng: &mut impl Rng,
    hand: HandPlacement,
    pucks: PuckSpacing,
) -> Result<Vec<f32>, EnvError> {
    let mut f: Vec<f64> = match task.family {
        Family::Push { pucks: n } => push(rng, n, hand, pucks)?,
        Family::Pickup => pickup(rng)?,
        Family::Door => {
            let angle = f64::from(rng.gen_range(DOOR_ANGLE_RANGE.0..=DOOR_ANGLE_RANGE.1));
            let hand = door_hand(rng, angle)?;
            vec![hand[0], hand[1], hand[2], angle]
        }
    };
    if task.lights {
        f.push(f64::from(rng.gen_range(LIGHT_RANGE.0..=LIGHT_RANGE.1)));
    }
    if task.colors {
        f.push(rng.gen_range(0..TABLE_COLORS.len()) as f64);
        f.push(rng.gen_range(0..OBJECT_COLORS.len()) as f64);
    }
    Ok(f.into_iter().map(|v| v as f32).collect())
}

fn push(
    rng: &mut impl Rng,
    pucks: usize,
    hand_placement: HandPlacement,
    spacing: PuckSpacing,
) -> Result<Vec<f64>, EnvError> {
    let b = scene::PUSH_HAND_BOX;
    let hand_clearance = scene::PUCK_RADIUS + scene::PUSH_HAND_RADIUS + 0.005;
    for _ in 0..MAX_ATTEMPTS {
        let hand = [uniform(rng, b.0), uniform(rng, b.1)];
        let mut placed: Vec<[f64; 2]> = Vec::with_capacity(pucks);
        for _ in 0..pucks {
            for _ in 0..MAX_ATTEMPTS {
                let p = [uniform(rng, [-0.15, 0.15]), uniform(rng, [0.5, 0.7])];
                let clear_of_pucks = spacing == PuckSpacing::MayOverlap
                    || placed
                        .iter()
                        .all(|q| dist(p, *q) >= scene::PUCK_MIN_DISTANCE + 0.002);
                if clear_of_pucks {
                    placed.push(p);
                    break;
                }
            }
        }
        let hand_ok = hand_placement == HandPlacement::Independent
            || placed.iter().all(|p| dist(*p, hand) >= hand_clearance);
        if placed.len() == pucks && hand_ok {
            let mut f = hand.to_vec();
            f.extend(placed.iter().flatten());
            return Ok(f);
        }
    }
    Err(EnvError::Infeasible {
        what: format!("placement of {pucks} pucks and the hand"),
        attempts: MAX_ATTEMPTS,
    })
}

fn pickup(rng: &mut impl Rng) -> Result<Vec<f64>, EnvError> {
    let b = scene::PICKUP_HAND_BOX;
    let held = rng.gen_bool(PICKUP_IN_HAND_PROBABILITY);
    let object_y = uniform(rng, [0.55, 0.65]);
    for _ in 0..MAX_ATTEMPTS {
        let (hy, hz) = (uniform(rng, b.1), uniform(rng, b.2));
        if held {
            return Ok(vec![hy, hz, hy, hz + scene::PICKUP_GRASP_OFFSET_Z]);
        }
        if !fingers_hit_resting_object(hy, hz, object_y) {
            return Ok(vec![
                hy,
                hz,
                object_y,
                f64::from(scene::PICKUP_OBJECT_REST_Z),
            ]);
        }
    }
    Err(EnvError::Infeasible {
        what: "pickup hand placement".into(),
        attempts: MAX_ATTEMPTS,
    })
}

/// Whether an open gripper at (hy, hz) would intersect a box resting on the table at `object_y`.
fn fingers_hit_resting_object(hy: f64, hz: f64, object_y: f64) -> bool {
    let margin = 0.002;
    let finger_bottom = hz - scene::FINGER_DROP_Z - scene::FINGER_HALF[2];
    let object_top = 2.0 * scene::PICKUP_OBJECT_HALF;
    if finger_bottom > object_top + margin {
        return false;
    }
    [-scene::FINGER_OPEN_Y, scene::FINGER_OPEN_Y]
        .iter()
        .any(|dy| {
            (object_y - (hy + dy)).abs()
                < scene::PICKUP_OBJECT_HALF + scene::FINGER_HALF[1] + margin
        })
}

/// A hand position uniform over the part of the hand box that is clear of a door at `angle`.
pub fn door_hand(rng: &mut impl Rng, angle: f64) -> Result<[f64; 3], EnvError> {
    let b = scene::DOOR_HAND_BOX;
    for _ in 0..MAX_ATTEMPTS {
        let hand = [uniform(rng, b.0), uniform(rng, b.1), uniform(rng, b.2)];
        if door_clearance_ok(angle, [hand[0], hand[1]]) {
            return Ok(hand);
        }
    }
    Err(EnvError::Infeasible {
        what: format!("hand position clear of the door at {angle:.3} rad"),
        attempts: MAX_ATTEMPTS,
    })
}

/// Hand radius (the sphere) plus a margin.
const DOOR_HAND_CLEARANCE: f64 = 0.018 + 0.01;

/// Whether a hand at `xy` is on the handle side of the door and clear of panel and handle.
pub fn door_clearance_ok(angle: f64, xy: [f64; 2]) -> bool {
    let hinge = [scene::DOOR_POS[0] + scene::DOOR_HINGE_X, scene::DOOR_POS[1]];
    // Along the panel from the hinge towards the free edge, and the normal out of the handle side.
    let along = [-angle.cos(), -angle.sin()];
    let normal = [angle.sin(), -angle.cos()];
    let rel = [xy[0] - hinge[0], xy[1] - hinge[1]];
    let s = rel[0] * along[0] + rel[1] * along[1];
    let d = rel[0] * normal[0] + rel[1] * normal[1];
    let panel_end = scene::DOOR_HINGE_X + scene::DOOR_PANEL_HALF[0];
    if s > panel_end + DOOR_HAND_CLEARANCE {
        return true; // beyond the free edge
    }
    let handle_span = [
        scene::DOOR_HINGE_X - scene::DOOR_HANDLE_X[1] - 0.03,
        scene::DOOR_HINGE_X - scene::DOOR_HANDLE_X[0] + 0.03,
    ];
    let in_front_of_handle = s >= handle_span[0] && s <= handle_span[1];
    let needed = scene::DOOR_PANEL_HALF[1]
        + DOOR_HAND_CLEARANCE
        + if in_front_of_handle {
            scene::DOOR_HANDLE_DEPTH + 0.008
        } else {
            0.0
        };
    d >= needed
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::TASKS;
    use rand::SeedableRng;

    #[test]
    fn samples_stay_in_range_and_feasible() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for task in &TASKS {
            let specs = task.factors();
            for _ in 0..300 {
                let f = sample_factors(
                    task,
                    &mut rng,
                    HandPlacement::ClearOfPucks,
                    PuckSpacing::Apart,
                )
                .unwrap();
                assert_eq!(f.len(), specs.len());
                for (v, s) in f.iter().zip(&specs) {
                    assert!(
                        *v >= s.low - 1e-6 && *v <= s.high + 1e-6,
                        "{}: {} = {v}",
                        task.name,
                        s.name
                    );
                }
                if let Family::Push { pucks } = task.family {
                    for i in 0..pucks {
                        for j in 0..i {
                            let d = dist(
                                [f64::from(f[2 + 2 * i]), f64::from(f[3 + 2 * i])],
                                [f64::from(f[2 + 2 * j]), f64::from(f[3 + 2 * j])],
                            );
                            assert!(
                                d >= scene::PUCK_MIN_DISTANCE,
                                "{}: pucks {i},{j} at {d}",
                                task.name
                            );
                        }
                    }
                }
                if task.family == Family::Door {
                    assert!(door_clearance_ok(
                        f64::from(f[3]),
                        [f64::from(f[0]), f64::from(f[1])]
                    ));
                }
            }
        }
    }

    #[test]
    fn the_hand_is_clear_of_the_puck_unless_drawn_independently() {
        let task = Task::by_name("push1").unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut touching = |hand| {
            (0..2000)
                .filter(|_| {
                    let f: Vec<f64> = sample_factors(task, &mut rng, hand, PuckSpacing::Apart)
                        .unwrap()
                        .into_iter()
                        .map(f64::from)
                        .collect();
                    dist([f[0], f[1]], [f[2], f[3]]) < scene::PUCK_RADIUS + scene::PUSH_HAND_RADIUS
                })
                .count()
        };
        assert_eq!(touching(HandPlacement::ClearOfPucks), 0);
        // A 5.5 cm disc around the hand covers about 16% of the puck's 30 x 20 cm box.
        let independent = touching(HandPlacement::Independent);
        assert!((150..500).contains(&independent), "{independent} of 2000");
    }

    #[test]
    fn pucks_overlap_only_when_asked() {
        let task = Task::by_name("push3").unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(6);
        let mut closest = |spacing| {
            (0..2000)
                .map(|_| {
                    let f = sample_factors(task, &mut rng, HandPlacement::Independent, spacing)
                        .unwrap();
                    let puck = |i: usize| [f64::from(f[2 + 2 * i]), f64::from(f[3 + 2 * i])];
                    dist(puck(0), puck(1))
                        .min(dist(puck(0), puck(2)))
                        .min(dist(puck(1), puck(2)))
                })
                .fold(f64::INFINITY, f64::min)
        };
        assert!(closest(PuckSpacing::Apart) >= scene::PUCK_MIN_DISTANCE);
        assert!(closest(PuckSpacing::MayOverlap) < 0.01);
    }

    #[test]
    fn pickup_holds_the_object_about_a_fifth_of_the_time() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let task = Task::by_name("pickup").unwrap();
        let n = 4000;
        let held = (0..n)
            .filter(|_| {
                sample_factors(
                    task,
                    &mut rng,
                    HandPlacement::ClearOfPucks,
                    PuckSpacing::Apart,
                )
                .unwrap()[3]
                    > scene::PICKUP_OBJECT_REST_Z + 0.005
            })
            .count();
        let p = held as f64 / n as f64;
        assert!(
            (p - PICKUP_IN_HAND_PROBABILITY).abs() < 0.03,
            "in-hand fraction {p}"
        );
    }

    #[test]
    fn door_hand_is_never_behind_or_inside_the_door() {
        // Closed door: its front face is at y = 0.715, the handle reaches out to y = 0.647.
        assert!(!door_clearance_ok(0.0, [-0.08, 0.70]));
        assert!(!door_clearance_ok(0.0, [-0.08, 0.63]));
        assert!(door_clearance_ok(0.0, [-0.08, 0.55]));
        assert!(!door_clearance_ok(0.0, [0.0, 0.80]));
    }
}
