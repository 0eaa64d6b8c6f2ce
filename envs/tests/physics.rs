//! The scenes do what the tasks need, in real MuJoCo with real offscreen rendering.

use std::collections::BTreeSet;

use rand::SeedableRng;
use wsc_envs::sampling::{HandPlacement, PuckSpacing};
use wsc_envs::{Env, EnvError, Task, TASKS};

fn env(name: &str) -> Env {
    Env::new(Task::by_name(name).expect("task exists")).expect("scene builds and renders")
}

fn run(env: &mut Env, script: &[(usize, &[f32])]) -> Vec<f32> {
    let mut factors = env.factors();
    for (times, action) in script {
        for _ in 0..*times {
            factors = env.step(action).expect("step").factors;
        }
    }
    factors
}

#[test]
fn push_hand_really_pushes_the_puck() {
    let mut e = env("push1");
    let start = e.reset(1).unwrap().factors; // hand (0, 0.55), puck (0, 0.62)
    let end = run(&mut e, &[(5, &[0.0, 1.0])]);
    assert!(
        (end[1] - 0.65).abs() < 0.005,
        "hand should reach the top of its box: {end:?}"
    );
    assert!(
        end[3] - start[3] > 0.05,
        "puck should be pushed forward: {start:?} -> {end:?}"
    );
    assert!(
        end[2].abs() < 0.01,
        "a straight push keeps the puck on its line: {end:?}"
    );
}

#[test]
fn pickup_grasps_lifts_and_releases_the_object() {
    let mut e = env("pickup");
    e.reset(1).unwrap(); // hand above the object at (0.6, 0.12)
    let down = run(&mut e, &[(4, &[0.0, -1.0, -1.0]), (3, &[0.0, 0.0, 1.0])]);
    assert!(
        down[3] < 0.02,
        "object still on the table before lifting: {down:?}"
    );
    let lifted = run(&mut e, &[(5, &[0.0, 1.0, 1.0])]);
    assert!(
        lifted[3] > 0.08,
        "a closed gripper lifts the object: {lifted:?}"
    );
    let carried = run(&mut e, &[(5, &[1.0, 0.0, 1.0])]);
    assert!(
        (carried[2] - 0.65).abs() < 0.005 && carried[3] > 0.08,
        "object is carried sideways: {carried:?}"
    );
    let dropped = run(&mut e, &[(3, &[0.0, 0.0, -1.0])]);
    assert!(
        dropped[3] < 0.02,
        "opening the gripper drops the object: {dropped:?}"
    );
}

#[test]
fn door_opens_by_its_handle() {
    let mut e = env("door");
    e.reset(0).unwrap();
    e.set_factors(&[-0.08, 0.55, 0.22, 0.0]).unwrap(); // door closed, hand above and in front of the handle
    let hooked = run(&mut e, &[(8, &[0.0, 1.0, 0.0]), (4, &[0.0, 0.0, -1.0])]);
    assert!(
        hooked[3].abs() < 0.02,
        "moving in behind the handle does not open the door: {hooked:?}"
    );
    let pulled = run(&mut e, &[(8, &[0.0, -1.0, 0.0])]);
    assert!(
        pulled[3] > 0.3,
        "pulling the hooked handle opens the door: {pulled:?}"
    );

    // Without the hook behind the handle, the same pull leaves the door shut.
    e.set_factors(&[-0.08, 0.55, 0.22, 0.0]).unwrap();
    let missed = run(&mut e, &[(8, &[0.0, -1.0, 0.0])]);
    assert!(missed[3].abs() < 0.02, "{missed:?}");
}

#[test]
fn same_seed_and_actions_give_bit_identical_frames() {
    let actions: Vec<[f32; 3]> = (0..12)
        .map(|i| [((i * 7) % 5) as f32 / 2.0 - 1.0, 0.6, -0.4])
        .collect();
    for name in ["push3", "pickuplightscolors", "doorlights"] {
        let mut a = env(name);
        let mut b = env(name);
        let dim = a.task().action_dim();
        let frames = |e: &mut Env| {
            let mut out = e.reset(42).unwrap().image;
            for act in &actions {
                out.extend(e.step(&act[..dim]).unwrap().image);
            }
            out
        };
        let first = frames(&mut a);
        let again = frames(&mut a);
        let other = frames(&mut b);
        assert!(
            first == again,
            "{name}: reset with the same seed must replay exactly"
        );
        assert!(
            first == other,
            "{name}: two environments must agree exactly"
        );
        assert!(
            first.iter().any(|&p| p != first[0]),
            "{name}: frames are not blank"
        );
    }
}

