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
//! - [`BisimVec`]: `N` games. [`BisimVec::reset`] is a masked reset; [`BisimVec::step`] steps
//!   every game under an [`AutoresetMode`] — with [`AutoresetMode::Disabled`] it is the plain
//!   step-without-autoreset on which torchrl's `_reset` protocol is built.
//! - [`ObsMut`] / [`StepMut`]: the caller-owned output buffers.
//!
//! # Buffer contract
//! Every buffer is env-major: env `i` owns row `i`. An observation is two padded canonical DFAs
//! (`left`, `right`), each `transitions [N * S * K]` `u8`, `accepting [N * S]` `bool`,
//! `n_states [N]` `i64` — the layout of [`DfaBatch`]. Steps write into these slices and
//! allocate nothing, except that drawing a new pair from a generated sampler returns owned
//! [`Dfa`]s (a few small vectors per reset).
//!
//! # Seeding
//! Env `i` draws its pairs from its own generator: [`Seeds::Base`]`(seed)` gives it
//! [`rng::stream`]`(seed, i)`, [`Seeds::PerEnv`] gives it `stream(seeds[i], 0)`; later episodes
//! keep drawing from it. Results depend on `(seed, i)` only, never on `N` or on threads.
//!
//! # Example: one game, played by hand
//! ```
//! use rad_core::dfa::Dfa;
//! use rad_core::env::AutoresetMode;
//! use rad_core::env::bisim::{BisimConfig, BisimVec, ObsBuffers, PairSource, Seeds, StepBuffers};
//! // Left accepts after token 0; right accepts after token 1.
//! let l = Dfa::new(2, vec![1, 0, 1, 1], vec![false, true], 0).unwrap();
//! let r = Dfa::new(2, vec![0, 1, 1, 1], vec![false, true], 0).unwrap();
//! let source = PairSource::pairs(&[(l, r)]).unwrap();
//! let mut env = BisimVec::new(source, BisimConfig::new(1)).unwrap();
//! let mut obs = ObsBuffers::new(1, env.max_states(), env.n_tokens());
//! env.reset(None, Seeds::Base(0), obs.view()).unwrap();
//! let mut out = StepBuffers::new(1, env.max_states(), env.n_tokens(), false);
//! env.step(&[0], AutoresetMode::Disabled, out.view()).unwrap();
//! assert_eq!(out.reward, [1.0]); // the left DFA accepts, the right does not yet
//! assert_eq!(out.terminated, [true]);
//! ```

use rand::RngExt;

use super::AutoresetMode;
use crate::dfa::batch::{check_fits, DfaBatch, RowScratch, Shape};
use crate::dfa::sampler::{SampleScratch, Sampler};
use crate::dfa::Dfa;
use crate::error::{Error, Result};
use crate::rng::{self, Rng};

/// The episode length of the JAX `DFABisimEnv` (`max_steps_in_episode`).
pub const DEFAULT_MAX_EPISODE_STEPS: u32 = 100;
/// Envs per work item: each chunk owns its DFAs, generators and scratch.
const CHUNK: usize = 128;
/// Batches of at least this many envs are stepped on several threads.
pub const PAR_MIN_ENVS: usize = 256;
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
    /// [`Error::Invalid`] (`sampler`) if a probe of the sampler draws only one DFA up to
    /// bisimulation (for instance a list of one DFA), since no pair could ever be drawn.
    pub fn sampler(sampler: Sampler) -> Result<Self> {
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

/// Options of [`BisimVec::new`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BisimConfig {
    /// Number of games `N`.
    pub num_envs: usize,
    /// State capacity `S` of the observation; `None`: the source's largest DFA.
    pub max_states: Option<usize>,
    /// Binary reward (rejection gives 0 and does not end the episode) instead of ternary.
    pub binary_reward: bool,
    /// Episodes are truncated after this many steps.
    pub max_episode_steps: u32,
}

impl BisimConfig {
    /// `num_envs` games with the JAX defaults: ternary reward, 100 steps.
    #[must_use]
    pub fn new(num_envs: usize) -> Self {
        Self {
            num_envs,
            max_states: None,
            binary_reward: false,
            max_episode_steps: DEFAULT_MAX_EPISODE_STEPS,
        }
    }
}

