//! LetterWorld: the LTL2Action / cDFA `Letter-7x7-v3` grid, with a DFA task, `N` envs per call.
//!
//! # Overview
//! - [`LetterConfig`]: every option (grid size, letters and repeats, fixed or per-episode maps,
//!   time limit, task sampler, DFA capacity) with the paper's defaults; [`LetterConfig::validate`]
//!   names the option at fault.
//! - [`LetterVec`]: `N` envs, a [`VecEnv`]. `step` steps all of them into an [`Out`] (with
//!   one of the three [`AutoresetMode`]s); `reset` resets those selected by a mask and writes
//!   every env's observation into an [`ObsMut`]. `step` in [`AutoresetMode::Disabled`] plus
//!   masked `reset` is the primitive every front end builds on (torchrl's `"_reset"`,
//!   Gymnasium's `reset_mask`).
//!
//! # The environment (LTL2Action `LetterEnv`, `docs/semantics.md#letterworld`)
//! - A `G × G` torus (`G` odd, default 7); moves wrap around, there are no walls.
//! - `n_letters` letters (default 12, a–l), each on `repeats` cells (default 2). The agent starts
//!   every episode at cell (0, 0), where no letter lies.
//! - A map puts the letters on distinct cells other than (0, 0), uniformly, and is kept only if
//!   every cell can be reached from (0, 0) by a path whose intermediate cells hold no letter
//!   (LTL2Action's `_is_valid_map`); otherwise it is drawn again.
//! - Actions ([`DELTAS`]): 0 up (row − 1), 1 down (row + 1), 2 left (col − 1), 3 right (col + 1).
//! - After each move the letter under the agent, if any, progresses the task DFA (canonical
//!   form). Reward +1 and `terminated` when the task becomes accepting, −1 and `terminated` when
//!   it becomes rejecting, else 0; only a change of the task can give a reward (cDFA
//!   `get_dfa_reward`). `truncated` once the episode has lasted `max_episode_steps` steps.
//! - Time limit: LTL2Action ends an episode when `time > timeout`, i.e. after `timeout + 1 = 76`
//!   steps for `Letter-7x7-v3`. We take Gymnasium's meaning instead: `max_episode_steps = 75`
//!   truncates the 75th step, so episodes have at most 75 steps; pass 76 to get the original.
//!   `truncated` is set on that step even if the task also ended there (as Gymnasium's
//!   `TimeLimit` does).
//!
//! # Observation (per env; shapes from [`LetterVec::dims`])
//! - `grid`: `u8 [C, G, G]` one-hot, **channel-first** (what `torch.nn.Conv2d` takes), with
//!   `C = n_letters + 1`: channel `l < n_letters` marks the cells holding letter `l`, channel
//!   `n_letters` marks the agent. The view is agent-centred: the agent is always at
//!   `(G / 2, G / 2)` and view cell `(i, j)` shows world cell
//!   `((row + i − G/2) mod G, (col + j − G/2) mod G)`. LTL2Action's layout is the same data,
//!   channel-last.
//! - `task`: the current DFA in canonical form, padded to `max_states`: `transitions
//!   u8 [S, n_letters]`, `accepting bool [S]`, `n_states i64` (the layout of
//!   [`DfaBatch`](crate::dfa::batch::DfaBatch)).
//!
//! # Seeding
//! A reset with seed `s` gives env `i` the generator
//! [`rng::stream`](crate::rng::stream)`(s, first_index + i)`; its later episodes keep drawing
//! from it. Each reset draws, in this order, the map (only when maps are drawn per episode) and
//! the task. With a fixed map (the default, as in the paper, where all workers share one map),
//! the map is a function of the seed alone: drawn from `rng::stream(s, MAP_STREAM)`, shared by
//! every env seeded with `s`, and kept for all their later episodes. Rollouts therefore depend
//! on `(s, first_index + i)` and the actions only — not on `N`, on chunking or on threads.
//!
//! # Buffers
//! [`ObsMut`] and [`StepMut`] follow the contract of [`crate::env`]: every element is written
//! (final observations: the rows of ended envs), so buffers may start uninitialised. Nothing
//! is allocated per step; new tasks are drawn into the sampler's scratch buffers.
//!
//! # Example
//! ```
//! use rad_core::env::letter::{Buffers, LetterConfig, LetterVec};
//! use rad_core::env::{AutoresetMode, Seeds, VecEnv};
//! let mut env = LetterVec::new(LetterConfig::default(), 4, 0).unwrap();
//! let mut buf = Buffers::new(4, &env.dims());
//! env.reset(None, Seeds::All(7), buf.obs.view()).unwrap();
//! env.step(&[0, 1, 2, 3], AutoresetMode::NextStep, buf.out()).unwrap();
//! assert_eq!(buf.obs.grid.len(), 4 * 13 * 7 * 7);
//! ```

use rand::RngExt;

use super::buffers::Rows;
use super::driver::{Chunked, EnvChunk, World, CHUNK};
use super::task::{
    check_conjunctions, CdfaTasks, Conjunctions, DfaTasks, TaskDims, TaskLayer, TaskRows,
};
use super::{
    check_actions, check_elapsed, check_mask, check_num_envs, load_rng, save_rng, AutoresetMode,
    Seeds, Status, StepOut, VecEnv, RNG_BYTES,
};
use crate::dfa::cdfa::{Cdfa, CdfaSampler};
use crate::dfa::sampler::{Generator, Kind, Sampler};
use crate::dfa::Dfa;
use crate::error::{Error, Result};
use crate::rng::{self, Rng};

/// Number of actions.
pub const N_ACTIONS: usize = 4;
/// `(row, col)` offset of each action: up, down, left, right (LTL2Action's order).
pub const DELTAS: [(i64, i64); N_ACTIONS] = [(-1, 0), (1, 0), (0, -1), (0, 1)];
/// The stream index, under the reset seed, from which a fixed map is drawn.
pub const MAP_STREAM: u64 = u64::MAX;
/// How many maps the constructor tries before declaring a layout infeasible.
pub const MAX_MAP_ATTEMPTS: usize = 10_000;
/// The largest grid side.
pub const MAX_GRID_SIZE: usize = 63;
/// The largest number of letters (a–z).
pub const MAX_LETTERS: usize = 26;

/// Every option of a LetterWorld; [`Default`] is the paper's `Letter-7x7-v3` with RAD tasks.
#[derive(Clone, Debug, PartialEq)]
pub struct LetterConfig {
    /// Side `G` of the torus (odd, so that the agent can sit at the centre of its view).
    pub grid_size: usize,
    /// Number of letters (the task alphabet).
    pub n_letters: usize,
    /// Number of cells holding each letter.
    pub repeats: usize,
    /// Keep one map per seed (true) or draw a new one at every reset (false).
    pub fixed_map: bool,
    /// Episodes are truncated on this step.
    pub max_episode_steps: u32,
    /// State capacity `S` of the task observation.
    pub max_states: usize,
    /// Where tasks come from (every conjunct's, for conjunctions); its alphabet must have
    /// `n_letters` tokens.
    pub sampler: Sampler,
    /// `Some`: the tasks are conjunctions of `sampler`'s DFAs under this law
    /// ([`crate::env::task`]); `None`: single DFAs.
    pub conjunctions: Option<Conjunctions>,
}

