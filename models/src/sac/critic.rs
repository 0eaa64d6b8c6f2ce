//! SAC's twin Q networks as one network with a leading dimension of 2: every layer of both critics is
//! one batched product (`baddbmm`), so the two critics cost one kernel per layer instead of two, and
//! their optimiser and Polyak step run over both at once. At batch 256 the update's time goes to
//! per-call costs (dispatch, bf16 weight casts and packing), which this halves for the critics.
//!
//! Checkpoints keep one file per critic (`q1.*`, `q2.*`, as two separate networks would write them):
//! [`split`] and [`join`] convert between the twin tensors and those names.

use std::collections::HashMap;

use tch::{nn, Kind, Tensor};

use super::SacConfig;
use crate::compute::Precision;

/// Two Q networks `[s, a] -> R` with ReLU hidden layers. Variables: `trunk.fc<l>.weight`
/// `[2, out, in]`, `trunk.fc<l>.bias` `[2, out]`, `out.weight` `[2, 1, h]`, `out.bias` `[2, 1]`;
/// index 0 is Q1.
#[derive(Debug)]
pub(super) struct TwinCritic {
    hidden: Vec<(Tensor, Tensor)>,
    out: (Tensor, Tensor),
    precision: Precision,
}

impl TwinCritic {
    /// rlkit's initialisation per critic: hidden weights U(+-1/sqrt(fan_in)) with bias 0.1, the
    /// output layer U(+-3e-3).
    pub fn new(path: &nn::Path, inputs: i64, config: &SacConfig, precision: Precision) -> Self {
        let trunk = path / "trunk";
        let mut width = inputs;
        let hidden = config
            .hidden
            .iter()
            .enumerate()
            .map(|(i, &h)| {
                let layer = &trunk / format!("fc{i}");
                let bound = 1.0 / (width as f64).sqrt();
                let w = layer.var(
                    "weight",
                    &[2, h, width],
                    nn::Init::Uniform {
                        lo: -bound,
                        up: bound,
                    },
                );
                let b = layer.var("bias", &[2, h], nn::Init::Const(0.1));
                width = h;
                (w, b)
            })
            .collect();
        let head = path / "out";
        let uniform = nn::Init::Uniform {
            lo: -3e-3,
            up: 3e-3,
        };
        let out = (
            head.var("weight", &[2, 1, width], uniform),
            head.var("bias", &[2, 1], uniform),
        );
        Self {
            hidden,
            out,
            precision,
        }
    }

    /// The weights as the products use them (hidden layers cast to the compute precision, the output
    /// layer in fp32). Cast once per update and shared by every evaluation in it.
    pub fn weights(&self) -> CriticWeights {
        let p = self.precision;
        CriticWeights {
            hidden: self
                .hidden
                .iter()
                .map(|(w, b)| (p.cast(w).transpose(1, 2), p.cast(b).unsqueeze(1)))
                .collect(),
            out: (self.out.0.transpose(1, 2), self.out.1.unsqueeze(1)),
            precision: p,
        }
    }
}

/// [`TwinCritic::weights`]: `W^T` as `[2, in, out]` and biases as `[2, 1, out]`.
pub(super) struct CriticWeights {
    hidden: Vec<(Tensor, Tensor)>,
    out: (Tensor, Tensor),
    precision: Precision,
}

impl CriticWeights {
    /// The same weights cut from autograd: Q(s, pi(s)) in the policy loss uses these, so its backward
    /// reaches the actions without forming (and then discarding) the critics' weight gradients.
    pub fn detached(&self) -> Self {
        let detach = |(w, b): &(Tensor, Tensor)| (w.detach(), b.detach());
        Self {
            hidden: self.hidden.iter().map(detach).collect(),
            out: detach(&self.out),
            precision: self.precision,
        }
    }

    /// `Q1(s, a)` and `Q2(s, a)` as `[2, B, 1]`.
    pub fn forward(&self, inputs: &Tensor, actions: &Tensor) -> Tensor {
        self.finish(&self.state_part(inputs), actions)
    }

