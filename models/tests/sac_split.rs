//! The SAC update split over two threads ([`Sac::split_sides`]) against the serial update: from the same
//! seed and batches, the same losses at every update and the same policy after them, to float
//! rounding (MKL's products round differently with one thread than with two).
//!
//! Its own test binary: the comparison needs libtorch's global generator to itself, and the crate's
//! unit tests draw from it in parallel.

use tch::{Device, Kind, Tensor};
use wsc_config::sac::SacConfig;
use wsc_models::sac::{Sac, SacBatch, UpdateStats};

fn batches(n: usize) -> Vec<SacBatch> {
    tch::manual_seed(7);
    (0..n)
        .map(|_| {
            let rand = |cols: i64| Tensor::rand([64, cols], (Kind::Float, Device::Cpu));
            let actions = rand(2) * 2.0 - 1.0;
            SacBatch {
                inputs: rand(10),
                rewards: -(&actions - 0.5)
                    .square()
                    .sum_dim_intlist(1, true, Kind::Float),
                actions,
                next_inputs: rand(10),
            }
        })
        .collect()
}

/// Every update's stats and the policy's weights at the end.
fn train(split: bool, batches: &[SacBatch]) -> (Vec<UpdateStats>, Vec<Vec<f32>>) {
    let config = SacConfig {
        hidden: vec![64, 48],
        ..Default::default()
    };
    let mut sac = Sac::new(10, 2, config, 3).unwrap();
    sac.split_sides(split).unwrap();
    let stats = batches.iter().map(|b| sac.update(b).unwrap()).collect();
    let policy = sac.policy_weights(0).unwrap();
    (stats, policy.tensors.into_iter().map(|t| t.data).collect())
}

fn close(what: &str, a: f64, b: f64) {
    assert!(
        (a - b).abs() <= 1e-4 * (1.0 + a.abs().max(b.abs())),
        "{what}: serial {a}, split {b}"
    );
}

#[test]
fn the_split_update_computes_what_the_serial_one_does() {
    tch::set_num_threads(2);
    let data = batches(30);
    let (serial, serial_policy) = train(false, &data);
    let (split, split_policy) = train(true, &data);
    for (i, (a, b)) in serial.iter().zip(&split).enumerate() {
        let n = i + 1;
        close(&format!("update {n} Q1 loss"), a.q1_loss, b.q1_loss);
        close(&format!("update {n} Q2 loss"), a.q2_loss, b.q2_loss);
        close(
            &format!("update {n} policy loss"),
            a.policy_loss,
            b.policy_loss,
        );
        close(&format!("update {n} alpha"), a.alpha, b.alpha);
        close(
            &format!("update {n} alpha loss"),
            a.alpha_loss,
            b.alpha_loss,
        );
        close(&format!("update {n} mean Q"), a.mean_q, b.mean_q);
        close(
            &format!("update {n} mean log-prob"),
            a.mean_log_prob,
            b.mean_log_prob,
        );
    }
    for (a, b) in serial_policy
        .iter()
        .flatten()
        .zip(split_policy.iter().flatten())
    {
        close("a policy weight", *a as f64, *b as f64);
    }
    // The networks moved: a comparison of untouched weights would prove nothing.
    let initial = {
        let sac = Sac::new(
            10,
            2,
            SacConfig {
                hidden: vec![64, 48],
                ..Default::default()
            },
            3,
        )
        .unwrap();
        sac.policy_weights(0).unwrap()
    };
    let moved = initial
        .tensors
        .iter()
        .flat_map(|t| &t.data)
        .zip(split_policy.iter().flatten())
        .filter(|(a, b)| (**a - **b).abs() > 1e-5)
        .count();
    assert!(
        moved > 1000,
        "only {moved} policy weights changed in 30 updates"
    );
}
