//! Stats records: one typed record per role, published as JSON (not bincode) so that any zenoh client,
//! the Python `eclipse-zenoh` package included, can read them without our types.
//!
//! A record is `{"role": ..., "id": ..., "schema_version": ..., "protocol_version": ..., "unix_time": ...,
//! "values": {...}}`, where `values` holds the role's fields. Every field name is spelt here and nowhere
//! else: writers fill the structs and readers read their fields. A change of any field's name, type or
//! meaning bumps [`STATS_SCHEMA_VERSION`], and a reader refuses other versions with an error naming both,
//! as the wire protocol does.

use serde::{Deserialize, Deserializer, Serialize};

use crate::topics::Role;
use crate::DecodeError;

/// The version of the stats records' schema.
pub const STATS_SCHEMA_VERSION: u16 = 5;

/// One stats sample from one process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatsRecord {
    pub id: String,
    pub schema_version: u16,
    pub protocol_version: u16,
    /// Seconds since the Unix epoch when the record was made.
    pub unix_time: f64,
    #[serde(flatten)]
    pub stats: RoleStats,
}

/// What one role reports; serialised as `"role"` beside the record's header and `"values"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "role", content = "values", rename_all = "lowercase")]
pub enum RoleStats {
    Actor(ActorStats),
    Replay(ReplayStats),
    Learner(LearnerStats),
}

impl RoleStats {
    pub fn role(&self) -> Role {
        match self {
            RoleStats::Actor(_) => Role::Actor,
            RoleStats::Replay(_) => Role::Replay,
            RoleStats::Learner(_) => Role::Learner,
        }
    }
}

/// An actor's counters since it started (its `epoch` tells restarts apart).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ActorStats {
    /// Changes each time the actor process starts, so that cumulative sums can be differenced safely.
    pub epoch: u32,
    pub env_steps: u64,
    pub episodes: u64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub env_steps_per_s: f64,
    /// The policy version acting; `None` until the first weights arrive.
    pub policy_version: Option<u64>,
    pub weights_updates: u64,
    pub bad_messages: u64,
    pub eval: EvalTotals,
    /// The true goal distance at the end of the latest evaluation episode (raw factor units).
    pub last_eval_final_distance: Option<f64>,
    /// Mean over recent exploration episodes of the final distance in the goal space.
    pub latent_distance_final: Option<f64>,
    /// The observation VAE version encoding its frames (0: the phase-1 VAE).
    pub vae_version: u64,
    /// Exploration episodes whose goal came with the replay's admission (Skew-Fit's replay goals).
    pub replay_goals: u64,
}

/// Cumulative evaluation results of one actor epoch: the learner differences successive totals, so a lost
/// record loses nothing and a restarted actor starts again from zero.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalTotals {
    pub episodes: u64,
    /// Sum over evaluation episodes of the true goal distance at the last step.
    #[serde(deserialize_with = "f64_or_nan")]
    pub final_distance_sum: f64,
    /// Sum over evaluation episodes of the episode's mean true goal distance.
    #[serde(deserialize_with = "f64_or_nan")]
    pub mean_distance_sum: f64,
}

/// The replay's store, traffic, limiter and relabelling state.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ReplayStats {
    pub stored_transitions: u64,
    pub stored_episodes: u64,
    pub capacity: u64,
    pub inserted_transitions: u64,
    pub inserted_episodes: u64,
    pub evicted_transitions: u64,
    pub sampled_transitions: u64,
    pub sampled_batches: u64,
    pub bad_messages: u64,
    /// Episodes refused because their policy version was too old.
    pub stale_episodes: u64,
    pub learner_version: u64,
    /// The samples-per-insert limiter's deficit (positive: inserts are ahead).
    #[serde(deserialize_with = "f64_or_nan")]
    pub limiter_diff: f64,
    pub inserts_blocked: bool,
    pub samples_blocked: bool,
    /// Rates over the previous stats period; `None` in the first record.
    pub inserts_per_s: Option<f64>,
    pub samples_per_s: Option<f64>,
    /// Over the actors whose episodes arrived: the newest policy version and the lag behind the learner.
    pub episode_policy_version_max: Option<u64>,
    pub policy_lag: Option<PolicyLag>,
    /// Where relabelled goals came from, as fractions of all goals sampled so far.
    pub goal_sources: Option<GoalSourceFractions>,
    /// The observation VAE trained online; `None` when the run keeps its phase-1 VAE. (Boxed: the
    /// record stays small beside the other roles'.)
    pub vae: Option<Box<OnlineVaeStats>>,
}

