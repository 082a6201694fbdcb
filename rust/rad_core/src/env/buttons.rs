//! Buttons-and-rooms: multi-agent DFA-task grid worlds (dfa-gym's `TokenEnv` + `DFAWrapper`, as
//! used by ACC-MARL), `N` copies stepped in one call.
//!
//! # Overview
//! - [`Config`]: the map ([`MapSpec`]: a [`Layout`] or random maps), the tasks ([`TaskSpec`]),
//!   rewards, time limit and observation options; [`Config::new`] fills the ACC-MARL defaults.
//! - [`ButtonsVec`]: `N` copies, a [`VecEnv`]: `step` moves every agent of every copy,
//!   progresses every task and writes the caller-owned buffers ([`ObsMut`], [`StepMut`]) under
//!   an [`AutoresetMode`]; `reset` resets the copies of a mask. Nothing is allocated per step.
//!
//! # One step of one copy
//! 1. Every agent moves at once under the rules of [`crate::grid::motion`] (wrap-around, walls judged by
//!    the previous door state, collisions to a fixed point, swaps), then the doors are recomputed.
//! 2. `time += 1`. Each agent's label is the token under it (−1 for none); its task is
//!    progressed by that label in the copy's task layer ([`crate::env::task`]: one row per
//!    agent, a canonical DFA or a canonical conjunction). An agent is *finished* once its task
//!    is accepted or rejected (a DFA of one state; a conjunction whose [`Cdfa::reward`] is ±1);
//!    finished agents stay finished until the copy is reset.
//! 3. Per agent: `terminated = finished`; `truncated = time >= max_episode_steps && !finished`.
//!    The episode ends when every agent is finished (`env_terminated`) or at the time limit
//!    (`env_truncated`, unless every agent finished in that same step).
//! 4. Rewards: when the episode ends, every agent gets the **team reward** `min_j R(task_j)` with
//!    `R` the binary (1 accepted, else 0) or ternary (+1 accepted, −1 rejected, else 0) reward:
//!    1 exactly when every task is accepted (dfa-gym `DFAWrapper`). With `gamma` set, an agent
//!    that finishes in this step also gets the potential-based shaping term
//!    `gamma * R(new) - R(old)` of ACC-MARL (`R(old) = 0` for a task that was not finished).
//!
//! # Finished agents (dfa-gym bug #9, our choice)
//! In dfa-gym a finished agent keeps acting, emits `done` every step, and PBRS charges it
//! `gamma - 1` per waiting step. Here:
//! - [`Finished::Act`] (default): finished agents keep acting — their bodies still block cells
//!   and press buttons, which is how ACC-MARL's helper agents (those given the trivially accepting
//!   task) hold doors for the others — and they receive the team reward when the episode ends, but
//!   **no shaping after finishing** (no `gamma - 1` drain). `terminated` stays true for them.
//! - [`Finished::Stop`]: a finished agent stops: its actions are ignored (it stands still, still
//!   occupying its cell and pressing the button under it). Agents whose task is already finished
//!   at reset (the trivial task) are still reported terminated only by the first step, as in
//!   dfa-gym, but never move.
//!
//! # Observation of agent `i` (all `uint8` planes are egocentric: agent `i` at `(0, 0)`)
//! `grid [C, H, W]` with, in order: `[0]` self; if `wall_channels`, `[1]` walls (doors included)
//! and `[2]` walls currently blocking; `n_tokens` token planes; `n_agents − 1` planes of the other
//! agents in increasing index; 3 planes per button (all its cells, its pressable cells, its
//! doors). Then `task`: the canonical DFAs of all agents, **own first**, then the others in
//! increasing index: `transitions [A, S, K]`, `accepting [A, S]`, `n_states [A]`; with
//! [`Config::conjunctions`], their conjunctions padded as [`CdfaBatch`](crate::dfa::cdfa::CdfaBatch)
//! pads them, in the same order: `transitions [A, C, S, K]`, `accepting [A, C, S]`, `n_states
//! [A, C]`, `n_conjuncts [A]`. A trivial task is then the empty conjunction.
//!
//! dfa-gym draws the `(−1, −1)` padding of tokens and buttons that occur fewer times than the
//! most frequent one at cell `(H−1, W−1)` (bug #6, "phantom tokens"); here padding is not drawn
//! unless [`Config::phantom_padding`] asks for the artefact (to match policies trained on it).
//! Labels never see it, in both.
//!
//! Not offered: dfa-gym's `collision_reward` path (its authors flag it as unfinished, bug #7; it
//! kills colliding agents and leaves them overlapping). Collisions always just block.
//!
//! # Step outputs
//! Per agent (`[N, A]`): `reward`, `terminated`, `truncated`, `label`, `task_changed`,
//! `episode_return`; per copy (`[N]`): `env_terminated`, `env_truncated`, `stepped`,
//! `success` (the episode ended with every task accepted) and `episode_length`. The episode of
//! a copy, for autoreset and [`Status`], is the copy's: it ends with `env_terminated` or
//! `env_truncated`.
//!
//! # Seeding
//! Copy `i` draws its maps (random mode), task assignment and task samples from
//! [`rng::stream`]`(seed, first_index + i)` and keeps drawing from it for later episodes (see
//! [`crate::env`]).

use rand::RngExt;

use super::buffers::Rows;
use super::driver::{Chunked, CHUNK};
use super::task::{
    check_conjunctions, CdfaTasks, Conjunctions, DfaTasks, TaskDims, TaskLayer, TaskRows,
};
use super::{
    check_actions, check_elapsed, check_mask, check_num_envs, load_rng, save_rng, AutoresetMode,
    Seeds, Status, StepOut, VecEnv, RNG_BYTES,
};
use crate::dfa::batch::{check_fits, Shape};
use crate::dfa::cdfa::{Cdfa, CdfaSampler};
use crate::dfa::sampler::Sampler;
use crate::dfa::Dfa;
use crate::error::{Error, Result};
use crate::grid::layout::{check_random_map, sample_random_map, Layout};
use crate::grid::motion::{self, MAX_AGENTS};
use crate::grid::{action::N_ACTIONS, Cell, Geometry};
use crate::rng::{self, Rng};

/// The largest static-channel cache, in bytes (larger maps draw every plane each step).
const MAX_CACHE_BYTES: usize = 8 << 20;

/// Where the map of each episode comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MapSpec {
    /// The same static map every episode.
    Layout(Layout),
    /// A fresh wall-less map per episode: agents and `n_token_repeat` copies of each of
    /// `n_tokens` tokens on distinct uniform cells (dfa-gym's random-map mode).
    Random {
        /// Grid size.
        geometry: Geometry,
        /// Number of agents.
        n_agents: usize,
        /// Number of token ids.
        n_tokens: usize,
        /// Copies of each token.
        n_token_repeat: usize,
    },
}

impl MapSpec {
    fn n_agents(&self) -> usize {
        match self {
            MapSpec::Layout(l) => l.n_agents(),
            MapSpec::Random { n_agents, .. } => *n_agents,
        }
    }

    fn n_tokens(&self) -> usize {
        match self {
            MapSpec::Layout(l) => l.n_tokens(),
            MapSpec::Random { n_tokens, .. } => *n_tokens,
        }
    }
}

/// How tasks are assigned at reset.
#[derive(Clone, Debug, PartialEq)]
pub enum TaskSpec {
    /// Draw each agent's task from `sampler`; with `trivial`, first give a uniform number
    /// `0..n_agents` of agents (chosen uniformly) the trivially accepting task (ACC-MARL's
    /// `DFAWrapper`, so at least one agent always has a real task).
    Sampler {
        /// The source of tasks.
        sampler: Sampler,
        /// Mix in trivially accepting tasks as ACC-MARL does.
        trivial: bool,
    },
    /// The same task per agent every episode (canonicalised).
    Fixed(Vec<Dfa>),
}

/// What a finished agent (task accepted or rejected) does until the episode ends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Finished {
    /// It keeps acting (and can help); see the module docs.
    Act,
    /// It stands still; its actions are ignored.
    Stop,
}

impl Finished {
    /// Parses `"act"` or `"stop"`.
    ///
    /// # Errors
    /// [`Error::Invalid`] (argument `finished`) for another name.
    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "act" => Ok(Finished::Act),
            "stop" => Ok(Finished::Stop),
            _ => Err(Error::invalid(
                "finished",
                format!("expected 'act' or 'stop', got {name:?}"),
            )),
        }
    }
}

/// Everything that defines a buttons-and-rooms environment.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// The map.
    pub map: MapSpec,
    /// Truncation after this many steps (dfa-gym `max_steps_in_episode`, default 100).
    pub max_episode_steps: u32,
    /// Task assignment.
    pub tasks: TaskSpec,
    /// State capacity `S` of the task observation.
    pub max_states: usize,
    /// Binary (`true`, default) or ternary DFA reward.
    pub binary_reward: bool,
    /// Potential-based shaping discount (ACC-MARL's PBRS); `None` (default) for none.
    pub gamma: Option<f32>,
    /// What finished agents do.
    pub finished: Finished,
    /// Draw dfa-gym's padding artefact (phantom tokens and buttons at `(H−1, W−1)`).
    pub phantom_padding: bool,
    /// Whether the wall and blocking-wall planes are part of the observation.
    pub wall_channels: bool,
    /// `Some`: every agent's task is a conjunction of the task sampler's DFAs under this law
    /// ([`crate::env::task`]; only with [`TaskSpec::Sampler`]); `None`: single DFAs.
    pub conjunctions: Option<Conjunctions>,
}