/// How [`BisimVec::reset`] reseeds the envs it resets.
#[derive(Clone, Copy, Debug)]
pub enum Seeds<'a> {
    /// Keep each env's generator.
    Keep,
    /// Env `i` gets [`rng::stream`]`(seed, i)`.
    Base(u64),
    /// Env `i` gets `stream(s, 0)` for `Some(s)`, or keeps its generator for `None`.
    PerEnv(&'a [Option<u64>]),
}

/// One padded DFA per env, borrowed mutably (the [`DfaBatch`] layout).
#[derive(Debug)]
pub struct TaskMut<'a> {
    /// `[N * S * K]` transitions.
    pub transitions: &'a mut [u8],
    /// `[N * S]` acceptance.
    pub accepting: &'a mut [bool],
    /// `[N]` state counts.
    pub n_states: &'a mut [i64],
}

impl<'a> TaskMut<'a> {
    fn split(self, n: usize, s: usize, k: usize) -> (Self, Self) {
        let (t0, t1) = self.transitions.split_at_mut(n * s * k);
        let (a0, a1) = self.accepting.split_at_mut(n * s);
        let (n0, n1) = self.n_states.split_at_mut(n);
        (
            Self {
                transitions: t0,
                accepting: a0,
                n_states: n0,
            },
            Self {
                transitions: t1,
                accepting: a1,
                n_states: n1,
            },
        )
    }

    fn check(&self, name: &'static str, n: usize, s: usize, k: usize) -> Result<()> {
        let want = |what: &str, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(Error::invalid(
                    name,
                    format!("{what}: expected {want} entries, got {got}"),
                ))
            }
        };
        want("transitions", self.transitions.len(), n * s * k)?;
        want("accepting", self.accepting.len(), n * s)?;
        want("n_states", self.n_states.len(), n)
    }

    fn write(&mut self, j: usize, batch: &DfaBatch, s: usize, k: usize) {
        batch.copy_row(
            j,
            &mut self.transitions[j * s * k..(j + 1) * s * k],
            &mut self.accepting[j * s..(j + 1) * s],
            &mut self.n_states[j],
        );
    }
}

/// An observation buffer: both DFAs of every game.
#[derive(Debug)]
pub struct ObsMut<'a> {
    /// The left DFA `A` of each game.
    pub left: TaskMut<'a>,
    /// The right DFA `A′` of each game.
    pub right: TaskMut<'a>,
}

impl ObsMut<'_> {
    fn split(self, n: usize, s: usize, k: usize) -> (Self, Self) {
        let (l0, l1) = self.left.split(n, s, k);
        let (r0, r1) = self.right.split(n, s, k);
        (
            Self {
                left: l0,
                right: r0,
            },
            Self {
                left: l1,
                right: r1,
            },
        )
    }

    fn check(&self, n: usize, s: usize, k: usize) -> Result<()> {
        self.left.check("left", n, s, k)?;
        self.right.check("right", n, s, k)
    }
}

/// The output buffers of [`BisimVec::step`].
#[derive(Debug)]
pub struct StepMut<'a> {
    /// The observation after the step (the first of a new episode for reset envs).
    pub obs: ObsMut<'a>,
    /// `[N]` rewards `r(A/σ) − r(A′/σ)` (0 on a NextStep reset step).
    pub reward: &'a mut [f32],
    /// `[N]` whether either side's reward was nonzero.
    pub terminated: &'a mut [bool],
    /// `[N]` whether the episode reached `max_episode_steps`.
    pub truncated: &'a mut [bool],
    /// `[N]` the return of the episode so far, including this step (its final return when the
    /// step ended it, even under SameStep).
    pub episode_return: &'a mut [f32],
    /// `[N]` the number of steps of the episode so far (likewise).
    pub episode_length: &'a mut [i64],
    /// SameStep only (required there): rows of the envs whose episode ended get the final
    /// observation; other rows are left as they were.
    pub final_obs: Option<ObsMut<'a>>,
}

