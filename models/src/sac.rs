//! Soft actor-critic (Haarnoja et al. 2018) as the reference runs it (rlkit `SACTrainer` behind
//! `HERTrainer`): twin Q with a clipped double-Q target, Polyak-averaged target networks, automatic
//! entropy tuning, and a tanh-squashed Gaussian policy. Every hyperparameter is in [`SacConfig`] with the
//! paper's value as its default.
//!
//! The policy input is `[observation latent, goal]`; the caller concatenates it. The update follows
//! rlkit's order (see [`Sac::update`]): the temperature step, then every loss from the networks as they
//! were, then the policy, critic and target steps.
//!
//! `precision = "bf16"` runs the hidden layers' products in bfloat16 with fp32 master weights, fp32
//! output layers, losses and optimiser; `"f32"` is plain fp32; `"auto"` (the default) is bf16 where the
//! CPU has native bf16 (AMX or AVX512-BF16) and fp32 elsewhere ([`crate::cpu`]). Each process resolves
//! it for its own CPU, so actors on other machines choose for theirs.

use std::collections::HashMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use tch::{nn, nn::Module, Device, Kind, Tensor};
use wsc_config::precision::PrecisionChoice;
use wsc_config::sac::{InvalidSac, SacConfig};
use wsc_proto::messages::Weights;

use crate::adam::Adam;
use crate::compute::Precision;
use crate::cpu::{Bf16Work, PrecisionError, ResolvePrecision};
use crate::weights::{self, WeightsError};
use crate::weights::{copy_into, sorted_variables};

mod critic;
use critic::TwinCritic;

/// The hidden layers' arithmetic on this CPU (logged; see [`crate::cpu`]).
pub fn resolve_precision(config: &SacConfig) -> Result<Precision, PrecisionError> {
    config
        .precision
        .resolve(Bf16Work::Products, "precision in [sac]")
}

/// The hidden layers' arithmetic on `device`: on a GPU, `auto` is fp32 (bf16 there has not been
/// measured against it) and `bf16` is taken as asked.
pub fn resolve_precision_on(
    config: &SacConfig,
    device: Device,
) -> Result<Precision, PrecisionError> {
    if !device.is_cuda() {
        return resolve_precision(config);
    }
    Ok(match config.precision {
        PrecisionChoice::Bf16 => Precision::Bf16,
        PrecisionChoice::Auto | PrecisionChoice::F32 => Precision::F32,
    })
}

