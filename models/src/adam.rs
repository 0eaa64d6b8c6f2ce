//! Adam with state that can be saved and restored, so `--resume` continues training exactly where a
//! checkpoint left it (tch's built-in optimiser keeps its moments out of reach).

use std::collections::HashMap;
use std::path::Path;

use std::ffi::c_char;

use tch::{nn::VarStore, Kind, Tensor};
use torch_sys::C_tensor;

extern "C" {
    #[allow(clippy::too_many_arguments)]
    fn wsc_adam_update(
        p: *const C_tensor,
        grad: *const C_tensor,
        m: *const C_tensor,
        u: *const C_tensor,
        first_weight: f64,
        beta2: f64,
        root_scale: f64,
        eps_scaled: f64,
    ) -> *mut c_char;
    fn wsc_adam_vector_path() -> *const c_char;
}

/// The vector instructions the update kernel uses on this CPU: `avx512`, `avx2` or `scalar`, chosen
/// at run time (and capped by `ATEN_CPU_CAPABILITY`).
pub fn vector_path() -> &'static str {
    // SAFETY: the kernel returns a pointer to one of its static, NUL-terminated strings.
    let path = unsafe { std::ffi::CStr::from_ptr(wsc_adam_vector_path()) };
    path.to_str().unwrap_or("unknown")
}

/// Adam (Kingma and Ba 2015) over every trainable variable of one VarStore. It takes over the
/// variables' storage (see [`flatten`]), so a store has one optimiser.
///
/// The variables are moved into one flat buffer (each stays a tensor of its own shape, now a view of
/// that buffer), and so are both moments: a step is one pass of one kernel (C++, `csrc/adam.cpp`) over
/// the whole network instead of a few kernels per tensor, and a target network laid out alike is
/// averaged in one. Gradients come from `autograd::grad` restricted to these variables (nothing
/// accumulates into `.grad`, so there is nothing to zero) and are concatenated into one buffer.
///
/// The second moment is kept as `v / (1 - beta2)`, which turns its update into `u = beta2 * u + g^2`,
/// and the step size is folded into the denominator. The state is saved as it is kept (`u.<name>`),
/// so a resumed run continues bit for bit; checkpoints that hold the usual `v.<name>` load too.
#[derive(Debug)]
pub struct Adam {
    /// Sorted by name; each a view of `flat`.
    params: Vec<(String, Tensor)>,
    /// Where each variable starts in `flat` (see [`layout`]).
    offsets: Vec<i64>,
    flat: Tensor,
    /// Zeros for the gaps between variables in the concatenated gradient.
    gap: Tensor,
    first: Tensor,
    /// `v / (1 - beta2)`.
    second_scaled: Tensor,
    steps: i64,
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl Adam {
    pub fn new(vs: &VarStore, lr: f64, beta1: f64, beta2: f64) -> Self {
        let mut params: Vec<(String, Tensor)> = vs
            .variables()
            .into_iter()
            .filter(|(_, t)| t.requires_grad())
            .collect();
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let flat = flatten(&mut params);
        let (offsets, _) = layout(&params);
        Self {
            first: flat.zeros_like(),
            second_scaled: flat.zeros_like(),
            gap: Tensor::zeros([ALIGN], (flat.kind(), flat.device())),
            offsets,
            params,
            flat,
            steps: 0,
            lr,
            beta1,
            beta2,
            eps: 1e-8,
        }
    }

    pub fn steps(&self) -> i64 {
        self.steps
    }

    /// Every parameter, end to end, in name order: the buffer the variables are views of. Two stores
    /// with the same variable names and shapes lay it out alike (see [`flatten`]), so one in-place
    /// kernel over it updates a whole network (Polyak averaging).
    pub fn flat_parameters(&self) -> &Tensor {
        &self.flat
    }

    /// The variables, in the order [`Adam::step`] takes their gradients.
    pub fn parameters(&self) -> impl Iterator<Item = &Tensor> {
        self.params.iter().map(|(_, p)| p)
    }

    /// Back-propagates `loss` to this optimiser's variables and applies one update.
    pub fn backward_step(&mut self, loss: &Tensor) {
        let inputs: Vec<&Tensor> = self.parameters().collect();
        let grads = Tensor::run_backward(&[loss], &inputs, false, false);
        self.step(&grads);
    }

    /// One update with the gradients of [`Adam::parameters`] (undefined where a variable got none).
    pub fn step(&mut self, grads: &[Tensor]) {
        assert_eq!(grads.len(), self.params.len(), "one gradient per variable");
        self.steps += 1;
        let t = self.steps as i32;
        let correction1 = 1.0 - self.beta1.powi(t);
        let correction2 = 1.0 - self.beta2.powi(t);
        let step_size = self.lr / correction1;
        // p -= step * m / (sqrt(v / c2) + eps) is p += m / d with
        // d = sqrt(u) * (-sqrt((1 - beta2) / c2) / step) - eps / step.
        let root_scale = -((1.0 - self.beta2) / correction2).sqrt() / step_size;
        let eps_scaled = -self.eps / step_size;
        // One pass over the four buffers (`models/csrc/adam.cpp`): as libtorch operations the update
        // was seven kernels and about twenty passes, bound by memory bandwidth (bench/RESULTS.md).
        let (beta1, beta2) = (self.beta1, self.beta2);
        let update = |p: &mut Tensor, g: &Tensor, m: &mut Tensor, u: &mut Tensor| {
            // SAFETY: four live tensors for the duration of the call, which follows
            // `native::run`'s conventions.
            unsafe {
                crate::native::run("adam_update", || {
                    wsc_adam_update(
                        p.as_ptr(),
                        g.as_ptr(),
                        m.as_ptr(),
                        u.as_ptr(),
                        1.0 - beta1,
                        beta2,
                        root_scale,
                        eps_scaled,
                    )
                })
            }
        };
        tch::no_grad(|| {
            if grads.iter().all(Tensor::defined) {
                let mut pieces = Vec::with_capacity(2 * grads.len());
                let ends = self.offsets.iter().skip(1).copied();
                let total = self.flat.size()[0];
                for ((g, &start), end) in grads.iter().zip(&self.offsets).zip(ends.chain([total])) {
                    pieces.push(g.reshape([-1]));
                    let gap = end - start - g.numel() as i64;
                    if gap > 0 {
                        pieces.push(self.gap.narrow(0, 0, gap));
                    }
                }
                let g = Tensor::cat(&pieces, 0);
                update(&mut self.flat, &g, &mut self.first, &mut self.second_scaled);
                return;
            }
            // A variable the loss does not reach keeps its moments, as in torch's Adam.
            for (((_, p), g), &offset) in self.params.iter_mut().zip(grads).zip(&self.offsets) {
                let n = p.numel() as i64;
                if g.defined() {
                    update(
                        p,
                        g,
                        &mut self.first.narrow(0, offset, n).view_as(p),
                        &mut self.second_scaled.narrow(0, offset, n).view_as(p),
                    );
                }
            }
        });
    }

    /// The moments of each variable, as views of the flat buffers.
    fn moments(&self) -> Vec<(Tensor, Tensor)> {
        self.params
            .iter()
            .zip(&self.offsets)
            .map(|((_, p), &offset)| {
                let n = p.numel() as i64;
                (
                    self.first.narrow(0, offset, n).view_as(p),
                    self.second_scaled.narrow(0, offset, n).view_as(p),
                )
            })
            .collect()
    }

    /// The state as named tensors: `steps`, and `m.<name>` and `u.<name>` per variable.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut named = vec![("steps".to_string(), Tensor::from_slice(&[self.steps]))];
        for ((name, _), (m, u)) in self.params.iter().zip(self.moments()) {
            named.push((format!("m.{name}"), m));
            named.push((format!("u.{name}"), u));
        }
        named
    }