impl Config {
    /// The ACC-MARL defaults on `map`: RAD tasks of up to 5 states over the map's tokens (uniform
    /// size, stutter 0.9) mixed with trivial tasks, binary team reward, no shaping, 100 steps,
    /// finished agents acting, no phantom padding, wall planes iff the map is a layout.
    ///
    /// # Errors
    /// [`Error::Invalid`] if the map has fewer than 2 tokens (RAD tasks need 2).
    pub fn new(map: MapSpec) -> Result<Self> {
        let mut g =
            crate::dfa::sampler::Generator::new(crate::dfa::sampler::Kind::Rad, map.n_tokens());
        g.max_size = 5;
        g.p = None;
        g.validate().map_err(|e| match e {
            Error::Invalid { msg, .. } => Error::invalid(
                "layout",
                format!("the default RAD tasks need at least 2 tokens on the map ({msg})"),
            ),
            e => e,
        })?;
        Ok(Self::with_tasks(
            map,
            TaskSpec::Sampler {
                sampler: Sampler::Generated(g),
                trivial: true,
            },
            5,
        ))
    }

    /// The other defaults of [`Config::new`] with the given tasks and state capacity.
    #[must_use]
    pub fn with_tasks(map: MapSpec, tasks: TaskSpec, max_states: usize) -> Self {
        let wall_channels = matches!(map, MapSpec::Layout(_));
        Self {
            map,
            max_episode_steps: 100,
            tasks,
            max_states,
            binary_reward: true,
            gamma: None,
            finished: Finished::Act,
            phantom_padding: false,
            wall_channels,
            conjunctions: None,
        }
    }

    /// The sizes of one agent's task observation.
    #[must_use]
    pub fn task_dims(&self) -> TaskDims {
        TaskDims::new(
            self.conjunctions.map(|c| c.capacity),
            self.max_states,
            self.map.n_tokens(),
        )
    }
}

/// Channel offsets of the grid observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Channels {
    /// Plane of the walls (the blocking-wall plane follows it), if present.
    pub walls: Option<usize>,
    /// First token plane.
    pub tokens: usize,
    /// First plane of the other agents.
    pub others: usize,
    /// First button plane (3 per button).
    pub buttons: usize,
    /// Number of planes `C`.
    pub total: usize,
}

impl Channels {
    /// The channel layout for these counts (dfa-gym `get_obs`).
    #[must_use]
    pub fn new(wall_channels: bool, n_tokens: usize, n_agents: usize, n_buttons: usize) -> Self {
        let walls = wall_channels.then_some(1);
        let tokens = 1 + 2 * usize::from(wall_channels);
        let others = tokens + n_tokens;
        let buttons = others + n_agents.saturating_sub(1);
        Self {
            walls,
            tokens,
            others,
            buttons,
            total: buttons + 3 * n_buttons,
        }
    }
}

/// Shapes of one copy's outputs; every buffer is `num_envs` times these.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// Agents `A`.
    pub n_agents: usize,
    /// Grid planes `C`.
    pub channels: usize,
    /// Rows `H`.
    pub height: usize,
    /// Columns `W`.
    pub width: usize,
    /// Task state capacity `S`.
    pub max_states: usize,
    /// Task alphabet `K`.
    pub n_tokens: usize,
    /// Token cells drawn per episode (random maps: `K` × repeats; 0 for layouts), part of the
    /// saved state.
    pub token_slots: usize,
    /// Conjunct capacity `C` for conjunction tasks, `None` for single DFAs.
    pub max_conjuncts: Option<usize>,
}

impl Dims {
    /// The sizes of one agent's task observation.
    #[must_use]
    pub fn task(&self) -> TaskDims {
        TaskDims::new(self.max_conjuncts, self.max_states, self.n_tokens)
    }
}

crate::buffers! {
    /// The observation buffers of `N` copies (see the [module docs](self)).
    ObsMut / ObsBuffers (d: Dims) {
        /// `[N, A, C, H, W]` egocentric planes of each agent.
        grid: u8 = [d.n_agents, d.channels, d.height, d.width],
        /// `[N, A, A, S, K]` every agent's task, own first (`[N, A, A, C, S, K]` for
        /// conjunctions).
        transitions: u8 = [d.n_agents, d.n_agents, d.max_states, d.n_tokens]
            [per d.max_conjuncts, at 2],
        /// `[N, A, A, S]` task acceptance, own first (`[N, A, A, C, S]`).
        accepting: bool = [d.n_agents, d.n_agents, d.max_states] [per d.max_conjuncts, at 2],
        /// `[N, A, A]` task state counts, own first (`[N, A, A, C]`).
        n_states: i64 = [d.n_agents, d.n_agents] [per d.max_conjuncts, at 2],
        /// `[N, A, A]` conjunct counts, own first (conjunctions only).
        n_conjuncts: i64 = [d.n_agents, d.n_agents] if d.max_conjuncts.is_some(),
    }
}

crate::buffers! {
    /// The other outputs of one step of `N` copies (the contract of [`crate::env`]).
    StepMut / StepBuffers (d: Dims) {
        /// `[N, A]` rewards.
        reward: f32 = [d.n_agents],
        /// `[N, A]` per-agent termination (task finished).
        terminated: bool = [d.n_agents],
        /// `[N, A]` per-agent truncation (time limit, task unfinished).
        truncated: bool = [d.n_agents],
        /// `[N, A]` the token under each agent after the move (−1 for none, or a reset row).
        label: i64 = [d.n_agents],
        /// `[N, A]` whether each agent's task changed.
        task_changed: bool = [d.n_agents],
        /// `[N]` every task finished.
        env_terminated: bool = [],
        /// `[N]` time limit reached with some task unfinished.
        env_truncated: bool = [],
        /// `[N]` false where the copy was reset instead of stepped.
        stepped: bool = [],
        /// `[N]` whether the episode ended in this step with every task accepted.
        success: bool = [],
        /// `[N, A]` each agent's return so far, this step included.
        episode_return: f32 = [d.n_agents],
        /// `[N]` the episode's length so far, this step included.
        episode_length: i64 = [],
    }
}

crate::buffers! {
    /// The state of `N` copies (see [`VecEnv::save`]).
    StateMut / StateBuffers (d: Dims) {
        /// `[N, 32]` each copy's generator.
        rng: u8 = [RNG_BYTES],
        /// `[N]` [`Status::code`].
        status: u8 = [],
        /// `[N]` steps taken in the episode.
        elapsed: i64 = [],
        /// `[N, A]` each agent's cell, `row * W + col`.
        position: i64 = [d.n_agents],
        /// `[N, A]` each agent's return so far.
        episode_return: f32 = [d.n_agents],
        /// `[N, T]` the cells of this episode's tokens (random maps), token-major.
        token_cells: i64 = [d.token_slots],
        /// `[N, A, S, K]` every agent's task, in index order (`[N, A, C, S, K]` for
        /// conjunctions).
        transitions: u8 = [d.n_agents, d.max_states, d.n_tokens] [per d.max_conjuncts, at 1],
        /// `[N, A, S]` their acceptance (`[N, A, C, S]`).
        accepting: bool = [d.n_agents, d.max_states] [per d.max_conjuncts, at 1],
        /// `[N, A]` their state counts (`[N, A, C]`).
        n_states: i64 = [d.n_agents] [per d.max_conjuncts, at 1],
        /// `[N, A]` their conjunct counts (conjunctions only).
        n_conjuncts: i64 = [d.n_agents] if d.max_conjuncts.is_some(),
    }
}
// Row `j * A + i` is agent `i`'s task in copy `j`.
crate::task_rows!(StateMut);

/// Everything a step of [`ButtonsVec`] writes.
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
    /// Zeroed buffers for `n` copies.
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

/// The read-only part shared by every copy.
#[derive(Debug)]
struct World {
    cfg: Config,
    geometry: Geometry,
    /// Static parts of the map (for random maps: no walls, no buttons, no tokens).
    layout: Layout,
    random: Option<usize>,
    n_agents: usize,
    n_tokens: usize,
    n_buttons: usize,
    channels: Channels,
    dims: Dims,
    /// Per button, its door cells.
    doors: Vec<Vec<Cell>>,
    /// Whether dfa-gym pads token `k` (it occurs fewer times than the most frequent one).
    token_padded: Vec<bool>,
    /// Same for buttons.
    button_padded: Vec<bool>,
    /// `[cell][walls? | tokens | buttons]` egocentric static planes of an agent at `cell`.
    cache: Option<Vec<u8>>,
    /// Planes per cache entry.
    cache_planes: usize,
}

