//! `wsc-replay`: the replay server of the distributed WSC loop (DESIGN sections 4 and 8).
//!
//! * [`config`]: the typed configuration and its documented defaults.
//! * [`limiter`]: the samples-per-insert rate limiter (Reverb's semantics), validated at start.
//! * [`store`]: episodes stored once per step up to a capacity in transitions, oldest evicted first.
//! * [`relabel`]: WSC goal relabelling at sample time and the batch it produces.
//! * [`skew`]: Skew-Fit's p(x)^alpha sampling distribution over stored images, and its entropy.
//! * [`skew_pool`]: the stored transitions Skew-Fit draws from, scored by the online VAE.
//! * [`checkpoint`]: the on-disk snapshot of episodes, counters and sampler state.
//! * [`replay`]: the server's state ([`replay::Replay`]): store, limiter, relabeller and counters.
//! * [`service`]: [`service::serve`], the whole service: episode subscriber, sample and admission
//!   queryables, stats and checkpoints.

pub mod checkpoint;
pub mod config;
pub mod limiter;
#[cfg(test)]
mod numpy_check;
pub mod online;
pub mod relabel;
pub mod replay;
pub mod service;
pub mod skew;
pub mod skew_pool;
pub mod store;