    /// `b + s W_s^T` for both critics, `[2, B, h]`: the part of the first layer that depends on the
    /// states only, which Q(s, a) and Q(s, pi(s)) share.
    pub fn state_part(&self, inputs: &Tensor) -> Tensor {
        let (w, b) = &self.hidden[0];
        let w_s = w.narrow(1, 0, inputs.size()[1]);
        b.baddbmm(&self.both(inputs), &w_s, 1, 1)
    }

    /// Q for both critics from [`CriticWeights::state_part`] and the actions.
    pub fn finish(&self, state_part: &Tensor, actions: &Tensor) -> Tensor {
        let (w, _) = &self.hidden[0];
        let a = actions.size()[1];
        let w_a = w.narrow(1, w.size()[1] - a, a);
        let first = state_part.baddbmm(&self.both(actions), &w_a, 1, 1).relu();
        let h = self.hidden[1..]
            .iter()
            .fold(first, |h, (w, b)| b.baddbmm(&h, w, 1, 1).relu());
        self.out
            .1
            .baddbmm(&h.to_kind(Kind::Float), &self.out.0, 1, 1)
    }

    /// `x` (`[B, n]`) in the compute precision, seen by both critics (`[2, B, n]`, no copy).
    fn both(&self, x: &Tensor) -> Tensor {
        let x = self.precision.cast(x);
        let size = x.size();
        x.unsqueeze(0).expand([2, size[0], size[1]], false)
    }
}

/// The tensors of `named` (twin variables, or Adam state `m.<name>` / `u.<name>` of them) for one
/// critic (`critic` is 1 or 2), named as that critic's own network: `q1.trunk.fc0.weight`,
/// `m.q1.trunk.fc0.weight`. A `steps` counter is kept as it is.
pub(super) fn split(named: &[(String, Tensor)], critic: i64) -> Vec<(String, Tensor)> {
    named
        .iter()
        .map(|(name, t)| {
            if name == "steps" {
                (name.clone(), t.shallow_clone())
            } else {
                (critic_name(name, critic), t.select(0, critic - 1))
            }
        })
        .collect()
}

/// The inverse of [`split`]: the twin tensors from the two critics' saved tensors. `names` are the
/// twin names wanted; each must be in both critics' sets, with the same shape. Prefixed names (Adam's
/// `u.` / `v.`) that `names` does not list are carried over when both critics have them.
pub(super) fn join(
    names: &[String],
    q1: &HashMap<String, Tensor>,
    q2: &HashMap<String, Tensor>,
) -> Result<HashMap<String, Tensor>, String> {
    let mut joined = HashMap::new();
    for name in names {
        if name == "steps" {
            let steps = q1.get(name).ok_or("steps is missing")?;
            joined.insert(name.clone(), steps.shallow_clone());
            continue;
        }
        let (n1, n2) = (critic_name(name, 1), critic_name(name, 2));
        let (Some(a), Some(b)) = (q1.get(&n1), q2.get(&n2)) else {
            // Adam state may hold v.<name> where u.<name> is asked for; the caller reports what is
            // missing by the name it wanted.
            continue;
        };
        if a.size() != b.size() {
            return Err(format!("{n1} is {:?} but {n2} is {:?}", a.size(), b.size()));
        }
        joined.insert(name.clone(), Tensor::stack(&[a, b], 0));
    }
    // The legacy second moment (v.<name>) of checkpoints written before u.<name>.
    for (n1, a) in q1 {
        if let Some(rest) = n1.strip_prefix("v.q1.") {
            let n2 = format!("v.q2.{rest}");
            if let Some(b) = q2.get(&n2) {
                joined.insert(format!("v.{rest}"), Tensor::stack(&[a, b], 0));
            }
        }
    }
    Ok(joined)
}

/// `name` of a twin tensor as critic `critic`'s own: `q<critic>.` after Adam's `m.`/`u.`/`v.`.
fn critic_name(name: &str, critic: i64) -> String {
    match name.split_once('.') {
        Some((prefix @ ("m" | "u" | "v"), rest)) => format!("{prefix}.q{critic}.{rest}"),
        _ => format!("q{critic}.{name}"),
    }
}