/// The mutable state of one copy, its agents' tasks in a task layer of one row per agent.
#[derive(Clone, Debug)]
struct EnvState<T> {
    pos: Vec<Cell>,
    new: Vec<Cell>,
    moving: Vec<bool>,
    actions: Vec<u8>,
    /// Bit `b`: button `b` is pressed.
    pressed: u64,
    /// Bit `i`: agent `i`'s task is finished.
    finished: u64,
    /// Bit `i`: agent `i`'s task is accepted.
    accepted: u64,
    time: u32,
    status: Status,
    /// Per agent, the episode's return so far.
    ret: Vec<f32>,
    tasks: T,
    rng: Rng,
    order: Vec<usize>,
    /// Random maps: token cells, token-major `[K * R]`, and the token of each cell.
    token_cells: Vec<Cell>,
    token_at: Vec<i16>,
    perm: Vec<Cell>,
}

/// The copies of one kind of task.
type Chunks<T> = Chunked<Vec<EnvState<T>>>;

/// The copies, with single-DFA or conjunction tasks, and the source of their tasks (for fixed
/// single-DFA tasks, their list, never drawn from): each kind has its own monomorphised loop.
#[derive(Debug)]
enum Envs {
    Dfa(Chunks<DfaTasks>, Box<Sampler>),
    Cdfa(Chunks<CdfaTasks>, Box<CdfaSampler>),
}

/// Runs `$body` with `$c` bound to the chunks and `$src` to the task source of either kind.
macro_rules! with_envs {
    ($envs:expr, |$c:ident, $src:ident| $body:expr) => {
        match $envs {
            Envs::Dfa($c, $src) => $body,
            Envs::Cdfa($c, $src) => $body,
        }
    };
}

/// `N` copies of a buttons-and-rooms environment (see the [module docs](self)).
#[derive(Debug)]
pub struct ButtonsVec {
    world: World,
    first_index: u64,
    envs: Envs,
}

/// Agent `i`'s reward from its task's outcome bits (binary: 1 accepted, else 0; ternary: +1
/// accepted, −1 rejected, else 0).
#[inline(always)]
fn outcome(finished: u64, accepted: u64, i: usize, binary: bool) -> i32 {
    if accepted >> i & 1 == 1 {
        1
    } else if finished >> i & 1 == 1 && !binary {
        -1
    } else {
        0
    }
}

impl World {
    fn new(cfg: Config) -> Result<Self> {
        let (layout, random) = match &cfg.map {
            MapSpec::Layout(l) => (l.clone(), None),
            MapSpec::Random {
                geometry,
                n_agents,
                n_tokens,
                n_token_repeat,
            } => {
                check_random_map(*geometry, *n_agents, *n_tokens, *n_token_repeat)?;
                let empty = Layout::random(*geometry, *n_agents, 0, 0, &mut rng::stream(0, 0))?;
                (empty, Some(*n_token_repeat))
            }
        };
        let geometry = layout.geometry();
        let n_agents = cfg.map.n_agents();
        let n_tokens = cfg.map.n_tokens();
        let n_buttons = layout.n_buttons();
        if n_agents > MAX_AGENTS {
            return Err(Error::invalid(
                "n_agents",
                format!("at most {MAX_AGENTS} agents, got {n_agents}"),
            ));
        }
        if n_tokens == 0 {
            return Err(Error::invalid(
                "layout",
                "the map has no tokens, so tasks have no alphabet (place tokens 0, 1, ...)",
            ));
        }
        if cfg.max_episode_steps == 0 {
            return Err(Error::invalid(
                "max_episode_steps",
                "must be at least 1, got 0",
            ));
        }
        if let Some(g) = cfg.gamma {
            if !g.is_finite() {
                return Err(Error::invalid("gamma", format!("must be finite, got {g}")));
            }
        }
        let s = cfg.max_states;
        Shape {
            batch: 1,
            max_states: s,
            n_tokens,
        }
        .validate()?;
        match &cfg.tasks {
            TaskSpec::Sampler { sampler, .. } => {
                sampler.validate()?;
                if sampler.n_tokens() != n_tokens {
                    return Err(Error::invalid(
                        "sampler",
                        format!(
                            "draws tasks over {} tokens but the map has {n_tokens} token ids",
                            sampler.n_tokens()
                        ),
                    ));
                }
                if sampler.max_states() > s {
                    return Err(Error::invalid(
                        "max_states",
                        format!(
                            "is {s} but the sampler draws tasks of up to {} states",
                            sampler.max_states()
                        ),
                    ));
                }
            }
            TaskSpec::Fixed(_) if cfg.conjunctions.is_some() => {
                return Err(Error::invalid(
                    "tasks",
                    "fixed tasks are single DFAs; conjunction tasks come from a sampler",
                ));
            }
            TaskSpec::Fixed(list) => {
                if list.len() != n_agents {
                    return Err(Error::invalid(
                        "tasks",
                        format!(
                            "expected one task per agent ({n_agents}), got {}",
                            list.len()
                        ),
                    ));
                }
                for (i, d) in list.iter().enumerate() {
                    if !d.accepting_are_sinks() {
                        return Err(Error::invalid(
                            "tasks",
                            format!("task {i} has an accepting state that is not a sink"),
                        ));
                    }
                    check_fits(d, s, n_tokens)
                        .map_err(|e| Error::invalid("tasks", format!("task {i}: {e}")))?;
                }
            }
        }
        if let (Some(c), TaskSpec::Sampler { sampler, .. }) = (&cfg.conjunctions, &cfg.tasks) {
            check_conjunctions(&c.sampler(sampler), &cfg.task_dims())?;
        }
        let channels = Channels::new(cfg.wall_channels, n_tokens, n_agents, n_buttons);
        let dims = Dims {
            n_agents,
            channels: channels.total,
            height: geometry.height,
            width: geometry.width,
            max_states: s,
            n_tokens,
            token_slots: random.map_or(0, |rep| n_tokens * rep),
            max_conjuncts: cfg.conjunctions.map(|c| c.capacity),
        };
        let doors = (0..n_buttons)
            .map(|b| {
                layout
                    .button_cells(b)
                    .iter()
                    .copied()
                    .filter(|&c| layout.is_door(c))
                    .collect()
            })
            .collect();
        let rep = layout.token_repeat();
        let token_padded = (0..layout.n_tokens())
            .map(|k| layout.token_cells(k).len() < rep)
            .collect();
        let brep = layout.button_repeat();
        let button_padded = (0..n_buttons)
            .map(|b| layout.button_cells(b).len() < brep)
            .collect();
        let mut cfg = cfg;
        if let TaskSpec::Fixed(list) = &mut cfg.tasks {
            for d in list.iter_mut() {
                *d = d.minimize();
            }
        }
        let mut world = Self {
            cfg,
            geometry,
            layout,
            random,
            n_agents,
            n_tokens,
            n_buttons,
            channels,
            dims,
            doors,
            token_padded,
            button_padded,
            cache: None,
            cache_planes: usize::from(channels.walls.is_some()) + n_tokens + 3 * n_buttons,
        };
        world.build_cache();
        Ok(world)
    }

    fn hw(&self) -> usize {
        self.geometry.cells()
    }

    /// Whether `cell` is a wall that is not a door (nothing can ever stand on it).
    fn is_solid(&self, cell: Cell) -> bool {
        self.layout.walls()[usize::from(cell)] && self.layout.button_at(cell).is_none()
    }

    fn blocked(&self, pressed: u64, cell: Cell) -> bool {
        self.layout.walls()[usize::from(cell)]
            && self
                .layout
                .button_at(cell)
                .is_none_or(|b| pressed >> b & 1 == 0)
    }

    /// Writes the static planes (walls, tokens, buttons) of an agent at `o` into a zeroed `out`
    /// of `C` planes; tokens come from the layout, or from `token_cells` (random maps).
    fn write_static(&self, o: Cell, token_cells: &[Cell], out: &mut [u8]) {
        let g = &self.geometry;
        let hw = self.hw();
        let ch = &self.channels;
        let corner = g.cell(g.height - 1, g.width - 1);
        if let Some(wc) = ch.walls {
            let plane = &mut out[wc * hw..(wc + 1) * hw];
            for &c in self.layout.wall_cells() {
                plane[g.relative(c, o)] = 1;
            }
        }
        match self.random {
            None => {
                for k in 0..self.n_tokens {
                    let plane = &mut out[(ch.tokens + k) * hw..(ch.tokens + k + 1) * hw];
                    for &c in self.layout.token_cells(k) {
                        plane[g.relative(c, o)] = 1;
                    }
                    if self.cfg.phantom_padding && self.token_padded[k] {
                        plane[g.relative(corner, o)] = 1;
                    }
                }
            }
            Some(rep) => {
                for (k, cells) in token_cells.chunks(rep.max(1)).enumerate() {
                    let plane = &mut out[(ch.tokens + k) * hw..(ch.tokens + k + 1) * hw];
                    for &c in cells {
                        plane[g.relative(c, o)] = 1;
                    }
                }
            }
        }
        for b in 0..self.n_buttons {
            let base = (ch.buttons + 3 * b) * hw;
            for &c in self.layout.button_cells(b) {
                let r = g.relative(c, o);
                out[base + r] = 1;
                let kind = if self.layout.is_door(c) { 2 } else { 1 };
                out[base + kind * hw + r] = 1;
            }
            if self.cfg.phantom_padding && self.button_padded[b] {
                // dfa-gym's padded (−1, −1) entry: drawn at the corner, never a door.
                let r = g.relative(corner, o);
                out[base + r] = 1;
                out[base + hw + r] = 1;
            }
        }
    }

