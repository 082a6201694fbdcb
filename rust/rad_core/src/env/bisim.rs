//! The automata bisimulation game (paper §3.2): `N` games stepped in one call.
//!
//! # Overview
//! A game state is a pair of canonical DFAs `(A, A′)` that are not bisimilar. The action is a
//! token `σ`; both DFAs progress (`A/σ`, `A′/σ`) and the reward is `r(A/σ) − r(A′/σ)`, with
//! `r = +1` for A⊤, `−1` for A⊥ (ternary) or `0` (binary), `0` otherwise. The episode is
//! *terminated* once either side's reward is nonzero and *truncated* after
//! `max_episode_steps` steps. This follows the authors' JAX `DFABisimEnv` (dfa-gym), whose
//! `done` is the union of the two.
//!
//! - [`PairSource`]: where pairs come from: any [`Sampler`] (both sides drawn independently,
//!   redrawn together while bisimilar) or an explicit list of non-bisimilar pairs.
//! - [`BisimVec`]: `N` games, a [`VecEnv`]: `reset` is a masked reset, `step` steps every game
//!   under an [`AutoresetMode`] — with [`AutoresetMode::Disabled`] it is the plain
//!   step-without-autoreset on which torchrl's `_reset` protocol is built.
//! - [`ObsMut`] / [`StepMut`]: the caller-owned output buffers (the contract of
//!   [`crate::env`]). An observation is two padded canonical DFAs (`left_*`, `right_*`), each
//!   in the layout of [`DfaBatch`]. In the step outputs, `label` is the token played and
//!   `task_changed` whether either DFA changed. Nothing is allocated per step; new pairs are
//!   drawn into the sampler's scratch buffers.
//!
//! # Seeding
//! Env `i` draws its pairs from its own generator, [`rng::stream`]`(seed, first_index + i)`
//! after a reset with `seed`; later episodes keep drawing from it (see [`crate::env`]).
//!
//! # Example: one game, played by hand
//! ```
//! use rad_core::dfa::Dfa;
//! use rad_core::env::bisim::{BisimConfig, BisimVec, Buffers, PairSource};
//! use rad_core::env::{AutoresetMode, Seeds, VecEnv};
//! // Left accepts after token 0; right accepts after token 1.
//! let l = Dfa::new(2, vec![1, 0, 1, 1], vec![false, true], 0).unwrap();
//! let r = Dfa::new(2, vec![0, 1, 1, 1], vec![false, true], 0).unwrap();
//! let source = PairSource::pairs(&[(l, r)]).unwrap();
//! let mut env = BisimVec::new(source, BisimConfig::default(), 1, 0).unwrap();
//! let mut buf = Buffers::new(1, &env.dims());
//! env.reset(None, Seeds::All(0), buf.obs.view()).unwrap();
//! env.step(&[0], AutoresetMode::Disabled, buf.out()).unwrap();
//! assert_eq!(buf.step.reward, [1.0]); // the left DFA accepts, the right does not yet
//! assert_eq!(buf.step.terminated, [true]);
//! ```

use rand::RngExt;

use super::buffers::Rows;
use super::driver::{Chunked, CHUNK};
use super::{
    check_actions, check_elapsed, check_mask, check_num_envs, load_rng, load_task, save_rng,
    AutoresetMode, Seeds, Status, StepOut, VecEnv, RNG_BYTES,
};
use crate::dfa::batch::{check_fits, DfaBatch, RowScratch, Shape};
use crate::dfa::sampler::{SampleScratch, Sampler};
use crate::dfa::Dfa;
use crate::error::{Error, Result};
use crate::rng::{self, Rng};

/// The episode length of the JAX `DFABisimEnv` (`max_steps_in_episode`).
pub const DEFAULT_MAX_EPISODE_STEPS: u32 = 100;
/// A draw gives up after this many bisimilar pairs in a row (a sampler that almost never
/// produces two different DFAs; [`PairSource::sampler`] already refuses one that never does).
const MAX_REDRAWS: u32 = 1 << 16;
/// Samples drawn at construction to check that a sampler can produce two different DFAs.
const PROBE_SAMPLES: u64 = 256;

/// Where the pairs of new episodes come from.
#[derive(Clone, Debug)]
pub enum PairSource {
    /// Both DFAs are drawn independently from one sampler; bisimilar pairs are redrawn.
    Sampler(Sampler),
    /// A uniform draw from a fixed list of non-bisimilar pairs (stored canonical).
    Pairs(Vec<(Dfa, Dfa)>),
}

