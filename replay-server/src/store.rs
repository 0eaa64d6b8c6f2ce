//! Episodes as they arrived, each frame stored once (a transition's next observation is the following
//! frame), up to a capacity in transitions. Whole episodes are evicted oldest first, so every stored
//! transition keeps its episode's future for relabelling.

use std::collections::VecDeque;
use std::sync::Arc;

use wsc_proto::messages::{Episode, IMAGE_BYTES};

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

/// An episode's observation latents at one VAE version.
#[derive(Debug, Clone)]
enum Latents {
    /// The episode's own, as its actor encoded them.
    Own,
    /// Encoded here, by the replay's VAE thread.
    Encoded(Vec<f32>),
    /// Not computed yet: the episode is not sampled until they are.
    Missing,
}

#[derive(Debug)]
struct Stored {
    /// Shared, so a checkpoint takes the store's contents under the lock without copying them.
    episode: Arc<Episode>,
    /// At the served VAE version.
    served: Latents,
    /// At the version being filled, while there is one.
    next: Option<Vec<f32>>,
}

/// A transition's episode with its latents at the served VAE version.
#[derive(Debug, Clone, Copy)]
pub struct Located<'a> {
    pub episode: &'a Episode,
    /// `(steps + 1) x latent_dim`.
    pub latents: &'a [f32],
    pub step: usize,
}

impl<'a> Located<'a> {
    /// The frame the transition reached.
    pub fn next_frame(&self) -> &'a [u8] {
        frame_after(self.episode, self.step)
    }
}

/// The frame that action `step` of `episode` reached.
fn frame_after(episode: &Episode, step: usize) -> &[u8] {
    let at = (step + 1) * IMAGE_BYTES;
    &episode.frames[at..at + IMAGE_BYTES]
}

/// Work for the VAE thread: encode `episode`'s frames with VAE `version`.
#[derive(Debug, Clone)]
pub struct EncodeJob {
    /// The episode's running start, which names it while it stays stored.
    pub start: u64,
    pub version: u64,
    pub episode: Arc<Episode>,
}

/// The episodes, and their observation latents at one or two VAE versions. Every batch is sampled
/// at the served version; while the online VAE's newest version is being filled in, the served one
/// stays whole, and [`EpisodeStore::try_swap`] switches every episode at once.
#[derive(Debug)]
pub struct EpisodeStore {
    capacity: u64,
    episodes: VecDeque<Stored>,
    /// `starts[i]` is the running transition count before `episodes[i]`; `end` follows the last one.
    starts: VecDeque<u64>,
    end: u64,
    shapes: Option<Shapes>,
    served_version: u64,
    next_version: Option<u64>,
    /// Transitions of episodes whose served latents are missing, and of those missing the next ones.
    missing_served: u64,
    missing_next: u64,
}

impl EpisodeStore {
    pub fn new(capacity: u64) -> Self {
        Self::at_version(capacity, 0)
    }

    /// An empty store whose batches are served at VAE version `served_version`: episodes that arrive
    /// encoded by another version wait for the VAE thread.
    pub fn at_version(capacity: u64, served_version: u64) -> Self {
        Self {
            capacity,
            episodes: VecDeque::new(),
            starts: VecDeque::new(),
            end: 0,
            shapes: None,
            served_version,
            next_version: None,
            missing_served: 0,
            missing_next: 0,
        }
    }

    /// Stored transitions.
    pub fn transitions(&self) -> u64 {
        self.end - self.starts.front().copied().unwrap_or(self.end)
    }

    pub fn episodes(&self) -> impl Iterator<Item = &Arc<Episode>> {
        self.episodes.iter().map(|s| &s.episode)
    }

    pub fn episode_count(&self) -> usize {
        self.episodes.len()
    }

    pub fn shapes(&self) -> Option<&Shapes> {
        self.shapes.as_ref()
    }

    pub fn served_version(&self) -> u64 {
        self.served_version
    }

    /// The version being filled in, if any.
    pub fn next_version(&self) -> Option<u64> {
        self.next_version
    }

    /// Stored transitions that cannot be sampled yet (their latents at the served version are
    /// missing).
    pub fn unencoded_transitions(&self) -> u64 {
        self.missing_served
    }

    /// Stored transitions still to be encoded with the next version.
    pub fn reencode_remaining(&self) -> u64 {
        self.missing_next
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
        let served = if e.vae_version == self.served_version {
            Latents::Own
        } else {
            self.missing_served += steps;
            Latents::Missing
        };
        let next = match self.next_version {
            Some(v) if v == e.vae_version => Some(e.observation_latents.clone()),
            Some(_) => {
                self.missing_next += steps;
                None
            }
            None => None,
        };
        self.starts.push_back(self.end);
        self.end += steps;
        self.episodes.push_back(Stored {
            episode: Arc::new(e),
            served,
            next,
        });
        let mut evicted = 0;
        while self.transitions() > self.capacity && self.episodes.len() > 1 {
            if let Some(gone) = self.episodes.pop_front() {
                let steps = gone.episode.steps as u64;
                if matches!(gone.served, Latents::Missing) {
                    self.missing_served -= steps;
                }
                if self.next_version.is_some() && gone.next.is_none() {
                    self.missing_next -= steps;
                }
                evicted += steps;
            }
            self.starts.pop_front();
        }
        Ok(evicted)
    }