    fn build_cache(&mut self) {
        if self.random.is_some() {
            return;
        }
        let hw = self.hw();
        let bytes = hw * self.cache_planes * hw;
        if bytes > MAX_CACHE_BYTES {
            return;
        }
        let ch = self.channels;
        let mut cache = vec![0u8; bytes];
        let mut full = vec![0u8; ch.total * hw];
        for o in 0..hw {
            full.fill(0);
            self.write_static(o as Cell, &[], &mut full);
            let entry = &mut cache[o * self.cache_planes * hw..(o + 1) * self.cache_planes * hw];
            let mut at = 0;
            if let Some(wc) = ch.walls {
                entry[..hw].copy_from_slice(&full[wc * hw..(wc + 1) * hw]);
                at = hw;
            }
            let nt = self.n_tokens * hw;
            entry[at..at + nt].copy_from_slice(&full[ch.tokens * hw..ch.tokens * hw + nt]);
            at += nt;
            entry[at..].copy_from_slice(&full[ch.buttons * hw..]);
        }
        self.cache = Some(cache);
    }

    /// Writes agent `i`'s grid observation (`C` planes) of a copy whose agents are at `pos`,
    /// with buttons `pressed` and (random maps) tokens at `token_cells`.
    #[inline(always)]
    fn write_grid(
        &self,
        pos: &[Cell],
        pressed: u64,
        token_cells: &[Cell],
        i: usize,
        out: &mut [u8],
    ) {
        let g = &self.geometry;
        let hw = self.hw();
        let ch = &self.channels;
        let o = pos[i];
        if let Some(cache) = &self.cache {
            let entry = &cache[usize::from(o) * self.cache_planes * hw..][..self.cache_planes * hw];
            out[..hw].fill(0);
            let mut at = 0;
            if let Some(wc) = ch.walls {
                let walls = &entry[..hw];
                out[wc * hw..(wc + 1) * hw].copy_from_slice(walls);
                let block = &mut out[(wc + 1) * hw..(wc + 2) * hw];
                block.copy_from_slice(walls);
                let mut p = pressed;
                while p != 0 {
                    let b = p.trailing_zeros() as usize;
                    p &= p - 1;
                    for &d in &self.doors[b] {
                        block[g.relative(d, o)] = 0;
                    }
                }
                at = hw;
            }
            let nt = self.n_tokens * hw;
            out[ch.tokens * hw..ch.tokens * hw + nt].copy_from_slice(&entry[at..at + nt]);
            out[ch.others * hw..ch.buttons * hw].fill(0);
            out[ch.buttons * hw..].copy_from_slice(&entry[at + nt..]);
        } else {
            out.fill(0);
            self.write_static(o, token_cells, out);
            if let Some(wc) = ch.walls {
                let block = &mut out[(wc + 1) * hw..(wc + 2) * hw];
                for &c in self.layout.wall_cells() {
                    if self.blocked(pressed, c) {
                        block[g.relative(c, o)] = 1;
                    }
                }
            }
        }
        out[0] = 1;
        let mut slot = ch.others;
        for (j, &p) in pos.iter().enumerate() {
            if j != i {
                out[slot * hw + g.relative(p, o)] = 1;
                slot += 1;
            }
        }
    }

    /// Writes the observations of every agent of copy `e` into row `j` of `obs`.
    fn write_obs<T: TaskLayer>(&self, e: &EnvState<T>, obs: &mut ObsMut<'_>, j: usize) {
        let d = &self.dims;
        let a = d.n_agents;
        let c = d.max_conjuncts.unwrap_or(1);
        let (chw, sk, s) = (
            d.channels * self.hw(),
            c * d.max_states * d.n_tokens,
            c * d.max_states,
        );
        // One task row per agent, contiguous: `c` DFA rows each (see `TaskLayer::rows`).
        let (tt, ta, tn, tm) = e.tasks.rows();
        let (grid, trans) = (
            &mut obs.grid[j * a * chw..],
            &mut obs.transitions[j * a * a * sk..],
        );
        let (acc, ns) = (
            &mut obs.accepting[j * a * a * s..],
            &mut obs.n_states[j * a * a * c..],
        );
        for i in 0..a {
            self.write_grid(
                &e.pos,
                e.pressed,
                &e.token_cells,
                i,
                &mut grid[i * chw..(i + 1) * chw],
            );
            // Own task first, then the others in increasing index: rows i, 0..i, i+1..a.
            copy_own_first(tt, &mut trans[i * a * sk..(i + 1) * a * sk], i, sk);
            copy_own_first(ta, &mut acc[i * a * s..(i + 1) * a * s], i, s);
            copy_own_first(tn, &mut ns[i * a * c..(i + 1) * a * c], i, c);
        }
        if !tm.is_empty() {
            let nc = &mut obs.n_conjuncts[j * a * a..(j + 1) * a * a];
            for i in 0..a {
                copy_own_first(tm, &mut nc[i * a..(i + 1) * a], i, 1);
            }
        }
    }

    fn token_at<T>(&self, e: &EnvState<T>, cell: Cell) -> i64 {
        if self.random.is_some() {
            i64::from(e.token_at[usize::from(cell)])
        } else {
            self.layout.token_at(cell).map_or(-1, |k| k as i64)
        }
    }

    fn new_env<T: TaskLayer>(&self, stream: u64) -> Result<EnvState<T>> {
        let a = self.n_agents;
        let n_tok = self.random.map_or(0, |rep| self.n_tokens * rep);
        Ok(EnvState {
            pos: self.layout.agents().to_vec(),
            new: vec![0; a],
            moving: vec![true; a],
            actions: vec![0; a],
            pressed: 0,
            finished: 0,
            accepted: 0,
            time: 0,
            status: Status::Fresh,
            ret: vec![0.0; a],
            tasks: T::new(a, self.dims.task())?,
            rng: rng::stream(0, stream),
            order: (0..a).collect(),
            token_cells: vec![0; n_tok],
            token_at: if self.random.is_some() {
                vec![-1; self.hw()]
            } else {
                Vec::new()
            },
            perm: Vec::new(),
        })
    }

    fn reset_env<T: AgentTasks>(&self, e: &mut EnvState<T>, src: &T::Source) {
        let a = self.n_agents;
        if self.random.is_some() {
            for &c in &e.token_cells {
                e.token_at[usize::from(c)] = -1;
            }
            sample_random_map(
                self.geometry,
                &mut e.rng,
                &mut e.perm,
                &mut e.pos,
                &mut e.token_cells,
            );
            let rep = self.random.unwrap_or(1).max(1);
            for (j, &c) in e.token_cells.iter().enumerate() {
                e.token_at[usize::from(c)] = (j / rep) as i16;
            }
        } else {
            e.pos.copy_from_slice(self.layout.agents());
        }
        e.pressed = self.pressed(&e.pos);
        e.time = 0;
        e.status = Status::Running;
        e.ret.fill(0.0);
        match &self.cfg.tasks {
            TaskSpec::Sampler { trivial, .. } => {
                let n_trivial = if *trivial {
                    e.rng.random_range(0..a)
                } else {
                    0
                };
                for (i, slot) in e.order.iter_mut().enumerate() {
                    *slot = i;
                }
                let mut is_trivial = 0u64;
                for t in 0..n_trivial {
                    let j = e.rng.random_range(t..a);
                    e.order.swap(t, j);
                    is_trivial |= 1 << e.order[t];
                }
                for i in 0..a {
                    if is_trivial >> i & 1 == 1 {
                        e.tasks.set_trivial(i);
                    } else {
                        e.tasks.draw(i, src, &mut e.rng);
                    }
                }
            }
            TaskSpec::Fixed(_) => {
                if let TaskSpec::Fixed(list) = &self.cfg.tasks {
                    for (i, d) in list.iter().enumerate() {
                        e.tasks.set_dfa(i, d);
                    }
                }
            }
        }
        e.set_outcomes(src);
    }

    fn pressed(&self, pos: &[Cell]) -> u64 {
        let mut p = 0u64;
        for &c in pos {
            if let Some(b) = self.layout.button_at(c) {
                p |= 1 << b;
            }
        }
        p
    }

