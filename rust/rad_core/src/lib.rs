//! The core of `rad_envs`, written in Rust: a DFA engine for automata-conditioned RL.
//!
//! Nothing here knows about Python; the binding crate `rad_py` wraps it for `rad_envs._core`.
//!
//! 1. [`dfa`]: DFAs, canonical minimisation, progression, products, samplers, batches, graphs.
//! 2. [`rng`]: the seeding rule every random stream follows.
//! 3. [`error`]: the error type every fallible function returns.
//! 4. [`grid`]: layouts, actions and movement rules of the buttons-and-rooms grid worlds.
//! 5. [`env`](mod@env): vectorised environments ([`env::buttons`]: buttons-and-rooms, ACC-MARL).

pub mod dfa;
pub mod env;
pub mod error;
pub mod grid;
pub mod rng;

pub use error::{Error, Result};
