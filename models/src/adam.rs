//! Adam with state that can be saved and restored, so `--resume` continues training exactly where a
//! checkpoint left it (tch's built-in optimiser keeps its moments out of reach).

use std::path::Path;

use tch::{nn::VarStore, Tensor};

/// Adam (Kingma and Ba 2015) over every trainable variable of one VarStore.
///
/// The second moment is kept as `v / (1 - beta2)`, which turns its update into `u = beta2 * u + g^2`:
/// one in-place `mul_` and one `addcmul_` (libtorch's C API has no scaled `addcmul_`). With `lerp_` for
/// the first moment and the step size folded into the denominator, a step is seven kernels and one
/// temporary per tensor instead of thirteen and eight. The state is saved as it is kept (`u.<name>`), so
/// a resumed run continues bit for bit; checkpoints that hold the usual `v.<name>` load too.
#[derive(Debug)]
pub struct Adam {
    params: Vec<(String, Tensor)>,
    first: Vec<Tensor>,
    /// `v / (1 - beta2)`.
    second_scaled: Vec<Tensor>,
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
        let first = params.iter().map(|(_, p)| p.zeros_like()).collect();
        let second_scaled = params.iter().map(|(_, p)| p.zeros_like()).collect();
        Self {
            params,
            first,
            second_scaled,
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

    /// Zeroes the gradients, back-propagates `loss`, and applies one update.
    pub fn backward_step(&mut self, loss: &Tensor) {
        for (_, p) in &mut self.params {
            p.zero_grad();
        }
        loss.backward();
        self.step();
    }

    fn step(&mut self) {
        self.steps += 1;
        let t = self.steps as i32;
        let correction1 = 1.0 - self.beta1.powi(t);
        let correction2 = 1.0 - self.beta2.powi(t);
        let step_size = self.lr / correction1;
        // p -= step * m / (sqrt(v / c2) + eps) is p += m / d with
        // d = sqrt(u) * (-sqrt((1 - beta2) / c2) / step) - eps / step.
        let root_scale = -((1.0 - self.beta2) / correction2).sqrt() / step_size;
        let eps_scaled = -self.eps / step_size;
        tch::no_grad(|| {
            for (i, (_, p)) in self.params.iter_mut().enumerate() {
                let g = p.grad();
                if !g.defined() {
                    continue;
                }
                let _ = self.first[i].lerp_(&g, 1.0 - self.beta1);
                let _ = self.second_scaled[i]
                    .g_mul_scalar_(self.beta2)
                    .addcmul_(&g, &g);
                let mut denominator = self.second_scaled[i].sqrt();
                let _ = denominator
                    .g_mul_scalar_(root_scale)
                    .g_add_scalar_(eps_scaled);
                let _ = p.addcdiv_(&self.first[i], &denominator);
            }
        });
    }

    /// Writes the moments and the step count.
    pub fn save(&self, path: &Path) -> Result<(), tch::TchError> {
        let steps = Tensor::from_slice(&[self.steps]);
        let mut named: Vec<(String, &Tensor)> = vec![("steps".to_string(), &steps)];
        for (i, (name, _)) in self.params.iter().enumerate() {
            named.push((format!("m.{name}"), &self.first[i]));
            named.push((format!("u.{name}"), &self.second_scaled[i]));
        }
        Tensor::write_safetensors(&named, path)
    }

    /// Restores what [`Adam::save`] wrote (or a checkpoint with the unscaled `v.<name>`); every
    /// parameter's moments must be present with their shapes.
    pub fn load(&mut self, path: &Path) -> Result<(), tch::TchError> {
        let saved: std::collections::HashMap<String, Tensor> =
            Tensor::read_safetensors(path)?.into_iter().collect();
        let missing = |name: &str| {
            tch::TchError::TensorNameNotFound(name.to_string(), path.display().to_string())
        };
        let steps = saved
            .get("steps")
            .ok_or_else(|| missing("steps"))?
            .int64_value(&[0]);
        let unscale = 1.0 / (1.0 - self.beta2);
        tch::no_grad(|| -> Result<(), tch::TchError> {
            for (i, (name, p)) in self.params.iter().enumerate() {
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
                self.first[i].copy_(first);
                self.second_scaled[i].copy_(second);
                if let Some(k) = scale {
                    let _ = self.second_scaled[i].g_mul_scalar_(k);
                }
            }
            Ok(())
        })?;
        self.steps = steps;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{nn, Device, Kind};

    #[test]
    fn minimises_a_quadratic_and_matches_torch_adam() {
        // The same problem with libtorch's own Adam: both must follow the same trajectory.
        let run = |ours: bool| {
            let vs = VarStore::new(Device::Cpu);
            let x = vs
                .root()
                .var_copy("x", &Tensor::from_slice(&[3.0f32, -2.0]));
            let target = Tensor::from_slice(&[1.0f32, 1.0]);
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
                let loss = (&x - &target).square().sum(Kind::Float);
                if ours {
                    mine.backward_step(&loss);
                } else {
                    theirs.backward_step(&loss);
                }
            }
            Vec::<f32>::try_from(&x.detach()).unwrap()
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
        assert!(restored.first[0].equal(&adam.first[0]));
        assert!(restored.second_scaled[0].equal(&adam.second_scaled[0]));
        // A checkpoint with the unscaled second moment (the usual v) loads to the same state.
        let v = &adam.second_scaled[0] * (1.0 - adam.beta2);
        let steps = Tensor::from_slice(&[5i64]);
        let legacy = dir.path().join("legacy.safetensors");
        Tensor::write_safetensors(
            &[("steps", &steps), ("m.x", &adam.first[0]), ("v.x", &v)],
            &legacy,
        )
        .unwrap();
        let mut old = Adam::new(&vs, 0.1, 0.9, 0.999);
        old.load(&legacy).unwrap();
        assert!(old.second_scaled[0].allclose(&adam.second_scaled[0], 1e-6, 0.0, false));
    }
}