impl Default for LetterConfig {
    fn default() -> Self {
        Self {
            grid_size: 7,
            n_letters: 12,
            repeats: 2,
            fixed_map: true,
            max_episode_steps: 75,
            max_states: 10,
            sampler: Sampler::Generated(Generator::new(Kind::Rad, 12)),
            conjunctions: None,
        }
    }
}

impl LetterConfig {
    /// Checks every option, including that a valid map exists (by drawing up to
    /// [`MAX_MAP_ATTEMPTS`] maps).
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the option and its bound.
    pub fn validate(&self) -> Result<()> {
        let g = self.grid_size;
        if !(3..=MAX_GRID_SIZE).contains(&g) || g % 2 == 0 {
            return Err(Error::invalid(
                "grid_size",
                format!(
                    "must be odd and in 3..={MAX_GRID_SIZE} (the agent sits at the centre of \
                     its view), got {g}"
                ),
            ));
        }
        if !(1..=MAX_LETTERS).contains(&self.n_letters) {
            return Err(Error::invalid(
                "n_letters",
                format!("must be in 1..={MAX_LETTERS}, got {}", self.n_letters),
            ));
        }
        if self.repeats == 0 {
            return Err(Error::invalid("repeats", "must be at least 1, got 0"));
        }
        let cells = self.n_letters * self.repeats;
        if cells > g * g - 1 {
            return Err(Error::invalid(
                "repeats",
                format!(
                    "n_letters * repeats = {cells} letter cells do not fit the {} cells of a \
                     {g}x{g} grid other than the start",
                    g * g - 1
                ),
            ));
        }
        if self.max_episode_steps == 0 {
            return Err(Error::invalid(
                "max_episode_steps",
                "must be at least 1, got 0",
            ));
        }
        self.sampler.validate()?;
        if self.sampler.n_tokens() != self.n_letters {
            return Err(Error::invalid(
                "sampler",
                format!(
                    "its alphabet has {} tokens but the grid has n_letters = {}",
                    self.sampler.n_tokens(),
                    self.n_letters
                ),
            ));
        }
        // Lists inside mixtures too: every DFA a reset can draw must be undecided (`validate`
        // checked that their accepting states are sinks).
        for (i, d) in self.sampler.listed().into_iter().enumerate() {
            if d.n_states() < 2 {
                return Err(Error::invalid(
                    "sampler",
                    format!(
                        "listed DFA {i} is already {} at reset (one state); a task must be \
                         undecided at the start of an episode",
                        if d.is_accepting() {
                            "accepting"
                        } else {
                            "rejecting"
                        }
                    ),
                ));
            }
        }
        if !(1..=256).contains(&self.max_states) || self.max_states < self.sampler.max_states() {
            return Err(Error::invalid(
                "max_states",
                format!(
                    "must be in {}..=256 (the sampler draws up to {} states), got {}",
                    self.sampler.max_states().max(1),
                    self.sampler.max_states(),
                    self.max_states
                ),
            ));
        }
        if let Some(c) = &self.conjunctions {
            check_conjunctions(&c.sampler(&self.sampler), &self.task_dims())?;
        }
        let geo = Geo::new(g);
        let mut map = MapRow::new(&geo, cells);
        let found = generate_map(
            &mut rng::stream(0, MAP_STREAM),
            &geo,
            self.repeats,
            &mut map,
            &mut MapScratch::default(),
            MAX_MAP_ATTEMPTS,
        );
        if !found {
            return Err(Error::invalid(
                "n_letters",
                format!(
                    "no map in {MAX_MAP_ATTEMPTS} draws puts {cells} letter cells on a {g}x{g} \
                     grid with every cell reachable by a letter-free path; use a larger grid or \
                     fewer letters"
                ),
            ));
        }
        Ok(())
    }

    /// The sizes of the task observation.
    #[must_use]
    pub fn task_dims(&self) -> TaskDims {
        TaskDims::new(
            self.conjunctions.map(|c| c.capacity),
            self.max_states,
            self.n_letters,
        )
    }
}

/// Buffer sizes per env.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Dims {
    /// Grid side `G`.
    pub grid_size: usize,
    /// Channels `C = n_letters + 1`.
    pub channels: usize,
    /// Task capacity `S`.
    pub max_states: usize,
    /// Task alphabet `K = n_letters`.
    pub n_tokens: usize,
    /// Conjunct capacity `C` for conjunction tasks, `None` for single DFAs.
    pub max_conjuncts: Option<usize>,
}

impl Dims {
    /// `C * G * G`.
    #[must_use]
    pub fn grid(&self) -> usize {
        self.channels * self.grid_size * self.grid_size
    }

    /// `S * K`.
    #[must_use]
    pub fn transitions(&self) -> usize {
        self.max_states * self.n_tokens
    }

    /// The sizes of the task observation.
    #[must_use]
    pub fn task(&self) -> TaskDims {
        TaskDims::new(self.max_conjuncts, self.max_states, self.n_tokens)
    }
}

crate::buffers! {
    /// The observation buffers of `N` envs (see the [module docs](self)).
    ObsMut / ObsBuffers (d: Dims) {
        /// `[N, C, G, G]` one-hot grid.
        grid: u8 = [d.channels, d.grid_size, d.grid_size],
        /// `[N, S, K]` task transitions (`[N, C, S, K]` for conjunctions).
        transitions: u8 = [d.max_states, d.n_tokens] [per d.max_conjuncts],
        /// `[N, S]` task acceptance (`[N, C, S]`).
        accepting: bool = [d.max_states] [per d.max_conjuncts],
        /// `[N]` task state counts (`[N, C]`).
        n_states: i64 = [] [per d.max_conjuncts],
        /// `[N]` conjunct counts (conjunctions only).
        n_conjuncts: i64 = [] if d.max_conjuncts.is_some(),
    }
}
crate::task_rows!(ObsMut);

crate::buffers! {
    /// The other outputs of one step of `N` envs (the contract of [`crate::env`]).
    StepMut / StepBuffers (d: Dims) {
        /// `[N]` rewards.
        reward: f32 = [],
        /// `[N]` whether the task became accepting or rejecting in this step.
        terminated: bool = [],
        /// `[N]` whether this step reached the time limit.
        truncated: bool = [],
        /// `[N]` the letter under the agent after the move, −1 for none (or for a reset row).
        label: i64 = [],
        /// `[N]` whether the task changed in this step.
        task_changed: bool = [],
        /// `[N]` false where the env was reset instead of stepped ([`AutoresetMode::NextStep`]).
        stepped: bool = [],
        /// `[N]` whether the episode ended in this step with its task accepted.
        success: bool = [],
        /// `[N]` the episode's return so far, this step included.
        episode_return: f32 = [],
        /// `[N]` the episode's length so far, this step included.
        episode_length: i64 = [],
    }
}
crate::step_rows!(StepMut);

