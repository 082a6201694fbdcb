//! The core of `rad_envs`, written in Rust: a DFA engine for automata-conditioned RL.
//!
//! Nothing here knows about Python; the binding crate `rad_py` wraps it for `rad_envs._core`.
//!
//! 1. [`dfa`]: DFAs, canonical minimisation, progression, products, samplers, batches, graphs.
//! 2. [`encoder`]: the RAD encoder (the GATv2 DFA encoder): inference and the gradient of its
//!    message-passing rounds, on batches of DFAs.
//! 3. [`rng`]: the seeding rule every random stream follows.
//! 4. [`error`]: the error type every fallible function returns; [`mem`]: checked sizes and
//!    fallible allocation for buffers sized by a caller.
//! 5. [`grid`]: layouts, actions and movement rules of the buttons-and-rooms grid worlds.
//! 6. [`env`](mod@env): vectorised environments (letterworld, buttons-and-rooms, the bisimulation
//!    game).

pub mod dfa;
pub mod encoder;
pub mod env;
pub mod error;
pub mod grid;
pub mod mem;
pub mod rng;

pub use error::{Error, Result};
