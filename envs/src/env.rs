//! [`Env`]: one task with its own MuJoCo model and data, its own offscreen EGL context and the `view`
//! camera. An `Env` is not `Send` (the GL context belongs to the thread that made it), so each actor
//! process or thread builds its own.

use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::sampling;
use crate::scene::{self, IMAGE_SIZE};
use crate::task::{
    Family, Task, DEFAULT_LIGHT, DEFAULT_OBJECT_COLOR, DEFAULT_TABLE_COLOR, LIGHT_RANGE,
    OBJECT_COLORS, TABLE_COLORS,
};
use crate::EnvError;

/// Metres the mocap target moves per unit of action per control step (reference `pos_action_scale`).
pub const ACTION_SCALE: f64 = 0.02;
/// Physics steps run after staging a scene with [`Env::set_factors`], so contacts settle before the
/// achieved factors are read back.
pub const SETTLE_SUBSTEPS: usize = 10;

/// What the agent (or a dataset) sees after a reset or a step.
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// 48 x 48 x 3 RGB, row-major, top row first.
    pub image: Vec<u8>,
    /// True factor values in raw units, in the task's factor order.
    pub factors: Vec<f32>,
    /// True goal distance in raw units when a goal is set: l2 over the factors of interest
    /// (puck xy or object yz in metres, |angle difference| in radians for Door).
    pub goal_distance: Option<f32>,
}

/// See [`Env::physics_state`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PhysicsState {
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
    pub mocap_pos: [f64; 3],
    pub ctrl: Vec<f64>,
}

/// Per-episode appearance: light level and colour indices.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Appearance {
    light: f32,
    table_color: usize,
    obj_color: usize,
}

/// Addresses into MuJoCo's arrays, looked up once by name.
#[derive(Debug)]
struct Layout {
    hand_body: usize,
    /// qpos addresses of the hand's x, y, z slide joints (absent axes are fixed).
    hand_qpos: [Option<usize>; 3],
    /// (body id, qpos address of the x slide joint; y follows it) per puck.
    pucks: Vec<(usize, usize)>,
    object: Option<(usize, usize)>,
    finger_qpos: Option<[usize; 2]>,
    hinge_qpos: Option<usize>,
    table_geom: usize,
    object_geom: Option<usize>,
}

pub struct Env {
    task: &'static Task,
    data: MjData<Box<MjModel>>,
    renderer: MjRenderer,
    layout: Layout,
    mocap: [f64; 3],
    appearance: Appearance,
    rng: ChaCha8Rng,
    goal: Option<Vec<f32>>,
    factor_names: Vec<String>,
}

impl Env {
    /// Compiles the task's scene and opens an offscreen context for it.
    pub fn new(task: &'static Task) -> Result<Self, EnvError> {
        let xml = scene::mjcf(task);
        let model = MjModel::from_xml_string(&xml).map_err(|e| EnvError::Model {
            task: task.name,
            reason: e.to_string(),
        })?;
        let layout = Layout::find(&model, task)?;
        let camera = model
            .name_to_id(MjtObjBase::mjOBJ_CAMERA, "view")
            .ok_or_else(|| EnvError::Model {
                task: task.name,
                reason: "no camera named view".into(),
            })?;
        let renderer = MjRenderer::builder()
            .width(IMAGE_SIZE as u32)
            .height(IMAGE_SIZE as u32)
            .camera(MjvCamera::new_fixed(camera))
            .build(&model)
            .map_err(|e| EnvError::Render {
                reason: format!("{e} ({e:?})"),
            })?;
        let data = MjData::new(Box::new(model));
        tracing::debug!(task = task.name, camera, "environment ready");
        let mut env = Env {
            task,
            data,
            renderer,
            layout,
            mocap: [0.0; 3],
            appearance: Appearance {
                light: DEFAULT_LIGHT,
                table_color: DEFAULT_TABLE_COLOR,
                obj_color: DEFAULT_OBJECT_COLOR,
            },
            rng: ChaCha8Rng::seed_from_u64(0),
            goal: None,
            factor_names: task.factors().into_iter().map(|f| f.name).collect(),
        };
        env.reset(0)?;
        Ok(env)
    }

