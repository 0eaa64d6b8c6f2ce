//! What a receiver sees for good and bad frames: each kind of damage has its own error.

use wsc_proto::codec::{check_header, MessageKind, HEADER_LEN, MAGIC};
use wsc_proto::messages::*;
use wsc_proto::{DecodeError, WireMessage, PROTOCOL_VERSION};

mod common;
use common::episode;

fn weights() -> Weights {
    Weights {
        network: "policy".into(),
        version: 5,
        tensors: vec![NamedTensor {
            name: "fc1.weight".into(),
            shape: vec![2, 3],
            data: vec![1.0; 6],
        }],
    }
}

#[test]
fn every_message_type_round_trips() {
    let e = episode(5);
    assert_eq!(Episode::decode(&e.encode()).unwrap(), e);

    let r = SampleRequest {
        batch_size: 256,
        kind: SampleKind::SkewFit,
        with_images: true,
    };
    assert_eq!(SampleRequest::decode(&r.encode()).unwrap(), r);

    let batch = SampleReply::Batch(TransitionBatch {
        batch_size: 2,
        action_dim: 3,
        goal_dim: 1,
        latent_dim: 2,
        observations: vec![9; 2 * IMAGE_BYTES],
        next_observations: vec![8; 2 * IMAGE_BYTES],
        observation_latents: vec![0.5; 4],
        next_observation_latents: vec![0.25; 4],
        actions: vec![0.5; 6],
        goals: vec![0.1, 0.2],
        rewards: vec![-0.3, -0.4],
        oldest_policy_version: 1,
        inserted_transitions: 100,
        vae_version: 3,
        vae_newest: 4,
    });
    assert_eq!(SampleReply::decode(&batch.encode()).unwrap(), batch);
    let wait = SampleReply::NotReady {
        reason: "min size".into(),
        stored_transitions: 10,
    };
    assert_eq!(SampleReply::decode(&wait.encode()).unwrap(), wait);

    let w = weights();
    assert_eq!(Weights::decode(&w.encode()).unwrap(), w);

    let a = Admission {
        admitted: false,
        reason: "inserts are 600 ahead".into(),
        replay_goal: None,
    };
    assert_eq!(Admission::decode(&a.encode()).unwrap(), a);
    let with_goal = Admission {
        admitted: true,
        reason: String::new(),
        replay_goal: Some(vec![0.25, -3.0, 1.5]),
    };
    assert_eq!(Admission::decode(&with_goal.encode()).unwrap(), with_goal);
    // A goal that is not finite, or too long, is refused at decoding.
    for goal in [vec![f32::NAN], vec![0.0; Admission::MAX_GOAL + 1]] {
        let bad = Admission {
            replay_goal: Some(goal),
            ..with_goal.clone()
        };
        assert!(Admission::decode(&bad.encode()).is_err());
    }
}

#[test]
fn truncated_header_is_reported_with_sizes() {
    let bytes = episode(1).encode();
    assert_eq!(
        Episode::decode(&bytes[..3]),
        Err(DecodeError::Truncated {
            needed: HEADER_LEN,
            got: 3
        })
    );
}

#[test]
fn truncated_body_is_malformed_not_a_panic() {
    let bytes = episode(2).encode();
    for cut in [HEADER_LEN, HEADER_LEN + 5, bytes.len() / 2, bytes.len() - 1] {
        match Episode::decode(&bytes[..cut]) {
            Err(DecodeError::Malformed {
                kind: "episode", ..
            }) => {}
            other => panic!("cut at {cut}: {other:?}"),
        }
    }
}

#[test]
fn absurd_length_field_is_refused_without_allocating() {
    // The first body field is the actor id string: its u64 length prefix follows the header.
    let mut bytes = episode(1).encode();
    bytes[HEADER_LEN..HEADER_LEN + 8].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
    // Were the length trusted, this would try to allocate 2^62 bytes and abort the test process.
    assert!(matches!(
        Episode::decode(&bytes),
        Err(DecodeError::Malformed {
            kind: "episode",
            ..
        })
    ));
    // The same on a vector field: frames' length prefix claims a petabyte.
    let e = episode(1);
    let mut bytes = e.encode();
    let frames_at = find_len_prefix(&bytes, e.frames.len() as u64);
    bytes[frames_at..frames_at + 8].copy_from_slice(&(1u64 << 50).to_le_bytes());
    assert!(matches!(
        Episode::decode(&bytes),
        Err(DecodeError::Malformed { .. })
    ));
}

fn find_len_prefix(bytes: &[u8], len: u64) -> usize {
    let needle = len.to_le_bytes();
    bytes
        .windows(8)
        .position(|w| w == needle)
        .expect("length prefix present")
}

#[test]
fn other_protocol_version_names_both_versions() {
    let mut bytes = weights().encode();
    bytes[4..6].copy_from_slice(&(PROTOCOL_VERSION + 1).to_le_bytes());
    let err = Weights::decode(&bytes).unwrap_err();
    assert_eq!(
        err,
        DecodeError::VersionMismatch {
            received: PROTOCOL_VERSION + 1,
            expected: PROTOCOL_VERSION
        }
    );
    assert_eq!(
        err.to_string(),
        format!(
            "protocol version {} received, {} expected",
            PROTOCOL_VERSION + 1,
            PROTOCOL_VERSION
        )
    );
}

#[test]
fn foreign_bytes_and_wrong_kinds_are_told_apart() {
    assert!(matches!(
        Episode::decode(b"hello world"),
        Err(DecodeError::BadMagic { .. })
    ));
    let bytes = weights().encode();
    assert_eq!(
        Episode::decode(&bytes),
        Err(DecodeError::WrongKind {
            expected: "episode",
            found: "weights"
        })
    );
    let mut unknown = bytes.clone();
    unknown[6] = 200;
    assert_eq!(
        Weights::decode(&unknown),
        Err(DecodeError::UnknownKind(200))
    );
    assert_eq!(
        check_header(&bytes, MessageKind::Weights).unwrap().len(),
        bytes.len() - HEADER_LEN
    );
    assert_eq!(&bytes[..4], &MAGIC);
}

