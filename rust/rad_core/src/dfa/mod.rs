//! A module for building, minimising, combining, sampling and featurising DFA tasks.
//!
//! # Overview
//! - [`Dfa`]: a total DFA as a dense table; progression ([`Dfa::advance`]), canonical
//!   minimisation ([`Dfa::minimize`]), acceptance and the paper's reward.
//! - [`cdfa`]: conjunctions of DFAs kept as their conjuncts, their batches and samplers.
//! - [`ops`]: Boolean products, bisimilarity without a product, shortest words.
//! - [`sampler`]: Reach, ReachAvoid, RAD, Parity, ReachAvoidRedemption and list samplers.
//! - [`batch`]: padded `u8` batches stepped in place, for environments and encoders.
//! - [`graph`]: node/edge features for the GATv2 encoder, also for conjunctions.
//!
//! # Example: progression and canonical forms
//! ```
//! use rad_core::dfa::Dfa;
//! // Reach token 0, then token 1; other tokens stutter.
//! let d = Dfa::new(2, vec![1, 0, 1, 2, 2, 2], vec![false, false, true], 0).unwrap();
//! let after = d.advance(&[0]).unwrap();
//! assert_eq!(after.n_states(), 2);
//! assert_eq!(after.advance(&[1]).unwrap(), Dfa::trivial(2, true));
//! ```

pub mod batch;
pub mod cdfa;
mod dense;
pub mod graph;
pub mod minimize;
pub mod ops;
pub mod sampler;

pub use dense::{Dfa, MAX_STATES, MAX_TOKENS};
