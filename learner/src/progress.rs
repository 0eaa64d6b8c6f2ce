//! `metrics.jsonl`: one line every `log_every_s` with the learner's losses (averaged since the last
//! line), the run's env steps, and the actors' evaluation episodes since the last line (true goal
//! distance in raw units). Actors report cumulative sums per epoch, so the learner can take differences
//! and a restarted actor (new epoch) is counted from zero.

use std::collections::HashMap;
use std::fs;
use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};
use wsc_models::sac::UpdateStats;
use wsc_proto::stats::{EvalTotals, RoleStats, StatsRecord};

/// An actor's evaluation totals in one epoch.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct EpochTotals {
    epoch: u32,
    totals: EvalTotals,
}

#[derive(Debug, Default)]
pub struct Progress {
    latest: HashMap<String, EpochTotals>,
    logged: HashMap<String, EpochTotals>,
    latent_distance: HashMap<String, f64>,
    losses: Vec<UpdateStats>,
    /// The replay's inserted-transition count, as the batches it serves carry it. Stats records are
    /// for watching a run: anyone on the network can publish one, so none may move the budget.
    pub env_steps: u64,
}

/// One line of `metrics.jsonl`, written by the learner and read back by `wsc eval`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
        match &r.stats {
            RoleStats::Actor(a) => {
                let now = EpochTotals {
                    epoch: a.epoch,
                    totals: a.eval,
                };
                // Called between every two updates: the ids are copied only the first time.
                match self.latest.get_mut(&r.id) {
                    Some(latest) => *latest = now,
                    None => {
                        self.latest.insert(r.id.clone(), now);
                    }
                }
                if let Some(d) = a.latent_distance_final {
                    match self.latent_distance.get_mut(&r.id) {
                        Some(latest) => *latest = d,
                        None => {
                            self.latent_distance.insert(r.id.clone(), d);
                        }
                    }
                }
            }
            RoleStats::Replay(_) | RoleStats::Learner(_) => {}
        }
    }

    /// The next line, resetting the per-line accumulators.
    pub fn line(&mut self, wall_s: f64, updates: u64, updates_per_s: f64) -> Line {
        let (mut episodes, mut final_sum, mut mean_sum) = (0u64, 0.0, 0.0);
        let mut logged = HashMap::new();
        for (id, now) in &self.latest {
            let before = self
                .logged
                .get(id)
                .filter(|b| b.epoch == now.epoch)
                .map(|b| b.totals)
                .unwrap_or_default();
            // A record that arrives out of order counts nothing rather than a negative number, and the
            // totals already counted stay the reference.
            if now.totals.episodes < before.episodes {
                logged.insert(id.clone(), self.logged[id]);
                continue;
            }
            logged.insert(id.clone(), *now);
            episodes += now.totals.episodes - before.episodes;
            final_sum += now.totals.final_distance_sum - before.final_distance_sum;
            mean_sum += now.totals.mean_distance_sum - before.mean_distance_sum;
        }
        self.logged = logged;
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
            eval_episodes: episodes,
            eval_final_distance: (episodes > 0).then(|| final_sum / episodes as f64),
            eval_mean_distance: (episodes > 0).then(|| mean_sum / episodes as f64),
            latent_distance_final: (!self.latent_distance.is_empty()).then(|| {
                self.latent_distance.values().sum::<f64>() / self.latent_distance.len() as f64
            }),
        };
        self.losses.clear();
        line
    }
}

impl Line {
    /// The line as TensorBoard scalars; absent values are left out.
    pub fn scalars(&self) -> Vec<(&'static str, f64)> {
        let optional = [
            ("loss/q1", self.q1_loss),
            ("loss/q2", self.q2_loss),
            ("loss/policy", self.policy_loss),
            ("sac/alpha", self.alpha),
            ("sac/mean_q", self.mean_q),
            ("eval/final_distance", self.eval_final_distance),
            ("eval/mean_distance", self.eval_mean_distance),
            ("explore/latent_distance_final", self.latent_distance_final),
        ];
        let mut v = vec![
            ("speed/updates_per_s", self.updates_per_s),
            ("progress/updates", self.updates as f64),
        ];
        v.extend(optional.into_iter().filter_map(|(k, x)| Some((k, x?))));
        if self.eval_episodes > 0 {
            v.push(("eval/episodes", self.eval_episodes as f64));
        }
        v
    }
}

/// The lines of a `metrics.jsonl`; an error names the file and the line that does not read as a [`Line`].
pub fn read(path: &Path) -> anyhow::Result<Vec<Line>> {
    use anyhow::Context;
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l)
                .with_context(|| format!("{} line {}: not a metrics line", path.display(), i + 1))
        })
        .collect()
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
    use wsc_proto::stats::ActorStats;

    fn actor(id: &str, epoch: u32, episodes: u64, final_sum: f64) -> StatsRecord {
        let stats = ActorStats {
            epoch,
            eval: EvalTotals {
                episodes,
                final_distance_sum: final_sum,
                mean_distance_sum: final_sum * 2.0,
            },
            ..Default::default()
        };
        StatsRecord::new(id, 0.0, RoleStats::Actor(stats))
    }

    #[test]
    fn replay_stats_do_not_move_the_env_step_count() {
        use wsc_proto::stats::ReplayStats;
        let mut p = Progress::starting_at(2_150);
        let forged = ReplayStats {
            inserted_transitions: 1_000_000_000_000_000,
            ..Default::default()
        };
        p.observe(&StatsRecord::new("replay", 0.0, RoleStats::Replay(forged)));
        assert_eq!(p.env_steps, 2_150);
    }

    #[test]
    fn evaluation_means_count_only_new_episodes_and_restarts_from_zero() {
        let mut p = Progress::default();
        p.observe(&actor("a", 0, 2, 0.2));
        p.observe(&actor("b", 0, 1, 0.3));
        let l = p.line(1.0, 0, 0.0);
        assert_eq!(l.eval_episodes, 3);
        assert!((l.eval_final_distance.unwrap() - 0.5 / 3.0).abs() < 1e-12);
        // a adds one episode at distance 0.1; b restarted (epoch 1) and has one at 0.4.
        p.observe(&actor("a", 0, 3, 0.3));
        p.observe(&actor("b", 1, 1, 0.4));
        let l = p.line(2.0, 0, 0.0);
        assert_eq!(l.eval_episodes, 2);
        assert!((l.eval_final_distance.unwrap() - 0.25).abs() < 1e-12);
        assert!((l.eval_mean_distance.unwrap() - 0.5).abs() < 1e-12);
        let l = p.line(3.0, 0, 0.0);
        assert_eq!((l.eval_episodes, l.eval_final_distance), (0, None));
        // An older record of a arriving late counts nothing, and a's next record counts only its new
        // episode.
        p.observe(&actor("a", 0, 2, 0.2));
        assert_eq!(p.line(4.0, 0, 0.0).eval_episodes, 0);
        p.observe(&actor("a", 0, 4, 0.5));
        let l = p.line(5.0, 0, 0.0);
        assert_eq!(l.eval_episodes, 1);
        assert!((l.eval_final_distance.unwrap() - 0.2).abs() < 1e-12);
    }
}
