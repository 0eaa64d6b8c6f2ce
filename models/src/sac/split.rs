//! [`Sac::update`] split over two threads, each with its own intra-op team: the policy side (both
//! policy samples, the temperature, the policy loss and its step) on the calling thread, the critic
//! side (the critics' losses against the soft target, their step, the targets' Polyak step) on a second.
//!
//! The update's time is its matrix products; a product at batch 256 split over an OpenMP team waits at
//! a barrier after every kernel, and in the loop, where actors and the replay take the same cores by
//! turns, a team waits for whichever of its threads was preempted. Two sides that each run whole
//! products on their own cores meet only twice per update. The arithmetic is the serial update's:
//! every loss is formed from the networks as they were at the start (the temperature excepted, stepped
//! first), the random draws come in the same order from the same stream, and nothing is stepped
//! unless every loss is finite.
//!
//! The hand-offs: the policy side sends the critic side its sample on s' and the stepped temperature
//! (for the target), then says when it has finished reading the critics' weights (its backward pass
//! runs through them) and whether its loss was finite; the critic side says whether the critics'
//! losses were. Each side steps its networks only once both losses are known to be finite and, for
//! the critics, once the policy side no longer reads them.

use std::sync::mpsc::{channel, Receiver, Sender};

use tch::{Kind, Tensor};

use super::critic::{CriticWeights, TwinCritic};
use super::{finite_value, Net, Policy, Sac, SacBatch, SacConfig, SacError, UpdateStats};
use crate::adam::Adam;
use crate::openmp::ThreadTeam;

/// What the policy side tells the critic side.
enum FromPolicy {
    /// The policy's sample on s' and the stepped temperature, for the target.
    Target {
        action: Tensor,
        log_prob: Tensor,
        alpha: Tensor,
    },
    /// The policy side no longer reads the critics' weights; whether the policy loss was finite.
    Released { finite: bool },
}

/// The policy side's share of [`UpdateStats`].
struct PolicyStats {
    policy_loss: f64,
    alpha: f64,
    alpha_loss: f64,
    mean_log_prob: f64,
}

/// The critic side's share of [`UpdateStats`].
struct CriticStats {
    q_losses: [f64; 2],
    mean_q: f64,
}

/// The critic side's thread, kept for the learner's life, and the intra-op threads of each side.
pub(super) struct Sides {
    critic_thread: rayon::ThreadPool,
    threads: i32,
}

impl Sides {
    /// Two sides of `threads` intra-op threads each. The critic side's thread takes the calling
    /// thread's name, as threads it started itself would (the learner's CPU is counted by name).
    pub(super) fn new(threads: i32) -> Result<Self, rayon::ThreadPoolBuildError> {
        let name = std::thread::current()
            .name()
            .unwrap_or("sac-critics")
            .to_owned();
        let critic_thread = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .thread_name(move |_| name.clone())
            .build()?;
        Ok(Self {
            critic_thread,
            threads,
        })
    }
}

impl std::fmt::Display for Sides {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} intra-op thread(s) per side", self.threads)
    }
}

impl Sac {
    /// [`Sac::update`] with the critic side on `sides`' thread.
    pub(super) fn update_split(&mut self, batch: &SacBatch) -> Result<UpdateStats, SacError> {
        let update = self.updates + 1;
        let target_entropy = self.target_entropy();
        let critic_config = self.config.clone();
        let critic_batch = batch.shallow_clone();
        let (to_critics, from_policy) = channel();
        let (to_policy, from_critics) = channel();
        let Sac {
            policy,
            critics,
            targets,
            target_flat,
            log_alpha,
            policy_opt,
            critic_opt,
            alpha_opt,
            sides,
            ..
        } = self;
        let sides = sides.as_ref().expect("update_split runs with two sides");
        let threads = sides.threads;
        let critic_weights = critics.net.weights().detached();
        let mut critic_stats = None;
        let policy_stats = sides.critic_thread.in_place_scope(|scope| {
            let critic_stats = &mut critic_stats;
            scope.spawn(move |_| {
                let _team = ThreadTeam::set(threads);
                let side = CriticSide {
                    critics,
                    targets,
                    target_flat,
                    optimiser: critic_opt,
                    config: &critic_config,
                    update,
                };
                *critic_stats = Some(side.run(&critic_batch, from_policy, to_policy));
            });
            let _team = ThreadTeam::set(threads);
            let side = PolicySide {
                policy,
                optimiser: policy_opt,
                log_alpha,
                alpha_opt,
                target_entropy,
                update,
            };
            side.run(batch, &critic_weights, to_critics, from_critics)
        });
        // The serial update's order of errors: temperature, policy, critics.
        let policy_stats = policy_stats?;
        let critic_stats = critic_stats
            .expect("the scope waits for the critic side")?
            .expect("the critic side finishes once the policy side has");
        self.updates = update;
        Ok(UpdateStats {
            q1_loss: critic_stats.q_losses[0],
            q2_loss: critic_stats.q_losses[1],
            policy_loss: policy_stats.policy_loss,
            alpha: policy_stats.alpha,
            alpha_loss: policy_stats.alpha_loss,
            mean_q: critic_stats.mean_q,
            mean_log_prob: policy_stats.mean_log_prob,
        })
    }
}