impl StepMut<'_> {
    fn split(self, n: usize, s: usize, k: usize) -> (Self, Self) {
        let (o0, o1) = self.obs.split(n, s, k);
        let (r0, r1) = self.reward.split_at_mut(n);
        let (te0, te1) = self.terminated.split_at_mut(n);
        let (tr0, tr1) = self.truncated.split_at_mut(n);
        let (er0, er1) = self.episode_return.split_at_mut(n);
        let (el0, el1) = self.episode_length.split_at_mut(n);
        let (f0, f1) = match self.final_obs {
            Some(f) => {
                let (a, b) = f.split(n, s, k);
                (Some(a), Some(b))
            }
            None => (None, None),
        };
        (
            StepMut {
                obs: o0,
                reward: r0,
                terminated: te0,
                truncated: tr0,
                episode_return: er0,
                episode_length: el0,
                final_obs: f0,
            },
            StepMut {
                obs: o1,
                reward: r1,
                terminated: te1,
                truncated: tr1,
                episode_return: er1,
                episode_length: el1,
                final_obs: f1,
            },
        )
    }

    fn check(&self, mode: AutoresetMode, n: usize, s: usize, k: usize) -> Result<()> {
        self.obs.check(n, s, k)?;
        for (name, len) in [
            ("reward", self.reward.len()),
            ("terminated", self.terminated.len()),
            ("truncated", self.truncated.len()),
            ("episode_return", self.episode_return.len()),
            ("episode_length", self.episode_length.len()),
        ] {
            if len != n {
                return Err(Error::invalid(
                    name,
                    format!("expected {n} entries, got {len}"),
                ));
            }
        }
        match (&self.final_obs, mode) {
            (Some(f), _) => f.check(n, s, k),
            (None, AutoresetMode::SameStep) => Err(Error::invalid(
                "final_obs",
                "SameStep autoreset needs buffers for the final observations",
            )),
            (None, _) => Ok(()),
        }
    }
}

/// Where an env is in its episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Status {
    /// Never reset.
    Fresh,
    /// In an episode.
    Running,
    /// Its last step ended the episode; it has not been reset since.
    Ended,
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
                    let l = s.sample(rng, &mut self.sample);
                    let r = s.sample(rng, &mut self.sample);
                    // Samples are canonical: structural equality is bisimilarity.
                    if l != r {
                        self.left.set_canonical(j, &l);
                        self.right.set_canonical(j, &r);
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
        offset: usize,
        mask: Option<&[bool]>,
        seeds: Seeds<'_>,
        source: &PairSource,
        mut obs: ObsMut<'_>,
        (s, k): (usize, usize),
    ) -> Result<()> {
        for j in 0..self.len() {
            let i = offset + j;
            if mask.is_none_or(|m| m[i]) {
                match seeds {
                    Seeds::Keep => {}
                    Seeds::Base(seed) => self.rng[j] = rng::stream(seed, i as u64),
                    Seeds::PerEnv(v) => {
                        if let Some(seed) = v[i] {
                            self.rng[j] = rng::stream(seed, 0);
                        }
                    }
                }
                self.draw(j, source)?;
            }
            obs.left.write(j, &self.left, s, k);
            obs.right.write(j, &self.right, s, k);
        }
        Ok(())
    }

    fn step(
        &mut self,
        actions: &[i64],
        mode: AutoresetMode,
        cfg: &BisimConfig,
        source: &PairSource,
        mut out: StepMut<'_>,
        (s, k): (usize, usize),
    ) -> Result<()> {
        for (j, &action) in actions.iter().enumerate() {
            if self.status[j] == Status::Ended {
                // Only NextStep gets here (validated): reset, ignoring the action.
                self.draw(j, source)?;
                out.reward[j] = 0.0;
                out.terminated[j] = false;
                out.truncated[j] = false;
            } else {
                let a = action as usize;
                self.left.advance_row(j, a, &mut self.row);
                self.right.advance_row(j, a, &mut self.row);
                let rl = self.left.reward(j, cfg.binary_reward);
                let rr = self.right.reward(j, cfg.binary_reward);
                let reward = rl - rr;
                self.elapsed[j] += 1;
                self.ret[j] += reward;
                let terminated = rl != 0 || rr != 0;
                let truncated = self.elapsed[j] >= cfg.max_episode_steps;
                out.reward[j] = reward as f32;
                out.terminated[j] = terminated;
                out.truncated[j] = truncated;
                out.episode_return[j] = self.ret[j] as f32;
                out.episode_length[j] = i64::from(self.elapsed[j]);
                if terminated || truncated {
                    self.status[j] = Status::Ended;
                    if mode == AutoresetMode::SameStep {
                        if let Some(f) = out.final_obs.as_mut() {
                            f.left.write(j, &self.left, s, k);
                            f.right.write(j, &self.right, s, k);
                        }
                        self.draw(j, source)?;
                    }
                    out.obs.left.write(j, &self.left, s, k);
                    out.obs.right.write(j, &self.right, s, k);
                    continue;
                }
            }
            out.episode_return[j] = self.ret[j] as f32;
            out.episode_length[j] = i64::from(self.elapsed[j]);
            out.obs.left.write(j, &self.left, s, k);
            out.obs.right.write(j, &self.right, s, k);
        }
        Ok(())
    }
}

