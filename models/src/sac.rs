//! Soft actor-critic (Haarnoja et al. 2018) as the reference runs it (rlkit `SACTrainer` behind
//! `HERTrainer`): twin Q with a clipped double-Q target, Polyak-averaged target networks, automatic
//! entropy tuning, and a tanh-squashed Gaussian policy. Every hyperparameter is in [`SacConfig`] with the
//! paper's value as its default.
//!
//! The policy input is `[observation latent, goal]`; the caller concatenates it. The update follows
//! rlkit's order (see [`Sac::update`]): the temperature step, then every loss from the networks as they
//! were, then the policy, critic and target steps.
//!
//! `precision = "bf16"` runs the hidden layers' products in bfloat16 (AMX on CPUs that have it) with
//! fp32 master weights, fp32 output layers, losses and optimiser; `"f32"` (the default) is plain fp32.

use std::path::Path;

use serde::{Deserialize, Serialize};
use tch::{nn, nn::Module, Device, Kind, Tensor};
use wsc_proto::messages::Weights;

use crate::adam::Adam;
use crate::compute::Precision;
use crate::weights::{self, WeightsError};

/// SAC settings; defaults are the paper's (DESIGN section 8, reference section 4.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SacConfig {
    /// Hidden layer widths of the policy and of each critic.
    pub hidden: Vec<i64>,
    pub discount: f64,
    /// Polyak rate of the target critics, applied every update.
    pub tau: f64,
    pub policy_lr: f64,
    pub q_lr: f64,
    pub alpha_lr: f64,
    pub reward_scale: f64,
    /// Entropy target; `None` means -|A|.
    pub target_entropy: Option<f64>,
    /// The policy's log standard deviation is clamped to this range.
    pub log_std_min: f64,
    pub log_std_max: f64,
    /// Arithmetic of the hidden layers: "f32", or "bf16" (bfloat16 products, fp32 everything else).
    pub precision: Precision,
}

impl Default for SacConfig {
    fn default() -> Self {
        Self {
            hidden: vec![400, 300],
            discount: 0.99,
            tau: 0.001,
            policy_lr: 1e-3,
            q_lr: 1e-3,
            alpha_lr: 1e-3,
            reward_scale: 1.0,
            target_entropy: None,
            log_std_min: -20.0,
            log_std_max: 2.0,
            precision: Precision::F32,
        }
    }
}

