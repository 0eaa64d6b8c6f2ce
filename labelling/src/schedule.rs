//! Which question each person sees next.
//!
//! Pairs come from a seeded sequence in which every image appears once per round (a fresh random
//! permutation taken two at a time, no unordered pair twice), so every image appears about equally
//! often, whoever labels. Each pair is asked about every factor in turn, one question at a time. A pair
//! belongs to the first person who is shown it; every `share_every`-th pair is shown to everyone, so
//! the page can report how often people agree.

use std::collections::{BTreeMap, HashMap, HashSet};

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::answer::Answer;
use crate::journal::AnswerRecord;

/// One question: is factor `factor` larger in the left or the right image of pair `pair_index`?
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Question {
    pub pair_index: u64,
    /// Image indices (left, right).
    pub pair: [usize; 2],
    pub factor: usize,
}

/// The deterministic pair sequence.
#[derive(Debug)]
struct PairSequence {
    images: usize,
    rng: ChaCha8Rng,
    pairs: Vec<[usize; 2]>,
    seen: HashSet<(usize, usize)>,
    round: Vec<usize>,
    /// Appearances per image so far.
    shown: Vec<u64>,
}

impl PairSequence {
    fn new(images: usize, seed: u64) -> Self {
        Self {
            images,
            rng: ChaCha8Rng::seed_from_u64(seed),
            pairs: Vec::new(),
            seen: HashSet::new(),
            round: Vec::new(),
            shown: vec![0; images],
        }
    }

    fn max_pairs(&self) -> u64 {
        let m = self.images as u64;
        m * (m - 1) / 2
    }

    /// Pair `index`, generating up to it; `None` once every unordered pair has been used.
    fn get(&mut self, index: u64) -> Option<[usize; 2]> {
        while self.pairs.len() as u64 <= index {
            if self.pairs.len() as u64 >= self.max_pairs() {
                return None;
            }
            let next = self.draw();
            self.pairs.push(next);
        }
        Some(self.pairs[index as usize])
    }

    fn draw(&mut self) -> [usize; 2] {
        loop {
            if self.round.len() < 2 {
                // An image left over from the last round is the first of the next.
                let leftover = self.round.pop();
                let mut fresh: Vec<usize> =
                    (0..self.images).filter(|&i| Some(i) != leftover).collect();
                fresh.shuffle(&mut self.rng);
                self.round = fresh;
                self.round.extend(leftover);
            }
            let a = self.round.pop().expect("a round holds at least two images");
            let unused = |seen: &HashSet<(usize, usize)>, b: usize| {
                b != a && !seen.contains(&(a.min(b), a.max(b)))
            };
            // The partner nearest the top of this round that has not met `a`; failing that (late in
            // a small set), the least-shown image that has not.
            let partner = match self.round.iter().rposition(|&b| unused(&self.seen, b)) {
                Some(at) => Some(self.round.remove(at)),
                None => (0..self.images)
                    .filter(|&b| unused(&self.seen, b))
                    .min_by_key(|&b| self.shown[b]),
            };
            if let Some(b) = partner {
                self.seen.insert((a.min(b), a.max(b)));
                self.shown[a] += 1;
                self.shown[b] += 1;
                return [a, b];
            }
            // `a` has met every other image; max_pairs guarantees another image has not.
        }
    }
}

/// Agreement between people on the questions they both answered with an order (Left or Right).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Agreement {
    /// Comparisons of two people's ordered answers to the same question.
    pub compared: u64,
    pub agreed: u64,
}

impl Agreement {
    pub fn fraction(&self) -> Option<f64> {
        (self.compared > 0).then(|| self.agreed as f64 / self.compared as f64)
    }
}

#[derive(Debug)]
pub struct Schedule {
    factors: usize,
    share_every: u64,
    sequence: PairSequence,
    owner: HashMap<u64, String>,
    /// Standing answers: (pair index, factor) -> labeller -> answer.
    answers: BTreeMap<(u64, usize), BTreeMap<String, Answer>>,
    /// Per labeller, the first pair index that may still hold a question for them.
    cursor: HashMap<String, u64>,
}

