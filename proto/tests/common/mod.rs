//! Fixtures the proto integration tests share.

use wsc_proto::messages::*;

/// A valid episode of `steps` steps (push1 shapes).
pub fn episode(steps: u32) -> Episode {
    let states = steps as usize + 1;
    Episode {
        actor: ActorId {
            id: "actor-0".into(),
            epoch: 3,
        },
        episode_index: 7,
        seed: 42,
        task: "push1".into(),
        policy_version: 11,
        steps,
        action_dim: 2,
        goal_dim: 2,
        factor_dim: 4,
        latent_dim: 3,
        vae_version: 0,
        frames: (0..states * IMAGE_BYTES).map(|i| (i % 251) as u8).collect(),
        actions: (0..steps * 2).map(|i| i as f32 * 0.01).collect(),
        goal: vec![0.25, 0.75],
        achieved: vec![0.5; states * 2],
        factors: vec![0.1; states * 4],
        observation_latents: vec![-0.2; states * 3],
    }
}