    /// One step of copy `e` under `mode`, written into row `j` of `out`.
    #[inline(always)]
    fn step_env<T: AgentTasks>(
        &self,
        e: &mut EnvState<T>,
        src: &T::Source,
        actions: &[i64],
        mode: AutoresetMode,
        out: &mut Out<'_>,
        j: usize,
    ) {
        let a = self.n_agents;
        let st = &mut out.step;
        let agents = j * a..(j + 1) * a;
        if e.status == Status::Ended {
            // Only next-step autoreset gets here (checked): reset, ignoring the actions.
            self.reset_env(e, src);
            st.reward[agents.clone()].fill(0.0);
            st.terminated[agents.clone()].fill(false);
            st.truncated[agents.clone()].fill(false);
            st.label[agents.clone()].fill(-1);
            st.task_changed[agents.clone()].fill(false);
            st.env_terminated[j] = false;
            st.env_truncated[j] = false;
            st.stepped[j] = false;
            st.success[j] = false;
            st.episode_return[agents].fill(0.0);
            st.episode_length[j] = 0;
            self.write_obs(e, &mut out.obs, j);
            return;
        }
        let before = e.finished;
        let stop = self.cfg.finished == Finished::Stop;
        for (i, (&x, (act, moving))) in actions
            .iter()
            .zip(e.actions.iter_mut().zip(e.moving.iter_mut()))
            .enumerate()
        {
            *act = x as u8;
            *moving = !(stop && before >> i & 1 == 1);
        }
        let pressed = e.pressed;
        motion::step(
            &self.geometry,
            |c| self.blocked(pressed, c),
            &e.pos,
            &e.actions,
            &e.moving,
            &mut e.new,
        );
        std::mem::swap(&mut e.pos, &mut e.new);
        e.pressed = self.pressed(&e.pos);
        e.time = e.time.saturating_add(1);
        for i in 0..a {
            let label = self.token_at(e, e.pos[i]);
            st.label[j * a + i] = label;
            let mut changed = false;
            if before >> i & 1 == 0 && label >= 0 {
                if let Some(r) = e.tasks.advance(i, label as usize, src) {
                    changed = true;
                    e.finished |= u64::from(r != 0) << i;
                    e.accepted |= u64::from(r > 0) << i;
                }
            }
            st.task_changed[j * a + i] = changed;
        }
        let all = if a == 64 { u64::MAX } else { (1u64 << a) - 1 };
        let all_finished = e.finished == all;
        let time_up = e.time >= self.cfg.max_episode_steps;
        let ended = all_finished || time_up;
        let binary = self.cfg.binary_reward;
        // The team reward is paid in the step that ends the episode.
        let (fin, acc) = (e.finished, e.accepted);
        let team = if ended {
            (0..a)
                .map(|i| outcome(fin, acc, i, binary))
                .min()
                .unwrap_or(0) as f32
        } else {
            0.0
        };
        for i in 0..a {
            let bit = e.finished >> i & 1 == 1;
            let mut r = team;
            if let Some(gamma) = self.cfg.gamma {
                if before >> i & 1 == 0 {
                    // R(old) = 0: a task with more than one state has reward 0.
                    r += gamma * outcome(fin, acc, i, binary) as f32;
                }
            }
            e.ret[i] += r;
            st.reward[j * a + i] = r;
            st.terminated[j * a + i] = bit;
            st.truncated[j * a + i] = time_up && !bit;
            st.episode_return[j * a + i] = e.ret[i];
        }
        st.env_terminated[j] = all_finished;
        st.env_truncated[j] = time_up && !all_finished;
        st.stepped[j] = true;
        st.success[j] = ended && team > 0.0;
        st.episode_length[j] = i64::from(e.time);
        if ended {
            e.status = Status::Ended;
            if mode == AutoresetMode::SameStep {
                if let Some(f) = out.final_obs.as_mut() {
                    self.write_obs(e, f, j);
                }
                self.reset_env(e, src);
            }
        }
        self.write_obs(e, &mut out.obs, j);
        if !ended && mode == AutoresetMode::SameStep {
            if let Some(f) = out.final_obs.as_mut() {
                f.copy_row_from(&out.obs, j, &self.dims);
            }
        }
    }
}

/// Copies `rows` (`a` rows of `len`) into `out` with row `i` first, then the others in order.
fn copy_own_first<T: Copy>(rows: &[T], out: &mut [T], i: usize, len: usize) {
    out[..len].copy_from_slice(&rows[i * len..(i + 1) * len]);
    out[len..(i + 1) * len].copy_from_slice(&rows[..i * len]);
    out[(i + 1) * len..].copy_from_slice(&rows[(i + 1) * len..]);
}

/// The parts of a copy's state that do not depend on its kind of task.
struct EnvBase {
    status: Status,
    pressed: u64,
    finished: u64,
    time: u32,
}

/// The copies of `world` with tasks of kind `T`.
fn chunks<T: TaskLayer>(world: &World, num_envs: usize, first_index: u64) -> Result<Chunks<T>> {
    Chunked::new(num_envs, |first, len| {
        (first..first + len)
            .map(|i| world.new_env(first_index + i as u64))
            .collect()
    })
}

/// The task layer of one copy's agents.
trait AgentTasks: TaskLayer {
    /// Agent `i`'s task becomes the fixed canonical DFA `d` (which fits).
    fn set_dfa(&mut self, i: usize, d: &Dfa);
}

impl AgentTasks for DfaTasks {
    fn set_dfa(&mut self, i: usize, d: &Dfa) {
        self.set(i, d);
    }
}

impl AgentTasks for CdfaTasks {
    /// The conjunction of `d` alone (fixed tasks are refused with conjunctions, so unused).
    fn set_dfa(&mut self, i: usize, d: &Dfa) {
        if let Ok(c) = Cdfa::new(d.n_tokens(), vec![d.clone()]) {
            self.set(i, &c);
        }
    }
}

impl<T: TaskLayer> EnvState<T> {
    fn base(&self) -> EnvBase {
        EnvBase {
            status: self.status,
            pressed: self.pressed,
            finished: self.finished,
            time: self.time,
        }
    }

    /// Recomputes the finished and accepted bits from the tasks (after a reset or a load).
    fn set_outcomes(&mut self, src: &T::Source) {
        self.finished = 0;
        self.accepted = 0;
        for i in 0..self.pos.len() {
            let r = self.tasks.reward(i, src);
            self.finished |= u64::from(r != 0) << i;
            self.accepted |= u64::from(r > 0) << i;
        }
    }
}

impl ButtonsVec {
    /// `num_envs` copies, copy `i` drawing from seed stream `first_index + i`. Reset them
    /// before stepping.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the first bad option, or a `num_envs` out of `1..=MAX_ENVS`.
    pub fn new(cfg: Config, num_envs: usize, first_index: u64) -> Result<Self> {
        check_num_envs(num_envs, first_index)?;
        let world = World::new(cfg)?;
        let sampler = match &world.cfg.tasks {
            TaskSpec::Sampler { sampler, .. } => sampler.clone(),
            TaskSpec::Fixed(list) => Sampler::List(list.clone()),
        };
        let envs = match &world.cfg.conjunctions {
            None => Envs::Dfa(chunks(&world, num_envs, first_index)?, Box::new(sampler)),
            Some(c) => Envs::Cdfa(
                chunks(&world, num_envs, first_index)?,
                Box::new(c.sampler(&sampler)),
            ),
        };
        Ok(Self {
            world,
            first_index,
            envs,
        })
    }

    /// The channel layout of the grid observation.
    #[must_use]
    pub fn channels(&self) -> Channels {
        self.world.channels
    }

    /// The configuration (fixed tasks canonicalised).
    #[must_use]
    pub fn config(&self) -> &Config {
        &self.world.cfg
    }

    /// The static map (for random maps: the grid and agent count, without walls, buttons or
    /// tokens; see [`ButtonsVec::token_cells`]).
    #[must_use]
    pub fn layout(&self) -> &Layout {
        &self.world.layout
    }

    /// Number of buttons.
    #[must_use]
    pub fn n_buttons(&self) -> usize {
        self.world.n_buttons
    }

    /// Whether the static-plane cache is in use (small maps; larger ones draw every plane).
    #[must_use]
    pub fn has_cache(&self) -> bool {
        self.world.cache.is_some()
    }

    /// The stream index of copy 0.
    #[must_use]
    pub fn first_index(&self) -> u64 {
        self.first_index
    }

    /// Whether the tasks are conjunctions ([`Config::conjunctions`]).
    #[must_use]
    pub fn has_conjunctions(&self) -> bool {
        matches!(self.envs, Envs::Cdfa(..))
    }

    /// Sets the batch size from which steps run on several threads (see [`Chunked`]).
    pub fn set_par_min_envs(&mut self, n: usize) {
        with_envs!(&mut self.envs, |c, _src| c.set_par_min_envs(n));
    }

    /// `f` of copy `i`'s state (its parts that do not depend on the kind of task).
    fn with_env<R>(&self, i: usize, f: impl FnOnce(&EnvBase) -> R) -> R {
        with_envs!(&self.envs, |c, _src| {
            let (c, j) = c.locate(i);
            f(&c[j].base())
        })
    }

    /// Whether copy `i`'s last step ended its episode (and it has not been reset since).
    ///
    /// # Panics
    /// If `i >= N` (as every accessor below).
    #[must_use]
    pub fn is_ended(&self, i: usize) -> bool {
        self.with_env(i, |e| e.status == Status::Ended)
    }

    /// The agents' cells in copy `i`.
    #[must_use]
    pub fn positions(&self, i: usize) -> &[Cell] {
        with_envs!(&self.envs, |c, _src| {
            let (c, j) = c.locate(i);
            &c[j].pos
        })
    }