impl Schedule {
    pub fn new(images: usize, factors: usize, seed: u64, share_every: u64) -> Self {
        assert!(images >= 2 && factors >= 1 && share_every >= 1);
        Self {
            factors,
            share_every,
            sequence: PairSequence::new(images, seed),
            owner: HashMap::new(),
            answers: BTreeMap::new(),
            cursor: HashMap::new(),
        }
    }

    /// Whether pair `index` is shown to everyone.
    pub fn is_shared(&self, index: u64) -> bool {
        index.is_multiple_of(self.share_every)
    }

    /// The images of pair `index`, as the sequence makes them.
    pub fn pair(&mut self, index: u64) -> Option<[usize; 2]> {
        self.sequence.get(index)
    }

    /// The next question for `labeller`; `None` when every pair has been used.
    pub fn next_question(&mut self, labeller: &str) -> Option<Question> {
        let mut index = self.cursor.get(labeller).copied().unwrap_or(0);
        loop {
            let pair = self.sequence.get(index)?;
            let mine = match self.owner.get(&index) {
                None => true,
                Some(owner) => owner == labeller || self.is_shared(index),
            };
            if mine {
                let open = (0..self.factors).find(|&k| {
                    !self
                        .answers
                        .get(&(index, k))
                        .is_some_and(|by| by.contains_key(labeller))
                });
                if let Some(factor) = open {
                    self.owner.entry(index).or_insert_with(|| labeller.into());
                    self.cursor.insert(labeller.into(), index);
                    return Some(Question {
                        pair_index: index,
                        pair,
                        factor,
                    });
                }
            }
            index += 1;
        }
    }

    /// Checks `record` against the sequence (a journal from another dataset or seed would not match)
    /// and stores it.
    pub fn apply(&mut self, record: &AnswerRecord) -> Result<(), String> {
        match self.sequence.get(record.pair_index) {
            Some(pair) if pair == record.pair && record.factor < self.factors => {}
            _ => {
                return Err(format!(
                    "answer {} is for pair {} = {:?}, factor {}, which this dataset's schedule does not have",
                    record.id, record.pair_index, record.pair, record.factor
                ))
            }
        }
        self.owner
            .entry(record.pair_index)
            .or_insert_with(|| record.labeller.clone());
        self.answers
            .entry((record.pair_index, record.factor))
            .or_default()
            .insert(record.labeller.clone(), record.answer);
        Ok(())
    }

    /// Removes a retracted answer; its question is asked again next.
    pub fn retract(&mut self, record: &AnswerRecord) {
        if let Some(by) = self.answers.get_mut(&(record.pair_index, record.factor)) {
            by.remove(&record.labeller);
        }
        let cursor = self.cursor.entry(record.labeller.clone()).or_insert(0);
        *cursor = (*cursor).min(record.pair_index);
    }

    /// Standing answers, all people together.
    pub fn answered(&self) -> u64 {
        self.answers.values().map(|by| by.len() as u64).sum()
    }

    pub fn answered_by(&self, labeller: &str) -> u64 {
        self.answers
            .values()
            .filter(|by| by.contains_key(labeller))
            .count() as u64
    }

    /// Per factor: standing answers of each kind, in [`Answer::ALL`] order.
    pub fn counts_per_factor(&self) -> Vec<[u64; 4]> {
        let mut counts = vec![[0u64; 4]; self.factors];
        for ((_, k), by) in &self.answers {
            for a in by.values() {
                counts[*k][a.code() as usize] += 1;
            }
        }
        counts
    }