/// `N` bisimulation games stepped together.
///
/// Large batches are split into chunks of envs stepped on rayon's threads; results do not
/// depend on the split.
#[derive(Clone, Debug)]
pub struct BisimVec {
    cfg: BisimConfig,
    source: PairSource,
    max_states: usize,
    n_tokens: usize,
    chunks: Vec<Chunk>,
}

impl BisimVec {
    /// `cfg.num_envs` games drawing their pairs from `source`; call [`BisimVec::reset`] first.
    ///
    /// # Errors
    /// [`Error::Invalid`] if `num_envs` is 0, `max_episode_steps` is 0, or `max_states` is
    /// smaller than the source's largest DFA or larger than 256.
    pub fn new(source: PairSource, cfg: BisimConfig) -> Result<Self> {
        if cfg.num_envs == 0 {
            return Err(Error::invalid("num_envs", "must be at least 1, got 0"));
        }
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
        let mut chunks = Vec::new();
        let mut first = 0;
        while first < cfg.num_envs {
            let n = CHUNK.min(cfg.num_envs - first);
            let shape = Shape {
                batch: n,
                max_states: s,
                n_tokens: k,
            };
            chunks.push(Chunk {
                left: DfaBatch::new(shape)?,
                right: DfaBatch::new(shape)?,
                rng: (first..first + n)
                    .map(|i| rng::stream(0, i as u64))
                    .collect(),
                status: vec![Status::Fresh; n],
                elapsed: vec![0; n],
                ret: vec![0; n],
                row: RowScratch::default(),
                sample: SampleScratch::default(),
            });
            first += n;
        }
        Ok(Self {
            cfg,
            source,
            max_states: s,
            n_tokens: k,
            chunks,
        })
    }

