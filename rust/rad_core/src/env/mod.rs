//! Vectorised environments: the contract every environment family of the crate follows.
//!
//! # Overview
//! Each family — [`letter`] (LetterWorld), [`buttons`] (buttons-and-rooms) and [`bisim`] (the
//! bisimulation game) — is a struct stepping `N` copies in one call and implementing
//! [`VecEnv`]:
//!
//! - **Buffers** ([`buffers`]): `reset` writes an `ObsMut`, `step` a [`StepOut`] of `ObsMut` +
//!   `StepMut` (+ final observations); every family declares its buffers with the same names
//!   (`ObsMut`/`ObsBuffers`, `StepMut`/`StepBuffers`) and writes **every element** of every
//!   buffer it is given, so buffers may start uninitialised. Rows are env-major: env `i` owns row `i`. Nothing is allocated per step.
//! - **Seeding** ([`Seeds`]): env `i`'s stream index is `first_index + i`; a reset with seed `s`
//!   gives it [`rng::stream`](crate::rng::stream)`(s, first_index + i)`, and its later episodes
//!   keep drawing from it. Rollouts therefore depend on the seed, the env's index and the
//!   actions only — not on `N`, on chunking, or on threads.
//! - **Parallelism** ([`driver`]): envs live in chunks of [`driver::CHUNK`]; batches of
//!   [`driver::PAR_MIN_ENVS`] envs or more are stepped on rayon's threads.
//! - **Episodes**: an env must be reset before its first step, and (without autoreset) after
//!   its episode ended; stepping it otherwise is [`Error::ResetNeeded`](crate::Error), with
//!   nothing changed. [`AutoresetMode`] follows Gymnasium 1.x's three modes.
//! - **Step outputs** common to all families: `reward`, `terminated`, `truncated`, `label` (the
//!   token read, −1 for none), `task_changed`, `stepped` (false on a next-step reset),
//!   `success` (the episode ended in this step with its task accepted) and the episode's
//!   `episode_return` / `episode_length` so far (including this step; 0 on a reset step).
//! - **Tasks** ([`task`]): an env's current task is a canonical DFA or a canonical conjunction
//!   of DFAs, progressed by one label per step; the task observation is a copy of its padded
//!   row. The single-agent families step through [`driver::EnvChunk`], generic over the task
//!   layer, so that each kind of task gets its own monomorphised loop.

pub mod buffers;
pub mod buttons;
pub mod driver;
pub mod letter;
pub mod task;

pub use buffers::StepOut;

use crate::error::{Error, Result};
use crate::rng::{self, Rng};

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

/// How a `reset` reseeds the envs it resets.
#[derive(Clone, Copy, Debug)]
pub enum Seeds<'a> {
    /// Keep drawing from each env's generator.
    Keep,
    /// Every reset env `i` gets [`rng::stream`]`(seed, first_index + i)`.
    All(u64),
    /// One entry per env: env `i` gets `stream(s, first_index + i)` for `Some(s)`, or keeps
    /// its generator for `None`.
    PerEnv(&'a [Option<u64>]),
}

impl Seeds<'_> {
    /// Checks a per-env list against `n` envs.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming `seed` for a list of another length.
    pub fn check(&self, n: usize) -> Result<()> {
        match self {
            Seeds::PerEnv(s) => crate::error::check_len("seed", s.len(), n),
            _ => Ok(()),
        }
    }

    /// The user seed env `i` is reset with, if any.
    #[must_use]
    pub fn seed_of(&self, i: usize) -> Option<u64> {
        match self {
            Seeds::Keep => None,
            Seeds::All(s) => Some(*s),
            Seeds::PerEnv(s) => s[i],
        }
    }

    /// The new generator of env `i` (stream index `index`), or `None` to keep its own.
    #[must_use]
    pub fn stream(&self, i: usize, index: u64) -> Option<Rng> {
        self.seed_of(i).map(|s| rng::stream(s, index))
    }
}

/// Where an env is in its episode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Status {
    /// Never reset.
    #[default]
    Fresh,
    /// In an episode.
    Running,
    /// Its last step ended the episode and it has not been reset since.
    Ended,
}

impl Status {
    /// Whether env `env` in this status may be stepped under `mode`.
    ///
    /// # Errors
    /// [`Error::ResetNeeded`] for a fresh env, or an ended one without next-step autoreset.
    pub fn check_step(self, env: usize, mode: AutoresetMode) -> Result<()> {
        match (self, mode) {
            (Status::Fresh, _) => Err(Error::ResetNeeded { env, ended: false }),
            (Status::Ended, AutoresetMode::Disabled | AutoresetMode::SameStep) => {
                Err(Error::ResetNeeded { env, ended: true })
            }
            _ => Ok(()),
        }
    }
}

