//! `wsc-actor`: rollouts of the goal-conditioned policy in MuJoCo.
//!
//! * [`agent`]: the phase-1 encoders (disentangled e_I with its z range, observation VAE) and the
//!   policy, turning frames into policy inputs and achieved goals.
//! * [`rollout`]: one episode in an [`Env`](wsc_envs::Env), recording what the replay server stores.
//! * [`config`]: the actor's typed configuration and the options of one actor process.
//! * [`service`]: the zenoh service around these ([`service::serve`]), which `wsc-actor` calls;
//!   `wsc eval` reuses the agent and rollouts.

pub mod agent;
pub mod config;
pub mod rollout;
pub mod service;