    /// Bit `b`: button `b` of copy `i` is pressed (its doors are open).
    #[must_use]
    pub fn pressed(&self, i: usize) -> u64 {
        self.with_env(i, |e| e.pressed)
    }

    /// Bit `j`: agent `j`'s task in copy `i` is finished.
    #[must_use]
    pub fn finished(&self, i: usize) -> u64 {
        self.with_env(i, |e| e.finished)
    }

    /// Steps taken in copy `i`'s episode.
    #[must_use]
    pub fn elapsed(&self, i: usize) -> u32 {
        self.with_env(i, |e| e.time)
    }

    /// The cells of token `k` in copy `i` (the layout's, or this episode's random map).
    #[must_use]
    pub fn token_cells(&self, i: usize, k: usize) -> &[Cell] {
        match self.world.random {
            None => self.world.layout.token_cells(k),
            Some(rep) => with_envs!(&self.envs, |c, _src| {
                let (c, j) = c.locate(i);
                &c[j].token_cells[k * rep..(k + 1) * rep]
            }),
        }
    }

    /// Agent `j`'s current task in copy `i` (see [`ButtonsVec::conjunction`] for conjunction
    /// tasks).
    ///
    /// # Errors
    /// [`Error::Invalid`] if `i >= N` or `j` is not an agent, or if the tasks are conjunctions.
    pub fn task(&self, i: usize, j: usize) -> Result<Dfa> {
        self.check_agent(i, j)?;
        match &self.envs {
            Envs::Dfa(c, _) => {
                let (c, k) = c.locate(i);
                Ok(c[k].tasks.get(j))
            }
            Envs::Cdfa(..) => Err(Error::invalid(
                "task",
                "the tasks are conjunctions: use ButtonsVec::conjunction",
            )),
        }
    }

    /// Agent `j`'s current task in copy `i` as a conjunction (a single DFA is the conjunction
    /// of one).
    ///
    /// # Errors
    /// [`Error::Invalid`] if `i >= N` or `j` is not an agent.
    pub fn conjunction(&self, i: usize, j: usize) -> Result<Cdfa> {
        self.check_agent(i, j)?;
        match &self.envs {
            Envs::Dfa(c, _) => {
                let (c, k) = c.locate(i);
                Cdfa::from_canonical(self.world.n_tokens, vec![c[k].tasks.get(j)])
            }
            Envs::Cdfa(c, _) => {
                let (c, k) = c.locate(i);
                Ok(c[k].tasks.get(j))
            }
        }
    }

    /// [`Error::Invalid`] unless `i` is a copy and `j` one of its agents.
    fn check_agent(&self, i: usize, j: usize) -> Result<()> {
        let (n, a) = (self.num_envs(), self.world.dims.n_agents);
        if i >= n || j >= a {
            return Err(Error::invalid(
                "i, j",
                format!("({i}, {j}) is outside {n} copies x {a} agents"),
            ));
        }
        Ok(())
    }

    /// Whether `cell` blocks movement in copy `i` now (a wall, or a closed door).
    #[must_use]
    pub fn blocks(&self, i: usize, cell: Cell) -> bool {
        self.world.blocked(self.pressed(i), cell)
    }

    /// A benchmark loop: `steps` steps of uniform random actions (drawn from `seed`) with
    /// next-step autoreset, into `bufs`. Returns the number of episodes that ended.
    ///
    /// # Errors
    /// [`Error::Invalid`] if `bufs` do not fit; [`Error::ResetNeeded`] before the first reset.
    pub fn run_random(&mut self, steps: usize, seed: u64, bufs: &mut Buffers) -> Result<u64> {
        let n = self.num_envs();
        let a = self.world.dims.n_agents;
        let mut rng = rng::stream(seed, u64::MAX);
        let mut actions = vec![0i64; n * a];
        let mut episodes = 0u64;
        for _ in 0..steps {
            for x in &mut actions {
                *x = rng.random_range(0..N_ACTIONS as i64);
            }
            self.step(&actions, AutoresetMode::NextStep, bufs.out())?;
            let s = &bufs.step;
            episodes += (0..n)
                .filter(|&i| s.env_terminated[i] || s.env_truncated[i])
                .count() as u64;
        }
        Ok(episodes)
    }
}

/// One copy's checked saved state: status, time, agent cells, token cells and tasks.
type Saved<T> = (Status, u32, Vec<Cell>, Vec<Cell>, Vec<T>);

impl ButtonsVec {
    /// Every copy of a saved state, checked (so that a bad state changes nothing).
    fn check_state<T: TaskLayer>(
        &self,
        st: &mut StateMut<'_>,
        src: &T::Source,
    ) -> Result<Vec<Saved<T::Task>>> {
        let (n, d) = (self.num_envs(), self.dims());
        let (a, t) = (d.n_agents, d.token_slots);
        let td = d.task();
        let cells = self.world.hw();
        let cell = |i: usize, what: &str, v: i64| -> Result<Cell> {
            usize::try_from(v)
                .ok()
                .filter(|&c| c < cells)
                .map(|c| c as Cell)
                .ok_or_else(|| {
                    Error::invalid(
                        "state",
                        format!("copy {i}: {what} {v} is outside the {cells} cells"),
                    )
                })
        };
        let mut copies = Vec::with_capacity(n);
        for i in 0..n {
            let status = Status::from_code(st.status[i])?;
            let time = check_elapsed(
                "copy",
                i,
                status,
                st.elapsed[i],
                self.world.cfg.max_episode_steps,
            )?;
            let pos = (0..a)
                .map(|j| cell(i, "agent cell", st.position[i * a + j]))
                .collect::<Result<Vec<_>>>()?;
            let tokens = (0..t)
                .map(|j| cell(i, "token cell", st.token_cells[i * t + j]))
                .collect::<Result<Vec<_>>>()?;
            // A never-reset copy of a random map has no tokens placed yet (all slots read 0).
            let placed = status != Status::Fresh;
            for (what, v) in [("agents", &pos), ("tokens", &tokens)] {
                if what == "tokens" && !placed {
                    continue;
                }
                // Doors may be closed on an agent; walls hold nothing.
                if let Some(&c) = v.iter().find(|&&c| self.world.is_solid(c)) {
                    return Err(Error::invalid(
                        "state",
                        format!("copy {i}: one of the {what} is on the wall at cell {c}"),
                    ));
                }
                let mut sorted = v.clone();
                sorted.sort_unstable();
                if sorted.windows(2).any(|w| w[0] == w[1]) {
                    return Err(Error::invalid(
                        "state",
                        format!("copy {i}: two {what} share a cell"),
                    ));
                }
            }
            let tasks = (0..a)
                .map(|j| T::parse(st.task_row(i * a + j, &td), &td, src, i * a + j))
                .collect::<Result<Vec<_>>>()?;
            copies.push((status, time, pos, tokens, tasks));
        }
        Ok(copies)
    }
}

fn save_chunks<T: TaskLayer>(chunks: &Chunks<T>, d: &Dims, mut out: StateMut<'_>) -> Result<()> {
    let (a, t) = (d.n_agents, d.token_slots);
    let td = d.task();
    for i in 0..chunks.num_envs() {
        let (c, j) = chunks.locate(i);
        let e = &c[j];
        save_rng(&e.rng, &mut out.rng[i * RNG_BYTES..(i + 1) * RNG_BYTES]);
        out.status[i] = e.status.code();
        out.elapsed[i] = i64::from(e.time);
        for (o, &p) in out.position[i * a..(i + 1) * a].iter_mut().zip(&e.pos) {
            *o = i64::from(p);
        }
        out.episode_return[i * a..(i + 1) * a].copy_from_slice(&e.ret);
        for (o, &c) in out.token_cells[i * t..(i + 1) * t]
            .iter_mut()
            .zip(&e.token_cells)
        {
            *o = i64::from(c);
        }
        for r in 0..a {
            e.tasks.write(r, out.task_row(i * a + r, &td));
        }
    }
    Ok(())
}

fn load_chunks<T: TaskLayer>(
    chunks: &mut Chunks<T>,
    src: &T::Source,
    world: &World,
    copies: Vec<Saved<T::Task>>,
    st: &StateMut<'_>,
) {
    let a = world.n_agents;
    for (i, (status, time, pos, tokens, tasks)) in copies.into_iter().enumerate() {
        let (c, j) = chunks.locate_mut(i);
        let e = &mut c[j];
        e.rng = load_rng(&st.rng[i * RNG_BYTES..(i + 1) * RNG_BYTES]);
        e.status = status;
        e.time = time;
        e.pos.copy_from_slice(&pos);
        e.pressed = world.pressed(&e.pos);
        e.ret
            .copy_from_slice(&st.episode_return[i * a..(i + 1) * a]);
        if let Some(rep) = world.random {
            e.token_at.fill(-1);
            for (k, &c) in tokens.iter().enumerate() {
                e.token_at[usize::from(c)] = (k / rep.max(1)) as i16;
            }
            e.token_cells.copy_from_slice(&tokens);
        }
        for (agent, task) in tasks.iter().enumerate() {
            e.tasks.set(agent, task);
        }
        e.set_outcomes(src);
    }
}