crate::buffers! {
    /// The state of `N` envs (see [`VecEnv::save`]).
    StateMut / StateBuffers (d: Dims) {
        /// `[N, 32]` each env's generator.
        rng: u8 = [RNG_BYTES],
        /// `[N]` [`Status::code`].
        status: u8 = [],
        /// `[N]` the agent's cell, `row * G + col`.
        position: i64 = [],
        /// `[N]` steps taken in the episode.
        elapsed: i64 = [],
        /// `[N]` the episode's return so far.
        episode_return: f32 = [],
        /// `[N, G, G]` the map: the letter on each cell, −1 for none.
        cells: i64 = [d.grid_size, d.grid_size],
        /// `[N, S, K]` the task (`[N, C, S, K]` for conjunctions).
        transitions: u8 = [d.max_states, d.n_tokens] [per d.max_conjuncts],
        /// `[N, S]` the task's acceptance (`[N, C, S]`).
        accepting: bool = [d.max_states] [per d.max_conjuncts],
        /// `[N]` the task's state count (`[N, C]`).
        n_states: i64 = [] [per d.max_conjuncts],
        /// `[N]` the task's conjunct count (conjunctions only).
        n_conjuncts: i64 = [] if d.max_conjuncts.is_some(),
    }
}
crate::task_rows!(StateMut);

/// Everything [`LetterVec::step`] writes.
pub type Out<'a> = StepOut<ObsMut<'a>, StepMut<'a>>;

/// Owned buffers for every output of [`LetterVec::step`] (final observations included).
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
    /// Zeroed buffers for `n` envs.
    #[must_use]
    pub fn new(n: usize, d: &Dims) -> Self {
        Self {
            obs: ObsBuffers::new(n, d),
            step: StepBuffers::new(n, d),
            final_obs: ObsBuffers::new(n, d),
        }
    }

    /// Every output, for [`LetterVec::step`].
    pub fn out(&mut self) -> Out<'_> {
        StepOut {
            obs: self.obs.view(),
            step: self.step.view(),
            final_obs: Some(self.final_obs.view()),
        }
    }
}

/// Precomputed torus geometry.
#[derive(Clone, Debug)]
struct Geo {
    g: usize,
    gg: usize,
    /// `nbr[cell * 4 + action]`: the cell an action leads to.
    nbr: Vec<u16>,
    row: Vec<u8>,
    col: Vec<u8>,
    /// `shift[a * g + r] = (r − a + g/2) mod g`: where world row `r` appears when the agent is
    /// on row `a` (the same table serves columns).
    shift: Vec<u8>,
    /// The bitboard form, on grids of at most 64 cells.
    board: Option<Board>,
}

impl Geo {
    fn new(g: usize) -> Self {
        let gg = g * g;
        let gi = g as i64;
        let mut nbr = Vec::with_capacity(gg * N_ACTIONS);
        for cell in 0..gg {
            let (r, c) = ((cell / g) as i64, (cell % g) as i64);
            for (dr, dc) in DELTAS {
                let (nr, nc) = ((r + dr).rem_euclid(gi), (c + dc).rem_euclid(gi));
                nbr.push((nr * gi + nc) as u16);
            }
        }
        let h = g / 2;
        let mut shift = vec![0u8; gg];
        for a in 0..g {
            for r in 0..g {
                shift[a * g + r] = ((r + g + h - a) % g) as u8;
            }
        }
        Self {
            g,
            gg,
            nbr,
            row: (0..gg).map(|c| (c / g) as u8).collect(),
            col: (0..gg).map(|c| (c % g) as u8).collect(),
            shift,
            board: Board::new(g),
        }
    }
}

/// One map: the letter on each cell and the `(row, col)` of each letter instance
/// (letter-major), which is what drawing the view needs.
#[derive(Clone, Debug, Default, PartialEq)]
struct MapRow {
    cells: Vec<i8>,
    inst: Vec<[u8; 2]>,
}

impl MapRow {
    fn new(geo: &Geo, m: usize) -> Self {
        Self {
            cells: vec![-1; geo.gg],
            inst: vec![[0; 2]; m],
        }
    }
}

#[derive(Clone, Debug, Default)]
struct MapScratch {
    perm: Vec<u16>,
    stack: Vec<u16>,
    seen: Vec<bool>,
}

/// Draws maps until one is valid (at most `max_attempts`); returns whether one was found.
///
/// Validity depends only on which cells hold letters, so that set is drawn first, uniformly
/// among the sets of `m` cells other than 0, until it is valid; then the letter instances are
/// dealt onto it in a uniform random order (instance `j` is letter `j / repeats`). The result is
/// uniform over valid maps, like LTL2Action's rejection sampling of whole maps. On grids of at
/// most 64 cells a set is a [`Board`] checked by flood fill; larger grids use a depth-first
/// search.
fn generate_map(
    rng: &mut Rng,
    geo: &Geo,
    repeats: usize,
    map: &mut MapRow,
    s: &mut MapScratch,
    max_attempts: usize,
) -> bool {
    let m = map.inst.len();
    let found = match &geo.board {
        Some(board) => board.draw_valid(rng, m, max_attempts, &mut s.perm),
        None => (0..max_attempts).any(|_| {
            s.perm.clear();
            s.perm.extend(1..geo.gg as u16);
            for j in 0..m {
                let k = rng.random_range(j..s.perm.len());
                s.perm.swap(j, k);
            }
            map.cells.fill(-1);
            for &cell in &s.perm[..m] {
                map.cells[cell as usize] = 0;
            }
            is_valid(&map.cells, geo, s)
        }),
    };
    if !found {
        return false;
    }
    let cells = &mut s.perm[..m];
    for j in (1..m).rev() {
        cells.swap(j, rng.random_range(0..=j));
    }
    map.cells.fill(-1);
    for (j, &cell) in cells.iter().enumerate() {
        map.cells[cell as usize] = (j / repeats) as i8;
        map.inst[j] = [geo.row[cell as usize], geo.col[cell as usize]];
    }
    true
}

/// A torus of at most 64 cells as a bitboard: bit `r * g + c` is cell `(r, c)`.
#[derive(Clone, Debug)]
struct Board {
    g: u32,
    gg: u32,
    all: u64,
    col0: u64,
    col_last: u64,
}

impl Board {
    fn new(g: usize) -> Option<Self> {
        let gg = g * g;
        if gg > 64 {
            return None;
        }
        let col0 = (0..g).fold(0u64, |b, r| b | 1 << (r * g));
        Some(Self {
            g: g as u32,
            gg: gg as u32,
            all: if gg == 64 { u64::MAX } else { (1 << gg) - 1 },
            col0,
            col_last: col0 << (g - 1),
        })
    }

    /// The cells one move away from a cell of `s`, with wrap-around.
    #[inline]
    fn neighbours(&self, s: u64) -> u64 {
        let (g, gg, all) = (self.g, self.gg, self.all);
        let up = (s >> g | s << (gg - g)) & all;
        let down = (s << g | s >> (gg - g)) & all;
        let left = (s & !self.col0) >> 1 | (s & self.col0) << (g - 1);
        let right = (s & !self.col_last) << 1 | (s & self.col_last) >> (g - 1);
        up | down | left | right
    }