impl SacConfig {
    pub fn validate(&self) -> Result<(), SacError> {
        let bad = |what: &str, why: &str| {
            Err(SacError::Config(format!(
                "{what} {why} (in the [sac] section)"
            )))
        };
        if self.hidden.is_empty() || self.hidden.iter().any(|&h| h <= 0) {
            return bad("hidden", "must list at least one positive width");
        }
        if !(0.0..=1.0).contains(&self.discount) {
            return bad("discount", "must lie in [0, 1]");
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", "must lie in (0, 1]");
        }
        for (what, lr) in [
            ("policy_lr", self.policy_lr),
            ("q_lr", self.q_lr),
            ("alpha_lr", self.alpha_lr),
        ] {
            if !(lr > 0.0 && lr.is_finite()) {
                return bad(what, "must be a positive number");
            }
        }
        if self.log_std_min >= self.log_std_max {
            return bad("log_std_min", "must be below log_std_max");
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SacError {
    #[error("invalid SAC configuration: {0}")]
    Config(String),
    #[error("batch is not usable: {0}")]
    Batch(String),
    #[error("{what} became {value} at update {update}; the networks were not stepped with it")]
    NonFinite {
        what: &'static str,
        value: f64,
        update: u64,
    },
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: tch::TchError,
    },
    #[error(transparent)]
    Weights(#[from] WeightsError),
}

/// `fanin_init` for hidden layers (U(+-1/sqrt(fan_in)), bias 0.1) and U(+-init_w) for output layers,
/// as rlkit initialises its MLPs. rlkit's bound reads `weight.size(0)`, the output width, which is a
/// bug; the fan-in is what Glorot-style bounds mean.
fn layer(path: nn::Path, inputs: i64, outputs: i64, init_w: Option<f64>) -> nn::Linear {
    let (ws, bs) = match init_w {
        Some(w) => (
            nn::Init::Uniform { lo: -w, up: w },
            nn::Init::Uniform { lo: -w, up: w },
        ),
        None => {
            let bound = 1.0 / (inputs as f64).sqrt();
            (
                nn::Init::Uniform {
                    lo: -bound,
                    up: bound,
                },
                nn::Init::Const(0.1),
            )
        }
    };
    nn::linear(
        path,
        inputs,
        outputs,
        nn::LinearConfig {
            ws_init: ws,
            bs_init: Some(bs),
            bias: true,
        },
    )
}

/// ReLU hidden layers. Their activations stay in the compute precision; [`head`] brings them back.
#[derive(Debug)]
struct Trunk {
    layers: Vec<nn::Linear>,
    precision: Precision,
}

/// An output layer, always in fp32 (Q values and action moments need its resolution).
fn head(layer: &nn::Linear, hidden: &Tensor) -> Tensor {
    layer.forward(&hidden.to_kind(Kind::Float))
}

/// `b + x W^T` in `precision`, the result in `precision`.
fn affine(precision: Precision, x: &Tensor, weight: &Tensor, bias: Option<&Tensor>) -> Tensor {
    let w = precision.cast(weight);
    match bias {
        Some(b) => precision.cast(b).addmm(&precision.cast(x), &w.tr()),
        None => precision.cast(x).matmul(&w.tr()),
    }
}

impl Trunk {
    fn new(path: &nn::Path, inputs: i64, hidden: &[i64], precision: Precision) -> Self {
        let mut width = inputs;
        let layers = hidden
            .iter()
            .enumerate()
            .map(|(i, &h)| {
                let l = layer(path / format!("fc{i}"), width, h, None);
                width = h;
                l
            })
            .collect();
        Self { layers, precision }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let first = &self.layers[0];
        self.forward_after_first(affine(self.precision, x, &first.ws, first.bs.as_ref()))
    }

    /// The trunk from the first layer's pre-activation on.
    fn forward_after_first(&self, first: Tensor) -> Tensor {
        self.layers[1..].iter().fold(first.relu(), |h, l| {
            affine(self.precision, &h, &l.ws, l.bs.as_ref()).relu()
        })
    }
}

/// The tanh-squashed Gaussian policy. Actors build one from broadcast weights to act.
#[derive(Debug)]
pub struct Policy {
    trunk: Trunk,
    mean: nn::Linear,
    log_std: nn::Linear,
    log_std_range: (f64, f64),
}

/// A reparameterised action sample and its log-probability under the squashed distribution.
pub struct PolicySample {
    pub action: Tensor,
    pub log_prob: Tensor,
}

impl Policy {
    /// Network name in broadcast [`Weights`].
    pub const NETWORK: &'static str = "policy";

    pub fn new(path: &nn::Path, inputs: i64, actions: i64, config: &SacConfig) -> Self {
        let trunk = Trunk::new(&(path / "trunk"), inputs, &config.hidden, config.precision);
        let width = *config
            .hidden
            .last()
            .expect("validated: hidden is not empty");
        Self {
            trunk,
            mean: layer(path / "mean", width, actions, Some(1e-3)),
            log_std: layer(path / "log_std", width, actions, Some(1e-3)),
            log_std_range: (config.log_std_min, config.log_std_max),
        }
    }

    fn distribution(&self, inputs: &Tensor) -> (Tensor, Tensor) {
        let h = self.trunk.forward(inputs).to_kind(Kind::Float);
        let log_std = self
            .log_std
            .forward(&h)
            .clamp(self.log_std_range.0, self.log_std_range.1);
        (self.mean.forward(&h), log_std)
    }

    /// Reparameterised sample with the tanh correction (eps 1e-6, as rlkit).
    pub fn sample(&self, inputs: &Tensor) -> PolicySample {
        let (mean, log_std) = self.distribution(inputs);
        let noise = Tensor::randn_like(&mean);
        let pre_tanh = &mean + &noise * log_std.exp();
        let action = pre_tanh.tanh();
        let gaussian = (noise.square() * -0.5 - &log_std - 0.5 * (2.0 * std::f64::consts::PI).ln())
            .sum_dim_intlist(1, true, Kind::Float);
        let squash = (action.square().neg() + (1.0 + 1e-6))
            .log()
            .sum_dim_intlist(1, true, Kind::Float);
        PolicySample {
            action,
            log_prob: gaussian - squash,
        }
    }

    /// Actions for acting: a sample in training, tanh(mean) in evaluation. No gradients.
    pub fn act(&self, inputs: &Tensor, deterministic: bool) -> Tensor {
        tch::no_grad(|| {
            if deterministic {
                self.distribution(inputs).0.tanh()
            } else {
                self.sample(inputs).action
            }
        })
    }
}

#[derive(Debug)]
struct Critic {
    trunk: Trunk,
    out: nn::Linear,
}

impl Critic {
    fn new(path: &nn::Path, inputs: i64, config: &SacConfig) -> Self {
        let width = *config
            .hidden
            .last()
            .expect("validated: hidden is not empty");
        Self {
            trunk: Trunk::new(&(path / "trunk"), inputs, &config.hidden, config.precision),
            out: layer(path / "out", width, 1, Some(3e-3)),
        }
    }

    /// `Q(s, a)` with the first layer's `[s, a] W^T` computed as `s W_s^T + a W_a^T`: the same
    /// product without the concatenated copy, and when only the actions carry a gradient (the policy
    /// loss) the backward multiplies through W's action columns instead of all of W.
    fn forward(&self, inputs: &Tensor, actions: &Tensor) -> Tensor {
        self.finish(&self.state_part(inputs), actions)
    }

    /// `b + s W_s^T`, the part of the first layer that depends on the states only.
    fn state_part(&self, inputs: &Tensor) -> Tensor {
        let first = &self.trunk.layers[0];
        let w_s = first.ws.narrow(1, 0, inputs.size()[1]);
        affine(self.trunk.precision, inputs, &w_s, first.bs.as_ref())
    }

    /// Q from [`Critic::state_part`] and the actions.
    fn finish(&self, state_part: &Tensor, actions: &Tensor) -> Tensor {
        let first = &self.trunk.layers[0];
        let a = actions.size()[1];
        let w_a = first.ws.narrow(1, first.ws.size()[1] - a, a);
        let p = self.trunk.precision;
        let pre = state_part.addmm(&p.cast(actions), &p.cast(&w_a).tr());
        head(&self.out, &self.trunk.forward_after_first(pre))
    }
}

/// One batch in tensors: `inputs` are `[observation latent, goal]` rows.
pub struct SacBatch {
    pub inputs: Tensor,
    pub actions: Tensor,
    pub rewards: Tensor,
    pub next_inputs: Tensor,
}

impl SacBatch {
    fn check(&self, input_dim: i64, action_dim: i64) -> Result<(), SacError> {
        let n = self.inputs.size()[0];
        let want = [
            ("inputs", &self.inputs, vec![n, input_dim]),
            ("next_inputs", &self.next_inputs, vec![n, input_dim]),
            ("actions", &self.actions, vec![n, action_dim]),
            ("rewards", &self.rewards, vec![n, 1]),
        ];
        for (what, t, shape) in want {
            if t.size() != shape {
                return Err(SacError::Batch(format!(
                    "{what} has shape {:?}, expected {shape:?}",
                    t.size()
                )));
            }
            let finite = t.isfinite().all().int64_value(&[]) == 1;
            if !finite {
                return Err(SacError::Batch(format!("{what} holds NaN or infinity")));
            }
        }
        Ok(())
    }
}

/// What one update measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    pub q1_loss: f64,
    pub q2_loss: f64,
    pub policy_loss: f64,
    pub alpha: f64,
    pub alpha_loss: f64,
    pub mean_q: f64,
    pub mean_log_prob: f64,
}

struct Net<T> {
    vs: nn::VarStore,
    net: T,
}

/// The learner's SAC state: networks, targets, temperature and their optimisers.
pub struct Sac {
    config: SacConfig,
    input_dim: i64,
    action_dim: i64,
    policy: Net<Policy>,
    critics: [Net<Critic>; 2],
    targets: [Net<Critic>; 2],
    log_alpha_vs: nn::VarStore,
    log_alpha: Tensor,
    policy_opt: Adam,
    critic_opts: [Adam; 2],
    alpha_opt: Adam,
    updates: u64,
}

impl Sac {
    pub fn new(
        input_dim: i64,
        action_dim: i64,
        config: SacConfig,
        seed: i64,
    ) -> Result<Self, SacError> {
        config.validate()?;
        tch::manual_seed(seed);
        let device = Device::Cpu;
        let policy_vs = nn::VarStore::new(device);
        let policy = Policy::new(&policy_vs.root(), input_dim, action_dim, &config);
        let critic = |i: usize| {
            let vs = nn::VarStore::new(device);
            let net = Critic::new(
                &(vs.root() / format!("q{i}")),
                input_dim + action_dim,
                &config,
            );
            Net { vs, net }
        };
        let critics = [critic(1), critic(2)];
        let mut targets = [critic(1), critic(2)];
        for (t, c) in targets.iter_mut().zip(&critics) {
            t.vs.copy(&c.vs).expect("targets mirror their critics");
            t.vs.freeze();
        }
        let log_alpha_vs = nn::VarStore::new(device);
        let log_alpha = log_alpha_vs
            .root()
            .var("log_alpha", &[1], nn::Init::Const(0.0));
        let adam = |vs: &nn::VarStore, lr: f64| Adam::new(vs, lr, 0.9, 0.999);
        Ok(Self {
            policy_opt: adam(&policy_vs, config.policy_lr),
            critic_opts: [
                adam(&critics[0].vs, config.q_lr),
                adam(&critics[1].vs, config.q_lr),
            ],
            alpha_opt: adam(&log_alpha_vs, config.alpha_lr),
            policy: Net {
                vs: policy_vs,
                net: policy,
            },
            critics,
            targets,
            log_alpha_vs,
            log_alpha,
            input_dim,
            action_dim,
            config,
            updates: 0,
        })
    }

    pub fn updates(&self) -> u64 {
        self.updates
    }

    pub fn alpha(&self) -> f64 {
        self.log_alpha.exp().double_value(&[0])
    }

    fn target_entropy(&self) -> f64 {
        self.config
            .target_entropy
            .unwrap_or(-(self.action_dim as f64))
    }

    fn finite(&self, what: &'static str, t: &Tensor) -> Result<f64, SacError> {
        let value = t.double_value(&[]);
        if value.is_finite() {
            Ok(value)
        } else {
            Err(SacError::NonFinite {
                what,
                value,
                update: self.updates + 1,
            })
        }
    }

    /// One gradient step on every network, in rlkit's order: every loss is formed with the networks as
    /// they were at the start of the update (the temperature excepted, which is stepped first and then
    /// weighs the entropy terms), then the policy and the two critics are stepped. A non-finite batch
    /// or loss returns an error before the network it would have corrupted is stepped.
    ///
    /// Work shared rather than repeated: one policy sample on s serves the temperature and policy
    /// losses, and each critic's first-layer product of the states, `s W_s^T`, serves both Q(s, a) and
    /// Q(s, pi(s)); the critics' weights are frozen while the policy loss is formed, so its backward
    /// computes no weight gradients for them.
    pub fn update(&mut self, batch: &SacBatch) -> Result<UpdateStats, SacError> {
        batch.check(self.input_dim, self.action_dim)?;
        let c = self.config.clone();
        let sample = self.policy.net.sample(&batch.inputs);

        // Temperature.
        let log_prob = sample.log_prob.detach();
        let alpha_loss = -(&self.log_alpha * (&log_prob + self.target_entropy())).mean(Kind::Float);
        let alpha_loss_value = self.finite("alpha loss", &alpha_loss)?;
        self.alpha_opt.backward_step(&alpha_loss);
        let alpha = self.log_alpha.detach().exp();

        // Critic losses, against the clipped double-Q soft target.
        let target = tch::no_grad(|| {
            let next = self.policy.net.sample(&batch.next_inputs);
            let q_next = self.targets[0]
                .net
                .forward(&batch.next_inputs, &next.action)
                .min_other(
                    &self.targets[1]
                        .net
                        .forward(&batch.next_inputs, &next.action),
                )
                - &alpha * &next.log_prob;
            &batch.rewards * c.reward_scale + q_next * c.discount
        });
        let state_parts = self
            .critics
            .each_ref()
            .map(|critic| critic.net.state_part(&batch.inputs));
        let q_data: Vec<Tensor> = (0..2)
            .map(|i| self.critics[i].net.finish(&state_parts[i], &batch.actions))
            .collect();
        let q_losses: Vec<Tensor> = q_data
            .iter()
            .map(|q| q.mse_loss(&target, tch::Reduction::Mean))
            .collect();

        // Policy loss.
        for critic in &mut self.critics {
            critic.vs.freeze();
        }
        let q_new = (0..2)
            .map(|i| {
                self.critics[i]
                    .net
                    .finish(&state_parts[i].detach(), &sample.action)
            })
            .reduce(|a, b| a.min_other(&b))
            .expect("two critics");
        for critic in &mut self.critics {
            critic.vs.unfreeze();
        }
        let policy_loss = (&alpha * &sample.log_prob - q_new).mean(Kind::Float);

        // Steps, once every loss is known to be finite.
        let policy_loss_value = self.finite("policy loss", &policy_loss)?;
        let q_loss_values = [
            self.finite("Q1 loss", &q_losses[0])?,
            self.finite("Q2 loss", &q_losses[1])?,
        ];
        self.policy_opt.backward_step(&policy_loss);
        for (opt, loss) in self.critic_opts.iter_mut().zip(&q_losses) {
            opt.backward_step(loss);
        }
        let mean_q = q_data[0].mean(Kind::Float).double_value(&[]);

        tch::no_grad(|| {
            for (t, s) in self.targets.iter_mut().zip(&self.critics) {
                polyak(&t.vs, &s.vs, c.tau);
            }
        });
        self.updates += 1;
        Ok(UpdateStats {
            q1_loss: q_loss_values[0],
            q2_loss: q_loss_values[1],
            policy_loss: policy_loss_value,
            alpha: alpha.double_value(&[0]),
            alpha_loss: alpha_loss_value,
            mean_q,
            mean_log_prob: log_prob.mean(Kind::Float).double_value(&[]),
        })
    }

    /// The policy's weights for the broadcast, stamped with `version`.
    pub fn policy_weights(&self, version: u64) -> Result<Weights, SacError> {
        Ok(weights::to_wire(&self.policy.vs, Policy::NETWORK, version)?)
    }

    fn stores(&self) -> [(&'static str, &nn::VarStore); 6] {
        [
            ("policy", &self.policy.vs),
            ("q1", &self.critics[0].vs),
            ("q2", &self.critics[1].vs),
            ("q1_target", &self.targets[0].vs),
            ("q2_target", &self.targets[1].vs),
            ("log_alpha", &self.log_alpha_vs),
        ]
    }

    fn optimisers(&mut self) -> [(&'static str, &mut Adam); 4] {
        let [q1, q2] = &mut self.critic_opts;
        [
            ("policy", &mut self.policy_opt),
            ("q1", q1),
            ("q2", q2),
            ("log_alpha", &mut self.alpha_opt),
        ]
    }

    /// Writes every network, target, optimiser and the update count into `dir` (which must exist).
    pub fn save(&mut self, dir: &Path) -> Result<(), SacError> {
        let io = |p: &Path| {
            let path = p.display().to_string();
            move |source| SacError::Io { path, source }
        };
        for (name, vs) in self.stores() {
            let p = dir.join(format!("{name}.safetensors"));
            vs.save(&p).map_err(io(&p))?;
        }
        for (name, opt) in self.optimisers() {
            let p = dir.join(format!("{name}.adam.safetensors"));
            opt.save(&p).map_err(io(&p))?;
        }
        Ok(())
    }

    /// Restores what [`Sac::save`] wrote; `updates` comes from the caller's own counters file.
    pub fn load(&mut self, dir: &Path, updates: u64) -> Result<(), SacError> {
        let io = |p: &Path| {
            let path = p.display().to_string();
            move |source| SacError::Io { path, source }
        };
        for (name, vs) in self.stores() {
            let p = dir.join(format!("{name}.safetensors"));
            // VarStore::load needs a mutable store; the stores are behind shared references here.
            load_into(vs, &p).map_err(io(&p))?;
        }
        for (name, opt) in self.optimisers() {
            let p = dir.join(format!("{name}.adam.safetensors"));
            opt.load(&p).map_err(io(&p))?;
        }
        self.updates = updates;
        Ok(())
    }
}

/// Copies saved tensors into the variables of `vs` by name, checking shapes.
fn load_into(vs: &nn::VarStore, path: &Path) -> Result<(), tch::TchError> {
    let saved: std::collections::HashMap<String, Tensor> =
        Tensor::read_safetensors(path)?.into_iter().collect();
    tch::no_grad(|| {
        for (name, mut var) in vs.variables() {
            let source = saved.get(&name).ok_or_else(|| {
                tch::TchError::TensorNameNotFound(name.clone(), path.display().to_string())
            })?;
            if source.size() != var.size() {
                return Err(tch::TchError::Shape(format!(
                    "{name}: saved {:?}, network has {:?}",
                    source.size(),
                    var.size()
                )));
            }
            var.copy_(source);
        }
        Ok(())
    })
}

/// target <- (1 - tau) target + tau source, variable by variable.
fn polyak(target: &nn::VarStore, source: &nn::VarStore, tau: f64) {
    let source = source.variables();
    for (name, mut t) in target.variables() {
        let s = &source[&name];
        t.copy_(&(&t * (1.0 - tau) + s * tau));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// libtorch's generator is global: tests that seed it must not interleave.
    static TORCH_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

    fn serial() -> std::sync::MutexGuard<'static, ()> {
        TORCH_RNG.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn batch(
        n: i64,
        input_dim: i64,
        action_dim: i64,
        reward: impl Fn(&Tensor) -> Tensor,
    ) -> SacBatch {
        let inputs = Tensor::rand([n, input_dim], (Kind::Float, Device::Cpu));
        let actions = Tensor::rand([n, action_dim], (Kind::Float, Device::Cpu)) * 2.0 - 1.0;
        let rewards = reward(&actions);
        SacBatch {
            next_inputs: Tensor::rand([n, input_dim], (Kind::Float, Device::Cpu)),
            inputs,
            actions,
            rewards,
        }
    }

    #[test]
    fn policy_learns_the_action_a_bandit_rewards() {
        bandit(Precision::F32);
    }

    #[test]
    fn policy_learns_the_bandit_with_bf16_products_too() {
        bandit(Precision::Bf16);
    }

    fn bandit(precision: Precision) {
        // Reward -(a - 0.5)^2 per dimension, no bootstrapping: the deterministic action must approach
        // 0.5. The reward is scaled so the entropy bonus (alpha starts at 1) does not dominate 400 steps.
        let config = SacConfig {
            hidden: vec![64, 64],
            discount: 0.0,
            reward_scale: 10.0,
            precision,
            ..Default::default()
        };
        let _serial = serial();
        let mut sac = Sac::new(4, 2, config, 0).unwrap();
        for _ in 0..400 {
            let b = batch(128, 4, 2, |a| {
                -(a - 0.5).square().sum_dim_intlist(1, true, Kind::Float)
            });
            sac.update(&b).unwrap();
        }
        let probe = Tensor::rand([64, 4], (Kind::Float, Device::Cpu));
        let act = sac
            .policy
            .net
            .act(&probe, true)
            .mean(Kind::Float)
            .double_value(&[]);
        // It starts near 0 (heads initialised within 1e-3); the entropy bonus keeps it from settling
        // exactly on the optimum.
        assert!((act - 0.5).abs() < 0.2, "mean action {act}");
        assert_eq!(sac.updates(), 400);
    }

    #[test]
    fn critic_split_first_layer_is_the_concatenated_product() {
        let vs = nn::VarStore::new(Device::Cpu);
        let critic = Critic::new(&vs.root(), 5 + 2, &SacConfig::default());
        let s = Tensor::randn([9, 5], (Kind::Float, Device::Cpu));
        let a = Tensor::randn([9, 2], (Kind::Float, Device::Cpu)).set_requires_grad(true);
        let q = critic.forward(&s, &a);
        let reference = head(
            &critic.out,
            &critic.trunk.forward(&Tensor::cat(&[&s, &a], 1)),
        );
        assert!(q.allclose(&reference, 1e-5, 1e-5, false));
        // The gradient with respect to the actions agrees too.
        let g = Tensor::run_backward(&[q.sum(Kind::Float)], &[&a], true, false);
        let h = Tensor::run_backward(&[reference.sum(Kind::Float)], &[&a], true, false);
        assert!(g[0].allclose(&h[0], 1e-5, 1e-5, false));
    }

    #[test]
    fn non_finite_rewards_are_refused_before_any_step() {
        let _serial = serial();
        let mut sac = Sac::new(3, 2, SacConfig::default(), 0).unwrap();
        let before = sac.policy_weights(0).unwrap();
        let mut b = batch(8, 3, 2, |a| a.sum_dim_intlist(1, true, Kind::Float));
        b.rewards = b.rewards.fill_(f64::NAN);
        let err = sac.update(&b).unwrap_err();
        assert!(err.to_string().contains("rewards holds NaN"), "{err}");
        assert_eq!(sac.policy_weights(0).unwrap(), before);
        assert_eq!(sac.updates(), 0);
    }

    #[test]
    fn checkpoint_restores_every_network_optimiser_and_counter() {
        // Compared tensor by tensor, without torch's global generator (other tests use it in parallel).
        let (dir_a, dir_b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let config = SacConfig {
            hidden: vec![32, 32],
            ..Default::default()
        };
        let mut a = Sac::new(5, 2, config.clone(), 1).unwrap();
        for _ in 0..3 {
            a.update(&batch(16, 5, 2, |a| {
                a.sum_dim_intlist(1, true, Kind::Float)
            }))
            .unwrap();
        }
        a.save(dir_a.path()).unwrap();
        let mut b = Sac::new(5, 2, config, 99).unwrap();
        b.load(dir_a.path(), a.updates()).unwrap();
        b.save(dir_b.path()).unwrap();
        assert_eq!(b.updates(), 3);
        let mut files = 0;
        for entry in std::fs::read_dir(dir_a.path()).unwrap() {
            let name = entry.unwrap().file_name();
            let read = |d: &Path| -> std::collections::BTreeMap<String, Tensor> {
                Tensor::read_safetensors(d.join(&name))
                    .unwrap()
                    .into_iter()
                    .collect()
            };
            let (x, y) = (read(dir_a.path()), read(dir_b.path()));
            assert_eq!(x.keys().collect::<Vec<_>>(), y.keys().collect::<Vec<_>>());
            for (k, t) in &x {
                assert!(t.equal(&y[k]), "{name:?}: {k} differs after restore");
            }
            files += 1;
        }
        assert_eq!(files, 10, "6 networks and 4 optimisers");
        assert_eq!(a.alpha(), b.alpha());
        let probe = Tensor::rand([4, 5], (Kind::Float, Device::Cpu));
        assert!(a
            .policy
            .net
            .act(&probe, true)
            .equal(&b.policy.net.act(&probe, true)));
    }

    #[test]
    fn bad_configuration_names_the_field() {
        let err = Sac::new(
            3,
            2,
            SacConfig {
                tau: 0.0,
                ..Default::default()
            },
            0,
        )
        .err()
        .unwrap();
        assert!(err.to_string().contains("tau"), "{err}");
    }
}
