//! MJCF for every task, written here. Each scene has a table, a hand driven by a mocap body (the hand
//! follows it through a soft `connect` constraint, so contacts stay physical when the target jumps
//! 2 cm in one control step), the task's objects, and one fixed camera named `view`.
//!
//! The hand body and the mocap body share their model position: MuJoCo fixes the `connect` anchor in
//! the mocap frame from the pose at qpos0, so any offset there would become a permanent offset between
//! target and hand. The hand's slide joints therefore read absolute coordinates.
//!
//! The geometry is `wsc_tasks::geometry` (re-exported here), shared with sampling (feasibility
//! corrections) and the environment (action limits), which must agree with the scene.

use std::fmt::Write;

pub use wsc_tasks::geometry::*;
use wsc_tasks::task::{
    Family, Task, DEFAULT_LIGHT, DEFAULT_OBJECT_COLOR, DEFAULT_TABLE_COLOR, OBJECT_COLORS,
    TABLE_COLORS,
};

/// A free camera's parameters, turned into a fixed MJCF camera so that every consumer of the XML (the
/// Rust env, the Python benchmark) renders the same view.
struct View {
    lookat: [f64; 3],
    distance: f64,
    azimuth_deg: f64,
    elevation_deg: f64,
}

impl View {
    fn mjcf(&self) -> String {
        let (az, el) = (
            self.azimuth_deg.to_radians(),
            self.elevation_deg.to_radians(),
        );
        let forward = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
        let pos: Vec<f64> = (0..3)
            .map(|i| self.lookat[i] - self.distance * forward[i])
            .collect();
        // Camera frame: x to the right (forward x up), y up (back x right); MuJoCo cameras look along -z.
        let right = normalise([forward[1], -forward[0], 0.0]);
        let back = [-forward[0], -forward[1], -forward[2]];
        let up = cross(back, right);
        format!(
            r#"<camera name="view" pos="{}" xyaxes="{} {}" fovy="45"/>"#,
            fmt3(&[pos[0], pos[1], pos[2]]),
            fmt3(&right),
            fmt3(&up)
        )
    }
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalise(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

fn fmt3(v: &[f64; 3]) -> String {
    format!("{:.6} {:.6} {:.6}", v[0], v[1], v[2])
}

fn rgb(c: [f32; 3]) -> String {
    format!("{} {} {} 1", c[0], c[1], c[2])
}

/// Puck colours: the target is blue, then the red and green distractors (reference `COLORS`).
const PUCK_COLORS: [[f32; 3]; 3] = [[0.0, 0.5, 1.0], [1.0, 0.1, 0.1], [0.1, 0.8, 0.1]];

/// Starting puck positions per puck count: clear of the starting hand at (0, 0.55).
pub fn push_reset_pucks(pucks: usize) -> Vec<[f64; 2]> {
    match pucks {
        1 => vec![[0.0, 0.62]],
        2 => vec![[-0.05, 0.62], [0.05, 0.62]],
        _ => (0..pucks)
            .map(|i| {
                let a =
                    std::f64::consts::FRAC_PI_2 + i as f64 * std::f64::consts::TAU / pucks as f64;
                [0.0577 * a.cos(), 0.62 + 0.0577 * a.sin()]
            })
            .collect(),
    }
}

/// The complete MJCF of a task.
pub fn mjcf(task: &Task) -> String {
    let mut x = String::new();
    let light = DEFAULT_LIGHT;
    // Rendering is sized for 48x48 frames on a software rasteriser (Mesa llvmpipe), where every triangle
    // and sample costs CPU time:
    // - shadows are off: the only light is the headlight, which casts none, and MuJoCo's default 4096
    //   shadow map costs ~29 ms per frame on these machines against ~1 ms without;
    // - no multisampling: at 48x48 it mostly blurs edges, and it doubled the frame time here;
    // - coarse tessellation: a puck is ~8 pixels wide, so 12 slices are as round as 28.
    let _ = write!(
        x,
        r#"<mujoco model="{name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{ts}" integrator="Euler" iterations="50"/>
  <visual>
    <global offwidth="{s}" offheight="{s}"/>
    <quality shadowsize="0" offsamples="0" numslices="12" numstacks="6" numquads="1"/>
    <headlight ambient="{light} {light} {light}" diffuse="{light} {light} {light}" specular="0.1 0.1 0.1"/>
    <map znear="0.01" zfar="5"/>
  </visual>
  <default>
    <geom condim="3" friction="0.8 0.005 0.0001" solref="0.01 1"/>
  </default>
  <worldbody>
"#,
        name = task.name,
        ts = task.timestep(),
        s = IMAGE_SIZE,
    );
    let table = rgb(TABLE_COLORS[DEFAULT_TABLE_COLOR]);
    match task.family {
        Family::Push { pucks } => push_body(&mut x, pucks, &table),
        Family::Pickup => pickup_body(&mut x, &table),
        Family::Door => door_body(&mut x, &table),
    }
    x.push_str("  </worldbody>\n");
    match task.family {
        Family::Pickup => {
            let _ = write!(
                x,
                r#"  <actuator>
    <position name="finger_l" joint="finger_l" kp="100" ctrlrange="0 {t}"/>
    <position name="finger_r" joint="finger_r" kp="100" ctrlrange="0 {t}"/>
  </actuator>
"#,
                t = FINGER_TRAVEL
            );
        }
        Family::Push { .. } | Family::Door => {}
    }
    // The hand's box keeps it off the table and the door frame, and the door's hinge range keeps it off
    // the frame, so those pairs can never touch; excluding them spares the narrow phase on pairs whose
    // bounding boxes overlap anyway (the door sits 2 mm from its frame).
    match task.family {
        Family::Pickup => x.push_str(
            "  <contact>\n    <exclude body1=\"world\" body2=\"hand\"/>\n    <exclude body1=\"world\" body2=\"finger_l\"/>\n    <exclude body1=\"world\" body2=\"finger_r\"/>\n  </contact>\n",
        ),
        Family::Door => x.push_str(
            "  <contact>\n    <exclude body1=\"world\" body2=\"hand\"/>\n    <exclude body1=\"world\" body2=\"door\"/>\n  </contact>\n",
        ),
        Family::Push { .. } => {}
    }
    x.push_str("  <equality>\n    <connect body1=\"hand\" body2=\"mocap\" anchor=\"0 0 0\" solref=\"0.01 1\"/>\n  </equality>\n");
    x.push_str("</mujoco>\n");
    x
}

/// The hands carry a visual-only wrist rod and a bright knob: at 48x48 a bare 3 cm pusher is a 3-pixel
/// blob, and a representation can only learn where the hand is from pixels that move with it.
fn push_body(x: &mut String, pucks: usize, table: &str) {
    let view = View {
        lookat: [0.0, 0.6, 0.0],
        distance: 0.5,
        azimuth_deg: 90.0,
        elevation_deg: -65.0,
    };
    let _ = write!(
        x,
        r#"    {camera}
    <geom name="table" type="box" size="0.4 0.5 0.02" pos="0 0.7 -0.02" rgba="{table}" contype="0" conaffinity="0"/>
    <body name="mocap" mocap="true" pos="0 0 {hz}"/>
    <body name="hand" pos="0 0 {hz}">
      <joint name="hand_x" type="slide" axis="1 0 0" damping="2"/>
      <joint name="hand_y" type="slide" axis="0 1 0" damping="2"/>
      <geom name="pusher" type="cylinder" size="{hr} 0.035" rgba="0.85 0.85 0.85 1" mass="0.2"/>
      <geom name="knob" type="sphere" size="0.024" pos="0 0 0.04" rgba="0.92 0.92 0.95 1" mass="0.05"/>
      <geom name="wrist" type="capsule" fromto="0 0 0.06 0 0 0.2" size="0.014" rgba="0.25 0.25 0.3 1" contype="0" conaffinity="0" mass="0"/>
    </body>
"#,
        camera = view.mjcf(),
        hz = PUSH_HAND_Z,
        hr = PUSH_HAND_RADIUS,
    );
    // Pucks slide on the table top on x/y slide joints rather than resting on it through contacts: the
    // table's friction becomes joint friction (frictionloss ~ mu m g), so the only contacts left are the
    // ones that matter (hand-puck, puck-puck). That is the same planar pushing physics at a fraction of
    // the cost of cylinder-box contacts every substep. Pucks do not rotate, as in the reference (which
    // gave them a huge inertia for that).
    for i in 0..pucks {
        let _ = write!(
            x,
            r#"    <body name="puck{i}" pos="0 0 {pz}">
      <joint name="puck{i}_x" type="slide" axis="1 0 0" frictionloss="0.3" damping="0.5"/>
      <joint name="puck{i}_y" type="slide" axis="0 1 0" frictionloss="0.3" damping="0.5"/>
      <geom name="puck{i}" type="cylinder" size="{r} {h}" rgba="{c}" mass="0.1" friction="0.5 0.005 0.0001"/>
    </body>
"#,
            pz = PUCK_HALF_HEIGHT,
            r = PUCK_RADIUS,
            h = PUCK_HALF_HEIGHT,
            c = rgb(PUCK_COLORS[i % PUCK_COLORS.len()]),
        );
    }
}

fn pickup_body(x: &mut String, table: &str) {
    let view = View {
        lookat: [0.0, 0.6, 0.07],
        distance: 0.32,
        azimuth_deg: 180.0,
        elevation_deg: -10.0,
    };
    let [fx, fy, fz] = FINGER_HALF;
    let _ = write!(
        x,
        r#"    {camera}
    <geom name="table" type="box" size="0.4 0.5 0.02" pos="0 0.6 -0.02" rgba="{table}"/>
    <geom name="backdrop" type="box" size="0.01 0.5 0.3" pos="-0.3 0.6 0.3" rgba="0.35 0.35 0.4 1" contype="0" conaffinity="0"/>
    <body name="mocap" mocap="true" pos="0 0 0"/>
    <body name="hand" pos="0 0 0" gravcomp="1">
      <joint name="hand_y" type="slide" axis="0 1 0" damping="2"/>
      <joint name="hand_z" type="slide" axis="0 0 1" damping="2"/>
      <geom name="palm" type="box" size="0.015 0.048 0.006" pos="0 0 0.004" rgba="0.85 0.85 0.85 1" mass="0.2"/>
      <geom name="wrist" type="cylinder" size="0.012 0.03" pos="0 0 0.04" rgba="0.3 0.3 0.3 1" mass="0.05"/>
      <body name="finger_l" pos="0 {ny} {dz}" gravcomp="1">
        <joint name="finger_l" type="slide" axis="0 1 0" range="0 {t}" damping="1"/>
        <geom name="finger_l" type="box" size="{fx} {fy} {fz}" rgba="0.3 0.3 0.3 1" mass="0.1" friction="1.5 0.01 0.001" condim="4" solref="0.01 1"/>
      </body>
      <body name="finger_r" pos="0 {py} {dz}" gravcomp="1">
        <joint name="finger_r" type="slide" axis="0 -1 0" range="0 {t}" damping="1"/>
        <geom name="finger_r" type="box" size="{fx} {fy} {fz}" rgba="0.3 0.3 0.3 1" mass="0.1" friction="1.5 0.01 0.001" condim="4" solref="0.01 1"/>
      </body>
    </body>
    <body name="obj" pos="0 0.6 {rz}">
      <freejoint name="obj"/>
      <geom name="obj" type="box" size="{h} {h} {h}" rgba="{c}" mass="0.05" friction="1.5 0.01 0.001" condim="4" solref="0.01 1"/>
    </body>
"#,
        camera = view.mjcf(),
        ny = -FINGER_OPEN_Y,
        py = FINGER_OPEN_Y,
        dz = -FINGER_DROP_Z,
        t = FINGER_TRAVEL,
        rz = PICKUP_OBJECT_REST_Z,
        h = PICKUP_OBJECT_HALF,
        c = rgb(OBJECT_COLORS[DEFAULT_OBJECT_COLOR]),
    );
}

fn door_body(x: &mut String, table: &str) {
    let view = View {
        lookat: [0.0, 0.58, 0.1],
        distance: 0.65,
        azimuth_deg: 90.0,
        elevation_deg: -55.0,
    };
    let [px, py, pz] = DOOR_PANEL_HALF;
    let bar_y = -(py + DOOR_HANDLE_DEPTH);
    let standoff_y = -(py + DOOR_HANDLE_DEPTH / 2.0);
    let _ = write!(
        x,
        r#"    {camera}
    <geom name="table" type="box" size="0.4 0.5 0.02" pos="0 0.6 -0.13" rgba="{table}"/>
    <geom name="frame" type="box" size="0.22 0.2 0.22" pos="0 {fy} 0.1" rgba="0.45 0.3 0.2 1"/>
    <body name="mocap" mocap="true" pos="0 0 0"/>
    <body name="hand" pos="0 0 0" gravcomp="1">
      <joint name="hand_x" type="slide" axis="1 0 0" damping="2"/>
      <joint name="hand_y" type="slide" axis="0 1 0" damping="2"/>
      <joint name="hand_z" type="slide" axis="0 0 1" damping="2"/>
      <geom name="hand" type="sphere" size="0.018" rgba="0.92 0.92 0.95 1" mass="0.2"/>
      <geom name="wrist" type="capsule" fromto="0 0 0.02 0 0 0.16" size="0.012" rgba="0.25 0.25 0.3 1" contype="0" conaffinity="0" mass="0"/>
      <geom name="hook" type="capsule" fromto="0 0 0 0 0 -{hl}" size="{hr}" rgba="0.3 0.3 0.3 1" mass="0.02"/>
    </body>
    <body name="door" pos="{dx} {dy} {dz}">
      <joint name="hinge" type="hinge" axis="0 0 1" pos="{hx} 0 0" range="0 {max}" damping="0.1"/>
      <geom name="panel" type="box" size="{px} {py} {pz}" rgba="0.6 0.45 0.3 1" mass="1"/>
      <geom name="handle" type="capsule" fromto="{h0} {by} {hz} {h1} {by} {hz}" size="0.008" rgba="0.2 0.2 0.2 1" mass="0.05"/>
      <geom name="standoff0" type="box" size="0.006 {sd} 0.006" pos="{h0} {sy} {hz}" rgba="0.2 0.2 0.2 1" mass="0.01"/>
      <geom name="standoff1" type="box" size="0.006 {sd} 0.006" pos="{h1} {sy} {hz}" rgba="0.2 0.2 0.2 1" mass="0.01"/>
    </body>
"#,
        camera = view.mjcf(),
        // The frame sits behind the door, so the door can only swing towards the robot.
        fy = DOOR_POS[1] + py + 0.2 + 0.002,
        hl = HOOK_LENGTH,
        hr = HOOK_RADIUS,
        dx = DOOR_POS[0],
        dy = DOOR_POS[1],
        dz = DOOR_POS[2],
        hx = DOOR_HINGE_X,
        max = DOOR_MAX_ANGLE,
        h0 = DOOR_HANDLE_X[0],
        h1 = DOOR_HANDLE_X[1],
        by = bar_y,
        hz = DOOR_HANDLE_Z,
        sd = DOOR_HANDLE_DEPTH / 2.0,
        sy = standoff_y,
    );
}