    /// Whether, with letters on `letters`, every cell is reached from cell 0 through
    /// letter-free cells (flood fill of the letter-free region, then one step onto letters).
    #[inline]
    fn is_valid(&self, letters: u64) -> bool {
        let free = self.all & !letters;
        let mut reach = 1u64;
        loop {
            let next = reach | (self.neighbours(reach) & free);
            if next == reach {
                break;
            }
            reach = next;
        }
        (reach | self.neighbours(reach)) == self.all
    }

    /// Draws uniform `m`-sets of cells other than 0 until one is valid (at most `max_attempts`)
    /// and leaves it in `cells` (ascending).
    fn draw_valid(
        &self,
        rng: &mut Rng,
        m: usize,
        max_attempts: usize,
        cells: &mut Vec<u16>,
    ) -> bool {
        let n = self.gg as usize - 1;
        let candidates = self.all & !1;
        // A random word has exactly `m` of the `n` candidate bits with probability C(n, m) / 2^n;
        // when that is not too small, redrawing words is much cheaper than shuffling.
        let ln_choose: f64 = (0..m).map(|i| ((n - i) as f64 / (i + 1) as f64).ln()).sum();
        let by_words = ln_choose - n as f64 * std::f64::consts::LN_2 > (1.0f64 / 32.0).ln();
        for _ in 0..max_attempts {
            let letters = if by_words {
                loop {
                    let w = rng.random::<u64>() & candidates;
                    if w.count_ones() as usize == m {
                        break w;
                    }
                }
            } else {
                cells.clear();
                cells.extend(1..self.gg as u16);
                let mut w = 0u64;
                for j in 0..m {
                    let k = rng.random_range(j..cells.len());
                    cells.swap(j, k);
                    w |= 1 << cells[j];
                }
                w
            };
            if self.is_valid(letters) {
                cells.clear();
                cells.extend((0..self.gg as u16).filter(|&c| letters >> c & 1 == 1));
                return true;
            }
        }
        false
    }
}

/// Whether every cell is reached from cell 0 by a search that expands only letter-free cells.
fn is_valid(cells: &[i8], geo: &Geo, s: &mut MapScratch) -> bool {
    s.seen.clear();
    s.seen.resize(geo.gg, false);
    s.stack.clear();
    s.stack.push(0);
    s.seen[0] = true;
    let mut count = 1;
    while let Some(c) = s.stack.pop() {
        let c = c as usize;
        if cells[c] >= 0 {
            continue; // A letter is reached but not walked through.
        }
        for &nb in &geo.nbr[c * N_ACTIONS..(c + 1) * N_ACTIONS] {
            if !s.seen[nb as usize] {
                s.seen[nb as usize] = true;
                count += 1;
                s.stack.push(nb);
            }
        }
    }
    count == geo.gg
}

/// Whether a `grid_size²` map (letter index or −1 per cell) passes LetterWorld's validity check.
#[must_use]
pub fn is_valid_map(grid_size: usize, cells: &[i8]) -> bool {
    let geo = Geo::new(grid_size);
    cells.len() == geo.gg && cells[0] < 0 && is_valid(cells, &geo, &mut MapScratch::default())
}

/// The read-only parts shared by every chunk.
pub struct Ctx<'c> {
    cfg: &'c LetterConfig,
    geo: &'c Geo,
    dims: Dims,
    first_index: u64,
}

/// The world part of up to [`CHUNK`] consecutive envs (maps and agents), and its scratch.
#[derive(Clone, Debug)]
pub struct LetterWorld {
    /// `[len * G²]` letter per cell.
    cells: Vec<i8>,
    /// `[len * n_letters * repeats]` `(row, col)` of each letter instance.
    inst: Vec<[u8; 2]>,
    pos: Vec<u16>,
    map: MapScratch,
    map_row: MapRow,
}

impl LetterWorld {
    fn new(len: usize, cfg: &LetterConfig, geo: &Geo) -> Self {
        let m = cfg.n_letters * cfg.repeats;
        Self {
            cells: vec![-1; len * geo.gg],
            inst: vec![[0; 2]; len * m],
            pos: vec![0; len],
            map: MapScratch::default(),
            map_row: MapRow::new(geo, m),
        }
    }

    fn set_map(&mut self, j: usize, map: &MapRow) {
        let (gg, m) = (map.cells.len(), map.inst.len());
        self.cells[j * gg..(j + 1) * gg].copy_from_slice(&map.cells);
        self.inst[j * m..(j + 1) * m].copy_from_slice(&map.inst);
    }
}

impl World for LetterWorld {
    type Ctx<'c> = Ctx<'c>;
    type Obs<'a> = ObsMut<'a>;

    /// A new map (if drawn per episode); the agent back at the start.
    fn reset(&mut self, j: usize, rng: &mut Rng, ctx: &Ctx<'_>) {
        let cfg = ctx.cfg;
        if !cfg.fixed_map {
            let mut map = std::mem::take(&mut self.map_row);
            // `validate` found a valid map, so a draw succeeds with positive probability.
            generate_map(
                rng,
                ctx.geo,
                cfg.repeats,
                &mut map,
                &mut self.map,
                usize::MAX,
            );
            self.set_map(j, &map);
            self.map_row = map;
        }
        self.pos[j] = 0;
    }

    /// Moves the agent; the label is the letter now under it.
    #[inline(always)]
    fn act(&mut self, j: usize, action: usize, ctx: &Ctx<'_>) -> i64 {
        let geo = ctx.geo;
        let pos = geo.nbr[self.pos[j] as usize * N_ACTIONS + action];
        self.pos[j] = pos;
        i64::from(self.cells[j * geo.gg + pos as usize])
    }

    /// The agent-centred one-hot grid.
    #[inline(always)]
    fn observe(&self, j: usize, ctx: &Ctx<'_>, out: &mut ObsMut<'_>) {
        let (geo, d) = (ctx.geo, &ctx.dims);
        let (g, gg) = (geo.g, geo.gg);
        let grid = &mut out.grid[j * d.grid()..(j + 1) * d.grid()];
        grid.fill(0);
        let p = self.pos[j] as usize;
        let sr = &geo.shift[geo.row[p] as usize * g..][..g];
        let sc = &geo.shift[geo.col[p] as usize * g..][..g];
        let reps = ctx.cfg.repeats;
        let m = ctx.cfg.n_letters * reps;
        // Instances are letter-major: chunk `l` of `reps` cells holds letter `l`.
        for (plane, cells) in grid
            .chunks_exact_mut(gg)
            .zip(self.inst[j * m..(j + 1) * m].chunks_exact(reps))
        {
            for &[r, c] in cells {
                plane[sr[r as usize] as usize * g + sc[c as usize] as usize] = 1;
            }
        }
        let h = g / 2;
        grid[ctx.cfg.n_letters * gg + h * g + h] = 1;
    }

    fn copy_obs(ctx: &Ctx<'_>, dst: &mut ObsMut<'_>, src: &ObsMut<'_>, j: usize) {
        dst.copy_row_from(src, j, &ctx.dims);
    }

    fn task_dims(ctx: &Ctx<'_>) -> TaskDims {
        ctx.dims.task()
    }

    fn max_episode_steps(ctx: &Ctx<'_>) -> u32 {
        ctx.cfg.max_episode_steps
    }
}