#[test]
fn oversized_body_is_refused_before_decoding() {
    let mut bytes = SampleRequest {
        batch_size: 1,
        kind: SampleKind::Wsc,
        with_images: false,
    }
    .encode();
    bytes.resize(HEADER_LEN + 2048, 0);
    assert_eq!(
        SampleRequest::decode(&bytes),
        Err(DecodeError::TooLarge {
            kind: "sample request",
            len: 2048,
            limit: 1024
        })
    );
}

#[test]
fn trailing_garbage_is_malformed() {
    let mut bytes = SampleRequest {
        batch_size: 1,
        kind: SampleKind::Wsc,
        with_images: false,
    }
    .encode();
    bytes.push(0);
    assert!(matches!(
        SampleRequest::decode(&bytes),
        Err(DecodeError::Malformed { .. })
    ));
}

#[test]
fn inconsistent_shapes_are_invalid() {
    let mut e = episode(3);
    e.frames.pop();
    match Episode::decode(&e.encode()) {
        Err(DecodeError::Invalid {
            kind: "episode",
            reason: Invalid::Length { what, .. },
        }) => assert_eq!(what, "frames"),
        other => panic!("{other:?}"),
    }
    let mut e = episode(3);
    e.actions[1] = f32::NAN;
    assert!(matches!(
        Episode::decode(&e.encode()),
        Err(DecodeError::Invalid { .. })
    ));
    let zero = SampleRequest {
        batch_size: 0,
        kind: SampleKind::Wsc,
        with_images: false,
    };
    assert!(matches!(
        SampleRequest::decode(&zero.encode()),
        Err(DecodeError::Invalid { .. })
    ));
    let mut w = weights();
    w.tensors[0].shape = vec![u32::MAX, u32::MAX, u32::MAX];
    assert!(matches!(
        Weights::decode(&w.encode()),
        Err(DecodeError::Invalid { .. })
    ));
}

#[test]
fn stats_are_plain_json() {
    use wsc_proto::stats::{ActorStats, RoleStats, StatsRecord};
    let s = StatsRecord::new(
        "0",
        1.5,
        RoleStats::Actor(ActorStats {
            env_steps_per_s: 812.0,
            policy_version: Some(3),
            ..Default::default()
        }),
    );
    let json = s.to_json();
    let v: serde_json::Value = serde_json::from_slice(&json).unwrap();
    assert_eq!(v["role"], "actor");
    assert_eq!(v["protocol_version"], PROTOCOL_VERSION);
    assert_eq!(v["values"]["env_steps_per_s"], 812.0);
    assert_eq!(v["values"]["eval"]["episodes"], 0);
    assert_eq!(StatsRecord::from_json(&json).unwrap(), s);
    assert!(StatsRecord::from_json(b"{").is_err());
}

#[test]
fn huge_finite_values_and_non_finite_batch_actions_are_invalid() {
    let out_of_range = |r: Result<Episode, DecodeError>| {
        matches!(
            r,
            Err(DecodeError::Invalid {
                reason: Invalid::OutOfRange { .. },
                ..
            })
        )
    };
    for field in ["latents", "achieved", "goal", "factors", "actions"] {
        let mut e = episode(3);
        match field {
            "latents" => e.observation_latents[2] = 1e18,
            "achieved" => e.achieved[0] = -1e18,
            "goal" => e.goal[1] = 2e4,
            "factors" => e.factors[0] = 1e18,
            _ => e.actions[0] = 1.5,
        }
        assert!(out_of_range(Episode::decode(&e.encode())), "{field}");
    }
    let mut e = episode(3);
    e.actions[0] = -1.0;
    e.observation_latents[0] = MAX_MAGNITUDE;
    assert!(
        Episode::decode(&e.encode()).is_ok(),
        "the bounds themselves are allowed"
    );

    let batch = |actions: Vec<f32>, rewards: Vec<f32>| {
        SampleReply::Batch(TransitionBatch {
            batch_size: 2,
            action_dim: 1,
            goal_dim: 1,
            latent_dim: 1,
            observations: vec![],
            next_observations: vec![],
            observation_latents: vec![0.5; 2],
            next_observation_latents: vec![0.25; 2],
            actions,
            goals: vec![0.1, 0.2],
            rewards,
            oldest_policy_version: 1,
            inserted_transitions: 100,
            vae_version: 3,
            vae_newest: 4,
        })
    };
    let ok = batch(vec![0.5, -0.5], vec![-0.3, -0.4]);
    assert_eq!(SampleReply::decode(&ok.encode()).unwrap(), ok);
    for bad in [
        batch(vec![f32::NAN, 0.0], vec![-0.3, -0.4]),
        batch(vec![0.5, 0.0], vec![-1e30, -0.4]),
    ] {
        assert!(matches!(
            SampleReply::decode(&bad.encode()),
            Err(DecodeError::Invalid { .. })
        ));
    }
}

#[test]
fn every_kind_fits_under_the_wire_cap() {
    let largest = [
        Episode::MAX_BODY_BYTES,
        SampleRequest::MAX_BODY_BYTES,
        SampleReply::MAX_BODY_BYTES,
        Admission::MAX_BODY_BYTES,
        Weights::MAX_BODY_BYTES,
    ]
    .into_iter()
    .max()
    .unwrap();
    assert_eq!(largest + HEADER_LEN as u64, MAX_WIRE_BYTES);
}