    /// The names [`Adam::state`] gives.
    pub fn state_names(&self) -> Vec<String> {
        self.state().into_iter().map(|(name, _)| name).collect()
    }

    /// Writes [`Adam::state`].
    pub fn save(&self, path: &Path) -> Result<(), tch::TchError> {
        Tensor::write_safetensors(&self.state(), path)
    }

    /// Restores what [`Adam::save`] wrote (or a checkpoint with the unscaled `v.<name>`); every
    /// parameter's moments must be present with their shapes.
    pub fn load(&mut self, path: &Path) -> Result<(), tch::TchError> {
        let saved: HashMap<String, Tensor> = Tensor::read_safetensors(path)?.into_iter().collect();
        self.restore(&saved, &path.display().to_string())
    }

    /// [`Adam::load`] from tensors already read; `source` names where they came from in errors.
    pub fn restore(
        &mut self,
        saved: &HashMap<String, Tensor>,
        source: &str,
    ) -> Result<(), tch::TchError> {
        let missing =
            |name: &str| tch::TchError::TensorNameNotFound(name.to_string(), source.to_string());
        let steps = saved
            .get("steps")
            .ok_or_else(|| missing("steps"))?
            .int64_value(&[0]);
        let unscale = 1.0 / (1.0 - self.beta2);
        let moments = self.moments();
        tch::no_grad(|| -> Result<(), tch::TchError> {
            for ((name, p), (mut m, mut u)) in self.params.iter().zip(moments) {
                let first = saved
                    .get(&format!("m.{name}"))
                    .ok_or_else(|| missing(&format!("m.{name}")))?;
                let (second, scale) = match saved.get(&format!("u.{name}")) {
                    Some(u) => (u, None),
                    None => (
                        saved
                            .get(&format!("v.{name}"))
                            .ok_or_else(|| missing(&format!("u.{name}")))?,
                        Some(unscale),
                    ),
                };
                for (what, source) in [("m", first), ("u", second)] {
                    if source.size() != p.size() {
                        return Err(tch::TchError::Shape(format!(
                            "{what}.{name}: saved {:?}, network has {:?}",
                            source.size(),
                            p.size()
                        )));
                    }
                }
                m.copy_(first);
                u.copy_(second);
                if let Some(k) = scale {
                    let _ = u.g_mul_scalar_(k);
                }
            }
            Ok(())
        })?;
        self.steps = steps;
        Ok(())
    }
}

