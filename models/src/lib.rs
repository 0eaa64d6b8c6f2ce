//! `wsc-models`: the torch side of wsc.
//!
//! For now this crate holds the conversion between a `tch` [`VarStore`](tch::nn::VarStore) and the wire
//! type [`Weights`](wsc_proto::messages::Weights), which every network that is broadcast (the SAC policy,
//! the VAE) goes through. The networks themselves (rank-pairing GAN and encoder, beta-VAE, SAC) arrive
//! with the representation-learning and distributed-loop work.
//!
//! ```no_run
//! use tch::{nn, Device};
//! let vs = nn::VarStore::new(Device::Cpu);
//! let _layer = nn::linear(vs.root() / "fc", 4, 2, Default::default());
//! let weights = wsc_models::weights::to_wire(&vs, "policy", 1).unwrap();
//! wsc_models::weights::load_wire(&vs, &weights).unwrap();
//! ```

pub mod weights;
