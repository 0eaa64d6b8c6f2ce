//! Weight initialisation shared by the networks.

use tch::{nn, Tensor};

/// Glorot (Xavier) uniform: U(-l, l) with l = sqrt(6 / (fan_in + fan_out)), the reference's kernel
/// initialiser for all three rank-pairing networks.
pub fn glorot_uniform(
    path: &nn::Path,
    name: &str,
    shape: &[i64],
    fan_in: i64,
    fan_out: i64,
) -> Tensor {
    let limit = (6.0 / (fan_in + fan_out) as f64).sqrt();
    path.var(
        name,
        shape,
        nn::Init::Uniform {
            lo: -limit,
            up: limit,
        },
    )
}