    /// The running index of the oldest stored transition; transitions are numbered in arrival order
    /// from the first ever stored, so an index names its transition for as long as it is stored.
    pub fn first_transition(&self) -> u64 {
        self.starts.front().copied().unwrap_or(self.end)
    }

    /// The running index the next stored transition will get.
    pub fn end_transition(&self) -> u64 {
        self.end
    }

    /// The episode and step of stored transition `k` (0-based, oldest first), with the episode's
    /// served latents; `None` while those are missing.
    pub fn locate(&self, k: u64) -> Option<Located<'_>> {
        self.locate_running(self.first_transition() + k)
    }

    /// The next-observation frame of the transition with running index `global`; `None` when it is
    /// not stored (evicted, or not arrived).
    pub fn next_frame(&self, global: u64) -> Option<&[u8]> {
        let (i, t) = self.position(global)?;
        Some(frame_after(&self.episodes[i].episode, t))
    }

    /// The episode index and step of running index `global`, while it is stored.
    fn position(&self, global: u64) -> Option<(usize, usize)> {
        if global < self.first_transition() || global >= self.end {
            return None;
        }
        let i = self.starts.partition_point(|&s| s <= global) - 1;
        Some((i, (global - self.starts[i]) as usize))
    }

    /// [`EpisodeStore::locate`] by running index: `None` also when it is not stored.
    pub fn locate_running(&self, global: u64) -> Option<Located<'_>> {
        let (i, step) = self.position(global)?;
        let stored = &self.episodes[i];
        let latents = match &stored.served {
            Latents::Own => &stored.episode.observation_latents[..],
            Latents::Encoded(l) => &l[..],
            Latents::Missing => return None,
        };
        Some(Located {
            episode: &stored.episode,
            latents,
            step,
        })
    }

    /// The oldest episode whose served latents are missing, then (while a next version is being
    /// filled) the oldest missing its next ones.
    pub fn next_job(&self) -> Option<EncodeJob> {
        let job = |(s, start): (&Stored, &u64), version| EncodeJob {
            start: *start,
            version,
            episode: s.episode.clone(),
        };
        let pairs = || self.episodes.iter().zip(&self.starts);
        if self.missing_served > 0 {
            if let Some(p) = pairs().find(|(s, _)| matches!(s.served, Latents::Missing)) {
                return Some(job(p, self.served_version));
            }
        }
        let next = self.next_version?;
        pairs()
            .find(|(s, _)| s.next.is_none())
            .map(|p| job(p, next))
    }

    /// Stores latents the VAE thread computed for the episode starting at `start` with VAE
    /// `version`; dropped when the episode is gone or the version is neither served nor next.
    pub fn fill(&mut self, start: u64, version: u64, latents: Vec<f32>) {
        let Ok(i) = self.starts.binary_search(&start) else {
            return;
        };
        let stored = &mut self.episodes[i];
        let steps = stored.episode.steps as u64;
        let expected = (steps as usize + 1) * stored.episode.latent_dim as usize;
        if latents.len() != expected {
            return;
        }
        if version == self.served_version && matches!(stored.served, Latents::Missing) {
            stored.served = Latents::Encoded(latents);
            self.missing_served -= steps;
        } else if Some(version) == self.next_version && stored.next.is_none() {
            stored.next = Some(latents);
            self.missing_next -= steps;
        }
    }

    /// Starts filling in VAE `version` (a newer one replaces one being filled).
    pub fn begin_next(&mut self, version: u64) {
        self.next_version = Some(version);
        self.missing_next = 0;
        for s in &mut self.episodes {
            s.next =
                (s.episode.vae_version == version).then(|| s.episode.observation_latents.clone());
            if s.next.is_none() {
                self.missing_next += s.episode.steps as u64;
            }
        }
    }

    /// Serves the next version once every episode has its latents; returns whether it did.
    pub fn try_swap(&mut self) -> bool {
        let Some(version) = self.next_version else {
            return false;
        };
        if self.missing_next > 0 {
            return false;
        }
        for s in &mut self.episodes {
            let latents = s.next.take().unwrap_or_default();
            s.served = if s.episode.vae_version == version {
                Latents::Own
            } else {
                Latents::Encoded(latents)
            };
        }
        self.served_version = version;
        self.next_version = None;
        self.missing_served = 0;
        true
    }

    /// The running index of a transition drawn uniformly; `None` when the store is empty.
    pub fn random_transition(&self, rng: &mut impl rand::Rng) -> Option<u64> {
        let total = self.transitions();
        (total > 0).then(|| self.first_transition() + rng.gen_range(0..total))
    }

    /// `n` next-observation frames of transitions drawn uniformly (the online VAE's training images).
    pub fn random_frames(&self, n: usize, rng: &mut impl rand::Rng) -> Vec<u8> {
        let mut out = Vec::with_capacity(n * IMAGE_BYTES);
        for _ in 0..n {
            let Some(frame) = self.random_transition(rng).and_then(|g| self.next_frame(g)) else {
                break;
            };
            out.extend_from_slice(frame);
        }
        out
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use wsc_proto::messages::ActorId;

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
            vae_version: 0,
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
        for (k, index, step) in [(0, 2, 0), (89, 4, 29), (31, 3, 1)] {
            let at = s.locate(k).unwrap();
            assert_eq!((at.episode.episode_index, at.step), (index, step));
            assert_eq!(at.latents, &at.episode.observation_latents[..]);
        }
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

#[cfg(test)]
mod version_tests {
    use super::tests::episode;
    use super::*;
    use rand::SeedableRng;

    fn encoded(e: &Episode, version: u64) -> Vec<f32> {
        e.observation_latents
            .iter()
            .map(|x| x + 1000.0 * version as f32)
            .collect()
    }

    /// Runs the VAE thread's part by hand: every job encoded as `encoded` says.
    fn work(s: &mut EpisodeStore) -> usize {
        let mut jobs = 0;
        while let Some(job) = s.next_job() {
            let latents = encoded(&job.episode, job.version);
            s.fill(job.start, job.version, latents);
            jobs += 1;
        }
        jobs
    }

    #[test]
    fn a_new_version_is_served_only_when_every_episode_has_it() {
        let mut s = EpisodeStore::new(1000);
        for i in 0..3 {
            s.insert(episode(i, 10)).unwrap();
        }
        s.begin_next(1);
        assert_eq!(s.reencode_remaining(), 30);
        assert!(!s.try_swap());
        // Before the swap every batch still sees version 0 (the episodes' own latents).
        let job = s.next_job().unwrap();
        s.fill(job.start, 1, encoded(&job.episode, 1));
        assert_eq!(s.reencode_remaining(), 20);
        assert_eq!(s.locate(0).unwrap().latents[0], 0.0);
        assert!(!s.try_swap());
        // An episode already encoded by version 1 needs no work for it, but waits for version 0.
        let mut newer = episode(3, 10);
        newer.vae_version = 1;
        newer.observation_latents = encoded(&newer, 1);
        s.insert(newer).unwrap();
        assert_eq!(s.unencoded_transitions(), 10);
        assert!(
            s.locate(35).is_none(),
            "not sampled before it has version-0 latents"
        );
        assert_eq!(work(&mut s), 3, "one version-0 job and two version-1 jobs");
        assert_eq!(s.unencoded_transitions(), 0);
        assert!(s.try_swap());
        assert_eq!((s.served_version(), s.next_version()), (1, None));
        for k in 0..40 {
            let at = s.locate(k).unwrap();
            let want = at.episode.observation_latents[at.step * 3] % 1000.0 + 1000.0;
            assert_eq!(at.latents[at.step * 3], want, "transition {k}");
        }
        // Episodes of the version now old wait to be encoded again.
        s.insert(episode(4, 10)).unwrap();
        assert_eq!(s.unencoded_transitions(), 10);
        assert_eq!(work(&mut s), 1);
        assert_eq!(s.locate(45).unwrap().latents[15], 1005.0);
    }

    #[test]
    fn eviction_and_stale_fills_keep_the_counts_right() {
        let mut s = EpisodeStore::new(25);
        s.insert(episode(0, 10)).unwrap();
        s.insert(episode(1, 10)).unwrap();
        s.begin_next(1);
        let first = s.next_job().unwrap();
        // A third episode evicts the first before its job is filled: the fill is dropped.
        s.insert(episode(2, 10)).unwrap();
        assert_eq!(s.reencode_remaining(), 20);
        s.fill(first.start, 1, encoded(&first.episode, 1));
        assert_eq!(s.reencode_remaining(), 20);
        // Latents of the wrong length or an unknown version change nothing.
        let job = s.next_job().unwrap();
        s.fill(job.start, 1, vec![0.0; 3]);
        s.fill(job.start, 7, encoded(&job.episode, 7));
        assert_eq!(s.reencode_remaining(), 20);
        assert_eq!(work(&mut s), 2);
        assert!(s.try_swap());
        assert_eq!(s.transitions(), 20);
    }

    #[test]
    fn training_frames_are_next_observations() {
        let mut s = EpisodeStore::new(1000);
        s.insert(episode(0, 5)).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let frames = s.random_frames(200, &mut rng);
        assert_eq!(frames.len(), 200 * IMAGE_BYTES);
        // Frame t's bytes are t: the first frame (t = 0) is never a next observation.
        let firsts: Vec<u8> = frames.chunks(IMAGE_BYTES).map(|f| f[0]).collect();
        assert!(firsts.iter().all(|&t| (1..=5).contains(&t)), "{firsts:?}");
        assert!((1..=5).all(|t| firsts.contains(&t)));
    }
}