impl PairSource {
    /// Pairs drawn from `sampler`, redrawn while bisimilar (as the JAX `DFABisimEnv` does).
    ///
    /// # Errors
    /// [`Error::Invalid`] from [`Sampler::validate`], or naming `sampler` if a probe of the
    /// sampler draws only one DFA up to bisimulation (for instance a list of one DFA), since no
    /// pair could ever be drawn.
    pub fn sampler(sampler: Sampler) -> Result<Self> {
        sampler.validate()?;
        let mut scratch = SampleScratch::default();
        let first = sampler.sample(&mut rng::stream(0x5EED, 0), &mut scratch);
        let differs = (1..PROBE_SAMPLES)
            .any(|j| sampler.sample(&mut rng::stream(0x5EED, j), &mut scratch) != first);
        if !differs {
            return Err(Error::invalid(
                "sampler",
                format!(
                    "drew the same DFA (up to bisimulation) {PROBE_SAMPLES} times; the \
                     bisimulation game needs a sampler that produces DFAs that differ"
                ),
            ));
        }
        Ok(PairSource::Sampler(sampler))
    }

    /// A uniform draw from `pairs`, each canonicalised.
    ///
    /// # Errors
    /// [`Error::Invalid`] (`pairs`) if the list is empty, mixes alphabets, or holds a pair of
    /// bisimilar DFAs.
    pub fn pairs(pairs: &[(Dfa, Dfa)]) -> Result<Self> {
        let k = pairs
            .first()
            .ok_or_else(|| Error::invalid("pairs", "the list is empty"))?
            .0
            .n_tokens();
        let mut out = Vec::with_capacity(pairs.len());
        for (i, (l, r)) in pairs.iter().enumerate() {
            if l.n_tokens() != k || r.n_tokens() != k {
                return Err(Error::invalid(
                    "pairs",
                    format!(
                        "pair {i} has DFAs over {} and {} tokens, pair 0 over {k}",
                        l.n_tokens(),
                        r.n_tokens()
                    ),
                ));
            }
            let (l, r) = (l.minimize(), r.minimize());
            if l == r {
                return Err(Error::invalid(
                    "pairs",
                    format!("pair {i} is bisimilar; the game needs DFAs that differ"),
                ));
            }
            out.push((l, r));
        }
        Ok(PairSource::Pairs(out))
    }

    /// Size of the shared alphabet.
    #[must_use]
    pub fn n_tokens(&self) -> usize {
        match self {
            PairSource::Sampler(s) => s.n_tokens(),
            PairSource::Pairs(p) => p[0].0.n_tokens(),
        }
    }

    /// The largest number of states a drawn DFA can have.
    #[must_use]
    pub fn max_states(&self) -> usize {
        match self {
            PairSource::Sampler(s) => s.max_states(),
            PairSource::Pairs(p) => p
                .iter()
                .map(|(l, r)| l.n_states().max(r.n_states()))
                .max()
                .unwrap_or(1),
        }
    }
}

/// Options of [`BisimVec::new`]; [`Default`] is the JAX `DFABisimEnv`'s: ternary reward, 100
/// steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BisimConfig {
    /// State capacity `S` of the observation; `None`: the source's largest DFA.
    pub max_states: Option<usize>,
    /// Binary reward (rejection gives 0 and does not end the episode) instead of ternary.
    pub binary_reward: bool,
    /// Episodes are truncated after this many steps.
    pub max_episode_steps: u32,
}

impl Default for BisimConfig {
    fn default() -> Self {
        Self {
            max_states: None,
            binary_reward: false,
            max_episode_steps: DEFAULT_MAX_EPISODE_STEPS,
        }
    }
}

/// Buffer sizes per env.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// State capacity `S` of each observed DFA.
    pub max_states: usize,
    /// Alphabet size `K` (the number of actions).
    pub n_tokens: usize,
}

crate::buffers! {
    /// The observation buffers of `N` games: both DFAs, padded and canonical.
    ObsMut / ObsBuffers (d: Dims) {
        /// `[N, S, K]` transitions of the left DFA `A`.
        left_transitions: u8 = [d.max_states, d.n_tokens],
        /// `[N, S]` acceptance of `A`.
        left_accepting: bool = [d.max_states],
        /// `[N]` state count of `A`.
        left_n_states: i64 = [],
        /// `[N, S, K]` transitions of the right DFA `A′`.
        right_transitions: u8 = [d.max_states, d.n_tokens],
        /// `[N, S]` acceptance of `A′`.
        right_accepting: bool = [d.max_states],
        /// `[N]` state count of `A′`.
        right_n_states: i64 = [],
    }
}

crate::buffers! {
    /// The other outputs of one step of `N` games (the contract of [`crate::env`]).
    StepMut / StepBuffers (d: Dims) {
        /// `[N]` rewards `r(A/σ) − r(A′/σ)` (0 on a next-step reset).
        reward: f32 = [],
        /// `[N]` whether either side's reward was nonzero.
        terminated: bool = [],
        /// `[N]` whether the episode reached `max_episode_steps`.
        truncated: bool = [],
        /// `[N]` the token played, −1 on a reset row.
        label: i64 = [],
        /// `[N]` whether either DFA changed.
        task_changed: bool = [],
        /// `[N]` false where the env was reset instead of stepped.
        stepped: bool = [],
        /// `[N]` whether the episode ended in this step with a positive reward.
        success: bool = [],
        /// `[N]` the episode's return so far, this step included.
        episode_return: f32 = [],
        /// `[N]` the episode's length so far, this step included.
        episode_length: i64 = [],
    }
}

