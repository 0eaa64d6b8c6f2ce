//! Episodes as they arrived, each frame stored once (a transition's next observation is the following
//! frame), up to a capacity in transitions. Whole episodes are evicted oldest first, so every stored
//! transition keeps its episode's future for relabelling.

use std::collections::VecDeque;
use std::sync::Arc;

use wsc_proto::messages::Episode;

/// An episode whose shapes differ from the stored ones.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("episode shapes {got:?} differ from the stored episodes' {want:?}")]
pub struct ShapeMismatch {
    pub got: Shapes,
    pub want: Shapes,
}

/// The shapes every episode of one run must share.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Shapes {
    pub task: String,
    pub action_dim: u32,
    pub goal_dim: u32,
    pub latent_dim: u32,
}

impl Shapes {
    pub fn of(e: &Episode) -> Self {
        Self {
            task: e.task.clone(),
            action_dim: e.action_dim,
            goal_dim: e.goal_dim,
            latent_dim: e.latent_dim,
        }
    }
}

#[derive(Debug)]
pub struct EpisodeStore {
    capacity: u64,
    /// Shared, so a checkpoint takes the store's contents under the lock without copying them.
    episodes: VecDeque<Arc<Episode>>,
    /// `starts[i]` is the running transition count before `episodes[i]`; `end` follows the last one.
    starts: VecDeque<u64>,
    end: u64,
    shapes: Option<Shapes>,
}

impl EpisodeStore {
    pub fn new(capacity: u64) -> Self {
        Self {
            capacity,
            episodes: VecDeque::new(),
            starts: VecDeque::new(),
            end: 0,
            shapes: None,
        }
    }

    /// Stored transitions.
    pub fn transitions(&self) -> u64 {
        self.end - self.starts.front().copied().unwrap_or(self.end)
    }

    pub fn episodes(&self) -> impl Iterator<Item = &Arc<Episode>> {
        self.episodes.iter()
    }

    pub fn episode_count(&self) -> usize {
        self.episodes.len()
    }

    pub fn shapes(&self) -> Option<&Shapes> {
        self.shapes.as_ref()
    }

    /// Checks that `e` has this store's shapes (the first episode sets them).
    pub fn check(&self, e: &Episode) -> Result<(), ShapeMismatch> {
        let got = Shapes::of(e);
        match &self.shapes {
            Some(want) if *want != got => Err(ShapeMismatch {
                got,
                want: want.clone(),
            }),
            _ => Ok(()),
        }
    }

    /// Stores `e` (already validated) and evicts old episodes beyond capacity; returns how many
    /// transitions were evicted.
    pub fn insert(&mut self, e: Episode) -> Result<u64, ShapeMismatch> {
        self.check(&e)?;
        if self.shapes.is_none() {
            self.shapes = Some(Shapes::of(&e));
        }
        let steps = e.steps as u64;
        self.starts.push_back(self.end);
        self.end += steps;
        self.episodes.push_back(Arc::new(e));
        let mut evicted = 0;
        while self.transitions() > self.capacity && self.episodes.len() > 1 {
            let gone = self.episodes.pop_front().map_or(0, |e| e.steps as u64);
            self.starts.pop_front();
            evicted += gone;
        }
        Ok(evicted)
    }

    /// The episode and step of stored transition `k` (0-based, oldest first).
    pub fn locate(&self, k: u64) -> (&Episode, usize) {
        let global = self.starts.front().copied().unwrap_or(0) + k;
        let i = self.starts.partition_point(|&s| s <= global) - 1;
        (&*self.episodes[i], (global - self.starts[i]) as usize)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use wsc_proto::messages::{ActorId, IMAGE_BYTES};

    /// An episode whose frame bytes, latents and achieved goals encode (episode index, step), so a
    /// test can tell exactly which transition it got.
    pub fn episode(index: u64, steps: u32) -> Episode {
        let states = steps as usize + 1;
        let mut frames = Vec::with_capacity(states * IMAGE_BYTES);
        for t in 0..states {
            frames.extend(std::iter::repeat_n((t % 256) as u8, IMAGE_BYTES));
        }
        Episode {
            actor: ActorId {
                id: "a".into(),
                epoch: 0,
            },
            episode_index: index,
            seed: index,
            task: "push1".into(),
            policy_version: index,
            steps,
            action_dim: 2,
            goal_dim: 2,
            factor_dim: 4,
            latent_dim: 3,
            frames,
            // The step over 1000: within the action bound of 1 for any test episode.
            actions: (0..steps * 2).map(|i| (i / 2) as f32 / 1000.0).collect(),
            goal: vec![index as f32, -1.0],
            achieved: (0..states * 2)
                .map(|i| if i % 2 == 0 { (i / 2) as f32 } else { 0.0 })
                .collect(),
            factors: vec![0.0; states * 4],
            observation_latents: (0..states * 3).map(|i| (i / 3) as f32).collect(),
        }
    }

    #[test]
    fn evicts_whole_episodes_and_locates_transitions() {
        let mut s = EpisodeStore::new(100);
        for i in 0..5 {
            s.insert(episode(i, 30)).unwrap();
        }
        // 150 transitions offered, capacity 100: the two oldest episodes are gone.
        assert_eq!(s.transitions(), 90);
        assert_eq!(s.episode_count(), 3);
        let (e, t) = s.locate(0);
        assert_eq!((e.episode_index, t), (2, 0));
        let (e, t) = s.locate(89);
        assert_eq!((e.episode_index, t), (4, 29));
        let (e, t) = s.locate(31);
        assert_eq!((e.episode_index, t), (3, 1));
    }

    #[test]
    fn episodes_of_another_shape_are_refused() {
        let mut s = EpisodeStore::new(100);
        s.insert(episode(0, 10)).unwrap();
        let mut other = episode(1, 10);
        other.task = "door".into();
        let mismatch = s.insert(other).unwrap_err();
        assert_ne!(mismatch.got, mismatch.want);
        assert_eq!(s.episode_count(), 1);
    }
}