/// The chunks of one kind of task.
type Chunks<T> = Chunked<EnvChunk<LetterWorld, T>>;

/// The envs, with single-DFA or conjunction tasks: each kind has its own monomorphised loop,
/// chosen once per call.
#[derive(Clone, Debug)]
enum Envs {
    Dfa(Chunks<DfaTasks>),
    Cdfa(Chunks<CdfaTasks>, Box<CdfaSampler>),
}

/// Runs `$body` with `$c` bound to the chunks and `$src` to the task source of either kind.
macro_rules! with_envs {
    ($envs:expr, $cfg:expr, |$c:ident, $src:ident| $body:expr) => {
        match $envs {
            Envs::Dfa($c) => {
                let $src = &$cfg.sampler;
                $body
            }
            Envs::Cdfa($c, s) => {
                let $src = &**s;
                $body
            }
        }
    };
}

/// `N` LetterWorld envs stepped together (see the [module docs](self)).
#[derive(Clone, Debug)]
pub struct LetterVec {
    cfg: LetterConfig,
    geo: Geo,
    first_index: u64,
    envs: Envs,
    /// The last fixed map drawn, and its seed.
    fixed: Option<(u64, MapRow)>,
}

fn chunks<T: TaskLayer>(
    cfg: &LetterConfig,
    geo: &Geo,
    num_envs: usize,
    first_index: u64,
) -> Result<Chunks<T>> {
    Chunked::new(num_envs, |first, len| {
        EnvChunk::new(
            LetterWorld::new(len, cfg, geo),
            len,
            first_index + first as u64,
            cfg.task_dims(),
        )
    })
}

impl LetterVec {
    /// `num_envs` envs, env `i` using seed stream `first_index + i`. Reset them before stepping.
    ///
    /// # Errors
    /// [`Error::Invalid`] from [`LetterConfig::validate`], or if `num_envs` is 0.
    pub fn new(cfg: LetterConfig, num_envs: usize, first_index: u64) -> Result<Self> {
        cfg.validate()?;
        check_num_envs(num_envs, first_index)?;
        let geo = Geo::new(cfg.grid_size);
        let envs = match &cfg.conjunctions {
            None => Envs::Dfa(chunks(&cfg, &geo, num_envs, first_index)?),
            Some(c) => Envs::Cdfa(
                chunks(&cfg, &geo, num_envs, first_index)?,
                Box::new(c.sampler(&cfg.sampler)),
            ),
        };
        let mut v = Self {
            cfg,
            geo,
            first_index,
            envs,
            fixed: None,
        };
        // As if seeded with 0 until a reset says otherwise (the first reset may keep seeds).
        if v.cfg.fixed_map {
            let map = v.fixed_map(0);
            for i in 0..num_envs {
                v.world_mut(i, |w, j| w.set_map(j, &map));
            }
        }
        Ok(v)
    }

    /// The options.
    #[must_use]
    pub fn config(&self) -> &LetterConfig {
        &self.cfg
    }

    /// The stream index of env 0.
    #[must_use]
    pub fn first_index(&self) -> u64 {
        self.first_index
    }

    /// Sets the batch size from which steps run on several threads (see [`Chunked`]).
    pub fn set_par_min_envs(&mut self, n: usize) {
        with_envs!(&mut self.envs, self.cfg, |c, _src| c.set_par_min_envs(n));
    }

    /// The fixed map of `seed` (cached: all envs seeded alike share one draw).
    fn fixed_map(&mut self, seed: u64) -> MapRow {
        if let Some((s, map)) = &self.fixed {
            if *s == seed {
                return map.clone();
            }
        }
        let mut map = MapRow::new(&self.geo, self.cfg.n_letters * self.cfg.repeats);
        generate_map(
            &mut rng::stream(seed, MAP_STREAM),
            &self.geo,
            self.cfg.repeats,
            &mut map,
            &mut MapScratch::default(),
            usize::MAX,
        );
        self.fixed = Some((seed, map.clone()));
        map
    }

    /// `f(world, j)` for env `i`, which is env `j` of its chunk's world.
    fn world_mut<R>(&mut self, i: usize, f: impl FnOnce(&mut LetterWorld, usize) -> R) -> R {
        with_envs!(&mut self.envs, self.cfg, |c, _src| {
            let (chunk, j) = c.locate_mut(i);
            f(&mut chunk.world, j)
        })
    }

    fn status(&self, i: usize) -> Status {
        with_envs!(&self.envs, self.cfg, |c, _src| {
            let (chunk, j) = c.locate(i);
            chunk.status[j]
        })
    }
}

fn reset_chunks<T: TaskLayer>(
    chunks: &mut Chunks<T>,
    src: &T::Source,
    ctx: &Ctx<'_>,
    mask: Option<&[bool]>,
    seeds: Seeds<'_>,
    fixed: &mut dyn FnMut(u64) -> Option<MapRow>,
    out: ObsMut<'_>,
) -> Result<()> {
    let n = chunks.num_envs();
    // Seeding is serial and rare; the fixed map is copied in here and kept afterwards.
    for i in 0..n {
        if !mask.is_none_or(|m| m[i]) {
            continue;
        }
        let Some(seed) = seeds.seed_of(i) else {
            continue;
        };
        let map = fixed(seed);
        let (chunk, j) = chunks.locate_mut(i);
        chunk.rng[j] = rng::stream(seed, ctx.first_index + i as u64);
        if let Some(map) = map {
            chunk.world.set_map(j, &map);
        }
    }
    let d = ctx.dims;
    chunks.run(
        out,
        &|o: ObsMut<'_>, k| o.split_at(k, &d),
        &|c, first, o| {
            c.reset(mask.map(|m| &m[first..first + c.len()]), ctx, src, o);
            Ok(())
        },
    )
}

fn step_chunks<T: TaskLayer>(
    chunks: &mut Chunks<T>,
    src: &T::Source,
    ctx: &Ctx<'_>,
    actions: &[i64],
    mode: AutoresetMode,
    out: Out<'_>,
) -> Result<()> {
    for (c, chunk) in chunks.iter().enumerate() {
        for (j, st) in chunk.status.iter().enumerate() {
            st.check_step(c * CHUNK + j, mode)?;
        }
    }
    let d = ctx.dims;
    chunks.run(out, &|o: Out<'_>, k| o.split_at(k, &d), &|c, first, o| {
        c.step(&actions[first..first + c.len()], mode, ctx, src, o);
        Ok(())
    })
}

fn save_chunks<T: TaskLayer>(
    chunks: &Chunks<T>,
    d: &Dims,
    gg: usize,
    mut out: StateMut<'_>,
) -> Result<()> {
    for i in 0..chunks.num_envs() {
        let (c, j) = chunks.locate(i);
        save_rng(&c.rng[j], &mut out.rng[i * RNG_BYTES..(i + 1) * RNG_BYTES]);
        out.status[i] = c.status[j].code();
        out.position[i] = i64::from(c.world.pos[j]);
        out.elapsed[i] = i64::from(c.t[j]);
        out.episode_return[i] = c.ret[j];
        for (o, &x) in out.cells[i * gg..(i + 1) * gg]
            .iter_mut()
            .zip(&c.world.cells[j * gg..(j + 1) * gg])
        {
            *o = i64::from(x);
        }
        c.tasks.write(j, out.task_row(i, &d.task()));
    }
    Ok(())
}