crate::buffers! {
    /// The state of `N` games (see [`VecEnv::save`]).
    StateMut / StateBuffers (d: Dims) {
        /// `[N, 32]` each game's generator.
        rng: u8 = [RNG_BYTES],
        /// `[N]` [`Status::code`].
        status: u8 = [],
        /// `[N]` steps taken in the episode.
        elapsed: i64 = [],
        /// `[N]` the episode's return so far.
        episode_return: i64 = [],
        /// `[N, S, K]` the left DFA.
        left_transitions: u8 = [d.max_states, d.n_tokens],
        /// `[N, S]` its acceptance.
        left_accepting: bool = [d.max_states],
        /// `[N]` its state count.
        left_n_states: i64 = [],
        /// `[N, S, K]` the right DFA.
        right_transitions: u8 = [d.max_states, d.n_tokens],
        /// `[N, S]` its acceptance.
        right_accepting: bool = [d.max_states],
        /// `[N]` its state count.
        right_n_states: i64 = [],
    }
}

/// Everything a step of [`BisimVec`] writes.
pub type Out<'a> = StepOut<ObsMut<'a>, StepMut<'a>>;

/// Owned buffers for every output (final observations included), for tests and benchmarks.
#[derive(Clone, Debug, PartialEq)]
pub struct Buffers {
    /// The observation.
    pub obs: ObsBuffers,
    /// The step outputs.
    pub step: StepBuffers,
    /// The final observations of same-step autoreset.
    pub final_obs: ObsBuffers,
}

impl Buffers {
    /// Zeroed buffers for `n` games.
    #[must_use]
    pub fn new(n: usize, d: &Dims) -> Self {
        Self {
            obs: ObsBuffers::new(n, d),
            step: StepBuffers::new(n, d),
            final_obs: ObsBuffers::new(n, d),
        }
    }

    /// Every output, for a step.
    pub fn out(&mut self) -> Out<'_> {
        StepOut {
            obs: self.obs.view(),
            step: self.step.view(),
            final_obs: Some(self.final_obs.view()),
        }
    }
}

impl ObsMut<'_> {
    /// Writes game `j` of `chunk` into row `j`.
    fn write(&mut self, j: usize, chunk: &Chunk, d: &Dims) {
        let (s, k) = (d.max_states, d.n_tokens);
        chunk.left.copy_row(
            j,
            &mut self.left_transitions[j * s * k..(j + 1) * s * k],
            &mut self.left_accepting[j * s..(j + 1) * s],
            &mut self.left_n_states[j],
        );
        chunk.right.copy_row(
            j,
            &mut self.right_transitions[j * s * k..(j + 1) * s * k],
            &mut self.right_accepting[j * s..(j + 1) * s],
            &mut self.right_n_states[j],
        );
    }
}

/// A contiguous run of envs, stepped by one thread.
#[derive(Clone, Debug)]
struct Chunk {
    left: DfaBatch,
    right: DfaBatch,
    rng: Vec<Rng>,
    status: Vec<Status>,
    elapsed: Vec<u32>,
    ret: Vec<i32>,
    row: RowScratch,
    sample: SampleScratch,
}

impl Chunk {
    fn len(&self) -> usize {
        self.rng.len()
    }

    /// Draws a new non-bisimilar pair into row `j` and starts its episode.
    fn draw(&mut self, j: usize, source: &PairSource) -> Result<()> {
        match source {
            PairSource::Sampler(s) => {
                let rng = &mut self.rng[j];
                let mut attempts = 0;
                loop {
                    // Drawn into the sampler's scratch: nothing is allocated per reset.
                    let l = s.sample_into(rng, &mut self.sample);
                    self.left.set_canonical(j, l);
                    let r = s.sample_into(rng, &mut self.sample);
                    // Samples are canonical: structural equality is bisimilarity.
                    if !self.left.row_is(j, r) {
                        self.right.set_canonical(j, r);
                        break;
                    }
                    attempts += 1;
                    if attempts == MAX_REDRAWS {
                        return Err(Error::invalid(
                            "sampler",
                            format!("drew {MAX_REDRAWS} bisimilar pairs in a row"),
                        ));
                    }
                }
            }
            PairSource::Pairs(p) => {
                let (l, r) = &p[self.rng[j].random_range(0..p.len())];
                self.left.set_canonical(j, l);
                self.right.set_canonical(j, r);
            }
        }
        self.status[j] = Status::Running;
        self.elapsed[j] = 0;
        self.ret[j] = 0;
        Ok(())
    }