    /// Number of games `N`.
    #[must_use]
    pub fn num_envs(&self) -> usize {
        self.cfg.num_envs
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

    fn locate(&self, i: usize) -> (&Chunk, usize) {
        (&self.chunks[i / CHUNK], i % CHUNK)
    }

    /// The current left DFA of game `i`.
    ///
    /// # Panics
    /// If `i >= num_envs`.
    #[must_use]
    pub fn left(&self, i: usize) -> Dfa {
        let (c, j) = self.locate(i);
        c.left.get(j)
    }

    /// The current right DFA of game `i`.
    ///
    /// # Panics
    /// If `i >= num_envs`.
    #[must_use]
    pub fn right(&self, i: usize) -> Dfa {
        let (c, j) = self.locate(i);
        c.right.get(j)
    }

    /// Steps taken in the current episode of game `i`.
    ///
    /// # Panics
    /// If `i >= num_envs`.
    #[must_use]
    pub fn elapsed(&self, i: usize) -> u32 {
        let (c, j) = self.locate(i);
        c.elapsed[j]
    }

    /// Whether the last step of game `i` ended its episode (and it has not been reset since).
    ///
    /// # Panics
    /// If `i >= num_envs`.
    #[must_use]
    pub fn is_ended(&self, i: usize) -> bool {
        let (c, j) = self.locate(i);
        c.status[j] == Status::Ended
    }

    /// Reseeds every env without resetting it: env `i` draws its next pairs from
    /// [`rng::stream`]`(seed, i)`.
    pub fn seed(&mut self, seed: u64) {
        for (c, chunk) in self.chunks.iter_mut().enumerate() {
            for (j, g) in chunk.rng.iter_mut().enumerate() {
                *g = rng::stream(seed, (c * CHUNK + j) as u64);
            }
        }
    }

    /// Writes the return and the number of steps of every env's current episode so far.
    ///
    /// # Errors
    /// [`Error::Invalid`] for buffers of the wrong length.
    pub fn episode_stats(&self, ret: &mut [f32], len: &mut [i64]) -> Result<()> {
        let n = self.cfg.num_envs;
        if ret.len() != n || len.len() != n {
            return Err(Error::invalid(
                "episode_return",
                format!("expected {n} entries, got {} and {}", ret.len(), len.len()),
            ));
        }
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

    fn parallel(&self) -> bool {
        self.cfg.num_envs >= PAR_MIN_ENVS && rayon::current_num_threads() > 1
    }

    /// Starts a new episode in every env with `mask[i]` (all if `mask` is `None`) and writes the
    /// observation of every env into `obs` (envs not reset show their current pair).
    ///
    /// # Errors
    /// [`Error::Invalid`] for buffers or a mask or seed list of the wrong length (nothing is
    /// changed then), or if a sampler keeps drawing bisimilar pairs.
    pub fn reset(
        &mut self,
        mask: Option<&[bool]>,
        seeds: Seeds<'_>,
        obs: ObsMut<'_>,
    ) -> Result<()> {
        let (n, s, k) = (self.cfg.num_envs, self.max_states, self.n_tokens);
        obs.check(n, s, k)?;
        if let Some(m) = mask {
            if m.len() != n {
                return Err(Error::invalid(
                    "reset_mask",
                    format!("expected {n} entries, got {}", m.len()),
                ));
            }
        }
        if let Seeds::PerEnv(v) = seeds {
            if v.len() != n {
                return Err(Error::invalid(
                    "seed",
                    format!("expected {n} seeds (one per env), got {}", v.len()),
                ));
            }
        }
        if let Some(m) = mask {
            // Showing the current pair of an env never reset would show a placeholder.
            if let Some(i) =
                (0..n).find(|&i| !m[i] && self.locate(i).0.status[i % CHUNK] == Status::Fresh)
            {
                return Err(Error::invalid(
                    "reset_mask",
                    format!("env {i} has never been reset; the first reset must include every env"),
                ));
            }
        }
        let source = &self.source;
        let par = self.parallel();
        run(
            &mut self.chunks,
            0,
            obs,
            par,
            &|c: &mut Chunk, off, o| c.reset(off, mask, seeds, source, o, (s, k)),
            &|o: ObsMut<'_>, len| o.split(len, s, k),
        )
    }

    /// Steps every game by its token `actions[i]`.
    ///
    /// - [`AutoresetMode::Disabled`]: plain steps; an env whose episode ended must be reset
    ///   (by mask) before it is stepped again.
    /// - [`AutoresetMode::NextStep`]: an env whose last step ended its episode is reset instead
    ///   of stepped (its action is ignored), with reward 0 and both flags false.
    /// - [`AutoresetMode::SameStep`]: an env whose episode ends writes its final observation
    ///   into `out.final_obs` and is reset within the same step.
    ///
    /// # Errors
    /// [`Error::Invalid`] — with nothing changed — for an action outside `0..n_tokens`, buffers
    /// of the wrong size, a step before the first reset, or (Disabled, SameStep) a step of an
    /// env whose episode ended; also if a sampler keeps drawing bisimilar pairs.
    pub fn step(&mut self, actions: &[i64], mode: AutoresetMode, out: StepMut<'_>) -> Result<()> {
        let (n, s, k) = (self.cfg.num_envs, self.max_states, self.n_tokens);
        if actions.len() != n {
            return Err(Error::invalid(
                "actions",
                format!("expected {n} actions (one per env), got {}", actions.len()),
            ));
        }
        out.check(mode, n, s, k)?;
        if let Some(i) = actions.iter().position(|&a| !(0..k as i64).contains(&a)) {
            return Err(Error::invalid(
                "actions",
                format!("action {} of env {i} is outside 0..{k}", actions[i]),
            ));
        }
        for (c, chunk) in self.chunks.iter().enumerate() {
            for (j, &st) in chunk.status.iter().enumerate() {
                let i = c * CHUNK + j;
                match (st, mode) {
                    (Status::Fresh, _) => {
                        return Err(Error::invalid(
                            "actions",
                            format!("env {i} has never been reset; call reset() first"),
                        ))
                    }
                    (Status::Ended, AutoresetMode::Disabled | AutoresetMode::SameStep) => {
                        return Err(Error::invalid(
                            "actions",
                            format!(
                                "env {i}'s episode has ended; reset it (with a reset mask) \
                                 before stepping it again"
                            ),
                        ))
                    }
                    _ => {}
                }
            }
        }
        let cfg = self.cfg;
        let source = &self.source;
        let par = self.parallel();
        run(
            &mut self.chunks,
            0,
            out,
            par,
            &|c: &mut Chunk, off, o| {
                c.step(&actions[off..off + c.len()], mode, &cfg, source, o, (s, k))
            },
            &|o: StepMut<'_>, len| o.split(len, s, k),
        )
    }
}

/// Runs `op` on every chunk with its slice of `out` (split by `split`), serially or with
/// `rayon::join` recursion (no allocation either way).
fn run<O: Send>(
    chunks: &mut [Chunk],
    offset: usize,
    out: O,
    par: bool,
    op: &(impl Fn(&mut Chunk, usize, O) -> Result<()> + Sync),
    split: &(impl Fn(O, usize) -> (O, O) + Sync),
) -> Result<()> {
    match chunks {
        [] => Ok(()),
        [c] => op(c, offset, out),
        _ if par => {
            let mid = chunks.len() / 2;
            let (a, b) = chunks.split_at_mut(mid);
            let len: usize = a.iter().map(Chunk::len).sum();
            let (oa, ob) = split(out, len);
            let (ra, rb) = rayon::join(
                || run(a, offset, oa, par, op, split),
                || run(b, offset + len, ob, par, op, split),
            );
            ra.and(rb)
        }
        [c, rest @ ..] => {
            let len = c.len();
            let (oa, ob) = split(out, len);
            op(c, offset, oa)?;
            run(rest, offset + len, ob, par, op, split)
        }
    }
}

/// Owned observation buffers (for tests, benchmarks and callers without their own).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TaskBuffers {
    /// `[N * S * K]`.
    pub transitions: Vec<u8>,
    /// `[N * S]`.
    pub accepting: Vec<bool>,
    /// `[N]`.
    pub n_states: Vec<i64>,
}

impl TaskBuffers {
    fn new(n: usize, s: usize, k: usize) -> Self {
        Self {
            transitions: vec![0; n * s * k],
            accepting: vec![false; n * s],
            n_states: vec![0; n],
        }
    }