/// One env's checked saved state: status, position, elapsed, map and task.
type Saved<T> = (Status, u16, u32, MapRow, T);

fn load_chunks<T: TaskLayer>(chunks: &mut Chunks<T>, envs: Vec<Saved<T::Task>>, st: &StateMut<'_>) {
    for (i, (status, pos, elapsed, map, task)) in envs.into_iter().enumerate() {
        let (c, j) = chunks.locate_mut(i);
        c.rng[j] = load_rng(&st.rng[i * RNG_BYTES..(i + 1) * RNG_BYTES]);
        c.status[j] = status;
        c.world.pos[j] = pos;
        c.t[j] = elapsed;
        c.ret[j] = st.episode_return[i];
        c.world.set_map(j, &map);
        c.tasks.set(j, &task);
    }
}

impl VecEnv for LetterVec {
    type Dims = Dims;
    type Obs<'a> = ObsMut<'a>;
    type Step<'a> = StepMut<'a>;
    type State<'a> = StateMut<'a>;

    fn num_envs(&self) -> usize {
        with_envs!(&self.envs, self.cfg, |c, _src| c.num_envs())
    }

    fn dims(&self) -> Dims {
        Dims {
            grid_size: self.cfg.grid_size,
            channels: self.cfg.n_letters + 1,
            max_states: self.cfg.max_states,
            n_tokens: self.cfg.n_letters,
            max_conjuncts: self.cfg.conjunctions.map(|c| c.capacity),
        }
    }

    fn action_shape(&self) -> Vec<usize> {
        Vec::new()
    }

    /// Each reset draws, in this order, the map (only when maps are drawn per episode) and the
    /// task; a reseeded env with a fixed map gets its seed's map.
    fn reset(&mut self, mask: Option<&[bool]>, seeds: Seeds<'_>, out: ObsMut<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        out.check(n, &d)?;
        check_mask(mask, n, |i| self.status(i))?;
        seeds.check(n)?;
        // Draw the fixed maps of the seeds first (serially, cached), then reset.
        let mut maps: Vec<(u64, MapRow)> = Vec::new();
        if self.cfg.fixed_map {
            for i in 0..n {
                if let (true, Some(seed)) = (mask.is_none_or(|m| m[i]), seeds.seed_of(i)) {
                    if !maps.iter().any(|(s, _)| *s == seed) {
                        let map = self.fixed_map(seed);
                        maps.push((seed, map));
                    }
                }
            }
        }
        let mut fixed = |seed: u64| {
            maps.iter()
                .find(|(s, _)| *s == seed)
                .map(|(_, m)| m.clone())
        };
        let ctx = Ctx {
            cfg: &self.cfg,
            geo: &self.geo,
            dims: d,
            first_index: self.first_index,
        };
        with_envs!(&mut self.envs, self.cfg, |c, src| reset_chunks(
            c, src, &ctx, mask, seeds, &mut fixed, out
        ))
    }

    /// Actions: 0 up, 1 down, 2 left, 3 right. In [`AutoresetMode::NextStep`] an env whose
    /// episode ended in the previous step is reset instead (its action ignored, reward 0,
    /// `stepped` false); in [`AutoresetMode::SameStep`] an env whose episode ends is reset at
    /// once, its final observation written to `out.final_obs`.
    fn step(&mut self, actions: &[i64], mode: AutoresetMode, out: Out<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        check_actions(actions, n, None, N_ACTIONS, "0 up, 1 down, 2 left, 3 right")?;
        out.check(n, &d, mode == AutoresetMode::SameStep)?;
        let ctx = Ctx {
            cfg: &self.cfg,
            geo: &self.geo,
            dims: d,
            first_index: self.first_index,
        };
        with_envs!(&mut self.envs, self.cfg, |c, src| step_chunks(
            c, src, &ctx, actions, mode, out
        ))
    }

    fn save(&self, out: StateMut<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        out.check(n, &d)?;
        let gg = self.geo.gg;
        with_envs!(&self.envs, self.cfg, |c, _src| save_chunks(c, &d, gg, out))
    }

    fn load(&mut self, mut st: StateMut<'_>) -> Result<()> {
        let (n, d) = (self.num_envs(), self.dims());
        st.check(n, &d)?;
        match &self.envs {
            Envs::Dfa(_) => {
                let envs = self.check_state::<DfaTasks>(&mut st, &d, &self.cfg.sampler)?;
                let Envs::Dfa(c) = &mut self.envs else {
                    unreachable!()
                };
                load_chunks(c, envs, &st);
            }
            Envs::Cdfa(_, src) => {
                let envs = self.check_state::<CdfaTasks>(&mut st, &d, src)?;
                let Envs::Cdfa(c, _) = &mut self.envs else {
                    unreachable!()
                };
                load_chunks(c, envs, &st);
            }
        }
        Ok(())
    }
}

impl LetterVec {
    /// Every env of a saved state, checked (so that a bad state changes nothing).
    fn check_state<T: TaskLayer>(
        &self,
        st: &mut StateMut<'_>,
        d: &Dims,
        src: &T::Source,
    ) -> Result<Vec<Saved<T::Task>>> {
        let n = self.num_envs();
        let (g, gg) = (self.geo.g, self.geo.gg);
        let mut envs = Vec::with_capacity(n);
        for i in 0..n {
            let status = Status::from_code(st.status[i])?;
            let pos = st.position[i];
            if !(0..gg as i64).contains(&pos) {
                return Err(Error::invalid(
                    "state",
                    format!("env {i}: position {pos} is outside the {g}x{g} grid"),
                ));
            }
            let elapsed =
                check_elapsed("env", i, status, st.elapsed[i], self.cfg.max_episode_steps)?;
            let map = self
                .map_of(&st.cells[i * gg..(i + 1) * gg], status)
                .map_err(|msg| Error::invalid("state", format!("env {i}: {msg}")))?;
            let task = T::parse(st.task_row(i, &d.task()), &d.task(), src, i)?;
            envs.push((status, pos as u16, elapsed, map, task));
        }
        Ok(envs)
    }
    /// A saved map as a [`MapRow`]: each letter on exactly `repeats` cells and a valid map
    /// (LetterWorld's check); a never-reset env of a per-episode-map batch may have no letters.
    fn map_of(&self, cells: &[i64], status: Status) -> std::result::Result<MapRow, String> {
        let (reps, nl) = (self.cfg.repeats, self.cfg.n_letters);
        let mut map = MapRow::new(&self.geo, nl * reps);
        if status == Status::Fresh && cells.iter().all(|&c| c == -1) {
            return Ok(map);
        }
        let mut seen = vec![0usize; nl];
        for (cell, &l) in cells.iter().enumerate() {
            if l == -1 {
                continue;
            }
            let l = usize::try_from(l)
                .ok()
                .filter(|&l| l < nl)
                .ok_or_else(|| format!("cell {cell} holds letter {l}, outside -1..{nl}"))?;
            if seen[l] == reps {
                return Err(format!("letter {l} is on more than {reps} cells"));
            }
            map.inst[l * reps + seen[l]] = [self.geo.row[cell], self.geo.col[cell]];
            map.cells[cell] = l as i8;
            seen[l] += 1;
        }
        if seen.iter().any(|&c| c != reps) {
            return Err(format!("every letter must be on exactly {reps} cells"));
        }
        if !is_valid_map(self.geo.g, &map.cells) {
            return Err("the map fails the validity check (start cell, reachability)".into());
        }
        Ok(map)
    }