    fn reset(
        &mut self,
        mask: Option<&[bool]>,
        source: &PairSource,
        mut obs: ObsMut<'_>,
        d: &Dims,
    ) -> Result<()> {
        for j in 0..self.len() {
            if mask.is_none_or(|m| m[j]) {
                self.draw(j, source)?;
            }
            obs.write(j, self, d);
        }
        Ok(())
    }

    fn step(
        &mut self,
        actions: &[i64],
        mode: AutoresetMode,
        cfg: &BisimConfig,
        source: &PairSource,
        mut out: Out<'_>,
        d: &Dims,
    ) -> Result<()> {
        for (j, &action) in actions.iter().enumerate() {
            let st = &mut out.step;
            if self.status[j] == Status::Ended {
                // Only next-step autoreset gets here (checked): reset, ignoring the action.
                self.draw(j, source)?;
                st.reward[j] = 0.0;
                st.terminated[j] = false;
                st.truncated[j] = false;
                st.label[j] = -1;
                st.task_changed[j] = false;
                st.stepped[j] = false;
                st.success[j] = false;
                st.episode_return[j] = 0.0;
                st.episode_length[j] = 0;
                out.obs.write(j, self, d);
                continue;
            }
            let a = action as usize;
            let changed_l = self.left.advance_row(j, a, &mut self.row);
            let changed_r = self.right.advance_row(j, a, &mut self.row);
            let rl = self.left.reward(j, cfg.binary_reward);
            let rr = self.right.reward(j, cfg.binary_reward);
            let reward = rl - rr;
            self.elapsed[j] += 1;
            self.ret[j] += reward;
            let terminated = rl != 0 || rr != 0;
            let truncated = self.elapsed[j] >= cfg.max_episode_steps;
            st.reward[j] = reward as f32;
            st.terminated[j] = terminated;
            st.truncated[j] = truncated;
            st.label[j] = action;
            st.task_changed[j] = changed_l || changed_r;
            st.stepped[j] = true;
            st.success[j] = terminated && reward > 0;
            st.episode_return[j] = self.ret[j] as f32;
            st.episode_length[j] = i64::from(self.elapsed[j]);
            let done = terminated || truncated;
            if done {
                self.status[j] = Status::Ended;
                if mode == AutoresetMode::SameStep {
                    if let Some(f) = out.final_obs.as_mut() {
                        f.write(j, self, d);
                    }
                    self.draw(j, source)?;
                }
            }
            out.obs.write(j, self, d);
            if !done && mode == AutoresetMode::SameStep {
                if let Some(f) = out.final_obs.as_mut() {
                    f.copy_row_from(&out.obs, j, d);
                }
            }
        }
        Ok(())
    }
}

/// `N` bisimulation games stepped together (see the [module docs](self)).
#[derive(Clone, Debug)]
pub struct BisimVec {
    cfg: BisimConfig,
    source: PairSource,
    max_states: usize,
    n_tokens: usize,
    first_index: u64,
    chunks: Chunked<Chunk>,
}

impl BisimVec {
    /// `num_envs` games drawing their pairs from `source`, env `i` using seed stream
    /// `first_index + i`; reset them before stepping.
    ///
    /// # Errors
    /// [`Error::Invalid`] if `num_envs` is out of `1..=MAX_ENVS`, `max_episode_steps` is 0, or
    /// `max_states` is smaller than the source's largest DFA or larger than 256.
    pub fn new(
        source: PairSource,
        cfg: BisimConfig,
        num_envs: usize,
        first_index: u64,
    ) -> Result<Self> {
        check_num_envs(num_envs, first_index)?;
        if cfg.max_episode_steps == 0 {
            return Err(Error::invalid(
                "max_episode_steps",
                "must be at least 1, got 0",
            ));
        }
        let need = source.max_states();
        let s = cfg.max_states.unwrap_or(need);
        if s < need {
            return Err(Error::invalid(
                "max_states",
                format!("the source draws DFAs of up to {need} states, more than {s}"),
            ));
        }
        let k = source.n_tokens();
        if let PairSource::Pairs(p) = &source {
            for (l, r) in p {
                check_fits(l, s, k)?;
                check_fits(r, s, k)?;
            }
        }
        let chunks = Chunked::new(num_envs, |first, n| {
            let shape = Shape {
                batch: n,
                max_states: s,
                n_tokens: k,
            };
            Ok(Chunk {
                left: DfaBatch::new(shape)?,
                right: DfaBatch::new(shape)?,
                rng: (first..first + n)
                    .map(|i| rng::stream(0, first_index + i as u64))
                    .collect(),
                status: vec![Status::Fresh; n],
                elapsed: vec![0; n],
                ret: vec![0; n],
                row: RowScratch::default(),
                sample: SampleScratch::default(),
            })
        })?;
        Ok(Self {
            cfg,
            source,
            max_states: s,
            n_tokens: k,
            first_index,
            chunks,
        })
    }

