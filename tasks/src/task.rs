//! The twelve tasks: what varies in each scene (its factors), which factors carry weak labels by default,
//! which ones the user cares about (the indices I), and the control settings.

use serde::Serialize;

/// A task name that is not in the table.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown task {name:?}; valid tasks: {valid}")]
pub struct UnknownTask {
    pub name: String,
    pub valid: String,
}

/// The scene a task is built on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Family {
    /// Push the blue puck; `pucks - 1` red/green distractors.
    Push { pucks: usize },
    /// Grasp and lift a box (hand moves in y and z, plus a gripper).
    Pickup,
    /// Open a hinged door by hooking its handle.
    Door,
}

/// What a factor measures, which fixes its unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum FactorKind {
    /// Metres, world frame.
    Position,
    /// Radians.
    Angle,
    /// Headlight intensity (ambient = diffuse = value on all three channels).
    Light,
    /// Index into a fixed palette of `count` colours.
    Color { count: usize },
}

impl FactorKind {
    /// The unit's symbol, empty for the unitless light level.
    pub fn unit(self) -> &'static str {
        match self {
            FactorKind::Position => "m",
            FactorKind::Angle => "rad",
            FactorKind::Light => "",
            FactorKind::Color { .. } => "idx",
        }
    }
}

/// One factor of variation f_k.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FactorSpec {
    pub name: String,
    pub kind: FactorKind,
    /// Raw range used when sampling datasets (inclusive).
    pub low: f32,
    pub high: f32,
    /// Whether the default dataset carries weak labels for this factor.
    pub labelled: bool,
}

/// A task: one scene plus the wrappers (random lights, random colours) the paper adds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Task {
    pub name: &'static str,
    pub family: Family,
    /// Light level re-drawn from U(0.2, 0.8) every episode and a factor.
    pub lights: bool,
    /// Table (5) and object (3) colours re-drawn every episode and factors.
    pub colors: bool,
}

const fn task(name: &'static str, family: Family, lights: bool, colors: bool) -> Task {
    Task {
        name,
        family,
        lights,
        colors,
    }
}

/// Every task, in the order of the paper's tables.
pub const TASKS: [Task; 12] = [
    task("push1", Family::Push { pucks: 1 }, false, false),
    task("push2", Family::Push { pucks: 2 }, false, false),
    task("push3", Family::Push { pucks: 3 }, false, false),
    task("pushlights1", Family::Push { pucks: 1 }, true, false),
    task("pushlights2", Family::Push { pucks: 2 }, true, false),
    task("pushlights3", Family::Push { pucks: 3 }, true, false),
    task("pickup", Family::Pickup, false, false),
    task("pickuplights", Family::Pickup, true, false),
    task("pickupcolors", Family::Pickup, false, true),
    task("pickuplightscolors", Family::Pickup, true, true),
    task("door", Family::Door, false, false),
    task("doorlights", Family::Door, true, false),
];

