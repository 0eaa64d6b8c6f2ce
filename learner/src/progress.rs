//! `metrics.jsonl`: one line every `log_every_s` with the learner's losses (averaged since the last
//! line), the run's env steps, and the actors' evaluation episodes since the last line (true goal
//! distance in raw units). Actors report cumulative sums per epoch, so the learner can take differences
//! and a restarted actor (new epoch) is counted from zero.

use std::collections::HashMap;
use std::fs;
use std::io::Write;
use std::path::Path;

use serde::Serialize;
use wsc_models::sac::UpdateStats;
use wsc_proto::stats::StatsRecord;

#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct EvalTotals {
    epoch: f64,
    episodes: f64,
    final_sum: f64,
    mean_sum: f64,
}

#[derive(Debug, Default)]
pub struct Progress {
    latest: HashMap<String, EvalTotals>,
    logged: HashMap<String, EvalTotals>,
    latent_distance: HashMap<String, f64>,
    losses: Vec<UpdateStats>,
    /// The replay's inserted-transition count, from batches and from its stats.
    pub env_steps: u64,
}

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Line {
    pub wall_s: f64,
    pub env_steps: u64,
    pub updates: u64,
    pub updates_per_s: f64,
    pub q1_loss: Option<f64>,
    pub q2_loss: Option<f64>,
    pub policy_loss: Option<f64>,
    pub alpha: Option<f64>,
    pub mean_q: Option<f64>,
    /// Evaluation episodes finished since the previous line, and their mean true goal distance at the
    /// last step and over the episode.
    pub eval_episodes: u64,
    pub eval_final_distance: Option<f64>,
    pub eval_mean_distance: Option<f64>,
    /// Mean over actors of their recent exploration episodes' final distance in the goal space.
    pub latent_distance_final: Option<f64>,
}

impl Progress {
    /// Progress of a run that has already seen `env_steps` (a resumed learner).
    pub fn starting_at(env_steps: u64) -> Self {
        Self {
            env_steps,
            ..Default::default()
        }
    }

    pub fn record_update(&mut self, s: UpdateStats) {
        self.losses.push(s);
    }

    /// Takes in a stats record from another process.
    pub fn observe(&mut self, r: &StatsRecord) {
        let get = |k: &str| r.values.get(k).copied();
        match r.role.as_str() {
            "actor" => {
                if let (Some(epoch), Some(episodes), Some(final_sum), Some(mean_sum)) = (
                    get("epoch"),
                    get("eval_episodes"),
                    get("eval_final_distance_sum"),
                    get("eval_mean_distance_sum"),
                ) {
                    self.latest.insert(
                        r.id.clone(),
                        EvalTotals {
                            epoch,
                            episodes,
                            final_sum,
                            mean_sum,
                        },
                    );
                }
                if let Some(d) = get("latent_distance_final") {
                    self.latent_distance.insert(r.id.clone(), d);
                }
            }
            "replay" => {
                if let Some(n) = get("inserted_transitions") {
                    self.env_steps = self.env_steps.max(n as u64);
                }
            }
            _ => {}
        }
    }

    /// The next line, resetting the per-line accumulators.
    pub fn line(&mut self, wall_s: f64, updates: u64, updates_per_s: f64) -> Line {
        let (mut episodes, mut final_sum, mut mean_sum) = (0.0, 0.0, 0.0);
        for (id, now) in &self.latest {
            let before = self
                .logged
                .get(id)
                .filter(|b| b.epoch == now.epoch)
                .copied()
                .unwrap_or_default();
            episodes += now.episodes - before.episodes;
            final_sum += now.final_sum - before.final_sum;
            mean_sum += now.mean_sum - before.mean_sum;
        }
        self.logged = self.latest.clone();
        let mean = |f: fn(&UpdateStats) -> f64, v: &[UpdateStats]| {
            (!v.is_empty()).then(|| v.iter().map(f).sum::<f64>() / v.len() as f64)
        };
        let l = &self.losses;
        let line = Line {
            wall_s,
            env_steps: self.env_steps,
            updates,
            updates_per_s,
            q1_loss: mean(|s| s.q1_loss, l),
            q2_loss: mean(|s| s.q2_loss, l),
            policy_loss: mean(|s| s.policy_loss, l),
            alpha: mean(|s| s.alpha, l),
            mean_q: mean(|s| s.mean_q, l),
            eval_episodes: episodes.max(0.0) as u64,
            eval_final_distance: (episodes > 0.0).then(|| final_sum / episodes),
            eval_mean_distance: (episodes > 0.0).then(|| mean_sum / episodes),
            latent_distance_final: (!self.latent_distance.is_empty()).then(|| {
                self.latent_distance.values().sum::<f64>() / self.latent_distance.len() as f64
            }),
        };
        self.losses.clear();
        line
    }
}

pub fn append(path: &Path, line: &Line) -> std::io::Result<()> {
    let mut f = fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)?;
    let mut text = serde_json::to_string(line).map_err(std::io::Error::other)?;
    text.push('\n');
    f.write_all(text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

    fn actor(id: &str, epoch: f64, episodes: f64, final_sum: f64) -> StatsRecord {
        let mut values = BTreeMap::new();
        values.insert("epoch".into(), epoch);
        values.insert("eval_episodes".into(), episodes);
        values.insert("eval_final_distance_sum".into(), final_sum);
        values.insert("eval_mean_distance_sum".into(), final_sum * 2.0);
        StatsRecord {
            role: "actor".into(),
            id: id.into(),
            protocol_version: 2,
            unix_time: 0.0,
            values,
        }
    }

    #[test]
    fn evaluation_means_count_only_new_episodes_and_restarts_from_zero() {
        let mut p = Progress::default();
        p.observe(&actor("a", 0.0, 2.0, 0.2));
        p.observe(&actor("b", 0.0, 1.0, 0.3));
        let l = p.line(1.0, 0, 0.0);
        assert_eq!(l.eval_episodes, 3);
        assert!((l.eval_final_distance.unwrap() - 0.5 / 3.0).abs() < 1e-12);
        // a adds one episode at distance 0.1; b restarted (epoch 1) and has one at 0.4.
        p.observe(&actor("a", 0.0, 3.0, 0.3));
        p.observe(&actor("b", 1.0, 1.0, 0.4));
        let l = p.line(2.0, 0, 0.0);
        assert_eq!(l.eval_episodes, 2);
        assert!((l.eval_final_distance.unwrap() - 0.25).abs() < 1e-12);
        assert!((l.eval_mean_distance.unwrap() - 0.5).abs() < 1e-12);
        let l = p.line(3.0, 0, 0.0);
        assert_eq!((l.eval_episodes, l.eval_final_distance), (0, None));
    }
}