    fn view(&mut self) -> TaskMut<'_> {
        TaskMut {
            transitions: &mut self.transitions,
            accepting: &mut self.accepting,
            n_states: &mut self.n_states,
        }
    }
}

/// Owned buffers of one observation of `N` games.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ObsBuffers {
    /// Left DFAs.
    pub left: TaskBuffers,
    /// Right DFAs.
    pub right: TaskBuffers,
}

impl ObsBuffers {
    /// Zeroed buffers for `n` games of capacity `s` over `k` tokens.
    #[must_use]
    pub fn new(n: usize, s: usize, k: usize) -> Self {
        Self {
            left: TaskBuffers::new(n, s, k),
            right: TaskBuffers::new(n, s, k),
        }
    }

    /// A mutable view.
    pub fn view(&mut self) -> ObsMut<'_> {
        ObsMut {
            left: self.left.view(),
            right: self.right.view(),
        }
    }
}

/// Owned buffers of one [`BisimVec::step`] output.
#[derive(Clone, Debug, PartialEq)]
pub struct StepBuffers {
    /// Observation.
    pub obs: ObsBuffers,
    /// Rewards.
    pub reward: Vec<f32>,
    /// Terminated flags.
    pub terminated: Vec<bool>,
    /// Truncated flags.
    pub truncated: Vec<bool>,
    /// Episode returns so far.
    pub episode_return: Vec<f32>,
    /// Episode lengths so far.
    pub episode_length: Vec<i64>,
    /// Final observations (SameStep).
    pub final_obs: Option<ObsBuffers>,
}

impl StepBuffers {
    /// Zeroed buffers; `final_obs` allocates the SameStep final-observation buffers too.
    #[must_use]
    pub fn new(n: usize, s: usize, k: usize, final_obs: bool) -> Self {
        Self {
            obs: ObsBuffers::new(n, s, k),
            reward: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            episode_return: vec![0.0; n],
            episode_length: vec![0; n],
            final_obs: final_obs.then(|| ObsBuffers::new(n, s, k)),
        }
    }