    /// State capacity `S` of each observed DFA.
    #[must_use]
    pub fn max_states(&self) -> usize {
        self.max_states
    }

    /// Size of the alphabet `K` (the number of actions).
    #[must_use]
    pub fn n_tokens(&self) -> usize {
        self.n_tokens
    }

    /// Its options.
    #[must_use]
    pub fn config(&self) -> &BisimConfig {
        &self.cfg
    }

    /// Where its pairs come from.
    #[must_use]
    pub fn source(&self) -> &PairSource {
        &self.source
    }

    /// The stream index of env 0.
    #[must_use]
    pub fn first_index(&self) -> u64 {
        self.first_index
    }

    /// Sets the batch size from which steps run on several threads (see [`Chunked`]).
    pub fn set_par_min_envs(&mut self, n: usize) {
        self.chunks.set_par_min_envs(n);
    }

    /// The current left DFA of game `i`.
    ///
    /// # Panics
    /// If `i >= num_envs`.
    #[must_use]
    pub fn left(&self, i: usize) -> Dfa {
        let (c, j) = self.chunks.locate(i);
        c.left.get(j)
    }

    /// The current right DFA of game `i`.
    ///
    /// # Panics
    /// If `i >= num_envs`.
    #[must_use]
    pub fn right(&self, i: usize) -> Dfa {
        let (c, j) = self.chunks.locate(i);
        c.right.get(j)
    }

    /// Steps taken in the current episode of game `i`.
    ///
    /// # Panics
    /// If `i >= num_envs`.
    #[must_use]
    pub fn elapsed(&self, i: usize) -> u32 {
        let (c, j) = self.chunks.locate(i);
        c.elapsed[j]
    }

    /// Whether the last step of game `i` ended its episode (and it has not been reset since).
    ///
    /// # Panics
    /// If `i >= num_envs`.
    #[must_use]
    pub fn is_ended(&self, i: usize) -> bool {
        let (c, j) = self.chunks.locate(i);
        c.status[j] == Status::Ended
    }

    /// Writes the return and the number of steps of every env's current episode so far.
    ///
    /// # Errors
    /// [`Error::Invalid`] for buffers of the wrong length.
    pub fn episode_stats(&self, ret: &mut [f32], len: &mut [i64]) -> Result<()> {
        let n = self.num_envs();
        crate::error::check_len("episode_return", ret.len(), n)?;
        crate::error::check_len("episode_length", len.len(), n)?;
        let all = self
            .chunks
            .iter()
            .flat_map(|c| c.ret.iter().zip(&c.elapsed));
        for ((r, l), (&cr, &cl)) in ret.iter_mut().zip(len.iter_mut()).zip(all) {
            *r = cr as f32;
            *l = i64::from(cl);
        }
        Ok(())
    }
}

impl VecEnv for BisimVec {
    type Dims = Dims;
    type Obs<'a> = ObsMut<'a>;
    type Step<'a> = StepMut<'a>;
    type State<'a> = StateMut<'a>;

    fn save(&self, out: StateMut<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        out.check(n, &d)?;
        let (s, k) = (d.max_states, d.n_tokens);
        for i in 0..n {
            let (c, j) = self.chunks.locate(i);
            save_rng(&c.rng[j], &mut out.rng[i * RNG_BYTES..(i + 1) * RNG_BYTES]);
            out.status[i] = c.status[j].code();
            out.elapsed[i] = i64::from(c.elapsed[j]);
            out.episode_return[i] = i64::from(c.ret[j]);
            c.left.copy_row(
                j,
                &mut out.left_transitions[i * s * k..(i + 1) * s * k],
                &mut out.left_accepting[i * s..(i + 1) * s],
                &mut out.left_n_states[i],
            );
            c.right.copy_row(
                j,
                &mut out.right_transitions[i * s * k..(i + 1) * s * k],
                &mut out.right_accepting[i * s..(i + 1) * s],
                &mut out.right_n_states[i],
            );
        }
        Ok(())
    }