#[derive(Debug, thiserror::Error)]
pub enum SacError {
    #[error(transparent)]
    Config(#[from] InvalidSac),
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
    #[error(transparent)]
    Precision(#[from] PrecisionError),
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
    pub const NETWORK: &'static str = Weights::POLICY;

    /// The policy of `config`'s shape, its hidden products in `precision` (resolved from
    /// `config.precision` by [`SacConfig::resolve_precision`]).
    pub fn new(
        path: &nn::Path,
        inputs: i64,
        actions: i64,
        config: &SacConfig,
        precision: Precision,
    ) -> Self {
        let trunk = Trunk::new(&(path / "trunk"), inputs, &config.hidden, precision);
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

/// One batch in tensors: `inputs` are `[observation latent, goal]` rows.
pub struct SacBatch {
    pub inputs: Tensor,
    pub actions: Tensor,
    pub rewards: Tensor,
    pub next_inputs: Tensor,
}

impl SacBatch {
    /// The same batch on `device` (one copy per array; pinned-memory transfers are not worth it at
    /// these sizes).
    pub fn to_device(&self, device: Device) -> SacBatch {
        SacBatch {
            inputs: self.inputs.to_device(device),
            actions: self.actions.to_device(device),
            rewards: self.rewards.to_device(device),
            next_inputs: self.next_inputs.to_device(device),
        }
    }

    fn check(&self, input_dim: i64, action_dim: i64) -> Result<(), SacError> {
        let n = self.inputs.size()[0];
        let want = [
            ("inputs", &self.inputs, vec![n, input_dim]),
            ("next_inputs", &self.next_inputs, vec![n, input_dim]),
            ("actions", &self.actions, vec![n, action_dim]),
            ("rewards", &self.rewards, vec![n, 1]),
        ];
        for (what, t, shape) in &want {
            if t.size() != *shape {
                return Err(SacError::Batch(format!(
                    "{what} has shape {:?}, expected {shape:?}",
                    t.size()
                )));
            }
        }
        // One read-back for the four arrays; which one is bad is looked up only when one is.
        let finite: Vec<Tensor> = want.iter().map(|(_, t, _)| t.isfinite().all()).collect();
        let finite = Tensor::stack(&finite, 0);
        if finite.all().int64_value(&[]) == 1 {
            return Ok(());
        }
        let bad = (0..want.len())
            .find(|&i| finite.int64_value(&[i as i64]) == 0)
            .expect("one array is not finite");
        Err(SacError::Batch(format!(
            "{} holds NaN or infinity",
            want[bad].0
        )))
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
    device: Device,
    precision: Precision,
    input_dim: i64,
    action_dim: i64,
    policy: Net<Policy>,
    critics: Net<TwinCritic>,
    targets: Net<TwinCritic>,
    /// The targets' variables as one buffer laid out like the critic optimiser's (same names, same
    /// order), so Polyak averaging is one kernel.
    target_flat: Tensor,
    log_alpha_vs: nn::VarStore,
    log_alpha: Tensor,
    policy_opt: Adam,
    critic_opt: Adam,
    alpha_opt: Adam,
    updates: u64,
}

impl Sac {
    /// SAC on the CPU.
    pub fn new(
        input_dim: i64,
        action_dim: i64,
        config: SacConfig,
        seed: i64,
    ) -> Result<Self, SacError> {
        Self::on(Device::Cpu, input_dim, action_dim, config, seed)
    }

    /// SAC with every network, target and optimiser state on `device`; batches are moved there.
    pub fn on(
        device: Device,
        input_dim: i64,
        action_dim: i64,
        config: SacConfig,
        seed: i64,
    ) -> Result<Self, SacError> {
        config.validate()?;
        let precision = resolve_precision_on(&config, device)?;
        tch::manual_seed(seed);
        let policy_vs = nn::VarStore::new(device);
        let policy = Policy::new(&policy_vs.root(), input_dim, action_dim, &config, precision);
        let twin = || {
            let vs = nn::VarStore::new(device);
            let net = TwinCritic::new(&vs.root(), input_dim + action_dim, &config, precision);
            Net { vs, net }
        };
        let critics = twin();
        let mut targets = twin();
        targets
            .vs
            .copy(&critics.vs)
            .expect("targets mirror their critics");
        targets.vs.freeze();
        let log_alpha_vs = nn::VarStore::new(device);
        let log_alpha = log_alpha_vs
            .root()
            .var("log_alpha", &[1], nn::Init::Const(0.0));
        let adam = |vs: &nn::VarStore, lr: f64| Adam::new(vs, lr, 0.9, 0.999);
        let critic_opt = adam(&critics.vs, config.q_lr);
        let target_flat = crate::adam::flatten(&mut sorted_variables(&targets.vs));
        assert_eq!(
            target_flat.size(),
            critic_opt.flat_parameters().size(),
            "the targets have the critics' variables"
        );
        Ok(Self {
            policy_opt: adam(&policy_vs, config.policy_lr),
            critic_opt,
            target_flat,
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
            device,
            precision,
            updates: 0,
        })
    }

    /// The arithmetic the networks run in, as resolved for this device.
    pub fn precision(&self) -> Precision {
        self.precision
    }

    pub fn device(&self) -> Device {
        self.device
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
    /// losses; the critics' weights are cast once and serve every evaluation; each critic's
    /// first-layer product of the states, `s W_s^T`, serves both Q(s, a) and Q(s, pi(s)); Q(s, pi(s))
    /// uses the critics' weights detached, so the policy loss forms no weight gradients for them and
    /// one backward pass over the sum of the three losses gives each network exactly its own loss's
    /// gradient.
    pub fn update(&mut self, batch: &SacBatch) -> Result<UpdateStats, SacError> {
        let moved;
        let batch = if batch.inputs.device() == self.device {
            batch
        } else {
            moved = batch.to_device(self.device);
            &moved
        };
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
            let q_next = self
                .targets
                .net
                .weights()
                .forward(&batch.next_inputs, &next.action)
                .amin(0, false)
                - &alpha * &next.log_prob;
            &batch.rewards * c.reward_scale + q_next * c.discount
        });
        let weights = self.critics.net.weights();
        let state_part = weights.state_part(&batch.inputs);
        let q_data = weights.finish(&state_part, &batch.actions);
        let q_losses = (&q_data - &target)
            .square()
            .mean_dim(&[1i64, 2][..], false, Kind::Float);

        // Policy loss.
        let q_new = weights
            .detached()
            .finish(&state_part.detach(), &sample.action)
            .amin(0, false);
        let policy_loss = (&alpha * &sample.log_prob - q_new).mean(Kind::Float);

        // Steps, once every loss is known to be finite.
        let policy_loss_value = self.finite("policy loss", &policy_loss)?;
        let q_loss_values = Vec::<f64>::try_from(&q_losses).expect("two Q losses");
        for (what, &value) in ["Q1 loss", "Q2 loss"].into_iter().zip(&q_loss_values) {
            if !value.is_finite() {
                return Err(SacError::NonFinite {
                    what,
                    value,
                    update: self.updates + 1,
                });
            }
        }
        let total = &policy_loss + q_losses.sum(Kind::Float);
        let inputs: Vec<&Tensor> = self
            .policy_opt
            .parameters()
            .chain(self.critic_opt.parameters())
            .collect();
        let grads = Tensor::run_backward(&[total], &inputs, false, false);
        let (policy_grads, critic_grads) = grads.split_at(self.policy_opt.parameters().count());
        self.policy_opt.step(policy_grads);
        self.critic_opt.step(critic_grads);
        let mean_q = q_data.select(0, 0).mean(Kind::Float).double_value(&[]);

        // Polyak: target <- target + tau (critic - target), both critics in one kernel.
        tch::no_grad(|| {
            let _ = self
                .target_flat
                .lerp_(self.critic_opt.flat_parameters(), c.tau);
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

    /// The networks saved as they are (the twin critics are saved per critic, see [`Sac::save`]).
    fn stores(&self) -> [(&'static str, &nn::VarStore); 2] {
        [
            ("policy", &self.policy.vs),
            ("log_alpha", &self.log_alpha_vs),
        ]
    }

    /// Writes every network, target and optimiser into `dir` (which must exist): one file per network
    /// and per optimiser, the twin critics as `q1`/`q2`, `q1_target`/`q2_target` and
    /// `q1.adam`/`q2.adam`, each critic's tensors named as its own network would name them.
    pub fn save(&mut self, dir: &Path) -> Result<(), SacError> {
        let write = |file: String, named: &[(String, Tensor)]| {
            let p = dir.join(file);
            Tensor::write_safetensors(named, &p).map_err(io_error(&p))
        };
        for (name, vs) in self.stores() {
            write(format!("{name}.safetensors"), &sorted_variables(vs))?;
        }
        for (name, opt) in [("policy", &self.policy_opt), ("log_alpha", &self.alpha_opt)] {
            write(format!("{name}.adam.safetensors"), &opt.state())?;
        }
        let twins = [
            ("", sorted_variables(&self.critics.vs)),
            ("_target", sorted_variables(&self.targets.vs)),
            (".adam", self.critic_opt.state()),
        ];
        for (suffix, named) in &twins {
            for critic in [1, 2] {
                let file = format!("q{critic}{suffix}.safetensors");
                write(file, &critic::split(named, critic))?;
            }
        }
        Ok(())
    }

    /// Restores what [`Sac::save`] wrote; `updates` comes from the caller's own counters file.
    pub fn load(&mut self, dir: &Path, updates: u64) -> Result<(), SacError> {
        let read = |file: String| {
            let p = dir.join(file);
            let named = Tensor::read_safetensors(&p).map_err(io_error(&p))?;
            Ok::<_, SacError>((named.into_iter().collect::<HashMap<_, _>>(), p))
        };
        for (name, vs) in self.stores() {
            let (saved, p) = read(format!("{name}.safetensors"))?;
            copy_into(vs, &saved, &p).map_err(io_error(&p))?;
        }
        for (name, opt) in [
            ("policy", &mut self.policy_opt),
            ("log_alpha", &mut self.alpha_opt),
        ] {
            let (saved, p) = read(format!("{name}.adam.safetensors"))?;
            opt.restore(&saved, &p.display().to_string())
                .map_err(io_error(&p))?;
        }
        let read_twin = |suffix: &str, names: &[String]| {
            let (q1, p1) = read(format!("q1{suffix}.safetensors"))?;
            let (q2, p2) = read(format!("q2{suffix}.safetensors"))?;
            let both = format!("{} and {}", p1.display(), p2.display());
            let joined = critic::join(names, &q1, &q2).map_err(|why| SacError::Io {
                path: both.clone(),
                source: tch::TchError::Shape(why),
            })?;
            Ok::<_, SacError>((joined, both))
        };
        for (suffix, vs) in [("", &self.critics.vs), ("_target", &self.targets.vs)] {
            let names: Vec<String> = vs.variables().into_keys().collect();
            let (joined, both) = read_twin(suffix, &names)?;
            copy_into(vs, &joined, Path::new(&both)).map_err(io_error(Path::new(&both)))?;
        }
        let (joined, both) = read_twin(".adam", &self.critic_opt.state_names())?;
        self.critic_opt
            .restore(&joined, &both)
            .map_err(io_error(Path::new(&both)))?;
        self.updates = updates;
        Ok(())
    }
}

fn io_error(path: &Path) -> impl FnOnce(tch::TchError) -> SacError {
    let path = path.display().to_string();
    move |source| SacError::Io { path, source }
}

#[cfg(test)]
mod tests {
    use super::*;
    use wsc_config::precision::PrecisionChoice;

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
        bandit(PrecisionChoice::F32);
    }

    #[test]
    fn policy_learns_the_bandit_with_bf16_products_too() {
        bandit(PrecisionChoice::Bf16);
    }

    fn bandit(precision: PrecisionChoice) {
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
    fn twin_critics_are_two_plain_mlps_on_the_concatenated_input() {
        let vs = nn::VarStore::new(Device::Cpu);
        let twin = TwinCritic::new(&vs.root(), 5 + 2, &SacConfig::default(), Precision::F32);
        let s = Tensor::randn([9, 5], (Kind::Float, Device::Cpu));
        let a = Tensor::randn([9, 2], (Kind::Float, Device::Cpu)).set_requires_grad(true);
        let q = twin.weights().forward(&s, &a);
        assert_eq!(q.size(), [2, 9, 1]);
        let var = |name: &str| vs.variables()[name].shallow_clone();
        let x = Tensor::cat(&[&s, &a], 1);
        for i in 0..2 {
            let layer = |h: &Tensor, name: &str| {
                h.linear(
                    &var(&format!("{name}.weight")).select(0, i),
                    Some(&var(&format!("{name}.bias")).select(0, i)),
                )
            };
            let h = layer(&x, "trunk.fc0").relu();
            let h = layer(&h, "trunk.fc1").relu();
            let reference = layer(&h, "out");
            let mine = q.select(0, i);
            assert!(mine.allclose(&reference, 1e-5, 1e-5, false), "Q{}", i + 1);
            // The gradient with respect to the actions agrees too.
            let g = Tensor::run_backward(&[mine.sum(Kind::Float)], &[&a], true, false);
            let h = Tensor::run_backward(&[reference.sum(Kind::Float)], &[&a], true, false);
            assert!(g[0].allclose(&h[0], 1e-5, 1e-5, false), "dQ{}/da", i + 1);
        }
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
        // Each critic is stored as its own network would name it (the layout of checkpoints written
        // before the critics were twinned, which therefore still load).
        let keys = |file: &str| -> Vec<String> {
            let mut k: Vec<String> = Tensor::read_safetensors(dir_a.path().join(file))
                .unwrap()
                .into_iter()
                .map(|(name, _)| name)
                .collect();
            k.sort();
            k
        };
        let q2 = [
            "out.bias",
            "out.weight",
            "trunk.fc0.bias",
            "trunk.fc0.weight",
            "trunk.fc1.bias",
            "trunk.fc1.weight",
        ];
        assert_eq!(keys("q2_target.safetensors"), q2.map(|n| format!("q2.{n}")));
        let adam = keys("q2.adam.safetensors");
        assert!(
            adam.contains(&"m.q2.trunk.fc0.weight".to_string()),
            "{adam:?}"
        );
        assert!(adam.contains(&"u.q2.out.bias".to_string()), "{adam:?}");
        assert!(adam.contains(&"steps".to_string()), "{adam:?}");
        let w = &Tensor::read_safetensors(dir_a.path().join("q1.safetensors")).unwrap();
        let fc0 = &w
            .iter()
            .find(|(n, _)| n == "q1.trunk.fc0.weight")
            .unwrap()
            .1;
        assert_eq!(fc0.size(), [32, 7], "one critic's [out, in] weight");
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

    #[test]
    fn each_target_moves_toward_its_critic_by_tau() {
        let config = SacConfig {
            hidden: vec![8],
            tau: 0.25,
            ..Default::default()
        };
        let _serial = serial();
        let mut sac = Sac::new(3, 2, config, 0).unwrap();
        let values = |vs: &nn::VarStore| -> Vec<(String, Tensor)> {
            let mut v: Vec<(String, Tensor)> = vs
                .variables()
                .into_iter()
                .map(|(k, t)| (k, t.detach().copy()))
                .collect();
            v.sort_by(|a, b| a.0.cmp(&b.0));
            v
        };
        let before = values(&sac.targets.vs);
        sac.update(&batch(16, 3, 2, |a| {
            a.sum_dim_intlist(1, true, Kind::Float)
        }))
        .unwrap();
        let critic = values(&sac.critics.vs);
        let target = values(&sac.targets.vs);
        assert_eq!(critic.len(), 4, "one hidden and one output layer");
        for (((name, c), (_, t)), (_, t0)) in critic.iter().zip(&target).zip(&before) {
            let want = t0 * 0.75 + c * 0.25;
            assert!(t.allclose(&want, 1e-6, 1e-6, false), "{name}");
            for i in 0..2 {
                assert!(
                    !t.select(0, i).equal(&t0.select(0, i)),
                    "Q{}: {name} did not move",
                    i + 1
                );
            }
        }
    }
}