/// A saved step count checked against the time limit `limit` for env `env` (`what`: "env",
/// "game", "copy"): a running episode is below the limit (it would have been truncated), an
/// ended or fresh one at most at it.
///
/// # Errors
/// [`Error::Invalid`] naming `state`.
pub fn check_elapsed(
    what: &str,
    env: usize,
    status: Status,
    elapsed: i64,
    limit: u32,
) -> Result<u32> {
    let ok = u32::try_from(elapsed).ok().filter(|&t| match status {
        Status::Running => t < limit,
        Status::Fresh | Status::Ended => t <= limit,
    });
    ok.ok_or_else(|| {
        let (kind, top) = match status {
            Status::Running => ("running", u64::from(limit).saturating_sub(1)),
            Status::Fresh => ("fresh", u64::from(limit)),
            Status::Ended => ("ended", u64::from(limit)),
        };
        Error::invalid(
            "state",
            format!(
                "{what} {env}: elapsed {elapsed} is out of range for a {kind} episode \
                 (0..={top} under the time limit of {limit} steps)"
            ),
        )
    })
}

/// A time limit of this many steps means none: a step counter saturates there (after more than
/// four billion steps), so the limit is never reached in practice.
pub const NO_TIME_LIMIT: u32 = u32::MAX;

/// The largest number of envs of one vector env. Memory grows linearly with it (about 1 kB of
/// state per LetterWorld env, more with several agents), so this keeps a mistyped size from
/// exhausting memory.
pub const MAX_ENVS: usize = 1 << 20;

/// Checks `num_envs` against `1..=MAX_ENVS`, and that stream indices `first_index + i` fit.
///
/// # Errors
/// [`Error::Invalid`] naming `num_envs` or `first_index`.
pub fn check_num_envs(num_envs: usize, first_index: u64) -> Result<()> {
    if !(1..=MAX_ENVS).contains(&num_envs) {
        return Err(Error::invalid(
            "num_envs",
            format!("must be in 1..={MAX_ENVS}, got {num_envs}"),
        ));
    }
    if first_index.checked_add(num_envs as u64).is_none() {
        return Err(Error::invalid(
            "first_index",
            format!("first_index + num_envs must fit in 64 bits, got first_index = {first_index}"),
        ));
    }
    Ok(())
}

/// Checks a reset mask: one entry per env, and no never-reset env left out (its row would show
/// no episode); `status(i)` is env `i`'s status.
///
/// # Errors
/// [`Error::Invalid`] naming `reset_mask`.
pub fn check_mask(mask: Option<&[bool]>, n: usize, status: impl Fn(usize) -> Status) -> Result<()> {
    let Some(m) = mask else {
        return Ok(());
    };
    crate::error::check_len("reset_mask", m.len(), n)?;
    match (0..n).find(|&i| !m[i] && status(i) == Status::Fresh) {
        None => Ok(()),
        Some(i) => Err(Error::invalid(
            "reset_mask",
            format!("env {i} has never been reset; the first reset must include every env"),
        )),
    }
}

/// Checks that `actions` has one entry per env (`agents: None`) or one per env and agent
/// (`Some(A)`), each in `0..n_actions`; `what` names the actions in the message.
///
/// # Errors
/// [`Error::Invalid`] naming `actions`.
pub fn check_actions(
    actions: &[i64],
    n: usize,
    agents: Option<usize>,
    n_actions: usize,
    what: &str,
) -> Result<()> {
    let per_env = agents.unwrap_or(1);
    crate::error::check_len("actions", actions.len(), n * per_env)?;
    match actions
        .iter()
        .position(|&a| !(0..n_actions as i64).contains(&a))
    {
        None => Ok(()),
        Some(k) => {
            let at = match agents {
                None => format!("env {k}"),
                Some(a) => format!("env {}, agent {}", k / a, k % a),
            };
            Err(Error::invalid(
                "actions",
                format!(
                    "action {} of {at} is outside 0..{n_actions} ({what})",
                    actions[k]
                ),
            ))
        }
    }
}

impl Status {
    /// The status as one byte (saved states).
    #[must_use]
    pub fn code(self) -> u8 {
        match self {
            Status::Fresh => 0,
            Status::Running => 1,
            Status::Ended => 2,
        }
    }