    /// A mutable view.
    pub fn view(&mut self) -> StepMut<'_> {
        StepMut {
            obs: self.obs.view(),
            reward: &mut self.reward,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            episode_return: &mut self.episode_return,
            episode_length: &mut self.episode_length,
            final_obs: self.final_obs.as_mut().map(ObsBuffers::view),
        }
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

    fn obs_dfa(t: &TaskBuffers, i: usize, s: usize, k: usize) -> Dfa {
        let shape = Shape {
            batch: t.n_states.len(),
            max_states: s,
            n_tokens: k,
        };
        batch::get(shape, &t.transitions, &t.accepting, &t.n_states, i).unwrap()
    }

    /// Plays `n` games for `steps` steps with a fixed action pattern, returning every output.
    fn rollout(n: usize, steps: usize, mode: AutoresetMode) -> Vec<StepBuffers> {
        let mut env = BisimVec::new(rad(), BisimConfig::new(n)).unwrap();
        let (s, k) = (env.max_states(), env.n_tokens());
        let mut obs = ObsBuffers::new(n, s, k);
        env.reset(None, Seeds::Base(5), obs.view()).unwrap();
        let mut outs = Vec::new();
        for t in 0..steps {
            let actions: Vec<i64> = (0..n).map(|i| ((i * 7 + t * 3) % k) as i64).collect();
            let mut out = StepBuffers::new(n, s, k, mode == AutoresetMode::SameStep);
            env.step(&actions, mode, out.view()).unwrap();
            outs.push(out);
        }
        outs
    }

