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
use super::task::{check_conjunctions, CdfaTasks, DfaTasks, TaskDims, TaskLayer, TaskRowMut};
use super::{
    check_actions, check_elapsed, check_mask, check_num_envs, load_rng, save_rng, AutoresetMode,
    Seeds, Status, StepOut, VecEnv, RNG_BYTES,
};
use crate::dfa::batch::check_fits;
use crate::dfa::cdfa::{Cdfa, CdfaSampler};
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
    /// Both conjunctions are drawn independently from one compositional sampler; pairs whose
    /// products accept the same language are redrawn, and so are the pairs whose difference
    /// the search of [`Cdfa::shortest_distinguishing_word`] cannot establish within the
    /// sampler's `max_product_states` (`docs/compositional.md#the-bisimulation-game`).
    Conjunctions(CdfaSampler),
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

    /// Pairs of conjunctions drawn from `sampler`, redrawn while their languages are equal.
    ///
    /// # Errors
    /// [`Error::Invalid`] from [`CdfaSampler::validate`], or naming `sampler` if a probe draws
    /// no two conjunctions whose languages differ.
    pub fn conjunctions(sampler: CdfaSampler) -> Result<Self> {
        sampler.validate()?;
        let mut scratch = SampleScratch::default();
        // Lazily: a draw can cost many emptiness searches, and the first two usually differ.
        let mut draws = (0..PROBE_SAMPLES).filter_map(|j| {
            sampler
                .sample(&mut rng::stream(0x5EED, j), &mut scratch)
                .ok()
        });
        let differs = draws.next().is_some_and(|first| {
            draws.any(|c| {
                matches!(
                    first.shortest_distinguishing_word(&c, sampler.max_product_states),
                    Ok(Some(_))
                )
            })
        });
        if !differs {
            return Err(Error::invalid(
                "sampler",
                format!(
                    "drew no two conjunctions with different languages in {PROBE_SAMPLES} \
                     draws; the bisimulation game needs a sampler whose tasks differ"
                ),
            ));
        }
        Ok(PairSource::Conjunctions(sampler))
    }

    /// A uniform draw from `pairs`, each canonicalised.
    ///
    /// # Errors
    /// [`Error::Invalid`] (`pairs`) if the list is empty, mixes alphabets, or holds a pair of
    /// bisimilar DFAs or a DFA with an accepting state that is not a sink.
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
            for (side, d) in [l, r].into_iter().enumerate() {
                if let Some(why) = d.sink_violation() {
                    return Err(Error::invalid(
                        "pairs",
                        format!("pair {i}, DFA {side}: {why}; accepting states must be sinks"),
                    ));
                }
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
            PairSource::Conjunctions(s) => s.n_tokens(),
        }
    }

    /// The largest number of states a drawn DFA (or conjunct) can have.
    #[must_use]
    pub fn max_states(&self) -> usize {
        match self {
            PairSource::Sampler(s) => s.max_states(),
            PairSource::Pairs(p) => p
                .iter()
                .map(|(l, r)| l.n_states().max(r.n_states()))
                .max()
                .unwrap_or(1),
            PairSource::Conjunctions(s) => s.max_states(),
        }
    }

    /// The largest number of conjuncts a drawn task can have, `None` for DFA pairs.
    #[must_use]
    pub fn max_conjuncts(&self) -> Option<usize> {
        match self {
            PairSource::Conjunctions(s) => Some(s.max_conjuncts),
            _ => None,
        }
    }
}

/// Options of [`BisimVec::new`]; [`Default`] is the JAX `DFABisimEnv`'s: ternary reward, 100
/// steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BisimConfig {
    /// State capacity `S` of the observation; `None`: the source's largest DFA.
    pub max_states: Option<usize>,
    /// Conjunct capacity `C` of the observation of conjunction games; `None`: the source's
    /// largest draw. Must be `None` for DFA pairs.
    pub max_conjuncts: Option<usize>,
    /// Binary reward (rejection gives 0 and does not end the episode) instead of ternary.
    pub binary_reward: bool,
    /// Episodes are truncated after this many steps.
    pub max_episode_steps: u32,
}

impl Default for BisimConfig {
    fn default() -> Self {
        Self {
            max_states: None,
            max_conjuncts: None,
            binary_reward: false,
            max_episode_steps: DEFAULT_MAX_EPISODE_STEPS,
        }
    }
}

