//! `wsc-learner`: the SAC learner of the distributed WSC loop.
//!
//! * [`service`]: the learner service itself ([`service::serve`]), which `wsc-learner` calls.
//! * [`config`]: the typed `[learner]` configuration (SAC itself is `[sac]`, shared with the actors) and
//!   the options of one learner process.
//! * [`prefetch`]: a thread that keeps batches coming from the replay server while updates run.
//! * [`batch`]: wire batches to tensors.
//! * [`checkpoint`]: networks, optimisers, temperature and counters on disk, and resume.
//! * [`threads`]: how many intra-op threads the updates get, chosen by timing them.
//! * [`progress`]: `metrics.jsonl`, aggregating the actors' evaluation episodes.

pub mod batch;
pub mod checkpoint;
pub mod config;
pub mod prefetch;
pub mod progress;
pub mod service;
pub mod threads;