struct PolicySide<'a> {
    policy: &'a Net<Policy>,
    optimiser: &'a mut Adam,
    log_alpha: &'a Tensor,
    alpha_opt: &'a mut Adam,
    target_entropy: f64,
    update: u64,
}

impl PolicySide<'_> {
    /// Returning early drops `to_critics`, which tells the critic side to stop without stepping.
    fn run(
        self,
        batch: &SacBatch,
        critic_weights: &CriticWeights,
        to_critics: Sender<FromPolicy>,
        from_critics: Receiver<bool>,
    ) -> Result<PolicyStats, SacError> {
        let sample = self.policy.net.sample(&batch.inputs);

        // Temperature.
        let log_prob = sample.log_prob.detach();
        let alpha_loss = -(self.log_alpha * (&log_prob + self.target_entropy)).mean(Kind::Float);
        let alpha_loss = finite_value("alpha loss", &alpha_loss, self.update)
            .map(|value| (alpha_loss, value))?;
        self.alpha_opt.backward_step(&alpha_loss.0);
        let alpha = self.log_alpha.detach().exp();

        let next = tch::no_grad(|| self.policy.net.sample(&batch.next_inputs));
        let _ = to_critics.send(FromPolicy::Target {
            action: next.action,
            log_prob: next.log_prob,
            alpha: alpha.shallow_clone(),
        });

        // Policy loss, through the critics' weights as they were.
        let q_new = critic_weights
            .forward(&batch.inputs, &sample.action)
            .amin(0, false);
        let policy_loss = (&alpha * &sample.log_prob - q_new).mean(Kind::Float);
        let policy_loss_value = match finite_value("policy loss", &policy_loss, self.update) {
            Ok(value) => value,
            Err(e) => {
                let _ = to_critics.send(FromPolicy::Released { finite: false });
                return Err(e);
            }
        };
        let parameters: Vec<&Tensor> = self.optimiser.parameters().collect();
        let grads = Tensor::run_backward(&[policy_loss], &parameters, false, false);
        let _ = to_critics.send(FromPolicy::Released { finite: true });
        // A critic side that stopped (or failed) has the error to report.
        if from_critics.recv().unwrap_or(false) {
            self.optimiser.step(&grads);
        }
        Ok(PolicyStats {
            policy_loss: policy_loss_value,
            alpha: alpha.double_value(&[0]),
            alpha_loss: alpha_loss.1,
            mean_log_prob: log_prob.mean(Kind::Float).double_value(&[]),
        })
    }
}

/// Exclusive borrows: the critic side runs on its own thread, and tensors are not `Sync`.
struct CriticSide<'a> {
    critics: &'a mut Net<TwinCritic>,
    targets: &'a mut Net<TwinCritic>,
    target_flat: &'a mut Tensor,
    optimiser: &'a mut Adam,
    config: &'a SacConfig,
    update: u64,
}

impl CriticSide<'_> {
    /// `None` when the policy side stopped first (its error is the update's).
    fn run(
        self,
        batch: &SacBatch,
        from_policy: Receiver<FromPolicy>,
        to_policy: Sender<bool>,
    ) -> Result<Option<CriticStats>, SacError> {
        // Q(s, a) needs nothing from the policy side, so it runs while that side samples.
        let weights = self.critics.net.weights();
        let q_data = weights.forward(&batch.inputs, &batch.actions);
        let Ok(FromPolicy::Target {
            action,
            log_prob,
            alpha,
        }) = from_policy.recv()
        else {
            return Ok(None);
        };
        let c = self.config;
        let target = tch::no_grad(|| {
            let q_next = self
                .targets
                .net
                .weights()
                .forward(&batch.next_inputs, &action)
                .amin(0, false)
                - &alpha * &log_prob;
            &batch.rewards * c.reward_scale + q_next * c.discount
        });
        let q_losses = (&q_data - &target)
            .square()
            .mean_dim(&[1i64, 2][..], false, Kind::Float);
        let values = Vec::<f64>::try_from(&q_losses).expect("two Q losses");
        for (what, &value) in ["Q1 loss", "Q2 loss"].into_iter().zip(&values) {
            if !value.is_finite() {
                let _ = to_policy.send(false);
                return Err(SacError::NonFinite {
                    what,
                    value,
                    update: self.update,
                });
            }
        }
        let _ = to_policy.send(true);
        let parameters: Vec<&Tensor> = self.optimiser.parameters().collect();
        let grads = Tensor::run_backward(&[q_losses.sum(Kind::Float)], &parameters, false, false);
        match from_policy.recv() {
            Ok(FromPolicy::Released { finite: true }) => {}
            _ => return Ok(None),
        }
        self.optimiser.step(&grads);
        let mean_q = q_data.select(0, 0).mean(Kind::Float).double_value(&[]);
        // Polyak: target <- target + tau (critic - target), both critics in one kernel.
        tch::no_grad(|| {
            let _ = self
                .target_flat
                .lerp_(self.optimiser.flat_parameters(), c.tau);
        });
        Ok(Some(CriticStats {
            q_losses: [values[0], values[1]],
            mean_q,
        }))
    }
}