    /// The status of a saved byte.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming `state` for a byte other than 0, 1 or 2.
    pub fn from_code(code: u8) -> Result<Self> {
        match code {
            0 => Ok(Status::Fresh),
            1 => Ok(Status::Running),
            2 => Ok(Status::Ended),
            _ => Err(Error::invalid(
                "state",
                format!("status {code} is not 0 (fresh), 1 (running) or 2 (ended)"),
            )),
        }
    }
}

/// Bytes of a saved generator (its whole state).
pub const RNG_BYTES: usize = 32;

/// Writes `rng`'s state into `out` (`RNG_BYTES` bytes).
pub(crate) fn save_rng(rng: &Rng, out: &mut [u8]) {
    out.copy_from_slice(&rng.state());
}

/// The generator whose state `bytes` holds (`RNG_BYTES` bytes; all zeros, which no generator
/// reaches, maps to the generator of seed 0).
pub(crate) fn load_rng(bytes: &[u8]) -> Rng {
    use rand::SeedableRng;
    let mut seed = [0u8; RNG_BYTES];
    seed.copy_from_slice(bytes);
    Rng::from_seed(seed)
}

/// Row `b` of saved task buffers as a valid canonical DFA; `what` names it in errors.
///
/// # Errors
/// [`Error::Invalid`] naming `state` for a malformed or non-canonical row.
pub(crate) fn load_row(
    shape: crate::dfa::batch::Shape,
    transitions: &[u8],
    accepting: &[bool],
    n_states: &[i64],
    b: usize,
    what: &str,
) -> Result<crate::dfa::Dfa> {
    let d = crate::dfa::batch::get(shape, transitions, accepting, n_states, b)
        .map_err(|e| Error::invalid("state", format!("{what}: {e}")))?;
    if !d.is_canonical() {
        return Err(Error::invalid(
            "state",
            format!("{what} is not in canonical form"),
        ));
    }
    Ok(d)
}

/// `N` copies of an environment stepped in one call: the contract of the [module](self).
pub trait VecEnv {
    /// Per-env buffer sizes.
    type Dims: Copy + Send + Sync;
    /// Borrowed observation buffers.
    type Obs<'a>: buffers::Rows<'a, Dims = Self::Dims>;
    /// Borrowed step-output buffers.
    type Step<'a>: buffers::Rows<'a, Dims = Self::Dims>;
    /// Borrowed buffers of the envs' state: everything later steps depend on (the generators
    /// included), so that a saved and loaded batch continues bit-identically.
    type State<'a>: buffers::Rows<'a, Dims = Self::Dims>;

    /// Number of envs `N`.
    fn num_envs(&self) -> usize;

    /// Per-env buffer sizes.
    fn dims(&self) -> Self::Dims;

    /// The shape of one env's actions (`[]` for one action, `[A]` for one per agent).
    fn action_shape(&self) -> Vec<usize>;

    /// Resets the envs selected by `mask` (all if `None`), reseeding them per `seeds`, and
    /// writes **every** env's current observation into `out` (envs not reset show their
    /// current state).
    ///
    /// # Errors
    /// [`Error::Invalid`] for a buffer, mask or seed list of the wrong length, or a mask that
    /// leaves a never-reset env out; nothing changes then.
    fn reset(&mut self, mask: Option<&[bool]>, seeds: Seeds<'_>, out: Self::Obs<'_>) -> Result<()>;

    /// Steps every env with its actions under `mode` and writes every output.
    ///
    /// # Errors
    /// [`Error::Invalid`] for an invalid action or a buffer of the wrong length, and
    /// [`Error::ResetNeeded`] for an env that must be reset first; nothing changes then.
    fn step(
        &mut self,
        actions: &[i64],
        mode: AutoresetMode,
        out: StepOut<Self::Obs<'_>, Self::Step<'_>>,
    ) -> Result<()>;

    /// Writes every env's state into `out`.
    ///
    /// # Errors
    /// [`Error::Invalid`] for a buffer of the wrong length.
    fn save(&self, out: Self::State<'_>) -> Result<()>;

    /// Sets every env's state from `state` (as [`save`](VecEnv::save) wrote it), after checking
    /// all of it: a malformed state is refused with nothing changed.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming `state` (or the buffer) for a malformed state.
    fn load(&mut self, state: Self::State<'_>) -> Result<()>;
}

pub mod bisim;
pub mod bound;