    #[test]
    fn draws_are_never_bisimilar() {
        let n = 300;
        let mut env = BisimVec::new(rad(), BisimConfig::new(n)).unwrap();
        let (s, k) = (env.max_states(), env.n_tokens());
        let mut obs = ObsBuffers::new(n, s, k);
        for seed in 0..20 {
            env.reset(None, Seeds::Base(seed), obs.view()).unwrap();
            for i in 0..n {
                let (l, r) = (obs_dfa(&obs.left, i, s, k), obs_dfa(&obs.right, i, s, k));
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
        // 300 envs: 3 chunks, stepped in parallel; 1 env: one chunk.
        let big = rollout(300, 40, AutoresetMode::NextStep);
        let small = rollout(1, 40, AutoresetMode::NextStep);
        for (b, s) in big.iter().zip(&small) {
            assert_eq!(b.reward[0], s.reward[0]);
            assert_eq!(b.terminated[0], s.terminated[0]);
            assert_eq!(b.obs.left.transitions[..100], s.obs.left.transitions[..]);
            assert_eq!(b.obs.right.n_states[0], s.obs.right.n_states[0]);
        }
        let serial = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| rollout(300, 40, AutoresetMode::NextStep));
        assert_eq!(big, serial);
    }

    #[test]
    fn step_semantics() {
        let n = 64;
        let mut env = BisimVec::new(rad(), BisimConfig::new(n)).unwrap();
        let (s, k) = (env.max_states(), env.n_tokens());
        let mut obs = ObsBuffers::new(n, s, k);
        env.reset(None, Seeds::Base(1), obs.view()).unwrap();
        let mut out = StepBuffers::new(n, s, k, false);
        for t in 0..200 {
            let before: Vec<(Dfa, Dfa)> = (0..n).map(|i| (env.left(i), env.right(i))).collect();
            let ended: Vec<bool> = (0..n).map(|i| env.is_ended(i)).collect();
            let actions: Vec<i64> = (0..n).map(|i| ((i + t) % k) as i64).collect();
            env.step(&actions, AutoresetMode::NextStep, out.view())
                .unwrap();
            for i in 0..n {
                if ended[i] {
                    assert_eq!(out.reward[i], 0.0);
                    assert_eq!(env.elapsed(i), 0);
                    continue;
                }
                let l = before[i].0.advance(&[actions[i]]).unwrap();
                let r = before[i].1.advance(&[actions[i]]).unwrap();
                assert_eq!(obs_dfa(&out.obs.left, i, s, k), l);
                assert_eq!(obs_dfa(&out.obs.right, i, s, k), r);
                let want = l.reward(false) - r.reward(false);
                assert_eq!(out.reward[i], want as f32);
                assert_eq!(
                    out.terminated[i],
                    l.reward(false) != 0 || r.reward(false) != 0
                );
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
                assert_eq!(a.reward[i], b.reward[i]);
                if a.terminated[i] || a.truncated[i] {
                    ended += 1;
                    let f = a.final_obs.as_ref().unwrap();
                    assert_eq!(
                        f.left.transitions[i * 100..(i + 1) * 100],
                        b.obs.left.transitions[i * 100..(i + 1) * 100]
                    );
                    assert_eq!(f.right.n_states[i], b.obs.right.n_states[i]);
                    assert_eq!(a.episode_return[i], b.episode_return[i]);
                    *alive = false;
                }
            }
        }
        assert!(ended > n / 2);
    }

    #[test]
    fn bad_input_is_refused_without_change() {
        let n = 4;
        let mut env = BisimVec::new(rad(), BisimConfig::new(n)).unwrap();
        let (s, k) = (env.max_states(), env.n_tokens());
        let mut out = StepBuffers::new(n, s, k, false);
        // Before any reset.
        assert!(env
            .step(&[0; 4], AutoresetMode::NextStep, out.view())
            .is_err());
        let mut obs = ObsBuffers::new(n, s, k);
        env.reset(None, Seeds::Base(0), obs.view()).unwrap();
        let before = env.clone();
        for actions in [vec![0, 1, 10, 2], vec![-1, 0, 0, 0], vec![0; 3]] {
            assert!(matches!(
                env.step(&actions, AutoresetMode::NextStep, out.view()),
                Err(Error::Invalid { arg: "actions", .. })
            ));
        }
        assert!(env
            .step(&[0; 4], AutoresetMode::SameStep, out.view())
            .is_err());
        assert!(env
            .reset(Some(&[true; 3]), Seeds::Keep, obs.view())
            .is_err());
        assert_eq!(format!("{before:?}"), format!("{env:?}"));
        // Disabled refuses to step an ended env until it is reset.
        loop {
            env.step(&[3; 4], AutoresetMode::Disabled, out.view())
                .unwrap();
            if let Some(i) = (0..n).find(|&i| out.terminated[i] || out.truncated[i]) {
                assert!(env
                    .step(&[3; 4], AutoresetMode::Disabled, out.view())
                    .is_err());
                let mut mask = vec![false; n];
                mask[i] = true;
                env.reset(Some(&mask), Seeds::Keep, obs.view()).unwrap();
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
        let mut cfg = BisimConfig::new(2);
        cfg.max_states = Some(1);
        assert!(BisimVec::new(src.clone(), cfg).is_err());
        cfg.max_states = None;
        cfg.max_episode_steps = 0;
        assert!(BisimVec::new(src, cfg).is_err());
    }

    #[test]
    fn truncates_at_max_episode_steps() {
        // Token 0 stutters on both DFAs; token 1 makes the left accept, the right move on.
        let l = Dfa::new(2, vec![0, 1, 1, 1], vec![false, true], 0).unwrap();
        let r = Dfa::new(2, vec![0, 1, 1, 2, 2, 2], vec![false, false, true], 0).unwrap();
        let mut cfg = BisimConfig::new(1);
        cfg.max_episode_steps = 5;
        let mut env = BisimVec::new(PairSource::pairs(&[(l, r)]).unwrap(), cfg).unwrap();
        let mut obs = ObsBuffers::new(1, 3, 2);
        env.reset(None, Seeds::Base(0), obs.view()).unwrap();
        let mut out = StepBuffers::new(1, 3, 2, false);
        for t in 1..=5 {
            env.step(&[0], AutoresetMode::Disabled, out.view()).unwrap();
            assert_eq!(out.truncated[0], t == 5);
            assert!(!out.terminated[0]);
            assert_eq!(out.episode_length[0], t);
        }
        env.step(&[0], AutoresetMode::NextStep, out.view()).unwrap();
        assert_eq!(env.elapsed(0), 0);
        env.step(&[1], AutoresetMode::NextStep, out.view()).unwrap();
        assert_eq!(out.reward[0], 1.0);
        assert!(out.terminated[0]);
    }
}