    /// The map of env `i`: `G²` cells, row-major, each the letter on it or −1.
    ///
    /// # Panics
    /// If `i >= N`.
    #[must_use]
    pub fn cells(&self, i: usize) -> &[i8] {
        let gg = self.geo.gg;
        with_envs!(&self.envs, self.cfg, |c, _src| {
            let (c, j) = c.locate(i);
            &c.world.cells[j * gg..(j + 1) * gg]
        })
    }

    /// The agent's cell `(row, col)` in env `i`.
    ///
    /// # Panics
    /// If `i >= N`.
    #[must_use]
    pub fn agent(&self, i: usize) -> (usize, usize) {
        let p = with_envs!(&self.envs, self.cfg, |c, _src| {
            let (c, j) = c.locate(i);
            c.world.pos[j] as usize
        });
        (p / self.geo.g, p % self.geo.g)
    }

    /// Steps taken in env `i`'s current episode.
    ///
    /// # Panics
    /// If `i >= N`.
    #[must_use]
    pub fn elapsed(&self, i: usize) -> u32 {
        with_envs!(&self.envs, self.cfg, |c, _src| {
            let (c, j) = c.locate(i);
            c.t[j]
        })
    }

    /// Whether the tasks are conjunctions ([`LetterConfig::conjunctions`]).
    #[must_use]
    pub fn has_conjunctions(&self) -> bool {
        matches!(self.envs, Envs::Cdfa(..))
    }

    /// Env `i`'s current task (see [`LetterVec::conjunction`] for conjunction tasks).
    ///
    /// # Errors
    /// [`Error::Invalid`] if `i >= N`, or if the tasks are conjunctions.
    pub fn task(&self, i: usize) -> Result<Dfa> {
        self.check_index(i)?;
        match &self.envs {
            Envs::Dfa(c) => {
                let (c, j) = c.locate(i);
                Ok(c.tasks.get(j))
            }
            Envs::Cdfa(..) => Err(Error::invalid(
                "task",
                "the tasks are conjunctions: use LetterVec::conjunction",
            )),
        }
    }

    /// Env `i`'s current task as a conjunction (a single DFA is the conjunction of one).
    ///
    /// # Errors
    /// [`Error::Invalid`] if `i >= N`.
    pub fn conjunction(&self, i: usize) -> Result<Cdfa> {
        self.check_index(i)?;
        match &self.envs {
            Envs::Dfa(c) => {
                let (c, j) = c.locate(i);
                Cdfa::from_canonical(self.cfg.n_letters, vec![c.tasks.get(j)])
            }
            Envs::Cdfa(c, _) => {
                let (c, j) = c.locate(i);
                Ok(c.tasks.get(j))
            }
        }
    }

    fn check_index(&self, i: usize) -> Result<()> {
        let n = self.num_envs();
        if i >= n {
            return Err(Error::invalid("index", format!("{i} is outside 0..{n}")));
        }
        Ok(())
    }

    /// Replaces env `i`'s current task (which must fit), e.g. to script a test; with
    /// conjunction tasks, it becomes the conjunction of this one DFA.
    ///
    /// # Errors
    /// [`Error::Invalid`] if the DFA does not fit the task capacity or alphabet, or `i >= N`.
    pub fn set_task(&mut self, i: usize, dfa: &Dfa) -> Result<()> {
        self.check_index(i)?;
        let d = self.dims().task();
        match &mut self.envs {
            Envs::Dfa(c) => {
                let dfa = DfaTasks::check(dfa, &d, &self.cfg.sampler)?;
                let (chunk, j) = c.locate_mut(i);
                chunk.tasks.set(j, &dfa);
                Ok(())
            }
            Envs::Cdfa(..) => {
                let cdfa = Cdfa::new(self.cfg.n_letters, vec![dfa.clone()])?;
                self.set_conjunction(i, &cdfa)
            }
        }
    }