/// Variables start on 64-byte boundaries in the flat buffer, as each would on its own allocation, so
/// the matrix kernels see weights aligned for their vector loads; the gaps cost at most 60 bytes per
/// variable.
const ALIGN: i64 = 16;

/// Where each variable starts in the flat buffer, and the buffer's length (gaps hold zeros).
fn layout(params: &[(String, Tensor)]) -> (Vec<i64>, i64) {
    let mut end = 0;
    let offsets = params
        .iter()
        .map(|(_, p)| {
            let start = end;
            end += (p.numel() as i64 + ALIGN - 1) / ALIGN * ALIGN;
            start
        })
        .collect();
    (offsets, end)
}

/// Moves `params` into one flat buffer, in the given order, and returns it: each variable keeps its
/// identity (autograd, the VarStore and every layer holding it see the same tensor) and its values,
/// and its storage becomes a view of the buffer. Stores with the same names and shapes get the same
/// layout.
pub fn flatten(params: &mut [(String, Tensor)]) -> Tensor {
    let (offsets, total) = layout(params);
    let kind = params.first().map_or(Kind::Float, |(_, p)| p.kind());
    let device = params.first().map_or(tch::Device::Cpu, |(_, p)| p.device());
    let flat = Tensor::zeros([total], (kind, device));
    tch::no_grad(|| {
        for ((_, p), offset) in params.iter_mut().zip(offsets) {
            let view = flat.narrow(0, offset, p.numel() as i64).view_as(p);
            view.shallow_clone().copy_(p);
            p.set_data(&view);
        }
    });
    flat
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{nn, Device, Kind};

    #[test]
    fn the_kernel_takes_the_widest_path_the_cpu_and_the_cap_allow() {
        // What the quadratic test below checks the arithmetic of: `.ci/run` runs it once as the CPU
        // is and once capped to AVX2, so on an AVX-512 machine both vector paths are tested.
        let cap = std::env::var("ATEN_CPU_CAPABILITY")
            .unwrap_or_default()
            .to_lowercase();
        let want = if is_x86_feature_detected!("avx512f") && cap != "avx2" && cap != "default" {
            "avx512"
        } else if is_x86_feature_detected!("avx2")
            && is_x86_feature_detected!("fma")
            && cap != "default"
        {
            "avx2"
        } else {
            "scalar"
        };
        assert_eq!(vector_path(), want, "ATEN_CPU_CAPABILITY={cap:?}");
    }

    #[test]
    fn minimises_a_quadratic_and_matches_torch_adam() {
        // The same problem with libtorch's own Adam: both must follow the same trajectory. 37 + 20
        // values, so the update kernel runs whole 16-value steps and a tail.
        let run = |ours: bool| {
            let vs = VarStore::new(Device::Cpu);
            let cpu = (Kind::Float, Device::Cpu);
            let x = vs
                .root()
                .var_copy("x", &Tensor::linspace(-3.0, 3.0, 37, cpu));
            let y = vs
                .root()
                .var_copy("y", &Tensor::linspace(2.0, -2.0, 20, cpu).view([4, 5]));
            let mut mine = Adam::new(&vs, 0.1, 0.5, 0.999);
            let mut theirs = nn::OptimizerConfig::build(
                nn::Adam {
                    beta1: 0.5,
                    beta2: 0.999,
                    ..Default::default()
                },
                &vs,
                0.1,
            )
            .unwrap();
            for _ in 0..200 {
                let loss =
                    (&x - 1.0).square().sum(Kind::Float) + (&y - 1.0).square().sum(Kind::Float);
                if ours {
                    mine.backward_step(&loss);
                } else {
                    theirs.backward_step(&loss);
                }
            }
            Vec::<f32>::try_from(&Tensor::cat(&[x.detach(), y.detach().view([-1])], 0)).unwrap()
        };
        let (a, b) = (run(true), run(false));
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-4, "{a:?} vs {b:?}");
            assert!((p - 1.0).abs() < 1e-2, "{a:?}");
        }
    }

    #[test]
    fn state_survives_save_and_load() {
        let dir = tempfile::tempdir().unwrap();
        let vs = VarStore::new(Device::Cpu);
        let x = vs.root().var_copy("x", &Tensor::from_slice(&[3.0f32]));
        let mut adam = Adam::new(&vs, 0.1, 0.9, 0.999);
        for _ in 0..5 {
            adam.backward_step(&x.square().sum(Kind::Float));
        }
        let path = dir.path().join("adam.safetensors");
        adam.save(&path).unwrap();
        let mut restored = Adam::new(&vs, 0.1, 0.9, 0.999);
        restored.load(&path).unwrap();
        assert_eq!(restored.steps(), 5);
        assert!(restored.first.equal(&adam.first));
        assert!(restored.second_scaled.equal(&adam.second_scaled));
        // A checkpoint with the unscaled second moment (the usual v) loads to the same state.
        let (m, u) = &adam.moments()[0];
        let v = u * (1.0 - adam.beta2);
        let steps = Tensor::from_slice(&[5i64]);
        let legacy = dir.path().join("legacy.safetensors");
        Tensor::write_safetensors(&[("steps", &steps), ("m.x", m), ("v.x", &v)], &legacy).unwrap();
        let mut old = Adam::new(&vs, 0.1, 0.9, 0.999);
        old.load(&legacy).unwrap();
        assert!(old
            .second_scaled
            .allclose(&adam.second_scaled, 1e-6, 0.0, false));
    }

    #[test]
    fn variables_become_views_of_one_buffer_that_the_step_updates() {
        let vs = VarStore::new(Device::Cpu);
        let a = vs.root().var_copy("a", &Tensor::from_slice(&[1.0f32, 2.0]));
        let b = vs.root().var_copy(
            "b",
            &Tensor::from_slice(&[3.0f32, 4.0, 5.0, 6.0]).view([2, 2]),
        );
        let mut adam = Adam::new(&vs, 0.1, 0.9, 0.999);
        let flat = Vec::<f32>::try_from(adam.flat_parameters()).unwrap();
        assert_eq!(
            flat.len(),
            2 * ALIGN as usize,
            "each variable starts aligned"
        );
        assert_eq!(flat[..2], [1.0, 2.0]);
        assert_eq!(flat[16..20], [3.0, 4.0, 5.0, 6.0]);
        assert!(flat[2..16].iter().chain(&flat[20..]).all(|&x| x == 0.0));
        assert_eq!(b.size(), [2, 2]);
        adam.backward_step(&(a.sum(Kind::Float) + b.sum(Kind::Float)));
        // The first Adam step moves every coordinate by lr against its gradient's sign.
        let after = Vec::<f32>::try_from(&vs.variables()["b"].view([-1])).unwrap();
        for (x, y) in after.iter().zip([3.0f32, 4.0, 5.0, 6.0]) {
            assert!((x - (y - 0.1)).abs() < 1e-5, "{after:?}");
        }
        assert!(adam.flat_parameters().narrow(0, 0, 2).equal(&a.detach()));
        let gaps = adam.flat_parameters().narrow(0, 2, 14);
        assert_eq!(
            gaps.abs().sum(Kind::Float).double_value(&[]),
            0.0,
            "gaps stay zero"
        );
    }

    #[test]
    fn a_variable_the_loss_does_not_reach_keeps_its_value_and_moments() {
        let vs = VarStore::new(Device::Cpu);
        let used = vs.root().var_copy("used", &Tensor::from_slice(&[1.0f32]));
        let unused = vs.root().var_copy("unused", &Tensor::from_slice(&[7.0f32]));
        let mut adam = Adam::new(&vs, 0.1, 0.9, 0.999);
        adam.backward_step(&(&used * 2.0).sum(Kind::Float));
        assert_eq!(unused.double_value(&[0]), 7.0);
        assert!((used.double_value(&[0]) - 0.9).abs() < 1e-5);
        let moments = adam.moments();
        // Sorted by name: "unused" < "used".
        assert_eq!(moments[0].0.double_value(&[0]), 0.0);
        assert!(moments[1].0.double_value(&[0]) > 0.0);
    }
}