/// Buffer sizes per env.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// State capacity `S` of each observed DFA (of each conjunct).
    pub max_states: usize,
    /// Alphabet size `K` (the number of actions).
    pub n_tokens: usize,
    /// Conjunct capacity `C` of conjunction games, `None` for DFA pairs.
    pub max_conjuncts: Option<usize>,
}

impl Dims {
    /// The sizes of one side's task observation.
    #[must_use]
    pub fn task(&self) -> TaskDims {
        TaskDims::new(self.max_conjuncts, self.max_states, self.n_tokens)
    }
}

/// A [`buffers!`](crate::buffers) declaration over `Dims` whose fields end with both sides'
/// task rows (`left_*`, then `right_*`; the conjunct counts last, as conditional fields must
/// be), and `sides(j, dims)`, env `j`'s two task rows: the observation and the saved state
/// hold the same task fields.
macro_rules! with_sides {
    ($(#[$meta:meta])* $Mut:ident / $Owned:ident ($d:ident: Dims) { $($head:tt)* }) => {
        crate::buffers! {
            $(#[$meta])*
            $Mut / $Owned ($d: Dims) {
                $($head)*
                /// `[N, S, K]` transitions of the left task `A` (`[N, C, S, K]` for
                /// conjunctions).
                left_transitions: u8 = [$d.max_states, $d.n_tokens] [per $d.max_conjuncts],
                /// `[N, S]` acceptance of `A` (`[N, C, S]`).
                left_accepting: bool = [$d.max_states] [per $d.max_conjuncts],
                /// `[N]` state count of `A` (`[N, C]`).
                left_n_states: i64 = [] [per $d.max_conjuncts],
                /// `[N, S, K]` transitions of the right task `A′` (`[N, C, S, K]`).
                right_transitions: u8 = [$d.max_states, $d.n_tokens] [per $d.max_conjuncts],
                /// `[N, S]` acceptance of `A′` (`[N, C, S]`).
                right_accepting: bool = [$d.max_states] [per $d.max_conjuncts],
                /// `[N]` state count of `A′` (`[N, C]`).
                right_n_states: i64 = [] [per $d.max_conjuncts],
                /// `[N]` conjunct count of `A` (conjunctions only).
                left_n_conjuncts: i64 = [] if $d.max_conjuncts.is_some(),
                /// `[N]` conjunct count of `A′` (conjunctions only).
                right_n_conjuncts: i64 = [] if $d.max_conjuncts.is_some(),
            }
        }

        /// Both sides' task rows of env `j`.
        impl $Mut<'_> {
            #[inline(always)]
            fn sides(&mut self, j: usize, d: &TaskDims) -> [TaskRowMut<'_>; 2] {
                let r = d.rows();
                let (s, k) = (d.max_states, d.n_tokens);
                let c = usize::from(d.conjunctions());
                [
                    TaskRowMut {
                        transitions: &mut self.left_transitions[j * r * s * k..(j + 1) * r * s * k],
                        accepting: &mut self.left_accepting[j * r * s..(j + 1) * r * s],
                        n_states: &mut self.left_n_states[j * r..(j + 1) * r],
                        n_conjuncts: &mut self.left_n_conjuncts[j * c..(j + 1) * c],
                    },
                    TaskRowMut {
                        transitions: &mut self.right_transitions
                            [j * r * s * k..(j + 1) * r * s * k],
                        accepting: &mut self.right_accepting[j * r * s..(j + 1) * r * s],
                        n_states: &mut self.right_n_states[j * r..(j + 1) * r],
                        n_conjuncts: &mut self.right_n_conjuncts[j * c..(j + 1) * c],
                    },
                ]
            }
        }
    };
}

with_sides! {
    /// The observation buffers of `N` games: both tasks, padded and canonical (a conjunction
    /// as [`crate::dfa::cdfa::CdfaBatch`] pads it: `[N, C, ...]` and `n_conjuncts`).
    ObsMut / ObsBuffers (d: Dims) {}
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
        /// `[N]` whether either task changed.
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

with_sides! {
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

/// A task kind the game is played on: how a pair that differs is drawn.
trait GameTasks: TaskLayer {
    /// Draws into row `j` of `left` and `right` a new pair from `source` that differs.
    fn draw_pair(
        left: &mut Self,
        right: &mut Self,
        j: usize,
        source: &PairSource,
        tasks: &Self::Source,
        rng: &mut Rng,
    ) -> Result<()>;
}

/// The error of a sampler that keeps drawing pairs that do not differ.
fn too_many_redraws() -> Error {
    Error::invalid(
        "sampler",
        format!("drew {MAX_REDRAWS} bisimilar pairs in a row"),
    )
}

impl GameTasks for DfaTasks {
    fn draw_pair(
        left: &mut Self,
        right: &mut Self,
        j: usize,
        source: &PairSource,
        tasks: &Sampler,
        rng: &mut Rng,
    ) -> Result<()> {
        if let PairSource::Pairs(p) = source {
            let (l, r) = &p[rng.random_range(0..p.len())];
            left.set(j, l);
            right.set(j, r);
            return Ok(());
        }
        for _ in 0..MAX_REDRAWS {
            left.draw(j, tasks, rng);
            right.draw(j, tasks, rng);
            // Samples are canonical: structural equality is bisimilarity.
            if !left.same(j, right) {
                return Ok(());
            }
        }
        Err(too_many_redraws())
    }
}

impl GameTasks for CdfaTasks {
    fn draw_pair(
        left: &mut Self,
        right: &mut Self,
        j: usize,
        _: &PairSource,
        tasks: &CdfaSampler,
        rng: &mut Rng,
    ) -> Result<()> {
        for _ in 0..MAX_REDRAWS {
            left.draw(j, tasks, rng);
            right.draw(j, tasks, rng);
            if left.same(j, right) {
                continue;
            }
            // Structurally different conjunctions can still accept the same language.
            if matches!(left.languages_differ(right, j, tasks), Ok(true)) {
                return Ok(());
            }
        }
        Err(too_many_redraws())
    }
}

/// A contiguous run of envs, stepped by one thread.
#[derive(Clone, Debug)]
struct Chunk<T> {
    left: T,
    right: T,
    rng: Vec<Rng>,
    status: Vec<Status>,
    elapsed: Vec<u32>,
    ret: Vec<i32>,
    /// The ternary reward of each side's current task (a task that does not change keeps it).
    rewards: Vec<[i32; 2]>,
}

/// Ternary `r` as the game counts it: rejection is 0 with binary rewards.
#[inline(always)]
fn scored(r: i32, binary: bool) -> i32 {
    if binary {
        r.max(0)
    } else {
        r
    }
}

impl<T: GameTasks> Chunk<T> {
    fn new(n: usize, first: u64, d: &Dims) -> Result<Self> {
        Ok(Self {
            left: T::new(n, d.task())?,
            right: T::new(n, d.task())?,
            rng: (first..first + n as u64)
                .map(|i| rng::stream(0, i))
                .collect(),
            status: vec![Status::Fresh; n],
            elapsed: vec![0; n],
            ret: vec![0; n],
            rewards: vec![[0, 0]; n],
        })
    }

    fn len(&self) -> usize {
        self.rng.len()
    }

    /// Draws a new pair that differs into row `j` and starts its episode.
    fn draw(&mut self, j: usize, source: &PairSource, tasks: &T::Source) -> Result<()> {
        T::draw_pair(
            &mut self.left,
            &mut self.right,
            j,
            source,
            tasks,
            &mut self.rng[j],
        )?;
        self.rewards[j] = [self.left.reward(j, tasks), self.right.reward(j, tasks)];
        self.status[j] = Status::Running;
        self.elapsed[j] = 0;
        self.ret[j] = 0;
        Ok(())
    }

    /// Writes game `j` into row `j` of `obs`.
    #[inline(always)]
    fn write(&self, j: usize, obs: &mut ObsMut<'_>, d: &TaskDims) {
        let [l, r] = obs.sides(j, d);
        self.left.write(j, l);
        self.right.write(j, r);
    }

    fn reset(
        &mut self,
        mask: Option<&[bool]>,
        source: &PairSource,
        tasks: &T::Source,
        mut obs: ObsMut<'_>,
        d: &Dims,
    ) -> Result<()> {
        let td = d.task();
        for j in 0..self.len() {
            if mask.is_none_or(|m| m[j]) {
                self.draw(j, source, tasks)?;
            }
            self.write(j, &mut obs, &td);
        }
        Ok(())
    }

    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        actions: &[i64],
        mode: AutoresetMode,
        cfg: &BisimConfig,
        source: &PairSource,
        tasks: &T::Source,
        mut out: Out<'_>,
        d: &Dims,
    ) -> Result<()> {
        let td = d.task();
        for (j, &action) in actions.iter().enumerate() {
            let st = &mut out.step;
            if self.status[j] == Status::Ended {
                // Only next-step autoreset gets here (checked): reset, ignoring the action.
                self.draw(j, source, tasks)?;
                st.reward[j] = 0.0;
                st.terminated[j] = false;
                st.truncated[j] = false;
                st.label[j] = -1;
                st.task_changed[j] = false;
                st.stepped[j] = false;
                st.success[j] = false;
                st.episode_return[j] = 0.0;
                st.episode_length[j] = 0;
                self.write(j, &mut out.obs, &td);
                continue;
            }
            let a = action as usize;
            let changed_l = self.left.advance(j, a, tasks);
            let changed_r = self.right.advance(j, a, tasks);
            let [was_l, was_r] = self.rewards[j];
            let now = [changed_l.unwrap_or(was_l), changed_r.unwrap_or(was_r)];
            self.rewards[j] = now;
            let (rl, rr) = (
                scored(now[0], cfg.binary_reward),
                scored(now[1], cfg.binary_reward),
            );
            let reward = rl - rr;
            self.elapsed[j] += 1;
            self.ret[j] += reward;
            let terminated = rl != 0 || rr != 0;
            let truncated = self.elapsed[j] >= cfg.max_episode_steps;
            st.reward[j] = reward as f32;
            st.terminated[j] = terminated;
            st.truncated[j] = truncated;
            st.label[j] = action;
            st.task_changed[j] = changed_l.is_some() || changed_r.is_some();
            st.stepped[j] = true;
            st.success[j] = terminated && reward > 0;
            st.episode_return[j] = self.ret[j] as f32;
            st.episode_length[j] = i64::from(self.elapsed[j]);
            let done = terminated || truncated;
            if done {
                self.status[j] = Status::Ended;
                if mode == AutoresetMode::SameStep {
                    if let Some(f) = out.final_obs.as_mut() {
                        self.write(j, f, &td);
                    }
                    self.draw(j, source, tasks)?;
                }
            }
            self.write(j, &mut out.obs, &td);
            if !done && mode == AutoresetMode::SameStep {
                if let Some(f) = out.final_obs.as_mut() {
                    f.copy_row_from(&out.obs, j, d);
                }
            }
        }
        Ok(())
    }
}

/// The games of a [`BisimVec`], monomorphised by task kind.
#[derive(Clone, Debug)]
enum Games {
    /// DFA pairs; the task layer's source is the sampler (for a pair list, a list of its DFAs,
    /// never drawn from: pairs are drawn whole).
    Dfa(Chunked<Chunk<DfaTasks>>, Sampler),
    /// Conjunction pairs.
    Cdfa(Chunked<Chunk<CdfaTasks>>, CdfaSampler),
}

/// Runs `$body` with `$c` bound to the chunks and `$t` to the task source, whatever the kind.
macro_rules! with_games {
    ($games:expr, $c:ident, $t:ident => $body:expr) => {
        match $games {
            Games::Dfa($c, $t) => $body,
            Games::Cdfa($c, $t) => $body,
        }
    };
}

/// `N` bisimulation games stepped together (see the [module docs](self)).
#[derive(Clone, Debug)]
pub struct BisimVec {
    cfg: BisimConfig,
    source: PairSource,
    dims: Dims,
    first_index: u64,
    games: Games,
}

impl BisimVec {
    /// `num_envs` games drawing their pairs from `source`, env `i` using seed stream
    /// `first_index + i`; reset them before stepping.
    ///
    /// # Errors
    /// [`Error::Invalid`] if `num_envs` is out of `1..=MAX_ENVS`, `max_episode_steps` is 0,
    /// `max_states` is smaller than the source's largest DFA or larger than 256, or
    /// `max_conjuncts` is given for DFA pairs or does not fit the conjunction source (see
    /// [`check_conjunctions`], which also bounds every product search of its games).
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
        let max_conjuncts = match (source.max_conjuncts(), cfg.max_conjuncts) {
            (None, Some(_)) => {
                return Err(Error::invalid(
                    "max_conjuncts",
                    "only conjunction games have conjuncts; give a compositional sampler",
                ))
            }
            (None, None) => None,
            (Some(m), c) => Some(c.unwrap_or(m)),
        };
        let dims = Dims {
            max_states: s,
            n_tokens: source.n_tokens(),
            max_conjuncts,
        };
        let k = dims.n_tokens;
        let make = |first: usize| first_index + first as u64;
        let games = match &source {
            PairSource::Sampler(sampler) => Games::Dfa(
                Chunked::new(num_envs, |first, n| Chunk::new(n, make(first), &dims))?,
                sampler.clone(),
            ),
            PairSource::Pairs(p) => {
                let mut all = Vec::with_capacity(2 * p.len());
                for (l, r) in p {
                    check_fits(l, s, k)?;
                    check_fits(r, s, k)?;
                    all.extend([l.clone(), r.clone()]);
                }
                Games::Dfa(
                    Chunked::new(num_envs, |first, n| Chunk::new(n, make(first), &dims))?,
                    Sampler::List(all),
                )
            }
            PairSource::Conjunctions(sampler) => {
                check_conjunctions(sampler, &dims.task())?;
                Games::Cdfa(
                    Chunked::new(num_envs, |first, n| Chunk::new(n, make(first), &dims))?,
                    sampler.clone(),
                )
            }
        };
        Ok(Self {
            cfg,
            source,
            dims,
            first_index,
            games,
        })
    }

    /// State capacity `S` of each observed DFA.
    #[must_use]
    pub fn max_states(&self) -> usize {
        self.dims.max_states
    }

    /// Size of the alphabet `K` (the number of actions).
    #[must_use]
    pub fn n_tokens(&self) -> usize {
        self.dims.n_tokens
    }

    /// Conjunct capacity `C` of conjunction games, `None` for DFA pairs.
    #[must_use]
    pub fn max_conjuncts(&self) -> Option<usize> {
        self.dims.max_conjuncts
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
        with_games!(&mut self.games, c, _t => c.set_par_min_envs(n));
    }

    /// Game `i`'s current pair as conjunctions (a DFA is the conjunction of one).
    ///
    /// # Errors
    /// [`Error::Invalid`] (`i`) if `i >= num_envs`.
    pub fn pair(&self, i: usize) -> Result<(Cdfa, Cdfa)> {
        self.check_index(i)?;
        let k = self.dims.n_tokens;
        match &self.games {
            Games::Dfa(c, _) => {
                let (c, j) = c.locate(i);
                let one = |d: Dfa| Cdfa::from_canonical(k, vec![d]);
                Ok((one(c.left.get(j))?, one(c.right.get(j))?))
            }
            Games::Cdfa(c, _) => {
                let (c, j) = c.locate(i);
                Ok((c.left.get(j), c.right.get(j)))
            }
        }
    }

    fn check_index(&self, i: usize) -> Result<()> {
        let n = self.num_envs();
        if i >= n {
            return Err(Error::invalid("i", format!("{i} is outside 0..{n}")));
        }
        Ok(())
    }

    /// The current left DFA of game `i`.
    ///
    /// # Errors
    /// [`Error::Invalid`] (`i`) if `i >= num_envs` or in a conjunction game (see
    /// [`BisimVec::pair`]).
    pub fn left(&self, i: usize) -> Result<Dfa> {
        self.side(i, |c, j| c.left.get(j))
    }

    /// The current right DFA of game `i`.
    ///
    /// # Errors
    /// [`Error::Invalid`] (`i`) if `i >= num_envs` or in a conjunction game (see
    /// [`BisimVec::pair`]).
    pub fn right(&self, i: usize) -> Result<Dfa> {
        self.side(i, |c, j| c.right.get(j))
    }

    fn side(&self, i: usize, get: impl Fn(&Chunk<DfaTasks>, usize) -> Dfa) -> Result<Dfa> {
        self.check_index(i)?;
        match &self.games {
            Games::Dfa(c, _) => {
                let (c, j) = c.locate(i);
                Ok(get(c, j))
            }
            Games::Cdfa(..) => Err(Error::invalid(
                "i",
                "the game's tasks are conjunctions: use pair(i)",
            )),
        }
    }

    /// Steps taken in the current episode of game `i`.
    ///
    /// # Panics
    /// If `i >= num_envs`.
    #[must_use]
    pub fn elapsed(&self, i: usize) -> u32 {
        with_games!(&self.games, c, _t => {
            let (c, j) = c.locate(i);
            c.elapsed[j]
        })
    }

    /// Whether the last step of game `i` ended its episode (and it has not been reset since).
    ///
    /// # Panics
    /// If `i >= num_envs`.
    #[must_use]
    pub fn is_ended(&self, i: usize) -> bool {
        with_games!(&self.games, c, _t => {
            let (c, j) = c.locate(i);
            c.status[j] == Status::Ended
        })
    }

    /// Writes the return and the number of steps of every env's current episode so far.
    ///
    /// # Errors
    /// [`Error::Invalid`] for buffers of the wrong length.
    pub fn episode_stats(&self, ret: &mut [f32], len: &mut [i64]) -> Result<()> {
        let n = self.num_envs();
        crate::error::check_len("episode_return", ret.len(), n)?;
        crate::error::check_len("episode_length", len.len(), n)?;
        with_games!(&self.games, chunks, _t => {
            let all = chunks.iter().flat_map(|c| c.ret.iter().zip(&c.elapsed));
            for ((r, l), (&cr, &cl)) in ret.iter_mut().zip(len.iter_mut()).zip(all) {
                *r = cr as f32;
                *l = i64::from(cl);
            }
        });
        Ok(())
    }
}

/// Game `i`'s saved state, checked (see [`VecEnv::load`]).
type Saved<T> = (Status, u32, i32, T, T);

/// Reads and checks every game of `st` before anything changes.
fn check_state<T: GameTasks>(
    st: &mut StateMut<'_>,
    d: &Dims,
    cfg: &BisimConfig,
    src: &T::Source,
) -> Result<Vec<Saved<T::Task>>> {
    let (n, td) = (st.status.len(), d.task());
    let mut games = Vec::with_capacity(n);
    for i in 0..n {
        let status = Status::from_code(st.status[i])?;
        let elapsed = check_elapsed("game", i, status, st.elapsed[i], cfg.max_episode_steps)?;
        let ret = i32::try_from(st.episode_return[i]).map_err(|_| {
            Error::invalid(
                "state",
                format!(
                    "game {i}: episode_return {} is out of range",
                    st.episode_return[i]
                ),
            )
        })?;
        let [l, r] = st.sides(i, &td);
        let l = T::parse(l, &td, src, i)?;
        let r = T::parse(r, &td, src, i)?;
        games.push((status, elapsed, ret, l, r));
    }
    Ok(games)
}

/// Restores checked games into `chunks`.
fn restore<T: GameTasks>(
    chunks: &mut Chunked<Chunk<T>>,
    st: &StateMut<'_>,
    games: Vec<Saved<T::Task>>,
    tasks: &T::Source,
) {
    for (i, (status, elapsed, ret, l, r)) in games.into_iter().enumerate() {
        let (c, j) = chunks.locate_mut(i);
        c.rng[j] = load_rng(&st.rng[i * RNG_BYTES..(i + 1) * RNG_BYTES]);
        c.status[j] = status;
        c.elapsed[j] = elapsed;
        c.ret[j] = ret;
        c.left.set(j, &l);
        c.right.set(j, &r);
        c.rewards[j] = [c.left.reward(j, tasks), c.right.reward(j, tasks)];
    }
}

impl VecEnv for BisimVec {
    type Dims = Dims;
    type Obs<'a> = ObsMut<'a>;
    type Step<'a> = StepMut<'a>;
    type State<'a> = StateMut<'a>;

    fn save(&self, mut out: StateMut<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        out.check(n, &d)?;
        let td = d.task();
        for i in 0..n {
            with_games!(&self.games, chunks, _t => {
                let (c, j) = chunks.locate(i);
                save_rng(&c.rng[j], &mut out.rng[i * RNG_BYTES..(i + 1) * RNG_BYTES]);
                out.status[i] = c.status[j].code();
                out.elapsed[i] = i64::from(c.elapsed[j]);
                out.episode_return[i] = i64::from(c.ret[j]);
                let [l, r] = out.sides(i, &td);
                c.left.write(j, l);
                c.right.write(j, r);
            });
        }
        Ok(())
    }

    fn load(&mut self, mut st: StateMut<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        st.check(n, &d)?;
        // Check everything first, so that a bad state changes nothing.
        match &mut self.games {
            Games::Dfa(chunks, tasks) => {
                let games = check_state::<DfaTasks>(&mut st, &d, &self.cfg, tasks)?;
                restore(chunks, &st, games, tasks);
            }
            Games::Cdfa(chunks, tasks) => {
                let games = check_state::<CdfaTasks>(&mut st, &d, &self.cfg, tasks)?;
                restore(chunks, &st, games, tasks);
            }
        }
        Ok(())
    }

    fn num_envs(&self) -> usize {
        with_games!(&self.games, c, _t => c.num_envs())
    }

    fn dims(&self) -> Dims {
        self.dims
    }

    fn action_shape(&self) -> Vec<usize> {
        Vec::new()
    }

    /// Also [`Error::Invalid`] (`sampler`), with the batch partly reset, if a sampler keeps
    /// drawing bisimilar pairs.
    fn reset(&mut self, mask: Option<&[bool]>, seeds: Seeds<'_>, obs: ObsMut<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        obs.check(n, &d)?;
        let first_index = self.first_index;
        let source = &self.source;
        with_games!(&mut self.games, chunks, tasks => {
            check_mask(mask, n, |i| {
                let (c, j) = chunks.locate(i);
                c.status[j]
            })?;
            seeds.check(n)?;
            for i in 0..n {
                if mask.is_none_or(|m| m[i]) {
                    if let Some(g) = seeds.stream(i, first_index + i as u64) {
                        let (c, j) = chunks.locate_mut(i);
                        c.rng[j] = g;
                    }
                }
            }
            let tasks = &*tasks;
            chunks.run(
                obs,
                &|o: ObsMut<'_>, k| o.split_at(k, &d),
                &|c, first, o| {
                    c.reset(mask.map(|m| &m[first..first + c.len()]), source, tasks, o, &d)
                },
            )
        })
    }

    /// Actions are tokens in `0..n_tokens`. Also [`Error::Invalid`] (`sampler`), with the batch
    /// partly stepped, if a sampler draws 65,536 bisimilar pairs in a row, which
    /// [`PairSource::sampler`]'s probe makes unlikely.
    fn step(&mut self, actions: &[i64], mode: AutoresetMode, out: Out<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        check_actions(actions, n, None, d.n_tokens, "the tokens of the DFAs")?;
        out.check(n, &d, mode == AutoresetMode::SameStep)?;
        let cfg = self.cfg;
        let source = &self.source;
        with_games!(&mut self.games, chunks, tasks => {
            for (c, chunk) in chunks.iter().enumerate() {
                for (j, st) in chunk.status.iter().enumerate() {
                    st.check_step(c * CHUNK + j, mode)?;
                }
            }
            let tasks = &*tasks;
            chunks.run(out, &|o: Out<'_>, k| o.split_at(k, &d), &|c, first, o| {
                c.step(&actions[first..first + c.len()], mode, &cfg, source, tasks, o, &d)
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dfa::batch::{self, Shape};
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
                assert_eq!(l, env.left(i).unwrap());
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
            let before: Vec<(Dfa, Dfa)> = (0..n)
                .map(|i| (env.left(i).unwrap(), env.right(i).unwrap()))
                .collect();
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
        // "Never token 0": an accepting state that leaves.
        let never_0 = Dfa::new(2, vec![1, 0, 1, 1], vec![true, false], 0).unwrap();
        assert!(matches!(
            PairSource::pairs(&[(d.clone(), never_0)]),
            Err(Error::Invalid { arg: "pairs", .. })
        ));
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
        // Conjunctions of one DFA and its bisimilar copies all accept one language.
        let copy = Dfa::new(2, vec![1, 0, 1, 1, 2, 2], vec![false, true, true], 0).unwrap();
        let same = Sampler::list(&[d.clone(), copy]).unwrap();
        assert!(matches!(
            PairSource::conjunctions(CdfaSampler::new(same)),
            Err(Error::Invalid { arg: "sampler", .. })
        ));
        let two = Sampler::list(&[d, Dfa::trivial(2, true)]).unwrap();
        assert!(PairSource::conjunctions(CdfaSampler::new(two)).is_ok());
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

    fn conjunction_game(n: usize, binary: bool) -> (BisimVec, Buffers) {
        let sampler = CdfaSampler {
            max_conjuncts: 3,
            ..CdfaSampler::new(Sampler::Generated(Generator::new(Kind::Rad, 10)))
        };
        let cfg = BisimConfig {
            binary_reward: binary,
            ..BisimConfig::default()
        };
        let env = BisimVec::new(PairSource::conjunctions(sampler).unwrap(), cfg, n, 3).unwrap();
        let b = Buffers::new(n, &env.dims());
        (env, b)
    }

    #[test]
    fn conjunction_games_follow_cdfa_progression_and_reward() {
        const BOUND: usize = 1 << 20;
        for binary in [false, true] {
            let n = 40;
            let (mut env, mut b) = conjunction_game(n, binary);
            env.set_par_min_envs(2);
            let d = env.dims();
            assert_eq!(d.max_conjuncts, Some(3));
            env.reset(None, Seeds::All(1), b.obs.view()).unwrap();
            let mut pairs: Vec<(Cdfa, Cdfa)> = (0..n).map(|i| env.pair(i).unwrap()).collect();
            let (mut rewarded, mut ended) = (0, 0);
            for t in 0..60 {
                for (i, (l, r)) in pairs.iter().enumerate() {
                    // Every drawn pair differs in language; the observation holds it.
                    if env.elapsed(i) == 0 {
                        assert!(l.shortest_distinguishing_word(r, BOUND).unwrap().is_some());
                    }
                    assert_eq!(b.obs.left_n_conjuncts[i], l.n_conjuncts() as i64);
                    assert_eq!(b.obs.right_n_conjuncts[i], r.n_conjuncts() as i64);
                }
                let actions: Vec<i64> = (0..n).map(|i| ((i * 7 + t * 3) % 10) as i64).collect();
                env.step(&actions, AutoresetMode::NextStep, b.out())
                    .unwrap();
                for i in 0..n {
                    let now = env.pair(i).unwrap();
                    if b.step.stepped[i] {
                        let (l, r) = &pairs[i];
                        let (l, r) = (
                            l.advance(&[actions[i]]).unwrap(),
                            r.advance(&[actions[i]]).unwrap(),
                        );
                        let score = |c: &Cdfa| c.reward(binary, BOUND).unwrap();
                        let (rl, rr) = (score(&l), score(&r));
                        assert_eq!(b.step.reward[i], (rl - rr) as f32, "step {t} env {i}");
                        assert_eq!(b.step.terminated[i], rl != 0 || rr != 0);
                        assert_eq!(b.step.task_changed[i], l != pairs[i].0 || r != pairs[i].1);
                        assert_eq!(now, (l, r));
                        rewarded += usize::from(b.step.reward[i] != 0.0);
                        ended += usize::from(b.step.terminated[i]);
                    }
                    pairs[i] = now;
                }
            }
            assert!(rewarded > 10 && ended > 10, "{rewarded} {ended}");
            assert!(env.left(0).is_err());
            let e = env.pair(n).unwrap_err().to_string();
            assert_eq!(e, format!("i: {n} is outside 0..{n}"));
        }
    }

    #[test]
    fn conjunction_games_save_load_and_batch_independence() {
        let (mut a, mut ba) = conjunction_game(9, false);
        let (mut big, mut bb) = conjunction_game(300, false);
        big.set_par_min_envs(2);
        a.reset(None, Seeds::All(4), ba.obs.view()).unwrap();
        big.reset(None, Seeds::All(4), bb.obs.view()).unwrap();
        let d = a.dims();
        let mut saved = StateBuffers::new(9, &d);
        for t in 0..30 {
            if t == 10 {
                a.save(saved.view()).unwrap();
            }
            let actions: Vec<i64> = (0..300).map(|i| ((i + t) % 10) as i64).collect();
            a.step(&actions[..9], AutoresetMode::SameStep, ba.out())
                .unwrap();
            big.step(&actions, AutoresetMode::SameStep, bb.out())
                .unwrap();
            for i in 0..9 {
                assert_eq!(a.pair(i).unwrap(), big.pair(i).unwrap());
                assert_eq!(ba.step.reward[i], bb.step.reward[i]);
            }
        }
        // Loading the state of step 10 replays the same games.
        let (mut c, mut bc) = conjunction_game(9, false);
        c.load(saved.view()).unwrap();
        a.load(saved.view()).unwrap();
        for t in 10..30 {
            let actions: Vec<i64> = (0..9).map(|i| ((i + t) % 10) as i64).collect();
            a.step(&actions, AutoresetMode::SameStep, ba.out()).unwrap();
            c.step(&actions, AutoresetMode::SameStep, bc.out()).unwrap();
            assert_eq!(ba, bc);
        }
        // A tampered conjunct count is refused and changes nothing.
        let before: Vec<_> = (0..9).map(|i| c.pair(i).unwrap()).collect();
        saved.left_n_conjuncts[2] = 7;
        assert!(matches!(
            c.load(saved.view()),
            Err(Error::Invalid { arg: "state", .. })
        ));
        assert_eq!(
            (0..9).map(|i| c.pair(i).unwrap()).collect::<Vec<_>>(),
            before
        );
        // Conjunct capacity: only conjunction games have one, and it holds the largest draw.
        let cfg = BisimConfig {
            max_conjuncts: Some(2),
            ..BisimConfig::default()
        };
        assert!(matches!(
            BisimVec::new(a.source().clone(), cfg, 1, 0),
            Err(Error::Invalid {
                arg: "max_conjuncts",
                ..
            })
        ));
        assert!(matches!(
            BisimVec::new(rad(), cfg, 1, 0),
            Err(Error::Invalid {
                arg: "max_conjuncts",
                ..
            })
        ));
    }
}