fn reset_chunks<T: AgentTasks>(
    chunks: &mut Chunks<T>,
    src: &T::Source,
    world: &World,
    first_index: u64,
    mask: Option<&[bool]>,
    seeds: Seeds<'_>,
    out: ObsMut<'_>,
) -> Result<()> {
    let d = world.dims;
    chunks.run(
        out,
        &|o: ObsMut<'_>, k| o.split_at(k, &d),
        &|c, first, mut o| {
            for (j, e) in c.iter_mut().enumerate() {
                let i = first + j;
                if mask.is_none_or(|m| m[i]) {
                    if let Some(g) = seeds.stream(i, first_index + i as u64) {
                        e.rng = g;
                    }
                    world.reset_env(e, src);
                }
                world.write_obs(e, &mut o, j);
            }
            Ok(())
        },
    )
}

fn step_chunks<T: AgentTasks>(
    chunks: &mut Chunks<T>,
    src: &T::Source,
    world: &World,
    actions: &[i64],
    mode: AutoresetMode,
    out: Out<'_>,
) -> Result<()> {
    for (c, chunk) in chunks.iter().enumerate() {
        for (j, e) in chunk.iter().enumerate() {
            e.status.check_step(c * CHUNK + j, mode)?;
        }
    }
    let d = world.dims;
    let a = d.n_agents;
    chunks.run(
        out,
        &|o: Out<'_>, k| o.split_at(k, &d),
        &|c, first, mut o| {
            for (j, e) in c.iter_mut().enumerate() {
                let i = first + j;
                world.step_env(e, src, &actions[i * a..(i + 1) * a], mode, &mut o, j);
            }
            Ok(())
        },
    )
}

impl VecEnv for ButtonsVec {
    type Dims = Dims;
    type Obs<'a> = ObsMut<'a>;
    type Step<'a> = StepMut<'a>;
    type State<'a> = StateMut<'a>;

    fn save(&self, out: StateMut<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        out.check(n, &d)?;
        with_envs!(&self.envs, |c, _src| save_chunks(c, &d, out))
    }

    fn load(&mut self, mut st: StateMut<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        st.check(n, &d)?;
        match &self.envs {
            Envs::Dfa(_, src) => {
                let copies = self.check_state::<DfaTasks>(&mut st, src)?;
                let Envs::Dfa(c, src) = &mut self.envs else {
                    unreachable!()
                };
                load_chunks(c, src, &self.world, copies, &st);
            }
            Envs::Cdfa(_, src) => {
                let copies = self.check_state::<CdfaTasks>(&mut st, src)?;
                let Envs::Cdfa(c, src) = &mut self.envs else {
                    unreachable!()
                };
                load_chunks(c, src, &self.world, copies, &st);
            }
        }
        Ok(())
    }

    fn num_envs(&self) -> usize {
        with_envs!(&self.envs, |c, _src| c.num_envs())
    }

    fn dims(&self) -> Dims {
        self.world.dims
    }

    fn action_shape(&self) -> Vec<usize> {
        vec![self.world.n_agents]
    }

    fn reset(&mut self, mask: Option<&[bool]>, seeds: Seeds<'_>, out: ObsMut<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        out.check(n, &d)?;
        check_mask(mask, n, |i| self.with_env(i, |e| e.status))?;
        seeds.check(n)?;
        let (world, first_index) = (&self.world, self.first_index);
        with_envs!(&mut self.envs, |c, src| reset_chunks(
            c,
            src,
            world,
            first_index,
            mask,
            seeds,
            out
        ))
    }

