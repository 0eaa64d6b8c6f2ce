//! A wire batch as SAC tensors: policy inputs are `[observation latent, goal]`.

use tch::Tensor;
use wsc_models::sac::SacBatch;
use wsc_proto::messages::TransitionBatch;

pub fn to_tensors(b: &TransitionBatch) -> SacBatch {
    let n = b.batch_size as i64;
    let rows = |data: &[f32], width: u32| Tensor::from_slice(data).view([n, width as i64]);
    let goals = rows(&b.goals, b.goal_dim);
    SacBatch {
        inputs: Tensor::cat(
            &[
                rows(&b.observation_latents, b.latent_dim),
                goals.shallow_clone(),
            ],
            1,
        ),
        next_inputs: Tensor::cat(&[rows(&b.next_observation_latents, b.latent_dim), goals], 1),
        actions: rows(&b.actions, b.action_dim),
        rewards: rows(&b.rewards, 1),
    }
}
