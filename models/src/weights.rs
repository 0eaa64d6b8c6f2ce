//! VarStore <-> [`Weights`] conversion. Tensors travel as named f32 arrays with explicit shapes rather
//! than libtorch's archive format, so a message stays readable across libtorch versions and by tools
//! that have no torch at all.

use std::collections::HashMap;
use std::path::Path;

use tch::{nn::VarStore, Kind, Tensor};
use wsc_proto::messages::{NamedTensor, Weights};

#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    #[error("variable {0:?} of this network is missing from the weights")]
    Missing(String),
    #[error("weights carry {0:?}, which this network does not have")]
    Unexpected(String),
    #[error("variable {name:?} has shape {expected:?} here but {found:?} in the weights")]
    Shape {
        name: String,
        expected: Vec<i64>,
        found: Vec<u32>,
    },
    #[error("torch: {0}")]
    Torch(#[from] tch::TchError),
}

/// Copies every variable of `vs` (sorted by name, so the bytes are deterministic) into a message.
pub fn to_wire(vs: &VarStore, network: &str, version: u64) -> Result<Weights, WeightsError> {
    let tensors = sorted_variables(vs)
        .into_iter()
        .map(|(name, tensor)| {
            let shape = tensor.size().iter().map(|&d| d as u32).collect();
            let flat = tensor.detach().to_kind(Kind::Float).flatten(0, -1);
            let data = Vec::<f32>::try_from(&flat)?;
            Ok(NamedTensor { name, shape, data })
        })
        .collect::<Result<_, WeightsError>>()?;
    Ok(Weights {
        network: network.to_string(),
        version,
        tensors,
    })
}

/// Overwrites the variables of `vs` with `weights`. The sets of names and every shape must match exactly:
/// a partial load would leave a policy silently mixing two versions.
pub fn load_wire(vs: &VarStore, weights: &Weights) -> Result<(), WeightsError> {
    let mut variables = vs.variables();
    for t in &weights.tensors {
        let Some(var) = variables.get_mut(&t.name) else {
            return Err(WeightsError::Unexpected(t.name.clone()));
        };
        let expected = var.size();
        if expected.len() != t.shape.len()
            || expected.iter().zip(&t.shape).any(|(&e, &f)| e != f as i64)
        {
            return Err(WeightsError::Shape {
                name: t.name.clone(),
                expected,
                found: t.shape.clone(),
            });
        }
    }
    if let Some(missing) = variables
        .keys()
        .find(|k| !weights.tensors.iter().any(|t| &t.name == *k))
    {
        return Err(WeightsError::Missing(missing.clone()));
    }
    tch::no_grad(|| {
        for t in &weights.tensors {
            let source = Tensor::from_slice(&t.data).reshape(var_shape(&t.shape));
            if let Some(var) = variables.get_mut(&t.name) {
                var.copy_(&source.to_kind(var.kind()));
            }
        }
    });
    Ok(())
}

fn var_shape(shape: &[u32]) -> Vec<i64> {
    shape.iter().map(|&d| d as i64).collect()
}

/// A store's variables by name, in name order.
pub(crate) fn sorted_variables(vs: &VarStore) -> Vec<(String, Tensor)> {
    let mut named: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    named
}

/// Copies saved tensors into the variables of `vs` by name, checking shapes.
pub(crate) fn copy_into(
    vs: &VarStore,
    saved: &HashMap<String, Tensor>,
    source: &Path,
) -> Result<(), tch::TchError> {
    tch::no_grad(|| {
        for (name, mut var) in vs.variables() {
            let value = saved.get(&name).ok_or_else(|| {
                tch::TchError::TensorNameNotFound(name.clone(), source.display().to_string())
            })?;
            if value.size() != var.size() {
                return Err(tch::TchError::Shape(format!(
                    "{name}: saved {:?}, network has {:?}",
                    value.size(),
                    var.size()
                )));
            }
            var.copy_(value);
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{nn, Device};

    fn net(seed: i64) -> VarStore {
        tch::manual_seed(seed);
        let vs = VarStore::new(Device::Cpu);
        let root = vs.root();
        let _ = nn::linear(&root / "fc1", 5, 4, Default::default());
        let _ = nn::linear(&root / "fc2", 4, 2, Default::default());
        vs
    }

    #[test]
    fn weights_survive_the_wire_bit_for_bit() {
        use wsc_proto::WireMessage;
        let source = net(1);
        let target = net(2);
        let x = Tensor::randn([3, 5], (Kind::Float, Device::Cpu));
        let forward = |vs: &VarStore| {
            let v = vs.variables();
            x.matmul(&v["fc1.weight"].tr())
                .relu()
                .matmul(&v["fc2.weight"].tr())
        };
        assert!(
            forward(&source)
                .not_equal_tensor(&forward(&target))
                .any()
                .int64_value(&[])
                == 1
        );

        let bytes = to_wire(&source, "policy", 9).unwrap().encode();
        let received = Weights::decode(&bytes).unwrap();
        assert_eq!(received.version, 9);
        load_wire(&target, &received).unwrap();
        assert!(forward(&source).equal(&forward(&target)));
    }

    #[test]
    fn mismatched_networks_are_refused_by_name() {
        let source = net(1);
        let mut weights = to_wire(&source, "policy", 1).unwrap();
        weights.tensors[0].shape = vec![1, 1];
        weights.tensors[0].data = vec![0.0];
        assert!(matches!(
            load_wire(&net(2), &weights),
            Err(WeightsError::Shape { .. })
        ));

        let mut weights = to_wire(&source, "policy", 1).unwrap();
        weights.tensors.pop();
        assert!(matches!(
            load_wire(&net(2), &weights),
            Err(WeightsError::Missing(_))
        ));

        let mut weights = to_wire(&source, "policy", 1).unwrap();
        weights.tensors[0].name = "nope".into();
        assert!(matches!(
            load_wire(&net(2), &weights),
            Err(WeightsError::Unexpected(_))
        ));
    }
}