    /// Actions: `[N, A]`, values in `0..5` (down, right, up, left, noop).
    fn step(&mut self, actions: &[i64], mode: AutoresetMode, out: Out<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        let a = d.n_agents;
        check_actions(
            actions,
            n,
            Some(a),
            N_ACTIONS,
            "down, right, up, left, noop",
        )?;
        out.check(n, &d, mode == AutoresetMode::SameStep)?;
        let world = &self.world;
        with_envs!(&mut self.envs, |c, src| step_chunks(
            c, src, world, actions, mode, out
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::action::Action;

    fn layout_env(text: &str, n: usize) -> ButtonsVec {
        let mut cfg = Config::new(MapSpec::Layout(Layout::parse(text).unwrap())).unwrap();
        cfg.max_episode_steps = 10;
        ButtonsVec::new(cfg, n, 0).unwrap()
    }

    fn rollout(env: &mut ButtonsVec, steps: usize, seed: u64) -> Vec<Buffers> {
        let n = env.num_envs();
        let a = env.dims().n_agents;
        let mut bufs = Buffers::new(n, &env.dims());
        env.reset(None, Seeds::All(3), bufs.obs.view()).unwrap();
        let mut out = vec![bufs.clone()];
        let mut rng = rng::stream(seed, 0);
        for _ in 0..steps {
            let actions: Vec<i64> = (0..n * a).map(|_| rng.random_range(0..5)).collect();
            env.step(&actions, AutoresetMode::NextStep, bufs.out())
                .unwrap();
            out.push(bufs.clone());
        }
        out
    }

    #[test]
    fn channel_counts_match_the_notes() {
        for (name, c) in [
            ("2buttons_2agents", 20),
            ("2rooms_2agents", 17),
            ("4buttons_4agents", 28),
            ("4rooms_4agents", 19),
        ] {
            let cfg = Config::new(MapSpec::Layout(Layout::named(name).unwrap())).unwrap();
            let env = ButtonsVec::new(cfg, 1, 0).unwrap();
            assert_eq!(env.dims().channels, c, "{name}");
            assert!(env.has_cache());
        }
        let random = |a| MapSpec::Random {
            geometry: Geometry {
                height: 7,
                width: 7,
            },
            n_agents: a,
            n_tokens: 10,
            n_token_repeat: 2,
        };
        let env = ButtonsVec::new(Config::new(random(1)).unwrap(), 1, 0).unwrap();
        assert_eq!(env.dims().channels, 11);
        let env = ButtonsVec::new(Config::new(random(3)).unwrap(), 1, 0).unwrap();
        assert_eq!(env.dims().channels, 13);
    }

    #[test]
    fn cached_and_drawn_observations_agree() {
        for name in ["2buttons_2agents", "4buttons_4agents", "4rooms_4agents"] {
            for phantom in [false, true] {
                let mut cfg = Config::new(MapSpec::Layout(Layout::named(name).unwrap())).unwrap();
                cfg.phantom_padding = phantom;
                let mut cached = ButtonsVec::new(cfg.clone(), 4, 0).unwrap();
                let mut drawn = ButtonsVec::new(cfg, 4, 0).unwrap();
                drawn.world.cache = None;
                let a = rollout(&mut cached, 60, 1);
                let b = rollout(&mut drawn, 60, 1);
                for (x, y) in a.iter().zip(&b) {
                    assert_eq!(x.obs.grid, y.obs.grid, "{name}");
                    assert_eq!(x.step.reward, y.step.reward);
                }
            }
        }
    }

    #[test]
    fn same_seed_same_rollout_whatever_the_batch() {
        let cfg = Config::new(MapSpec::Layout(Layout::named("2rooms_2agents").unwrap())).unwrap();
        let mut one = ButtonsVec::new(cfg.clone(), 1, 0).unwrap();
        let mut many = ButtonsVec::new(cfg, 3 * CHUNK, 0).unwrap();
        many.set_par_min_envs(1);
        let d = one.dims();
        // Copy 0 of the big batch draws the same actions only if we feed them; compare tasks.
        let mut b1 = Buffers::new(1, &d);
        let mut bn = Buffers::new(3 * CHUNK, &d);
        one.reset(None, Seeds::All(5), b1.obs.view()).unwrap();
        many.reset(None, Seeds::All(5), bn.obs.view()).unwrap();
        let (t1, g1) = (b1.obs.transitions.len(), b1.obs.grid.len());
        assert_eq!(b1.obs.transitions[..], bn.obs.transitions[..t1]);
        assert_eq!(b1.obs.grid[..], bn.obs.grid[..g1]);
    }

    #[test]
    fn a_fresh_random_map_saves_and_loads() {
        // Found by the `env` fuzz target: the unplaced tokens of a never-reset copy all read
        // cell 0, which `load` took for two tokens sharing a cell.
        let map = MapSpec::Random {
            geometry: Geometry {
                height: 4,
                width: 4,
            },
            n_agents: 2,
            n_tokens: 3,
            n_token_repeat: 2,
        };
        let mut env = ButtonsVec::new(Config::new(map).unwrap(), 2, 0).unwrap();
        let mut st = StateBuffers::new(2, &env.dims());
        env.save(st.view()).unwrap();
        env.load(st.view()).unwrap();
        let mut bufs = Buffers::new(2, &env.dims());
        env.reset(None, Seeds::All(1), bufs.obs.view()).unwrap();
        env.save(st.view()).unwrap();
        st.token_cells[1] = st.token_cells[0];
        assert!(env.load(st.view()).is_err(), "placed tokens must differ");
    }

    #[test]
    fn samplers_built_field_by_field_are_checked() {
        let map = MapSpec::Layout(Layout::named("2rooms_2agents").unwrap());
        let k = Config::new(map.clone()).unwrap().map.n_tokens();
        let mut g = crate::dfa::sampler::Generator::new(crate::dfa::sampler::Kind::Rad, k);
        g.min_size = 0;
        let tasks = TaskSpec::Sampler {
            sampler: Sampler::Generated(g),
            trivial: false,
        };
        let e = ButtonsVec::new(Config::with_tasks(map, tasks, 10), 1, 0).unwrap_err();
        assert!(
            matches!(
                e,
                Error::Invalid {
                    arg: "min_size",
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn bad_actions_are_refused_and_change_nothing() {
        let mut env = layout_env("[ A ][   ][ 0 ][ 1 ]", 2);
        let mut bufs = Buffers::new(2, &env.dims());
        let mode = AutoresetMode::Disabled;
        assert_eq!(
            env.step(&[0, 0], mode, bufs.out()),
            Err(Error::ResetNeeded {
                env: 0,
                ended: false
            })
        );
        env.reset(None, Seeds::All(3), bufs.obs.view()).unwrap();
        let before = env.positions(1).to_vec();
        let e = env.step(&[0, 5], mode, bufs.out()).unwrap_err().to_string();
        assert!(e.contains("action 5 of env 1, agent 0"), "{e}");
        assert!(env.step(&[0], mode, bufs.out()).is_err());
        assert_eq!(env.positions(1), &before[..]);
        assert_eq!(env.elapsed(1), 0);
        env.step(
            &[Action::Right as i64, Action::Noop as i64],
            mode,
            bufs.out(),
        )
        .unwrap();
        assert_eq!(env.positions(0), &[1]);
    }

    /// `n` copies of two rooms and two agents with conjunctions of RAD tasks of up to 4 states.
    fn conjunction_env(n: usize) -> ButtonsVec {
        use crate::dfa::cdfa::CdfaSampler;
        use crate::dfa::sampler::{Generator, Kind};
        let map = MapSpec::Layout(Layout::named("2rooms_2agents").unwrap());
        let mut g = Generator::new(Kind::Rad, 10);
        g.max_size = 4;
        let law = Conjunctions::of(&CdfaSampler::new(Sampler::Generated(g.clone())));
        let mut cfg = Config::new(map).unwrap();
        cfg.tasks = TaskSpec::Sampler {
            sampler: Sampler::Generated(g),
            trivial: true,
        };
        cfg.max_states = 4;
        cfg.binary_reward = false;
        cfg.conjunctions = Some(law);
        ButtonsVec::new(cfg, n, 0).unwrap()
    }

    #[test]
    fn task_is_an_error_for_conjunctions_and_outside_the_copies_and_agents() {
        let cfg = Config::new(MapSpec::Layout(Layout::named("2rooms_2agents").unwrap())).unwrap();
        let mut env = ButtonsVec::new(cfg, 2, 0).unwrap();
        let mut b = Buffers::new(2, &env.dims());
        env.reset(None, Seeds::All(0), b.obs.view()).unwrap();
        let one = env.task(1, 1).unwrap();
        assert_eq!(env.conjunction(1, 1).unwrap().conjuncts(), [one]);
        for (i, j) in [(2, 0), (0, 2), (usize::MAX, usize::MAX)] {
            for e in [
                env.task(i, j).unwrap_err(),
                env.conjunction(i, j).unwrap_err(),
            ] {
                let want = format!("i, j: ({i}, {j}) is outside 2 copies x 2 agents");
                assert_eq!(e.to_string(), want);
            }
        }
        let mut env = conjunction_env(2);
        let mut b = Buffers::new(2, &env.dims());
        env.reset(None, Seeds::All(0), b.obs.view()).unwrap();
        let e = env.task(0, 0).unwrap_err().to_string();
        assert!(
            e.contains("conjunctions: use ButtonsVec::conjunction"),
            "{e}"
        );
        assert!(env.conjunction(1, 1).is_ok());
        assert!(env.conjunction(2, 0).is_err());
    }

    #[test]
    fn conjunction_tasks_follow_cdfa_progression_and_the_team_rule() {
        let n = 8;
        let mut env = conjunction_env(n);
        assert!(env.has_conjunctions());
        let d = env.dims();
        let mut b = Buffers::new(n, &d);
        env.reset(None, Seeds::All(1), b.obs.view()).unwrap();
        let mut want: Vec<Vec<Cdfa>> = (0..n)
            .map(|i| (0..2).map(|j| env.conjunction(i, j).unwrap()).collect())
            .collect();
        let mut r = rng::stream(2, 0);
        let (mut won, mut lost) = (0, 0);
        for _ in 0..300 {
            let actions: Vec<i64> = (0..2 * n).map(|_| r.random_range(0..5)).collect();
            env.step(&actions, AutoresetMode::NextStep, b.out())
                .unwrap();
            for (i, w) in want.iter_mut().enumerate() {
                if !b.step.stepped[i] {
                    *w = (0..2).map(|j| env.conjunction(i, j).unwrap()).collect();
                    continue;
                }
                let mut outcomes = [0; 2];
                for j in 0..2 {
                    let label = b.step.label[i * 2 + j];
                    let old = w[j].reward(false, 1 << 20).unwrap();
                    if old == 0 && label >= 0 {
                        let after = w[j].advance(&[label]).unwrap();
                        assert_eq!(b.step.task_changed[i * 2 + j], after != w[j]);
                        w[j] = after;
                    }
                    assert_eq!(env.conjunction(i, j).unwrap(), w[j]);
                    outcomes[j] = w[j].reward(false, 1 << 20).unwrap();
                    assert_eq!(b.step.terminated[i * 2 + j], outcomes[j] != 0);
                }
                let ended = b.step.env_terminated[i] || b.step.env_truncated[i];
                let team = if ended {
                    outcomes[0].min(outcomes[1])
                } else {
                    0
                };
                assert_eq!(b.step.reward[i * 2..i * 2 + 2], [team as f32; 2]);
                won += usize::from(team > 0);
                lost += usize::from(team < 0);
            }
        }
        assert!(won > 0 && lost > 0, "{won} {lost}");
        let mut st = StateBuffers::new(n, &d);
        env.save(st.view()).unwrap();
        let mut twin = ButtonsVec::new(env.config().clone(), n, 0).unwrap();
        twin.load(st.view()).unwrap();
        for i in 0..n {
            for j in 0..2 {
                assert_eq!(
                    twin.conjunction(i, j).unwrap(),
                    env.conjunction(i, j).unwrap()
                );
            }
        }
    }

    #[test]
    fn team_reward_and_termination() {
        // Agent A must visit token 0 (one step right); B has the trivially accepting task.
        let l = Layout::parse("[ A ][ 0 ][ 1 ]\n[ B ][   ][   ]").unwrap();
        let reach0 = Dfa::new(2, vec![1, 0, 1, 1], vec![false, true], 0).unwrap();
        let mut cfg = Config::new(MapSpec::Layout(l)).unwrap();
        cfg.tasks = TaskSpec::Fixed(vec![reach0, Dfa::trivial(2, true)]);
        cfg.gamma = Some(0.5);
        let mut env = ButtonsVec::new(cfg, 1, 0).unwrap();
        let mut b = Buffers::new(1, &env.dims());
        let mode = AutoresetMode::Disabled;
        env.reset(None, Seeds::All(0), b.obs.view()).unwrap();
        env.step(&[4, 1], mode, b.out()).unwrap();
        assert_eq!(b.step.terminated, vec![false, true]);
        assert_eq!(
            b.step.reward,
            vec![0.0, 0.0],
            "no shaping for an agent finished at reset"
        );
        assert!(!b.step.env_terminated[0] && !b.step.success[0]);
        env.step(&[1, 4], mode, b.out()).unwrap();
        assert_eq!(b.step.label, vec![0, -1]);
        assert_eq!(b.step.task_changed, vec![true, false]);
        assert_eq!(b.step.terminated, vec![true, true]);
        assert!(b.step.env_terminated[0] && !b.step.env_truncated[0]);
        // Team reward 1 for both; A also gets the shaping term gamma * 1.
        assert_eq!(b.step.reward, vec![1.5, 1.0]);
        assert_eq!(b.step.episode_return, vec![1.5, 1.0]);
        assert_eq!(b.step.episode_length, vec![2]);
        assert!(b.step.success[0] && env.is_ended(0));
        // Without autoreset, the ended copy must be reset before it steps again.
        assert_eq!(
            env.step(&[4, 4], mode, b.out()),
            Err(Error::ResetNeeded {
                env: 0,
                ended: true
            })
        );
        // Next-step autoreset resets it instead, ignoring the actions.
        env.step(&[1, 1], AutoresetMode::NextStep, b.out()).unwrap();
        assert_eq!((b.step.stepped[0], env.elapsed(0)), (false, 0));
        assert_eq!(b.step.reward, vec![0.0; 2]);
        assert_eq!(b.step.label, vec![-1; 2]);
    }
}