    fn load(&mut self, st: StateMut<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        st.check(n, &d)?;
        let shape = Shape {
            batch: n,
            max_states: d.max_states,
            n_tokens: d.n_tokens,
        };
        // Check everything first, so that a bad state changes nothing.
        let mut games = Vec::with_capacity(n);
        for i in 0..n {
            let status = Status::from_code(st.status[i])?;
            let bad = |what: &str, v: i64| {
                Error::invalid("state", format!("game {i}: {what} {v} is out of range"))
            };
            let elapsed =
                check_elapsed("game", i, status, st.elapsed[i], self.cfg.max_episode_steps)?;
            let ret = i32::try_from(st.episode_return[i])
                .map_err(|_| bad("episode_return", st.episode_return[i]))?;
            let l = load_task(
                shape,
                st.left_transitions,
                st.left_accepting,
                st.left_n_states,
                i,
            )?;
            let r = load_task(
                shape,
                st.right_transitions,
                st.right_accepting,
                st.right_n_states,
                i,
            )?;
            games.push((status, elapsed, ret, l, r));
        }
        for (i, (status, elapsed, ret, l, r)) in games.into_iter().enumerate() {
            let (c, j) = self.chunks.locate_mut(i);
            c.rng[j] = load_rng(&st.rng[i * RNG_BYTES..(i + 1) * RNG_BYTES]);
            c.status[j] = status;
            c.elapsed[j] = elapsed;
            c.ret[j] = ret;
            c.left.set_canonical(j, &l);
            c.right.set_canonical(j, &r);
        }
        Ok(())
    }

    fn num_envs(&self) -> usize {
        self.chunks.num_envs()
    }

    fn dims(&self) -> Dims {
        Dims {
            max_states: self.max_states,
            n_tokens: self.n_tokens,
        }
    }

    fn action_shape(&self) -> Vec<usize> {
        Vec::new()
    }

    /// Also [`Error::Invalid`] (`sampler`), with the batch partly reset, if a sampler keeps
    /// drawing bisimilar pairs.
    fn reset(&mut self, mask: Option<&[bool]>, seeds: Seeds<'_>, obs: ObsMut<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        obs.check(n, &d)?;
        check_mask(mask, n, |i| {
            let (c, j) = self.chunks.locate(i);
            c.status[j]
        })?;
        seeds.check(n)?;
        for i in 0..n {
            if mask.is_none_or(|m| m[i]) {
                if let Some(g) = seeds.stream(i, self.first_index + i as u64) {
                    let (c, j) = self.chunks.locate_mut(i);
                    c.rng[j] = g;
                }
            }
        }
        let source = &self.source;
        self.chunks.run(
            obs,
            &|o: ObsMut<'_>, k| o.split_at(k, &d),
            &|c, first, o| c.reset(mask.map(|m| &m[first..first + c.len()]), source, o, &d),
        )
    }