    /// Agreement over all pairs of people on shared questions, and for `labeller` with everyone else.
    pub fn agreement(&self, labeller: &str) -> (Agreement, Agreement) {
        let (mut all, mut mine) = (Agreement::default(), Agreement::default());
        for by in self.answers.values() {
            let ordered: Vec<(&String, Answer)> = by
                .iter()
                .filter(|(_, a)| a.rank_label().is_some())
                .map(|(l, &a)| (l, a))
                .collect();
            for (i, (la, a)) in ordered.iter().enumerate() {
                for (lb, b) in &ordered[i + 1..] {
                    let agreed = u64::from(a == b);
                    all.compared += 1;
                    all.agreed += agreed;
                    if la.as_str() == labeller || lb.as_str() == labeller {
                        mine.compared += 1;
                        mine.agreed += agreed;
                    }
                }
            }
        }
        (all, mine)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(id: u64, who: &str, q: Question, answer: Answer) -> AnswerRecord {
        AnswerRecord {
            id,
            labeller: who.into(),
            pair_index: q.pair_index,
            pair: q.pair,
            factor: q.factor,
            answer,
            at_ms: 0,
        }
    }

    #[test]
    fn every_image_appears_about_equally_and_no_pair_repeats() {
        let mut s = PairSequence::new(30, 4);
        let mut count = vec![0usize; 30];
        let mut seen = HashSet::new();
        for i in 0..300 {
            let [a, b] = s.get(i).unwrap();
            assert_ne!(a, b);
            assert!(seen.insert((a.min(b), a.max(b))), "pair {a},{b} repeated");
            count[a] += 1;
            count[b] += 1;
        }
        // 300 pairs over 30 images: 20 appearances each, one round at a time.
        let (lo, hi) = (count.iter().min().unwrap(), count.iter().max().unwrap());
        assert!(*lo >= 19 && *hi <= 21, "appearances {lo}..{hi}");
        // A small set runs out of pairs after all of them, each used once.
        let mut small = PairSequence::new(4, 0);
        let all: HashSet<_> = (0..6)
            .map(|i| {
                let [a, b] = small.get(i).unwrap();
                (a.min(b), a.max(b))
            })
            .collect();
        assert_eq!(all.len(), 6);
        assert_eq!(small.get(6), None);
    }

    #[test]
    fn people_split_the_pairs_share_some_and_undo_asks_again() {
        let mut s = Schedule::new(20, 2, 1, 3);
        let mut id = 0;
        let mut answer = |s: &mut Schedule, who: &str, a: Answer| {
            let q = s.next_question(who).unwrap();
            let r = record(id, who, q, a);
            id += 1;
            s.apply(&r).unwrap();
            r
        };
        // Ann answers both factors of pair 0 (shared) and pair 1.
        for _ in 0..4 {
            answer(&mut s, "ann", Answer::Left);
        }
        // Bob is shown the shared pair 0, then skips Ann's pair 1 and takes pair 2.
        let q = s.next_question("bob").unwrap();
        assert_eq!((q.pair_index, q.factor), (0, 0));
        answer(&mut s, "bob", Answer::Left);
        answer(&mut s, "bob", Answer::Right);
        assert_eq!(s.next_question("bob").unwrap().pair_index, 2);
        let (all, bob) = s.agreement("bob");
        assert_eq!((all.compared, all.agreed), (2, 1));
        assert_eq!(bob, all);
        // Undo puts the retracted question first again.
        let last = answer(&mut s, "bob", Answer::Same);
        s.retract(&last);
        let again = s.next_question("bob").unwrap();
        assert_eq!(
            (again.pair_index, again.factor),
            (last.pair_index, last.factor)
        );
        assert_eq!(s.answered_by("bob"), 2);
        // Factor 0: Ann on pairs 0 and 1, Bob on pair 0, all Left; Bob's Same was retracted.
        assert_eq!(s.counts_per_factor()[0], [3, 0, 0, 0]);
    }

    #[test]
    fn a_record_that_does_not_match_the_sequence_is_refused() {
        let mut s = Schedule::new(10, 1, 0, 10);
        let q = s.next_question("ann").unwrap();
        let mut r = record(0, "ann", q, Answer::Left);
        r.pair = [r.pair[1], r.pair[0]];
        assert!(s.apply(&r).is_err());
    }
}