    pub fn task(&self) -> &'static Task {
        self.task
    }

    /// Starts an episode. The same seed gives the same initial state, appearance and (with the same
    /// actions) bit-identical frames. Clears the goal.
    pub fn reset(&mut self, seed: u64) -> Result<Observation, EnvError> {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.goal = None;
        self.data.reset();
        let appearance = Appearance {
            light: if self.task.lights {
                self.rng.gen_range(LIGHT_RANGE.0..=LIGHT_RANGE.1)
            } else {
                DEFAULT_LIGHT
            },
            table_color: if self.task.colors {
                self.rng.gen_range(0..TABLE_COLORS.len())
            } else {
                DEFAULT_TABLE_COLOR
            },
            obj_color: if self.task.colors {
                self.rng.gen_range(0..OBJECT_COLORS.len())
            } else {
                DEFAULT_OBJECT_COLOR
            },
        };
        self.apply_appearance(appearance);
        match self.task.family {
            Family::Push { pucks } => {
                self.place_hand([0.0, 0.55, scene::PUSH_HAND_Z]);
                for (i, p) in scene::push_reset_pucks(pucks).into_iter().enumerate() {
                    self.place_puck(i, p);
                }
            }
            Family::Pickup => {
                self.place_hand([0.0, 0.6, 0.12]);
                self.place_object_on_table(0.6);
                self.set_fingers(0.0);
            }
            Family::Door => {
                // The door starts at a random angle (at rest), the hand somewhere clear of it.
                let angle = self
                    .rng
                    .gen_range(0.0..=sampling::DOOR_ANGLE_RANGE.1 as f64);
                let hand = sampling::door_hand(&mut self.rng, angle)?;
                self.set_door(angle);
                self.place_hand(hand);
            }
        }
        self.data.forward();
        self.observe()
    }

    /// Sets (or clears) the goal as a raw factor vector, typically a goal image's stored factors.
    pub fn set_goal(&mut self, goal: Option<Vec<f32>>) -> Result<(), EnvError> {
        if let Some(g) = &goal {
            self.check_factors(g)?;
        }
        self.goal = goal;
        Ok(())
    }

    /// One control step: moves the mocap target by `clip(a, -1, 1) * 0.02` m (clipped to the hand box),
    /// sets the gripper (Pickup), runs the physics substeps, renders and reads the factors.
    pub fn step(&mut self, action: &[f32]) -> Result<Observation, EnvError> {
        let expected = self.task.action_dim();
        if action.len() != expected {
            return Err(EnvError::ActionLength {
                task: self.task.name,
                expected,
                got: action.len(),
            });
        }
        if let Some(index) = action.iter().position(|a| !a.is_finite()) {
            return Err(EnvError::NonFiniteAction {
                index,
                value: action[index],
            });
        }
        let a: Vec<f64> = action
            .iter()
            .map(|&v| f64::from(v.clamp(-1.0, 1.0)))
            .collect();
        let delta = match self.task.family {
            Family::Push { .. } => [a[0], a[1], 0.0],
            Family::Pickup => {
                self.set_gripper_command(a[2]);
                [0.0, a[0], a[1]]
            }
            Family::Door => [a[0], a[1], a[2]],
        };
        let target = std::array::from_fn(|i| self.mocap[i] + delta[i] * ACTION_SCALE);
        self.set_mocap(target);
        for _ in 0..self.task.substeps() {
            self.data.step();
        }
        // mj_step leaves positions one integration behind the state; the image and the factors need
        // only positions, so kinematics (not a full mj_forward) brings them up to date.
        self.data.kinematics();
        self.check_stable()?;
        self.observe()
    }

    /// Stages the scene at `factors` (raw units) for dataset rendering and returns the factors actually
    /// achieved once contacts have settled. Light and colour factors are applied as given (rounded to
    /// the nearest palette index for colours).
    pub fn set_factors(&mut self, factors: &[f32]) -> Result<Vec<f32>, EnvError> {
        self.stage(factors, SETTLE_SUBSTEPS)
    }

    /// Poses the scene at exactly `factors` without simulating, as the reference stages its datasets
    /// (it teleports the pucks after placing the hand): bodies may interpenetrate, e.g. a hand drawn
    /// through a puck by [`crate::sampling::HandPlacement::Independent`]. Returns the factors read back,
    /// which equal the ones given.
    pub fn pose_factors(&mut self, factors: &[f32]) -> Result<Vec<f32>, EnvError> {
        self.stage(factors, 0)
    }

    fn stage(&mut self, factors: &[f32], settle_substeps: usize) -> Result<Vec<f32>, EnvError> {
        self.check_factors(factors)?;
        let f: Vec<f64> = factors.iter().map(|&v| f64::from(v)).collect();
        self.data.reset();
        let mut appearance = self.appearance;
        let mut next = self.scene_factor_count();
        if self.task.lights {
            appearance.light = factors[next];
            next += 1;
        }
        if self.task.colors {
            appearance.table_color = palette_index(factors[next], TABLE_COLORS.len());
            appearance.obj_color = palette_index(factors[next + 1], OBJECT_COLORS.len());
        }
        self.apply_appearance(appearance);
        match self.task.family {
            Family::Push { pucks } => {
                self.place_hand([f[0], f[1], scene::PUSH_HAND_Z]);
                for i in 0..pucks {
                    self.place_puck(i, [f[2 + 2 * i], f[3 + 2 * i]]);
                }
            }
            Family::Pickup => {
                self.place_hand([0.0, f[0], f[1]]);
                let held = factors[3] > scene::PICKUP_OBJECT_REST_Z + 0.005;
                if held {
                    let qpos = self.object_qpos();
                    self.place_free_body(qpos, [0.0, f[2], f[3]]);
                    // Fingers start touching the box and are commanded closed, so it is really gripped.
                    self.set_fingers(
                        scene::FINGER_OPEN_Y - scene::FINGER_HALF[1] - scene::PICKUP_OBJECT_HALF,
                    );
                    self.set_gripper_command(1.0);
                } else {
                    self.place_object_on_table(f[2]);
                    self.set_fingers(0.0);
                    self.set_gripper_command(-1.0);
                }
            }
            Family::Door => {
                self.set_door(f[3]);
                self.place_hand([f[0], f[1], f[2]]);
            }
        }
        self.data.forward();
        for _ in 0..settle_substeps {
            self.data.step();
        }
        self.data.forward();
        self.check_stable()?;
        Ok(self.factors())
    }

    /// The true factor values of the current state, in raw units.
    pub fn factors(&self) -> Vec<f32> {
        let xpos = self.data.xpos();
        let qpos = self.data.qpos();
        let hand = xpos[self.layout.hand_body];
        let mut f: Vec<f32> = match self.task.family {
            Family::Push { .. } => {
                let mut f = vec![hand[0] as f32, hand[1] as f32];
                for &(body, _) in &self.layout.pucks {
                    f.extend([xpos[body][0] as f32, xpos[body][1] as f32]);
                }
                f
            }
            Family::Pickup => {
                let (body, _) = self.layout.object.expect("pickup scene has an object");
                vec![
                    hand[1] as f32,
                    hand[2] as f32,
                    xpos[body][1] as f32,
                    xpos[body][2] as f32,
                ]
            }
            Family::Door => {
                let hinge = self.layout.hinge_qpos.expect("door scene has a hinge");
                vec![
                    hand[0] as f32,
                    hand[1] as f32,
                    hand[2] as f32,
                    qpos[hinge] as f32,
                ]
            }
        };
        if self.task.lights {
            f.push(self.appearance.light);
        }
        if self.task.colors {
            f.push(self.appearance.table_color as f32);
            f.push(self.appearance.obj_color as f32);
        }
        f
    }

    /// The raw simulator state (qpos, qvel, mocap target, controls), so another simulator loading the
    /// same MJCF (the Python benchmark baseline, say) can start from exactly this state.
    pub fn physics_state(&self) -> PhysicsState {
        PhysicsState {
            qpos: self.data.qpos().to_vec(),
            qvel: self.data.qvel().to_vec(),
            mocap_pos: self.mocap,
            ctrl: self.data.ctrl().to_vec(),
        }
    }

    /// Renders the current state from the `view` camera.
    pub fn render(&mut self) -> Result<Vec<u8>, EnvError> {
        self.renderer
            .sync_data(&mut self.data)
            .map_err(|e| EnvError::Render {
                reason: e.to_string(),
            })?;
        self.renderer.render().map_err(|e| EnvError::Render {
            reason: e.to_string(),
        })?;
        self.renderer
            .rgb_flat()
            .map(<[u8]>::to_vec)
            .ok_or_else(|| EnvError::Render {
                reason: "RGB output disabled".into(),
            })
    }

    /// True distance between the current state and the goal, if one is set.
    pub fn goal_distance(&self) -> Option<f32> {
        let goal = self.goal.as_ref()?;
        Some(goal_distance(self.task, &self.factors(), goal))
    }

    fn observe(&mut self) -> Result<Observation, EnvError> {
        let image = self.render()?;
        let factors = self.factors();
        let goal_distance = self
            .goal
            .as_ref()
            .map(|g| goal_distance(self.task, &factors, g));
        Ok(Observation {
            image,
            factors,
            goal_distance,
        })
    }

    fn check_factors(&self, factors: &[f32]) -> Result<(), EnvError> {
        let expected = self.factor_names.len();
        if factors.len() != expected {
            return Err(EnvError::FactorLength {
                task: self.task.name,
                expected,
                got: factors.len(),
            });
        }
        if let Some(i) = factors.iter().position(|v| !v.is_finite()) {
            return Err(EnvError::NonFiniteFactor {
                name: self.factor_names[i].clone(),
                value: factors[i],
            });
        }
        Ok(())
    }

    fn check_stable(&self) -> Result<(), EnvError> {
        if let Some(i) = self.data.qpos().iter().position(|q| !q.is_finite()) {
            return Err(EnvError::Unstable {
                task: self.task.name,
                reason: format!("qpos[{i}] is not finite"),
            });
        }
        Ok(())
    }

    fn scene_factor_count(&self) -> usize {
        self.factor_names.len() - usize::from(self.task.lights) - 2 * usize::from(self.task.colors)
    }

    fn set_mocap(&mut self, target: [f64; 3]) {
        let b = scene::hand_box(self.task);
        let ranges = [b.0, b.1, b.2];
        self.mocap = std::array::from_fn(|i| target[i].clamp(ranges[i][0], ranges[i][1]));
        self.data.mocap_pos_mut()[0] = self.mocap;
    }

    /// Moves hand and mocap target together (no simulation), so the connect constraint starts relaxed.
    fn place_hand(&mut self, at: [f64; 3]) {
        self.set_mocap(at);
        let target = self.mocap;
        let qpos = self.data.qpos_mut();
        for (axis, adr) in self.layout.hand_qpos.iter().enumerate() {
            if let Some(adr) = adr {
                qpos[*adr] = target[axis];
            }
        }
    }

    fn place_puck(&mut self, puck: usize, xy: [f64; 2]) {
        let adr = self.layout.pucks[puck].1;
        self.data.qpos_mut()[adr..adr + 2].copy_from_slice(&xy);
    }

    fn place_free_body(&mut self, qpos_adr: usize, at: [f64; 3]) {
        let qpos = self.data.qpos_mut();
        qpos[qpos_adr..qpos_adr + 3].copy_from_slice(&at);
        qpos[qpos_adr + 3..qpos_adr + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
    }

    fn object_qpos(&self) -> usize {
        self.layout.object.expect("pickup scene has an object").1
    }

    fn place_object_on_table(&mut self, y: f64) {
        let qpos = self.object_qpos();
        self.place_free_body(qpos, [0.0, y, f64::from(scene::PICKUP_OBJECT_REST_Z)]);
    }

    fn set_fingers(&mut self, closed_by: f64) {
        if let Some(adrs) = self.layout.finger_qpos {
            for adr in adrs {
                self.data.qpos_mut()[adr] = closed_by;
            }
        }
    }

    /// -1 opens the gripper fully, +1 closes it fully; the position servos squeeze whatever is between.
    fn set_gripper_command(&mut self, command: f64) {
        let target = scene::FINGER_TRAVEL * (command.clamp(-1.0, 1.0) + 1.0) / 2.0;
        self.data.ctrl_mut().fill(target);
    }

    fn set_door(&mut self, angle: f64) {
        if let Some(adr) = self.layout.hinge_qpos {
            self.data.qpos_mut()[adr] = angle.clamp(0.0, scene::DOOR_MAX_ANGLE);
        }
    }

    fn apply_appearance(&mut self, appearance: Appearance) {
        self.appearance = appearance;
        let v = appearance.light;
        let vis = self.data.model_vis_mut();
        vis.headlight.ambient = [v, v, v];
        vis.headlight.diffuse = [v, v, v];
        let table = TABLE_COLORS[appearance.table_color];
        let object = OBJECT_COLORS[appearance.obj_color];
        let (table_geom, object_geom) = (self.layout.table_geom, self.layout.object_geom);
        // SAFETY: only geom colours change; no size, index or address of the model is touched.
        let model = unsafe { self.data.model_mut() };
        let rgba = model.geom_rgba_mut();
        rgba[table_geom] = [table[0], table[1], table[2], 1.0];
        if let Some(g) = object_geom {
            rgba[g] = [object[0], object[1], object[2], 1.0];
        }
    }
}