    /// Actions are tokens in `0..n_tokens`. Also [`Error::Invalid`] (`sampler`), with the batch
    /// partly stepped, if a sampler draws 65,536 bisimilar pairs in a row, which
    /// [`PairSource::sampler`]'s probe makes unlikely.
    fn step(&mut self, actions: &[i64], mode: AutoresetMode, out: Out<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        check_actions(actions, n, None, d.n_tokens, "the tokens of the DFAs")?;
        out.check(n, &d, mode == AutoresetMode::SameStep)?;
        for (c, chunk) in self.chunks.iter().enumerate() {
            for (j, st) in chunk.status.iter().enumerate() {
                st.check_step(c * CHUNK + j, mode)?;
            }
        }
        let cfg = self.cfg;
        let source = &self.source;
        self.chunks
            .run(out, &|o: Out<'_>, k| o.split_at(k, &d), &|c, first, o| {
                c.step(&actions[first..first + c.len()], mode, &cfg, source, o, &d)
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dfa::batch;
    use crate::dfa::sampler::{Generator, Kind};

    fn rad() -> PairSource {
        PairSource::sampler(Sampler::Generated(Generator::new(Kind::Rad, 10))).unwrap()
    }

    fn env(n: usize) -> (BisimVec, Buffers) {
        let env = BisimVec::new(rad(), BisimConfig::default(), n, 0).unwrap();
        let b = Buffers::new(n, &env.dims());
        (env, b)
    }

    /// DFA `i` of one side of an observation.
    fn obs_dfa(t: &[u8], a: &[bool], n: &[i64], i: usize, d: Dims) -> Dfa {
        let shape = Shape {
            batch: n.len(),
            max_states: d.max_states,
            n_tokens: d.n_tokens,
        };
        batch::get(shape, t, a, n, i).unwrap()
    }

    fn left_of(o: &ObsBuffers, i: usize, d: Dims) -> Dfa {
        obs_dfa(
            &o.left_transitions,
            &o.left_accepting,
            &o.left_n_states,
            i,
            d,
        )
    }

    fn right_of(o: &ObsBuffers, i: usize, d: Dims) -> Dfa {
        obs_dfa(
            &o.right_transitions,
            &o.right_accepting,
            &o.right_n_states,
            i,
            d,
        )
    }

    /// Plays `n` games for `steps` steps with a fixed action pattern, returning every output;
    /// batches of 2 envs or more are stepped in parallel.
    fn rollout(n: usize, steps: usize, mode: AutoresetMode) -> Vec<Buffers> {
        let (mut env, mut b) = env(n);
        env.set_par_min_envs(2);
        let k = env.n_tokens();
        env.reset(None, Seeds::All(5), b.obs.view()).unwrap();
        let mut outs = Vec::new();
        for t in 0..steps {
            let actions: Vec<i64> = (0..n).map(|i| ((i * 7 + t * 3) % k) as i64).collect();
            env.step(&actions, mode, b.out()).unwrap();
            outs.push(b.clone());
        }
        outs
    }

    #[test]
    fn draws_are_never_bisimilar() {
        let n = 300;
        let (mut env, mut b) = env(n);
        let d = env.dims();
        for seed in 0..20 {
            env.reset(None, Seeds::All(seed), b.obs.view()).unwrap();
            for i in 0..n {
                let (l, r) = (left_of(&b.obs, i, d), right_of(&b.obs, i, d));
                assert!(l.is_canonical() && r.is_canonical());
                assert!(
                    !crate::dfa::ops::is_bisimilar(&l, &r),
                    "seed {seed} env {i}"
                );
                assert_eq!(l, env.left(i));
            }
        }
    }

    #[test]
    fn results_do_not_depend_on_batch_size_or_threads() {
        // 600 envs: 3 chunks, stepped in parallel; 1 env: one chunk.
        let big = rollout(600, 40, AutoresetMode::NextStep);
        let small = rollout(1, 40, AutoresetMode::NextStep);
        for (b, s) in big.iter().zip(&small) {
            assert_eq!(b.step.reward[0], s.step.reward[0]);
            assert_eq!(b.step.terminated[0], s.step.terminated[0]);
            assert_eq!(b.obs.left_transitions[..100], s.obs.left_transitions[..]);
            assert_eq!(b.obs.right_n_states[0], s.obs.right_n_states[0]);
        }
        let serial = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| rollout(600, 40, AutoresetMode::NextStep));
        assert_eq!(big, serial);
    }

    #[test]
    fn step_semantics() {
        let n = 64;
        let (mut env, mut b) = env(n);
        let (d, k) = (env.dims(), env.n_tokens());
        env.reset(None, Seeds::All(1), b.obs.view()).unwrap();
        for t in 0..200 {
            let before: Vec<(Dfa, Dfa)> = (0..n).map(|i| (env.left(i), env.right(i))).collect();
            let ended: Vec<bool> = (0..n).map(|i| env.is_ended(i)).collect();
            let actions: Vec<i64> = (0..n).map(|i| ((i + t) % k) as i64).collect();
            env.step(&actions, AutoresetMode::NextStep, b.out())
                .unwrap();
            for i in 0..n {
                if ended[i] {
                    assert_eq!(b.step.reward[i], 0.0);
                    assert_eq!((b.step.label[i], b.step.stepped[i]), (-1, false));
                    assert_eq!(env.elapsed(i), 0);
                    continue;
                }
                let l = before[i].0.advance(&[actions[i]]).unwrap();
                let r = before[i].1.advance(&[actions[i]]).unwrap();
                assert_eq!(left_of(&b.obs, i, d), l);
                assert_eq!(right_of(&b.obs, i, d), r);
                let want = l.reward(false) - r.reward(false);
                assert_eq!(b.step.reward[i], want as f32);
                let ends = l.reward(false) != 0 || r.reward(false) != 0;
                assert_eq!(b.step.terminated[i], ends);
                assert_eq!(b.step.success[i], ends && want > 0);
                assert_eq!(b.step.label[i], actions[i]);
                assert_eq!(b.step.task_changed[i], l != before[i].0 || r != before[i].1);
            }
        }
    }

    #[test]
    fn same_step_writes_final_obs_and_resets() {
        let n = 32;
        let outs = rollout(n, 60, AutoresetMode::SameStep);
        let next = rollout(n, 60, AutoresetMode::NextStep);
        let mut ended = 0;
        // Until its first episode ends, each env plays the same game in both modes.
        let mut alive = vec![true; n];
        for (a, b) in outs.iter().zip(&next) {
            for (i, alive) in alive.iter_mut().enumerate() {
                if !*alive {
                    continue;
                }
                assert_eq!(a.step.reward[i], b.step.reward[i]);
                if a.step.terminated[i] || a.step.truncated[i] {
                    ended += 1;
                    let f = &a.final_obs;
                    assert_eq!(
                        f.left_transitions[i * 100..(i + 1) * 100],
                        b.obs.left_transitions[i * 100..(i + 1) * 100]
                    );
                    assert_eq!(f.right_n_states[i], b.obs.right_n_states[i]);
                    assert_eq!(a.step.episode_return[i], b.step.episode_return[i]);
                    *alive = false;
                }
            }
        }
        assert!(ended > n / 2);
    }

    #[test]
    fn bad_input_is_refused_without_change() {
        let n = 4;
        let (mut env, mut b) = env(n);
        // Before any reset.
        assert_eq!(
            env.step(&[0; 4], AutoresetMode::NextStep, b.out()),
            Err(Error::ResetNeeded {
                env: 0,
                ended: false
            })
        );
        env.reset(None, Seeds::All(0), b.obs.view()).unwrap();
        let before = env.clone();
        for actions in [vec![0, 1, 10, 2], vec![-1, 0, 0, 0], vec![0; 3]] {
            assert!(matches!(
                env.step(&actions, AutoresetMode::NextStep, b.out()),
                Err(Error::Invalid { arg: "actions", .. })
            ));
        }
        assert!(env
            .step(
                &[0; 4],
                AutoresetMode::SameStep,
                StepOut {
                    final_obs: None,
                    ..b.out()
                }
            )
            .is_err());
        assert!(env
            .reset(Some(&[true; 3]), Seeds::Keep, b.obs.view())
            .is_err());
        assert_eq!(format!("{before:?}"), format!("{env:?}"));
        // Disabled refuses to step an ended env until it is reset.
        loop {
            env.step(&[3; 4], AutoresetMode::Disabled, b.out()).unwrap();
            if let Some(i) = (0..n).find(|&i| b.step.terminated[i] || b.step.truncated[i]) {
                assert!(matches!(
                    env.step(&[3; 4], AutoresetMode::Disabled, b.out()),
                    Err(Error::ResetNeeded { ended: true, .. })
                ));
                let mut mask = vec![false; n];
                mask[i] = true;
                env.reset(Some(&mask), Seeds::Keep, b.obs.view()).unwrap();
                break;
            }
            let done: Vec<usize> = (0..n).filter(|&i| env.is_ended(i)).collect();
            assert!(done.is_empty());
        }
    }

    #[test]
    fn sources_validate() {
        let one = Sampler::list(&[Dfa::trivial(3, true)]).unwrap();
        assert!(matches!(
            PairSource::sampler(one),
            Err(Error::Invalid { arg: "sampler", .. })
        ));
        let d = Dfa::new(2, vec![1, 0, 1, 1], vec![false, true], 0).unwrap();
        assert!(PairSource::pairs(&[(d.clone(), d.clone())]).is_err());
        assert!(PairSource::pairs(&[]).is_err());
        let src = PairSource::pairs(&[(d.clone(), Dfa::trivial(2, false))]).unwrap();
        let mut cfg = BisimConfig {
            max_states: Some(1),
            ..BisimConfig::default()
        };
        assert!(BisimVec::new(src.clone(), cfg, 2, 0).is_err());
        cfg.max_states = None;
        cfg.max_episode_steps = 0;
        assert!(BisimVec::new(src.clone(), cfg, 2, 0).is_err());
        assert!(BisimVec::new(src, BisimConfig::default(), 0, 0).is_err());
        // A generator built field by field is checked before the probe draws from it (found by
        // the `env` fuzz target: max_size 0 underflowed while drawing).
        let mut g = Generator::new(Kind::Parity, 2);
        g.max_size = 0;
        assert!(matches!(
            PairSource::sampler(Sampler::Generated(g)),
            Err(Error::Invalid {
                arg: "max_size",
                ..
            })
        ));
        assert!(matches!(
            PairSource::sampler(Sampler::List(Vec::new())),
            Err(Error::Invalid { arg: "dfas", .. })
        ));
    }

    #[test]
    fn truncates_at_max_episode_steps() {
        // Token 0 stutters on both DFAs; token 1 makes the left accept, the right move on.
        let l = Dfa::new(2, vec![0, 1, 1, 1], vec![false, true], 0).unwrap();
        let r = Dfa::new(2, vec![0, 1, 1, 2, 2, 2], vec![false, false, true], 0).unwrap();
        let cfg = BisimConfig {
            max_episode_steps: 5,
            ..BisimConfig::default()
        };
        let mut env = BisimVec::new(PairSource::pairs(&[(l, r)]).unwrap(), cfg, 1, 0).unwrap();
        let mut b = Buffers::new(1, &env.dims());
        env.reset(None, Seeds::All(0), b.obs.view()).unwrap();
        for t in 1..=5 {
            env.step(&[0], AutoresetMode::Disabled, b.out()).unwrap();
            assert_eq!(b.step.truncated[0], t == 5);
            assert!(!b.step.terminated[0]);
            assert_eq!(b.step.episode_length[0], t);
        }
        env.step(&[0], AutoresetMode::NextStep, b.out()).unwrap();
        assert_eq!(env.elapsed(0), 0);
        env.step(&[1], AutoresetMode::NextStep, b.out()).unwrap();
        assert_eq!(b.step.reward[0], 1.0);
        assert!(b.step.terminated[0] && b.step.success[0]);
    }
}
