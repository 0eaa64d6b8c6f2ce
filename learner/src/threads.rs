//! How many intra-op threads the updates get when `[learner] torch_threads = 0`: chosen by timing the
//! update on one thread and on every core, on a scratch copy of the networks, before training starts.
//!
//! A team of threads pays for itself only when the update's matrix products dominate it. Where they
//! do not (bf16 products on AVX512-BF16 leave the update to many small kernels, each ending in a
//! barrier; AMX is not measured), a second thread shortens the update a little while taking a whole core from the actors,
//! the replay and the router that share the machine in a local run. Measured on a 2-core Zen 5 EPYC
//! (`bench/RESULTS.md`, "Intra-op threads chosen by timing"): with the learner's sleeping OpenMP
//! workers two threads ran the bf16 update at 0.5-0.7x the speed of one in most timings, and even
//! spinning ones, up to 1.6x faster alone, left the whole loop slower than one thread did. On the fp32-only CPUs measured, two
//! threads made the update 1.5-1.6x faster, and on one of them the loop was measured faster with two.
//! The timing runs under the process's own wait policy, the one its updates will run under.

use std::time::Instant;

use tch::{Device, Kind, Tensor};
use wsc_config::sac::SacConfig;
use wsc_models::metrics::median;
use wsc_models::sac::{Sac, SacBatch, SacError};

/// The team must make the update at least this much faster than one thread to be chosen.
pub const MIN_SPEEDUP: f64 = 1.4;

/// Timed updates per setting and round, after the warm-up ones.
const UPDATES: usize = 6;
const WARM_UP: usize = 2;
/// The settings alternate this many times; medians are compared (the machines are noisy).
const ROUNDS: usize = 3;

/// What the timing found and chose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThreadChoice {
    pub threads: i32,
    /// Every core's team (libtorch's default).
    pub all: i32,
    /// Median milliseconds per update on one thread and on `all`.
    pub one_ms: f64,
    pub all_ms: f64,
}

impl ThreadChoice {
    pub fn speedup(&self) -> f64 {
        self.one_ms / self.all_ms
    }
}

/// Times the update of `config`'s networks at `batch_size` on one thread and on `all` threads (what
/// libtorch would use), chooses [`MIN_SPEEDUP`]'s rule, and leaves torch set to the choice. The
/// scratch networks are dropped; torch's global generator is left advanced (the learner seeds its own
/// networks afterwards).
pub fn choose(
    input_dim: i64,
    action_dim: i64,
    config: &SacConfig,
    batch_size: u32,
    all: i32,
) -> Result<ThreadChoice, SacError> {
    if all <= 1 {
        tch::set_num_threads(1);
        return Ok(ThreadChoice {
            threads: 1,
            all: 1,
            one_ms: f64::NAN,
            all_ms: f64::NAN,
        });
    }
    let mut sac = Sac::on(Device::Cpu, input_dim, action_dim, config.clone(), 0)?;
    let batch = scratch_batch(i64::from(batch_size), input_dim, action_dim);
    let (mut one, mut team) = (Vec::new(), Vec::new());
    for _ in 0..ROUNDS {
        one.push(time_updates(&mut sac, &batch, 1)?);
        team.push(time_updates(&mut sac, &batch, all)?);
    }
    let mut choice = ThreadChoice {
        threads: 1,
        all,
        one_ms: median(&mut one),
        all_ms: median(&mut team),
    };
    if choice.speedup() >= MIN_SPEEDUP {
        choice.threads = all;
    }
    tch::set_num_threads(choice.threads);
    Ok(choice)
}

/// Milliseconds per update on `threads` threads, warm-up excluded.
fn time_updates(sac: &mut Sac, batch: &SacBatch, threads: i32) -> Result<f64, SacError> {
    tch::set_num_threads(threads);
    for _ in 0..WARM_UP {
        sac.update(batch)?;
    }
    let start = Instant::now();
    for _ in 0..UPDATES {
        sac.update(batch)?;
    }
    Ok(start.elapsed().as_secs_f64() * 1e3 / UPDATES as f64)
}

/// A batch of the update's shapes; its values only have to keep the losses finite.
fn scratch_batch(n: i64, input_dim: i64, action_dim: i64) -> SacBatch {
    let options = (Kind::Float, Device::Cpu);
    SacBatch {
        inputs: Tensor::randn([n, input_dim], options),
        actions: Tensor::rand([n, action_dim], options) * 2.0 - 1.0,
        rewards: -Tensor::rand([n, 1], options),
        next_inputs: Tensor::randn([n, input_dim], options),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_choice_follows_the_rule_and_leaves_torch_set_to_it() {
        let config = SacConfig {
            hidden: vec![64, 64],
            ..Default::default()
        };
        let choice = choose(10, 2, &config, 64, 2).unwrap();
        assert!(choice.one_ms > 0.0 && choice.all_ms > 0.0, "{choice:?}");
        let want = if choice.speedup() >= MIN_SPEEDUP {
            2
        } else {
            1
        };
        assert_eq!(choice.threads, want, "{choice:?}");
        assert_eq!(tch::get_num_threads(), want);
    }

    #[test]
    fn one_core_means_one_thread_without_timing() {
        let choice = choose(10, 2, &SacConfig::default(), 64, 1).unwrap();
        assert_eq!(choice.threads, 1);
        assert!(choice.one_ms.is_nan());
    }
}