impl std::fmt::Debug for Env {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Env")
            .field("task", &self.task.name)
            .field("mocap", &self.mocap)
            .finish_non_exhaustive()
    }
}

/// l2 distance over the factors of interest, in raw units.
pub fn goal_distance(task: &Task, factors: &[f32], goal: &[f32]) -> f32 {
    task.interest()
        .iter()
        .map(|&i| (factors[i] - goal[i]).powi(2))
        .sum::<f32>()
        .sqrt()
}

fn palette_index(value: f32, count: usize) -> usize {
    (value.round().max(0.0) as usize).min(count - 1)
}

impl Layout {
    fn find(model: &MjModel, task: &'static Task) -> Result<Self, EnvError> {
        let missing = |what: &str| EnvError::Model {
            task: task.name,
            reason: format!("no {what} in the scene"),
        };
        let body = |name: &str| {
            model
                .name_to_id(MjtObjBase::mjOBJ_BODY, name)
                .ok_or_else(|| missing(name))
        };
        let geom = |name: &str| {
            model
                .name_to_id(MjtObjBase::mjOBJ_GEOM, name)
                .ok_or_else(|| missing(name))
        };
        let qpos = |name: &str| -> Option<usize> {
            model
                .name_to_id(MjtObjBase::mjOBJ_JOINT, name)
                .map(|j| model.jnt_qposadr()[j] as usize)
        };
        let hand_qpos = [qpos("hand_x"), qpos("hand_y"), qpos("hand_z")];
        let mut pucks = Vec::new();
        if let Family::Push { pucks: n } = task.family {
            for i in 0..n {
                let name = format!("puck{i}");
                let joint = format!("puck{i}_x");
                pucks.push((body(&name)?, qpos(&joint).ok_or_else(|| missing(&joint))?));
            }
        }
        let object = match task.family {
            Family::Pickup => Some((
                body("obj")?,
                qpos("obj").ok_or_else(|| missing("obj joint"))?,
            )),
            _ => None,
        };
        let finger_qpos = match (qpos("finger_l"), qpos("finger_r")) {
            (Some(l), Some(r)) => Some([l, r]),
            _ => None,
        };
        Ok(Layout {
            hand_body: body("hand")?,
            hand_qpos,
            pucks,
            object,
            finger_qpos,
            hinge_qpos: qpos("hinge"),
            table_geom: geom("table")?,
            object_geom: model.name_to_id(MjtObjBase::mjOBJ_GEOM, "obj"),
        })
    }
}
