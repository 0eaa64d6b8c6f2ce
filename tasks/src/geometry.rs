//! The scenes' geometry: hand boxes, object sizes, the door's dimensions and the gripper's travel,
//! defined once and used by the MJCF (`wsc_envs::scene`), by the action clipping of the environment and
//! by the feasibility checks of sampling, so that they always agree.

use crate::task::{Family, Task};

/// Hand boxes as (x, y, z) ranges: the mocap target is clipped to them.
pub type HandBox = ([f64; 2], [f64; 2], [f64; 2]);

/// Push: hand box of the reference `PUSH_SHARED_KWARGS` (z is held fixed).
pub const PUSH_HAND_BOX: HandBox = ([-0.1, 0.1], [0.55, 0.65], [PUSH_HAND_Z, PUSH_HAND_Z]);
/// Height of the Push hand's centre; its pusher reaches down to 1 cm above the table.
pub const PUSH_HAND_Z: f64 = 0.045;
/// Radius of the Push hand's pusher cylinder.
pub const PUSH_HAND_RADIUS: f64 = 0.015;
/// Puck radius and half-height (reference: cylinder r 0.04, half-height 0.015).
pub const PUCK_RADIUS: f64 = 0.04;
pub const PUCK_HALF_HEIGHT: f64 = 0.015;
/// Pucks may not overlap: centres at least this far apart.
pub const PUCK_MIN_DISTANCE: f64 = 2.0 * PUCK_RADIUS;

/// Pickup: hand box (x is fixed at 0).
pub const PICKUP_HAND_BOX: HandBox = ([0.0, 0.0], [0.55, 0.65], [0.05, 0.13]);
/// Half-size of the Pickup box object (a cube).
pub const PICKUP_OBJECT_HALF: f64 = 0.018;
/// Height of the object's centre when it rests on the table.
pub const PICKUP_OBJECT_REST_Z: f32 = PICKUP_OBJECT_HALF as f32;
/// Fingers: offset of each finger from the hand centre when open (y), their centre below the hand (z),
/// half-sizes, and how far each may travel inwards.
pub const FINGER_OPEN_Y: f64 = 0.04;
pub const FINGER_DROP_Z: f64 = 0.02;
pub const FINGER_HALF: [f64; 3] = [0.012, 0.004, 0.015];
pub const FINGER_TRAVEL: f64 = 0.035;
/// Where a held object sits relative to the hand centre.
pub const PICKUP_GRASP_OFFSET_Z: f64 = -FINGER_DROP_Z;

/// Highest object centre a dataset can ask for: held at the top of the hand box.
pub fn pickup_max_object_z() -> f32 {
    (PICKUP_HAND_BOX.2[1] + PICKUP_GRASP_OFFSET_Z) as f32
}

/// Door: hand box. It covers the handle over the whole swing of the door (closed, the handle is at
/// y = 0.655; at 0.83 rad it has swung to about (0.07, 0.46)), and y reaches 0.70 so the hook fits
/// behind the closed handle.
pub const DOOR_HAND_BOX: HandBox = ([-0.15, 0.15], [0.40, 0.70], [0.1, 0.25]);
/// Door body origin (panel centre) and the hinge's offset from it along x.
pub const DOOR_POS: [f64; 3] = [0.0, 0.725, 0.1];
pub const DOOR_HINGE_X: f64 = 0.21;
/// Panel half-sizes.
pub const DOOR_PANEL_HALF: [f64; 3] = [0.2, 0.01, 0.2];
/// Hinge range in radians (reference: 0 to 60 degrees).
pub const DOOR_MAX_ANGLE: f64 = std::f64::consts::FRAC_PI_3;
/// The handle stands this far out of the panel's front face, so a hand must keep at least this much
/// (plus its own radius) away from the door plane.
pub const DOOR_HANDLE_DEPTH: f64 = 0.06;
/// Handle bar: x extent (door frame), height above the door centre.
pub const DOOR_HANDLE_X: [f64; 2] = [-0.13, -0.03];
pub const DOOR_HANDLE_Z: f64 = 0.03;
/// Hook rod under the Door hand: length and radius.
pub const HOOK_LENGTH: f64 = 0.07;
pub const HOOK_RADIUS: f64 = 0.006;

/// The box the mocap target (and so the hand) is clipped to.
pub fn hand_box(task: &Task) -> HandBox {
    match task.family {
        Family::Push { .. } => PUSH_HAND_BOX,
        Family::Pickup => PICKUP_HAND_BOX,
        Family::Door => DOOR_HAND_BOX,
    }
}

/// Side length of rendered images.
pub const IMAGE_SIZE: usize = 48;
