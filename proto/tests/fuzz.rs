//! Mutation fuzzing of every decoder: valid messages of each kind, mutated (bit flips, random bytes,
//! truncation, extension, length fields set to extremes, splices of other messages), are fed to every
//! decoder. None may panic (arithmetic overflow included: tests build with debug assertions), and
//! whatever a decoder accepts must pass its own validation again and re-encode to an equal message.
//!
//! `WSC_FUZZ_ITERS` sets the mutations per seed message (CI: 20,000); `proto/fuzz-decoders.sh` runs a
//! long one with optimisations.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wsc_proto::messages::*;
use wsc_proto::WireMessage;

mod common;
use common::episode;

fn seeds() -> Vec<Vec<u8>> {
    vec![
        episode(2).encode(),
        SampleRequest {
            batch_size: 256,
            kind: SampleKind::Wsc,
            with_images: true,
        }
        .encode(),
        SampleReply::Batch(TransitionBatch {
            batch_size: 2,
            action_dim: 2,
            goal_dim: 1,
            latent_dim: 2,
            observations: vec![9; 2 * IMAGE_BYTES],
            next_observations: vec![8; 2 * IMAGE_BYTES],
            observation_latents: vec![0.5; 4],
            next_observation_latents: vec![0.25; 4],
            actions: vec![0.5; 4],
            goals: vec![0.1, 0.2],
            rewards: vec![-0.3, -0.4],
            oldest_policy_version: 1,
            inserted_transitions: 100,
            vae_version: 3,
            vae_newest: 4,
        })
        .encode(),
        SampleReply::Refused {
            reason: "no".into(),
        }
        .encode(),
        Admission {
            admitted: false,
            reason: "limiter".into(),
            replay_goal: Some(vec![0.5, -1.0]),
        }
        .encode(),
        Weights {
            network: "policy".into(),
            version: 5,
            tensors: vec![NamedTensor {
                name: "fc1.weight".into(),
                shape: vec![2, 3],
                data: vec![1.0; 6],
            }],
        }
        .encode(),
    ]
}

fn mutate(rng: &mut ChaCha8Rng, bytes: &mut Vec<u8>, others: &[Vec<u8>]) {
    for _ in 0..rng.gen_range(1..=4) {
        if bytes.is_empty() {
            bytes.push(rng.gen());
            continue;
        }
        let at = rng.gen_range(0..bytes.len());
        match rng.gen_range(0..7) {
            0 => bytes[at] ^= 1 << rng.gen_range(0..8),
            1 => bytes[at] = rng.gen(),
            2 => bytes.truncate(at),
            3 => {
                let extra: Vec<u8> = (0..rng.gen_range(1..64)).map(|_| rng.gen()).collect();
                bytes.splice(at..at, extra);
            }
            4 => {
                // A length or count field set to an extreme: the decoders' limits must hold.
                let extreme: u64 = [0, 1, u32::MAX as u64, u64::MAX, 1 << 40][rng.gen_range(0..5)];
                let width = if rng.gen() { 4 } else { 8 };
                let end = (at + width).min(bytes.len());
                let le = extreme.to_le_bytes();
                bytes[at..end].copy_from_slice(&le[..end - at]);
            }
            5 => {
                let other = &others[rng.gen_range(0..others.len())];
                let from = rng.gen_range(0..other.len());
                let len = rng.gen_range(0..=(other.len() - from).min(256));
                let end = (at + len).min(bytes.len());
                bytes.splice(at..end, other[from..from + len].iter().copied());
            }
            _ => {
                // A float set to NaN, infinity or a huge finite value.
                let f: f32 = [f32::NAN, f32::INFINITY, 1e30, -1e30][rng.gen_range(0..4)];
                let end = (at + 4).min(bytes.len());
                bytes[at..end].copy_from_slice(&f.to_le_bytes()[..end - at]);
            }
        }
    }
}

/// Decodes `bytes` as `T`; whatever is accepted must be valid and round-trip. Returns whether it was.
fn check<T: WireMessage + PartialEq + std::fmt::Debug>(bytes: &[u8]) -> bool {
    match T::decode(bytes) {
        Ok(value) => {
            let again = T::decode(&value.encode()).expect("an accepted message re-encodes");
            assert_eq!(again, value);
            true
        }
        Err(_) => false,
    }
}

#[test]
fn mutated_messages_never_panic_a_decoder_and_what_is_accepted_is_valid() {
    let iterations: usize = std::env::var("WSC_FUZZ_ITERS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000);
    let seeds = seeds();
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed);
    let (mut accepted, mut total) = (0usize, 0usize);
    for seed in &seeds {
        for _ in 0..iterations {
            let mut bytes = seed.clone();
            mutate(&mut rng, &mut bytes, &seeds);
            let hits = [
                check::<Episode>(&bytes),
                check::<SampleRequest>(&bytes),
                check::<SampleReply>(&bytes),
                check::<Admission>(&bytes),
                check::<Weights>(&bytes),
            ];
            accepted += hits.iter().filter(|h| **h).count();
            total += 1;
        }
    }
    // Mutations that hit only payload bytes still decode: the run exercised both outcomes.
    assert!(accepted > 0 && accepted < total, "{accepted} of {total}");
    eprintln!("{total} mutated messages, {accepted} accepted by some decoder");
}