/// The online VAE's training and the re-encoding of the stored latents.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OnlineVaeStats {
    /// The version every sampled batch is encoded with now.
    pub served_version: u64,
    /// The newest version trained; above `served_version` while the store is re-encoded with it.
    pub newest_version: u64,
    /// Batches trained since phase 1, and what the schedule owes by now.
    pub trained_batches: u64,
    pub owed_batches: u64,
    /// The last round's mean losses; `None` before the first round.
    pub last_round: Option<VaeRound>,
    /// Stored transitions whose latents at the served version are not computed yet (not sampled).
    pub unencoded_transitions: u64,
    /// Stored transitions still to be encoded with the newest version before it is served.
    pub reencode_remaining: u64,
    /// Frames the replay's VAE thread has encoded in all, and its rate over the last re-encoding.
    pub encoded_frames: u64,
    pub encode_frames_per_s: Option<f64>,
    /// Skew-Fit's distribution over replay images; `None` for the other methods and before the
    /// skew starts.
    pub skew: Option<SkewStats>,
}

/// Skew-Fit's p(x)^alpha distribution over the scored replay transitions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SkewStats {
    pub alpha: f64,
    /// The VAE version that scored the pool's subset of the store.
    pub pool_version: u64,
    pub pool_transitions: u64,
    /// Entropy in nats, and over log(pool_transitions): 1 is uniform over the pool.
    #[serde(deserialize_with = "f64_or_nan")]
    pub entropy: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub normalized_entropy: f64,
    /// The largest single transition's probability.
    #[serde(deserialize_with = "f64_or_nan")]
    pub max_probability: f64,
    /// The range of the log-density estimates (nats).
    #[serde(deserialize_with = "f64_or_nan")]
    pub log_density_min: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub log_density_max: f64,
    /// Scores that came out non-finite and were left out.
    pub dropped_scores: u64,
    /// Images scored per second, over the last pool.
    pub score_frames_per_s: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct VaeRound {
    pub batches: u64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub loss: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub reconstruction: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub kl: f64,
    /// SkewFit+pred's factor head: mean squared error on the labelled batches (targets in [0, 1]).
    pub factor_mse: Option<f64>,
    #[serde(deserialize_with = "f64_or_nan")]
    pub seconds: f64,
}

/// Learner version minus each actor's latest episode's policy version.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PolicyLag {
    pub min: u64,
    pub max: u64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub mean: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GoalSourceFractions {
    #[serde(deserialize_with = "f64_or_nan")]
    pub rollout: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub prior: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub future: f64,
}

/// The learner's progress and its latest update's losses.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnerStats {
    pub updates: u64,
    /// Over the previous stats period; `None` in the first record.
    pub updates_per_s: Option<f64>,
    pub policy_version: u64,
    pub env_steps: u64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub alpha: f64,
    /// The latest update's losses; `None` before the first update.
    pub losses: Option<Losses>,
    pub bad_messages: u64,
    /// The VAE version of the latest batch's latents, and how many versions behind the newest
    /// trained one it was.
    pub batch_vae_version: Option<u64>,
    pub batch_vae_age: Option<u64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Losses {
    #[serde(deserialize_with = "f64_or_nan")]
    pub q1: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub q2: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub policy: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub mean_q: f64,
}

/// JSON has no NaN or infinity, so serde_json writes them as `null`; a diverged loss must still arrive,
/// as NaN, rather than make the whole record unreadable.
fn f64_or_nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

impl StatsRecord {
    /// Largest stats payload accepted; stats are small and a monitor should not be made to parse more.
    pub const MAX_BYTES: usize = 64 * 1024;

    /// A record of the current schema and protocol.
    pub fn new(id: &str, unix_time: f64, stats: RoleStats) -> Self {
        Self {
            id: id.to_string(),
            schema_version: STATS_SCHEMA_VERSION,
            protocol_version: crate::PROTOCOL_VERSION,
            unix_time,
            stats,
        }
    }