    /// Replaces env `i`'s current conjunction task (which must fit), e.g. to script a test.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming `task` if the tasks are single DFAs, naming the capacity the
    /// conjunction exceeds, or `index` if `i >= N`.
    pub fn set_conjunction(&mut self, i: usize, cdfa: &Cdfa) -> Result<()> {
        self.check_index(i)?;
        let d = self.dims().task();
        match &mut self.envs {
            Envs::Dfa(_) => Err(Error::invalid(
                "task",
                "the env's tasks are single DFAs; give it a conjunction sampler for conjunctions",
            )),
            Envs::Cdfa(c, src) => {
                let cdfa = CdfaTasks::check(cdfa, &d, src)?;
                let (chunk, j) = c.locate_mut(i);
                chunk.tasks.set(j, &cdfa);
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(n: usize) -> (LetterVec, Buffers) {
        let v = LetterVec::new(LetterConfig::default(), n, 0).unwrap();
        let b = Buffers::new(n, &v.dims());
        (v, b)
    }

    #[test]
    fn task_is_an_error_for_conjunctions_and_outside_the_envs() {
        let (v, _) = env(2);
        assert!(v.task(1).is_ok());
        assert!(v
            .task(2)
            .unwrap_err()
            .to_string()
            .starts_with("index: 2 is outside"));
        let law = Conjunctions::of(&CdfaSampler::new(LetterConfig::default().sampler));
        let cfg = LetterConfig {
            conjunctions: Some(law),
            ..LetterConfig::default()
        };
        let v = LetterVec::new(cfg, 2, 0).unwrap();
        let e = v.task(0).unwrap_err().to_string();
        assert!(
            e.contains("conjunctions: use LetterVec::conjunction"),
            "{e}"
        );
    }

    #[test]
    fn geometry_wraps_around() {
        let geo = Geo::new(7);
        assert_eq!(geo.nbr[0], 42); // up from (0,0) -> (6,0)
        assert_eq!(geo.nbr[1], 7); // down -> (1,0)
        assert_eq!(geo.nbr[2], 6); // left -> (0,6)
        assert_eq!(geo.nbr[3], 1); // right -> (0,1)
        assert_eq!(geo.nbr[48 * 4 + 1], 6); // down from (6,6) -> (0,6)
                                            // The agent's own row/col lands on the centre.
        for a in 0..7 {
            assert_eq!(geo.shift[a * 7 + a], 3);
        }
    }

    #[test]
    fn maps_are_valid_with_the_right_counts() {
        let (mut v, mut b) = env(300);
        v.cfg.fixed_map = false;
        v.reset(None, Seeds::All(5), b.obs.view()).unwrap();
        for i in 0..300 {
            let cells = v.cells(i);
            assert!(is_valid_map(7, cells));
            assert_eq!(cells[0], -1);
            for l in 0..12 {
                assert_eq!(cells.iter().filter(|&&c| c == l).count(), 2);
            }
            assert_eq!(cells.iter().filter(|&&c| c >= 0).count(), 24);
        }
    }

    #[test]
    fn validity_rejects_an_enclosed_cell() {
        // 3x3: letters on the four neighbours of (1,1) cut it off.
        let mut cells = [-1i8; 9];
        for c in [1, 3, 5, 7] {
            cells[c] = 0;
        }
        assert!(!is_valid_map(3, &cells));
        cells[1] = -1;
        assert!(is_valid_map(3, &cells));
    }

    #[test]
    fn bitboard_validity_matches_the_search() {
        let mut r = rng::stream(1, 2);
        for g in [3, 5, 7] {
            let geo = Geo::new(g);
            let board = geo.board.clone().unwrap();
            let mut scratch = MapScratch::default();
            let (mut valid, mut invalid) = (0, 0);
            for _ in 0..3000 {
                let m = r.random_range(1..g * g);
                let mut cells = vec![-1i8; g * g];
                let mut letters = 0u64;
                for (c, cell) in cells.iter_mut().enumerate().skip(1) {
                    if r.random_range(0..g * g) < m {
                        *cell = 0;
                        letters |= 1 << c;
                    }
                }
                let want = is_valid(&cells, &geo, &mut scratch);
                assert_eq!(board.is_valid(letters), want, "g={g} {cells:?}");
                if want {
                    valid += 1;
                } else {
                    invalid += 1;
                }
            }
            assert!(valid > 100 && invalid > 100, "g={g}: {valid} / {invalid}");
        }
        assert!(Geo::new(9).board.is_none());
    }

    #[test]
    fn crowded_grids_are_refused() {
        let cfg = LetterConfig {
            grid_size: 3,
            n_letters: 4,
            repeats: 2,
            sampler: Sampler::Generated(Generator::new(Kind::Rad, 4)),
            ..LetterConfig::default()
        };
        let e = cfg.validate().unwrap_err();
        assert!(matches!(
            e,
            Error::Invalid {
                arg: "n_letters",
                ..
            }
        ));
    }

    #[test]
    fn samplers_built_field_by_field_are_checked() {
        let mut g = Generator::new(Kind::Rad, 12);
        g.max_size = 0;
        let cfg = LetterConfig {
            sampler: Sampler::Generated(g),
            ..LetterConfig::default()
        };
        let e = cfg.validate().unwrap_err();
        assert!(
            matches!(
                e,
                Error::Invalid {
                    arg: "max_size",
                    ..
                }
            ),
            "{e}"
        );
        let cfg = LetterConfig {
            sampler: Sampler::List(Vec::new()),
            ..LetterConfig::default()
        };
        assert!(matches!(
            cfg.validate(),
            Err(Error::Invalid { arg: "dfas", .. })
        ));
    }

    #[test]
    fn decided_tasks_are_refused_inside_mixtures_too() {
        let top = Dfa::new(12, vec![0; 12], vec![true], 0).unwrap();
        let rad = Sampler::Generated(Generator::new(Kind::Rad, 12));
        let mixture = Sampler::mixture(vec![rad, Sampler::List(vec![top])], &[1.0, 1.0]);
        let cfg = LetterConfig {
            sampler: mixture.unwrap(),
            ..LetterConfig::default()
        };
        let e = cfg.validate().unwrap_err();
        assert!(
            e.to_string().contains("listed DFA 0 is already accepting"),
            "{e}"
        );
    }

    #[test]
    fn fixed_map_depends_on_the_seed_only() {
        let (mut v, mut b) = env(3);
        v.reset(None, Seeds::All(9), b.obs.view()).unwrap();
        let m0 = v.cells(0).to_vec();
        assert_eq!(v.cells(2), &m0[..]);
        for _ in 0..200 {
            v.step(&[1, 3, 0], AutoresetMode::NextStep, b.out())
                .unwrap();
        }
        assert_eq!(v.cells(1), &m0[..]);
        v.reset(None, Seeds::All(10), b.obs.view()).unwrap();
        assert_ne!(v.cells(0), &m0[..]);
    }

    #[test]
    fn bad_actions_change_nothing() {
        let (mut v, mut b) = env(2);
        v.reset(None, Seeds::All(1), b.obs.view()).unwrap();
        let before = (v.agent(0), v.elapsed(0));
        assert!(v.step(&[0, 4], AutoresetMode::NextStep, b.out()).is_err());
        assert!(v.step(&[-1, 0], AutoresetMode::NextStep, b.out()).is_err());
        assert!(v.step(&[0], AutoresetMode::NextStep, b.out()).is_err());
        assert_eq!((v.agent(0), v.elapsed(0)), before);
    }

    #[test]
    fn observation_is_agent_centred() {
        let (mut v, mut b) = env(1);
        v.reset(None, Seeds::All(3), b.obs.view()).unwrap();
        let d = v.dims();
        for a in [1, 1, 3, 0, 2, 2, 2, 1] {
            v.step(&[a], AutoresetMode::Disabled, b.out()).unwrap();
            let (ar, ac) = v.agent(0);
            let cells = v.cells(0);
            for r in 0..7 {
                for c in 0..7 {
                    let (vr, vc) = ((r + 7 + 3 - ar) % 7, (c + 7 + 3 - ac) % 7);
                    for l in 0..12 {
                        let on = b.obs.grid[l * 49 + vr * 7 + vc] == 1;
                        assert_eq!(on, cells[r * 7 + c] == l as i8);
                    }
                }
            }
            let agent = &b.obs.grid[12 * 49..13 * 49];
            assert_eq!(agent.iter().map(|&x| u32::from(x)).sum::<u32>(), 1);
            assert_eq!(agent[3 * 7 + 3], 1);
            assert_eq!(d.grid(), b.obs.grid.len());
        }
    }

    #[test]
    fn time_limit_truncates_the_75th_step() {
        let (mut v, mut b) = env(1);
        v.reset(None, Seeds::All(2), b.obs.view()).unwrap();
        // An undecided task no single label can finish: letter 0 moves on, then letter 11
        // accepts. Re-armed before every step, only the clock can end the episode.
        let mut t = vec![0u32; 36];
        t[0] = 1;
        for a in 0..12 {
            t[12 + a] = 1;
            t[24 + a] = 2;
        }
        t[12 + 11] = 2;
        let task = Dfa::new(12, t, vec![false, false, true], 0).unwrap();
        for k in 1..=75u32 {
            v.set_task(0, &task).unwrap(); // re-arm each step, so only the clock ends it
            v.step(&[k as i64 % 4], AutoresetMode::Disabled, b.out())
                .unwrap();
            assert_eq!(b.step.truncated[0], k == 75, "step {k}");
            assert_eq!(v.elapsed(0), k);
        }
        // The episode is over: without autoreset, the env must be reset first.
        let err = v.step(&[0], AutoresetMode::Disabled, b.out()).unwrap_err();
        assert_eq!(
            err,
            Error::ResetNeeded {
                env: 0,
                ended: true
            }
        );
        assert_eq!(v.elapsed(0), 75);
    }
}
