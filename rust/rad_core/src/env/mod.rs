//! Vectorised environments: the conventions every environment of the crate follows.
//!
//! # Overview
//! Each environment family (letterworld, buttons-and-rooms, the bisimulation game) has a
//! `VecEnv`-style struct stepping `N` copies in one call. They share these rules:
//!
//! - **Buffers.** `step`/`reset` write into caller-owned slices whose shapes come from the env's
//!   observation spec; nothing is allocated per step. Rows are env-major: env `i` owns the `i`-th
//!   row of every buffer.
//! - **Seeding.** `reset` with a seed gives env `i` the generator
//!   [`rng::stream`](crate::rng::stream)`(seed, i)`; later episodes of env `i` keep drawing from
//!   it. Rollouts therefore depend on `(seed, i)` only — not on `N`, on chunking, or on threads.
//! - **Autoreset.** [`AutoresetMode`] follows Gymnasium 1.x's three modes.
//! - **Tasks.** Current DFA tasks live in a [`DfaBatch`](crate::dfa::batch::DfaBatch) in canonical
//!   form and are progressed by one label per step; the task observation is a copy of the row.

/// When a vector env resets an env whose episode ended (Gymnasium's `AutoresetMode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AutoresetMode {
    /// The step after the one that ended the episode resets that env (ignoring its action) and
    /// returns the first observation of the new episode with reward 0.
    NextStep,
    /// The step that ends the episode also resets; the observation returned is the new
    /// episode's first, and the final observation goes to the info dict.
    SameStep,
    /// Never reset automatically; the caller resets ended envs with a mask.
    Disabled,
}

impl AutoresetMode {
    /// Parses Gymnasium's names (`"next_step"`, `"same_step"`, `"disabled"`).
    ///
    /// # Errors
    /// [`Error::Invalid`](crate::Error::Invalid) for another name.
    pub fn from_name(name: &str) -> crate::Result<Self> {
        match name {
            "next_step" | "NextStep" => Ok(Self::NextStep),
            "same_step" | "SameStep" => Ok(Self::SameStep),
            "disabled" | "Disabled" => Ok(Self::Disabled),
            _ => Err(crate::Error::invalid(
                "autoreset_mode",
                format!("expected 'next_step', 'same_step' or 'disabled', got {name:?}"),
            )),
        }
    }
}

pub mod bisim;