    pub fn role(&self) -> Role {
        self.stats.role()
    }

    pub fn to_json(&self) -> Vec<u8> {
        // Strings, integers, bools and floats always serialise (non-finite floats become null).
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Decodes a record, refusing oversized payloads and other schema versions.
    pub fn from_json(bytes: &[u8]) -> Result<Self, DecodeError> {
        if bytes.len() > Self::MAX_BYTES {
            return Err(DecodeError::TooLarge {
                kind: "stats",
                len: bytes.len(),
                limit: Self::MAX_BYTES as u64,
            });
        }
        #[derive(Deserialize)]
        struct Header {
            schema_version: u16,
        }
        let malformed = |e: serde_json::Error| DecodeError::Malformed {
            kind: "stats",
            reason: e.to_string(),
        };
        let header: Header = serde_json::from_slice(bytes).map_err(malformed)?;
        if header.schema_version != STATS_SCHEMA_VERSION {
            return Err(DecodeError::StatsSchema {
                got: header.schema_version,
                expected: STATS_SCHEMA_VERSION,
            });
        }
        serde_json::from_slice(bytes).map_err(malformed)
    }

    pub fn actor(&self) -> Option<&ActorStats> {
        match &self.stats {
            RoleStats::Actor(s) => Some(s),
            _ => None,
        }
    }

    pub fn replay(&self) -> Option<&ReplayStats> {
        match &self.stats {
            RoleStats::Replay(s) => Some(s),
            _ => None,
        }
    }

    pub fn learner(&self) -> Option<&LearnerStats> {
        match &self.stats {
            RoleStats::Learner(s) => Some(s),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn replay() -> StatsRecord {
        StatsRecord::new(
            "replay",
            1.5,
            RoleStats::Replay(ReplayStats {
                stored_transitions: 7,
                inserts_per_s: Some(2.0),
                ..Default::default()
            }),
        )
    }

    #[test]
    fn a_record_is_plain_json_with_the_role_beside_its_values() {
        let json: serde_json::Value = serde_json::from_slice(&replay().to_json()).unwrap();
        assert_eq!(json["role"], "replay");
        assert_eq!(json["id"], "replay");
        assert_eq!(json["schema_version"], STATS_SCHEMA_VERSION);
        assert_eq!(json["values"]["stored_transitions"], 7);
        assert_eq!(json["values"]["inserts_per_s"], 2.0);
        assert_eq!(
            StatsRecord::from_json(&replay().to_json()).unwrap(),
            replay()
        );
    }

    #[test]
    fn a_diverged_loss_arrives_as_nan() {
        let record = StatsRecord::new(
            "learner",
            0.0,
            RoleStats::Learner(LearnerStats {
                alpha: f64::NAN,
                losses: Some(Losses {
                    q1: f64::INFINITY,
                    q2: 1.0,
                    policy: 2.0,
                    mean_q: 3.0,
                }),
                ..Default::default()
            }),
        );
        let back = StatsRecord::from_json(&record.to_json()).unwrap();
        let learner = back.learner().unwrap();
        assert!(learner.alpha.is_nan());
        assert!(learner.losses.unwrap().q1.is_nan());
        assert_eq!(learner.losses.unwrap().q2, 1.0);
    }

    #[test]
    fn other_schema_versions_and_unknown_roles_are_refused() {
        let mut json: serde_json::Value = serde_json::from_slice(&replay().to_json()).unwrap();
        json["schema_version"] = 1.into();
        let err = StatsRecord::from_json(json.to_string().as_bytes()).unwrap_err();
        assert_eq!(
            err.to_string(),
            format!("stats schema version 1, but this build reads {STATS_SCHEMA_VERSION}")
        );
        json["schema_version"] = STATS_SCHEMA_VERSION.into();
        json["role"] = "router".into();
        assert!(matches!(
            StatsRecord::from_json(json.to_string().as_bytes()),
            Err(DecodeError::Malformed { .. })
        ));
        let big = vec![b' '; StatsRecord::MAX_BYTES + 1];
        assert!(matches!(
            StatsRecord::from_json(&big),
            Err(DecodeError::TooLarge { .. })
        ));
    }
}