/// Light level range, as in the reference `MujocoRandomLightsWrapper`.
pub const LIGHT_RANGE: (f32, f32) = (0.2, 0.8);
/// Light level of tasks without random lights.
pub const DEFAULT_LIGHT: f32 = 0.5;
/// Table colours (reference `tableTop` palette).
pub const TABLE_COLORS: [[f32; 3]; 5] = [
    [0.6, 0.6, 0.5],
    [1.0, 0.6, 0.5],
    [0.1, 0.0, 0.1],
    [0.6, 1.0, 1.0],
    [1.0, 1.0, 0.5],
];
/// Object colours: red, green, blue.
pub const OBJECT_COLORS: [[f32; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
/// Colour of the Pickup object when colours are not random (blue, index 2).
pub const DEFAULT_OBJECT_COLOR: usize = 2;
/// Table colour index when colours are not random.
pub const DEFAULT_TABLE_COLOR: usize = 0;

impl Task {
    /// Looks a task up by name; the error lists every valid name.
    pub fn by_name(name: &str) -> Result<&'static Task, UnknownTask> {
        TASKS
            .iter()
            .find(|t| t.name == name)
            .ok_or_else(|| UnknownTask {
                name: name.to_string(),
                valid: TASKS.iter().map(|t| t.name).collect::<Vec<_>>().join(", "),
            })
    }

    /// The factors, in the order of the factor vector (scene factors first, then light, then colours).
    pub fn factors(&self) -> Vec<FactorSpec> {
        let pos = |name: &str, low: f64, high: f64, labelled| FactorSpec {
            name: name.to_string(),
            kind: FactorKind::Position,
            low: low as f32,
            high: high as f32,
            labelled,
        };
        let mut factors = match self.family {
            Family::Push { pucks } => {
                let mut f = vec![
                    pos("hand_x", -0.1, 0.1, true),
                    pos("hand_y", 0.55, 0.65, true),
                ];
                for i in 0..pucks {
                    let prefix = if pucks == 1 {
                        "obj".to_string()
                    } else {
                        format!("obj{}", i + 1)
                    };
                    f.push(pos(&format!("{prefix}_x"), -0.15, 0.15, true));
                    f.push(pos(&format!("{prefix}_y"), 0.5, 0.7, true));
                }
                f
            }
            Family::Pickup => vec![
                pos(
                    "hand_y",
                    crate::geometry::PICKUP_HAND_BOX.1[0],
                    crate::geometry::PICKUP_HAND_BOX.1[1],
                    true,
                ),
                pos(
                    "hand_z",
                    crate::geometry::PICKUP_HAND_BOX.2[0],
                    crate::geometry::PICKUP_HAND_BOX.2[1],
                    true,
                ),
                pos("obj_y", 0.55, 0.65, true),
                pos(
                    "obj_z",
                    crate::geometry::PICKUP_OBJECT_REST_Z.into(),
                    crate::geometry::pickup_max_object_z().into(),
                    true,
                ),
            ],
            Family::Door => {
                let b = crate::geometry::DOOR_HAND_BOX;
                vec![
                    pos("hand_x", b.0[0], b.0[1], false),
                    pos("hand_y", b.1[0], b.1[1], false),
                    pos("hand_z", b.2[0], b.2[1], false),
                    FactorSpec {
                        name: "door_angle".into(),
                        kind: FactorKind::Angle,
                        low: 0.0,
                        high: 0.83,
                        labelled: true,
                    },
                ]
            }
        };
        if self.lights {
            factors.push(FactorSpec {
                name: "light".into(),
                kind: FactorKind::Light,
                low: LIGHT_RANGE.0,
                high: LIGHT_RANGE.1,
                labelled: true,
            });
        }
        if self.colors {
            for (name, count) in [
                ("table_color", TABLE_COLORS.len()),
                ("obj_color", OBJECT_COLORS.len()),
            ] {
                factors.push(FactorSpec {
                    name: name.into(),
                    kind: FactorKind::Color { count },
                    low: 0.0,
                    high: (count - 1) as f32,
                    labelled: true,
                });
            }
        }
        factors
    }

    /// The user-specified factor indices I (bold in the paper's Table 3): the target object's position,
    /// or the door angle.
    pub fn interest(&self) -> Vec<usize> {
        match self.family {
            Family::Push { .. } | Family::Pickup => vec![2, 3],
            Family::Door => vec![3],
        }
    }

    /// The unit of goal distances (over the factors of interest), for axis labels: the factors' shared
    /// unit, or `None` when they have none in common.
    pub fn distance_unit(&self) -> Option<&'static str> {
        let factors = self.factors();
        let mut units = self.interest().into_iter().map(|i| factors[i].kind.unit());
        let first = units.next()?;
        (!first.is_empty() && units.all(|u| u == first)).then_some(first)
    }

    /// Episode length in control steps (reference `max_path_length`).
    pub fn horizon(&self) -> usize {
        match self.family {
            Family::Push { .. } | Family::Pickup => 50,
            Family::Door => 100,
        }
    }

    /// Length of the action vector: (dx, dy) for Push, (dy, dz, grip) for Pickup, (dx, dy, dz) for Door.
    pub fn action_dim(&self) -> usize {
        match self.family {
            Family::Push { .. } => 2,
            Family::Pickup | Family::Door => 3,
        }
    }

    /// Physics time step in seconds. With [`Task::substeps`] it gives the reference control dt: 0.1 s
    /// (Push, Pickup) or 0.15 s (Door). The reference used 2-3 ms steps for a full Sawyer arm; these
    /// scenes have no arm, and 5 ms keeps every contact time constant (10 ms) at MuJoCo's stability
    /// limit of two steps while costing 2.5 times fewer substeps.
    pub fn timestep(&self) -> f64 {
        0.005
    }

    /// Physics steps per control step.
    pub fn substeps(&self) -> usize {
        match self.family {
            Family::Push { .. } | Family::Pickup => 20,
            Family::Door => 30,
        }
    }

    /// Default number of images per set. Push tasks: 2048, where the paper's M (256 or 512) left the
    /// rank-pairing model short of the paper's Pearson numbers and 2048 reached them
    /// (results/representation.md). Pickup and Door: the paper's M, 512 (Table 3).
    pub fn default_images(&self) -> usize {
        match self.family {
            Family::Push { .. } => 2048,
            Family::Pickup | Family::Door => 512,
        }
    }

    /// The paper's M for this task (Table 3): 256 on push1, push2 and pushlights1, else 512.
    pub fn paper_images(&self) -> usize {
        match self.name {
            "push1" | "push2" | "pushlights1" => 256,
            _ => 512,
        }
    }

    /// WSC p_goal: the fraction of relabelled goals drawn from p(Z_I) (Table 3 / reference configs).
    pub fn goal_fraction(&self) -> f32 {
        match self.name {
            "push1" => 0.2,
            "push2" | "pickuplights" | "pickuplightscolors" | "door" => 0.3,
            "pushlights3" | "doorlights" => 0.5,
            _ => 0.4,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_task_lists_the_valid_names() {
        let err = Task::by_name("push4").unwrap_err().to_string();
        assert!(err.contains("push4"), "{err}");
        for t in TASKS {
            assert!(err.contains(t.name), "{err} lacks {}", t.name);
        }
    }

    #[test]
    fn factor_counts_match_the_paper() {
        let k = |n: &str| Task::by_name(n).unwrap().factors().len();
        assert_eq!([k("push1"), k("push2"), k("push3")], [4, 6, 8]);
        assert_eq!(
            [k("pushlights1"), k("pushlights2"), k("pushlights3")],
            [5, 7, 9]
        );
        assert_eq!(
            [
                k("pickup"),
                k("pickuplights"),
                k("pickupcolors"),
                k("pickuplightscolors")
            ],
            [4, 5, 6, 7]
        );
        assert_eq!([k("door"), k("doorlights")], [4, 5]);
        let push3 = Task::by_name("push3").unwrap();
        let names: Vec<_> = push3.factors().into_iter().map(|f| f.name).collect();
        assert_eq!(&names[2..4], ["obj1_x", "obj1_y"]);
        let door = Task::by_name("doorlights").unwrap().factors();
        let labelled: Vec<_> = door
            .iter()
            .filter(|f| f.labelled)
            .map(|f| f.name.as_str())
            .collect();
        assert_eq!(labelled, ["door_angle", "light"]);
        assert_eq!(
            door[Task::by_name("door").unwrap().interest()[0]].name,
            "door_angle"
        );
    }
}