#[test]
fn lights_and_colours_are_redrawn_every_episode() {
    let mut lights = env("pickuplightscolors");
    let k = lights.task().factors().len();
    let draws: Vec<Vec<f32>> = (0..12)
        .map(|s| lights.reset(s).unwrap().factors[k - 3..].to_vec())
        .collect();
    let distinct_lights: BTreeSet<_> = draws.iter().map(|d| (d[0] * 1e6) as i64).collect();
    assert!(distinct_lights.len() > 10, "{draws:?}");
    assert!(draws.iter().all(|d| (0.2..=0.8).contains(&d[0])));
    let tables: BTreeSet<_> = draws.iter().map(|d| d[1] as i64).collect();
    let objects: BTreeSet<_> = draws.iter().map(|d| d[2] as i64).collect();
    assert!(tables.len() >= 3 && objects.len() >= 2, "{draws:?}");

    let mut dark = env("pushlights1");
    let mean = |img: &[u8]| img.iter().map(|&p| f64::from(p)).sum::<f64>() / img.len() as f64;
    let mut by_light: Vec<(f32, f64)> = (0..6)
        .map(|s| dark.reset(s).unwrap())
        .map(|o| (o.factors[4], mean(&o.image)))
        .collect();
    by_light.sort_by(|a, b| a.0.total_cmp(&b.0));
    assert!(
        by_light.last().unwrap().1 > by_light[0].1 + 10.0,
        "brighter light, brighter image: {by_light:?}"
    );
}

#[test]
fn staged_factors_are_achieved_and_visible() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    for task in &TASKS {
        let mut e = Env::new(task).unwrap();
        let mut images = Vec::new();
        for _ in 0..4 {
            let commanded = wsc_envs::sampling::sample_factors(
                task,
                &mut rng,
                HandPlacement::ClearOfPucks,
                PuckSpacing::Apart,
            )
            .unwrap();
            let achieved = e.set_factors(&commanded).unwrap();
            for (i, (c, a)) in commanded.iter().zip(&achieved).enumerate() {
                assert!(
                    (c - a).abs() < 0.01,
                    "{}: factor {i} asked {c}, got {a}",
                    task.name
                );
            }
            images.push(e.render().unwrap());
        }
        assert!(
            images.windows(2).all(|w| w[0] != w[1]),
            "{}: different factors, different images",
            task.name
        );
    }
}

#[test]
fn a_hand_through_the_puck_is_posed_as_given_but_settled_apart() {
    let mut e = env("push1");
    // Overlapping sideways, which contacts can undo along the slide joints (a concentric overlap would
    // resolve vertically, where the puck has no joint, and stay).
    let through = [0.0, 0.6, 0.035, 0.6];
    let posed = e.pose_factors(&through).unwrap();
    assert_eq!(posed, through.to_vec(), "posing simulates nothing");
    let posed_image = e.render().unwrap();
    let settled = e.set_factors(&through).unwrap();
    let moved = ((settled[2] - through[2]).powi(2) + (settled[3] - through[3]).powi(2)).sqrt();
    assert!(
        moved > 0.005,
        "physics pushes the puck off the hand: moved {moved}"
    );
    assert_ne!(posed_image, e.render().unwrap());
}

#[test]
fn goal_distance_is_true_distance_on_the_factors_of_interest() {
    let mut e = env("push2");
    let goal = e.set_factors(&[0.0, 0.6, 0.1, 0.55, -0.1, 0.65]).unwrap();
    e.reset(0).unwrap(); // obj1 back at (-0.05, 0.62)
    e.set_goal(Some(goal.clone())).unwrap();
    let obs = e.step(&[0.0, 0.0]).unwrap();
    let expected = ((obs.factors[2] - goal[2]).powi(2) + (obs.factors[3] - goal[3]).powi(2)).sqrt();
    assert!((obs.goal_distance.unwrap() - expected).abs() < 1e-6);
    assert!(expected > 0.1);

    let mut door = env("door");
    let goal = door.set_factors(&[0.1, 0.45, 0.2, 0.5]).unwrap();
    door.set_goal(Some(goal.clone())).unwrap();
    let at_goal = door.goal_distance().unwrap();
    assert!(at_goal < 1e-4, "{at_goal}");
    let shut = door.set_factors(&[0.1, 0.45, 0.2, 0.0]).unwrap();
    assert!((door.goal_distance().unwrap() - (goal[3] - shut[3]).abs()).abs() < 1e-6);
}

#[test]
fn bad_actions_and_factors_are_refused_by_name() {
    let mut e = env("push1");
    assert!(matches!(
        e.step(&[0.0]),
        Err(EnvError::ActionLength {
            expected: 2,
            got: 1,
            ..
        })
    ));
    assert!(matches!(
        e.step(&[0.0, f32::NAN]),
        Err(EnvError::NonFiniteAction { index: 1, .. })
    ));
    assert!(matches!(
        e.set_factors(&[0.0; 3]),
        Err(EnvError::FactorLength {
            expected: 4,
            got: 3,
            ..
        })
    ));
    let err = e
        .set_goal(Some(vec![0.0, f32::INFINITY, 0.0, 0.0]))
        .unwrap_err();
    assert!(err.to_string().contains("hand_y"), "{err}");
    // A refused action leaves the episode where it was.
    let before = e.factors();
    let _ = e.step(&[1.0, 1.0, 1.0]);
    assert_eq!(before, e.factors());
}
