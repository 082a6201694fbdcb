//! LetterWorld: the LTL2Action / cDFA `Letter-7x7-v3` grid, with a DFA task, `N` envs per call.
//!
//! # Overview
//! - [`LetterConfig`]: every option (grid size, letters and repeats, fixed or per-episode maps,
//!   time limit, task sampler, DFA capacity) with the paper's defaults; [`LetterConfig::validate`]
//!   names the option at fault.
//! - [`LetterVec`]: `N` envs. [`LetterVec::step`] steps all of them into an [`StepOut`] (with
//!   one of the three [`AutoresetMode`]s); [`LetterVec::reset`] resets those selected by a mask
//!   and writes every env's observation into an [`ObsOut`]. `step` in
//!   [`AutoresetMode::Disabled`] plus masked `reset` is the primitive every front end builds on
//!   (torchrl's `"_reset"`, Gymnasium's `reset_mask`).
//!
//! # The environment (LTL2Action `LetterEnv`, env-specs §1.1–1.2)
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
//! # Buffer contract
//! Buffers are caller-owned and env-major (env `i` owns row `i` of each). `step` and `reset`
//! write **every element** of every buffer they are given (except [`StepOut::final_obs`], whose
//! rows are written only for envs whose episode ended), so buffers may start uninitialised.
//! Nothing is allocated per step; new tasks are drawn into the sampler's scratch buffers.
//!
//! # Example
//! ```
//! use rad_core::env::letter::{LetterConfig, LetterVec, Seeds};
//! use rad_core::env::AutoresetMode;
//! let mut env = LetterVec::new(LetterConfig::default(), 4, 0).unwrap();
//! let mut buf = env.dims().buffers(4);
//! env.reset(Seeds::All(7), None, buf.obs()).unwrap();
//! env.step(&[0, 1, 2, 3], AutoresetMode::NextStep, buf.step()).unwrap();
//! assert_eq!(buf.grid.len(), 4 * 13 * 7 * 7);
//! ```

use rand::RngExt;

use super::AutoresetMode;
use crate::dfa::batch::{check_fits, DfaBatch, RowScratch, Shape};
use crate::dfa::sampler::{Generator, Kind, SampleScratch, Sampler};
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
/// Envs per work item: each chunk owns its envs' state and scratch, so chunks step in parallel.
const CHUNK: usize = 256;
/// Batches of at least this many envs are split across threads (rayon); smaller ones run on the
/// calling thread, where fork/join would cost more than it saves.
pub const PAR_THRESHOLD: usize = 2048;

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
    /// Where tasks come from; its alphabet must have `n_letters` tokens.
    pub sampler: Sampler,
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
        match &self.sampler {
            Sampler::Generated(gen) => gen.validate()?,
            // Built by `Sampler::mixture` from samplers that were checked when they were made.
            Sampler::Mixture(_) => {}
            Sampler::List(list) => {
                for (i, d) in list.iter().enumerate() {
                    if d.n_states() < 2 {
                        return Err(Error::invalid(
                            "sampler",
                            format!(
                                "DFA {i} is already {} at reset (one state); a task must be \
                                 undecided at the start of an episode",
                                if d.is_accepting() {
                                    "accepting"
                                } else {
                                    "rejecting"
                                }
                            ),
                        ));
                    }
                    if !d.accepting_are_sinks() {
                        return Err(Error::invalid(
                            "sampler",
                            format!("DFA {i} has an accepting state that is not a sink"),
                        ));
                    }
                }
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

    /// Owned buffers for `n` envs (for tests, benchmarks and Rust users).
    #[must_use]
    pub fn buffers(&self, n: usize) -> Buffers {
        let obs = || ObsBuffers {
            grid: vec![0; n * self.grid()],
            transitions: vec![0; n * self.transitions()],
            accepting: vec![false; n * self.max_states],
            n_states: vec![0; n],
        };
        let o = obs();
        Buffers {
            grid: o.grid,
            transitions: o.transitions,
            accepting: o.accepting,
            n_states: o.n_states,
            reward: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            label: vec![0; n],
            task_changed: vec![false; n],
            stepped: vec![false; n],
            episode_return: vec![0.0; n],
            episode_length: vec![0; n],
            success: vec![false; n],
            final_obs: obs(),
        }
    }
}

/// Owned observation buffers.
#[derive(Clone, Debug, PartialEq)]
pub struct ObsBuffers {
    /// `[N, C, G, G]`.
    pub grid: Vec<u8>,
    /// `[N, S, K]`.
    pub transitions: Vec<u8>,
    /// `[N, S]`.
    pub accepting: Vec<bool>,
    /// `[N]`.
    pub n_states: Vec<i64>,
}

impl ObsBuffers {
    /// A borrowed view.
    pub fn view(&mut self) -> ObsOut<'_> {
        ObsOut {
            grid: &mut self.grid,
            transitions: &mut self.transitions,
            accepting: &mut self.accepting,
            n_states: &mut self.n_states,
        }
    }
}

/// Owned buffers for every output of [`LetterVec::step`] (see [`StepOut`] for their meaning).
#[derive(Clone, Debug, PartialEq)]
#[allow(missing_docs)]
pub struct Buffers {
    pub grid: Vec<u8>,
    pub transitions: Vec<u8>,
    pub accepting: Vec<bool>,
    pub n_states: Vec<i64>,
    pub reward: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub label: Vec<i64>,
    pub task_changed: Vec<bool>,
    pub stepped: Vec<bool>,
    pub episode_return: Vec<f32>,
    pub episode_length: Vec<i64>,
    pub success: Vec<bool>,
    pub final_obs: ObsBuffers,
}

impl Buffers {
    /// The observation part, for [`LetterVec::reset`].
    pub fn obs(&mut self) -> ObsOut<'_> {
        ObsOut {
            grid: &mut self.grid,
            transitions: &mut self.transitions,
            accepting: &mut self.accepting,
            n_states: &mut self.n_states,
        }
    }

    /// Every output, for [`LetterVec::step`] (final observations included).
    pub fn step(&mut self) -> StepOut<'_> {
        StepOut {
            obs: ObsOut {
                grid: &mut self.grid,
                transitions: &mut self.transitions,
                accepting: &mut self.accepting,
                n_states: &mut self.n_states,
            },
            reward: &mut self.reward,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            label: &mut self.label,
            task_changed: &mut self.task_changed,
            stepped: &mut self.stepped,
            episode_return: &mut self.episode_return,
            episode_length: &mut self.episode_length,
            success: &mut self.success,
            final_obs: Some(self.final_obs.view()),
        }
    }
}

/// Observation buffers of `N` envs (shapes in [`Dims`]).
#[derive(Debug)]
pub struct ObsOut<'a> {
    /// `[N, C, G, G]` one-hot grid.
    pub grid: &'a mut [u8],
    /// `[N, S, K]` task transitions.
    pub transitions: &'a mut [u8],
    /// `[N, S]` task acceptance.
    pub accepting: &'a mut [bool],
    /// `[N]` task state counts.
    pub n_states: &'a mut [i64],
}

/// Every output of one step of `N` envs.
#[derive(Debug)]
pub struct StepOut<'a> {
    /// The observations (of the new episode where an env was reset in this step).
    pub obs: ObsOut<'a>,
    /// `[N]` rewards.
    pub reward: &'a mut [f32],
    /// `[N]` whether the task became accepting or rejecting in this step.
    pub terminated: &'a mut [bool],
    /// `[N]` whether this step reached the time limit.
    pub truncated: &'a mut [bool],
    /// `[N]` the letter under the agent after the move, −1 for none (or for a reset row).
    pub label: &'a mut [i64],
    /// `[N]` whether the task changed in this step.
    pub task_changed: &'a mut [bool],
    /// `[N]` false where the env was reset instead of stepped ([`AutoresetMode::NextStep`]).
    pub stepped: &'a mut [bool],
    /// `[N]` the episode's return where it ended in this step, else 0.
    pub episode_return: &'a mut [f32],
    /// `[N]` the episode's length where it ended in this step, else 0.
    pub episode_length: &'a mut [i64],
    /// `[N]` whether an episode that ended in this step was accepted.
    pub success: &'a mut [bool],
    /// [`AutoresetMode::SameStep`] only (required there): the final observation of each env
    /// whose episode ended, in its row; other rows are left untouched.
    pub final_obs: Option<ObsOut<'a>>,
}

/// Which seeds a reset applies.
#[derive(Clone, Copy, Debug)]
pub enum Seeds<'a> {
    /// Keep drawing from each env's generator.
    Keep,
    /// Seed every reset env with this seed (env `i` gets stream `first_index + i`).
    All(u64),
    /// One seed per env (length `N`); env `i` gets stream `first_index + i` of `seeds[i]`.
    PerEnv(&'a [u64]),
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
struct Ctx<'c> {
    cfg: &'c LetterConfig,
    geo: &'c Geo,
    dims: Dims,
}

/// The state of up to [`CHUNK`] consecutive envs, and their scratch.
#[derive(Clone, Debug)]
struct Chunk {
    rng: Vec<Rng>,
    /// `[len * G²]` letter per cell.
    cells: Vec<i8>,
    /// `[len * n_letters * repeats]` `(row, col)` of each letter instance.
    inst: Vec<[u8; 2]>,
    pos: Vec<u16>,
    t: Vec<u32>,
    ret: Vec<f32>,
    /// [`AutoresetMode::NextStep`]: reset at the next step.
    pending: Vec<bool>,
    tasks: DfaBatch,
    row: RowScratch,
    sample: SampleScratch,
    map: MapScratch,
    map_row: MapRow,
}

struct Outcome {
    reward: f32,
    terminated: bool,
    truncated: bool,
    label: i64,
    changed: bool,
}

impl Chunk {
    fn new(len: usize, cfg: &LetterConfig, geo: &Geo) -> Result<Self> {
        let m = cfg.n_letters * cfg.repeats;
        Ok(Self {
            rng: vec![rng::stream(0, 0); len],
            cells: vec![-1; len * geo.gg],
            inst: vec![[0; 2]; len * m],
            pos: vec![0; len],
            t: vec![0; len],
            ret: vec![0.0; len],
            pending: vec![false; len],
            tasks: DfaBatch::new(Shape {
                batch: len,
                max_states: cfg.max_states,
                n_tokens: cfg.n_letters,
            })?,
            row: RowScratch::default(),
            sample: SampleScratch::default(),
            map: MapScratch::default(),
            map_row: MapRow::new(geo, m),
        })
    }

    fn len(&self) -> usize {
        self.pos.len()
    }

    fn set_map(&mut self, j: usize, map: &MapRow) {
        let (gg, m) = (map.cells.len(), map.inst.len());
        self.cells[j * gg..(j + 1) * gg].copy_from_slice(&map.cells);
        self.inst[j * m..(j + 1) * m].copy_from_slice(&map.inst);
    }

    /// Starts a new episode of env `j`: map (if drawn per episode), then task.
    fn reset_env(&mut self, j: usize, ctx: &Ctx<'_>) {
        let cfg = ctx.cfg;
        if !cfg.fixed_map {
            let mut map = std::mem::take(&mut self.map_row);
            // `validate` found a valid map, so a draw succeeds with positive probability.
            generate_map(
                &mut self.rng[j],
                ctx.geo,
                cfg.repeats,
                &mut map,
                &mut self.map,
                usize::MAX,
            );
            self.set_map(j, &map);
            self.map_row = map;
        }
        let d = cfg.sampler.sample_into(&mut self.rng[j], &mut self.sample);
        self.tasks.set_canonical(j, d);
        self.pos[j] = 0;
        self.t[j] = 0;
        self.ret[j] = 0.0;
        self.pending[j] = false;
    }

    /// Moves env `j`, progresses its task by the letter now under the agent.
    #[inline]
    fn step_env(&mut self, j: usize, action: usize, ctx: &Ctx<'_>) -> Outcome {
        let geo = ctx.geo;
        let pos = geo.nbr[self.pos[j] as usize * N_ACTIONS + action];
        self.pos[j] = pos;
        self.t[j] = self.t[j].saturating_add(1); // an ended env stepped forever must not overflow
        let letter = self.cells[j * geo.gg + pos as usize];
        let (mut reward, mut changed) = (0.0, false);
        if letter >= 0 {
            changed = self.tasks.advance_row(j, letter as usize, &mut self.row);
            if changed {
                reward = self.tasks.reward(j, false) as f32;
            }
        }
        self.ret[j] += reward;
        Outcome {
            reward,
            terminated: reward != 0.0,
            truncated: self.t[j] >= ctx.cfg.max_episode_steps,
            label: i64::from(letter),
            changed,
        }
    }

    /// Writes env `j`'s observation into row `r` of `out` (rows are chunk-relative).
    #[inline]
    fn write_obs(&self, j: usize, ctx: &Ctx<'_>, out: &mut ObsOut<'_>) {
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
        let (s, tk) = (d.max_states, d.transitions());
        self.tasks.copy_row(
            j,
            &mut out.transitions[j * tk..(j + 1) * tk],
            &mut out.accepting[j * s..(j + 1) * s],
            &mut out.n_states[j],
        );
    }

    fn reset(&mut self, mask: Option<&[bool]>, ctx: &Ctx<'_>, mut out: ObsOut<'_>) {
        for j in 0..self.len() {
            if mask.is_none_or(|m| m[j]) {
                self.reset_env(j, ctx);
            }
            self.write_obs(j, ctx, &mut out);
        }
    }

    fn step(&mut self, actions: &[i64], mode: AutoresetMode, ctx: &Ctx<'_>, mut out: StepOut<'_>) {
        for (j, &action) in actions.iter().enumerate().take(self.len()) {
            if mode == AutoresetMode::NextStep && self.pending[j] {
                self.reset_env(j, ctx);
                out.reward[j] = 0.0;
                out.terminated[j] = false;
                out.truncated[j] = false;
                out.label[j] = -1;
                out.task_changed[j] = false;
                out.stepped[j] = false;
                out.episode_return[j] = 0.0;
                out.episode_length[j] = 0;
                out.success[j] = false;
                self.write_obs(j, ctx, &mut out.obs);
                continue;
            }
            let o = self.step_env(j, action as usize, ctx);
            let done = o.terminated || o.truncated;
            out.reward[j] = o.reward;
            out.terminated[j] = o.terminated;
            out.truncated[j] = o.truncated;
            out.label[j] = o.label;
            out.task_changed[j] = o.changed;
            out.stepped[j] = true;
            out.success[j] = done && o.reward > 0.0;
            out.episode_return[j] = if done { self.ret[j] } else { 0.0 };
            out.episode_length[j] = if done { i64::from(self.t[j]) } else { 0 };
            match mode {
                AutoresetMode::SameStep if done => {
                    if let Some(fin) = out.final_obs.as_mut() {
                        self.write_obs(j, ctx, fin);
                    }
                    self.reset_env(j, ctx);
                }
                AutoresetMode::NextStep => self.pending[j] = done,
                _ => {}
            }
            self.write_obs(j, ctx, &mut out.obs);
        }
    }
}

/// Splits buffers at an env boundary, so that chunks write disjoint rows.
trait Split: Sized + Send {
    fn split_at(self, envs: usize, d: &Dims) -> (Self, Self);
}

impl Split for ObsOut<'_> {
    fn split_at(self, envs: usize, d: &Dims) -> (Self, Self) {
        let (g0, g1) = self.grid.split_at_mut(envs * d.grid());
        let (t0, t1) = self.transitions.split_at_mut(envs * d.transitions());
        let (a0, a1) = self.accepting.split_at_mut(envs * d.max_states);
        let (n0, n1) = self.n_states.split_at_mut(envs);
        (
            ObsOut {
                grid: g0,
                transitions: t0,
                accepting: a0,
                n_states: n0,
            },
            ObsOut {
                grid: g1,
                transitions: t1,
                accepting: a1,
                n_states: n1,
            },
        )
    }
}

impl Split for StepOut<'_> {
    fn split_at(self, envs: usize, d: &Dims) -> (Self, Self) {
        let (o0, o1) = self.obs.split_at(envs, d);
        let (f0, f1) = match self.final_obs {
            Some(f) => {
                let (a, b) = f.split_at(envs, d);
                (Some(a), Some(b))
            }
            None => (None, None),
        };
        let (r0, r1) = self.reward.split_at_mut(envs);
        let (te0, te1) = self.terminated.split_at_mut(envs);
        let (tr0, tr1) = self.truncated.split_at_mut(envs);
        let (l0, l1) = self.label.split_at_mut(envs);
        let (c0, c1) = self.task_changed.split_at_mut(envs);
        let (s0, s1) = self.stepped.split_at_mut(envs);
        let (er0, er1) = self.episode_return.split_at_mut(envs);
        let (el0, el1) = self.episode_length.split_at_mut(envs);
        let (su0, su1) = self.success.split_at_mut(envs);
        (
            StepOut {
                obs: o0,
                reward: r0,
                terminated: te0,
                truncated: tr0,
                label: l0,
                task_changed: c0,
                stepped: s0,
                episode_return: er0,
                episode_length: el0,
                success: su0,
                final_obs: f0,
            },
            StepOut {
                obs: o1,
                reward: r1,
                terminated: te1,
                truncated: tr1,
                label: l1,
                task_changed: c1,
                stepped: s1,
                episode_return: er1,
                episode_length: el1,
                success: su1,
                final_obs: f1,
            },
        )
    }
}

/// Runs `f(chunk, first env of the chunk, its buffers)` over every chunk, in parallel when
/// `par`. Splitting recursively allocates nothing.
fn for_chunks<O: Split>(
    chunks: &mut [Chunk],
    first: usize,
    out: O,
    d: &Dims,
    par: bool,
    f: &(impl Fn(&mut Chunk, usize, O) + Sync),
) {
    if chunks.len() == 1 {
        f(&mut chunks[0], first, out);
        return;
    }
    let mid = chunks.len() / 2;
    let (a, b) = chunks.split_at_mut(mid);
    let envs = mid * CHUNK;
    let (oa, ob) = out.split_at(envs, d);
    if par {
        rayon::join(
            || for_chunks(a, first, oa, d, par, f),
            || for_chunks(b, first + envs, ob, d, par, f),
        );
    } else {
        for_chunks(a, first, oa, d, par, f);
        for_chunks(b, first + envs, ob, d, par, f);
    }
}

/// `N` LetterWorld envs stepped together (see the [module docs](self)).
#[derive(Clone, Debug)]
pub struct LetterVec {
    cfg: LetterConfig,
    geo: Geo,
    n: usize,
    first_index: u64,
    chunks: Vec<Chunk>,
    /// The last fixed map drawn, and its seed.
    fixed: Option<(u64, MapRow)>,
}

fn check_len(arg: &'static str, got: usize, want: usize) -> Result<()> {
    if got == want {
        Ok(())
    } else {
        Err(Error::invalid(
            arg,
            format!("expected {want} entries, got {got}"),
        ))
    }
}

impl LetterVec {
    /// `num_envs` envs, env `i` using seed stream `first_index + i`, reset with seed 0.
    ///
    /// # Errors
    /// [`Error::Invalid`] from [`LetterConfig::validate`], or if `num_envs` is 0.
    pub fn new(cfg: LetterConfig, num_envs: usize, first_index: u64) -> Result<Self> {
        cfg.validate()?;
        if num_envs == 0 {
            return Err(Error::invalid("num_envs", "must be at least 1, got 0"));
        }
        if first_index.checked_add(num_envs as u64).is_none() {
            return Err(Error::invalid(
                "first_index",
                format!(
                    "first_index + num_envs must fit in 64 bits, got first_index = {first_index}"
                ),
            ));
        }
        let geo = Geo::new(cfg.grid_size);
        let chunks = (0..num_envs.div_ceil(CHUNK))
            .map(|c| Chunk::new(CHUNK.min(num_envs - c * CHUNK), &cfg, &geo))
            .collect::<Result<Vec<_>>>()?;
        let mut v = Self {
            cfg,
            geo,
            n: num_envs,
            first_index,
            chunks,
            fixed: None,
        };
        let mut buf = v.dims().buffers(num_envs);
        v.reset(Seeds::All(0), None, buf.obs())?;
        Ok(v)
    }

    /// Number of envs `N`.
    #[must_use]
    pub fn num_envs(&self) -> usize {
        self.n
    }

    /// The options.
    #[must_use]
    pub fn config(&self) -> &LetterConfig {
        &self.cfg
    }

    /// Buffer sizes per env.
    #[must_use]
    pub fn dims(&self) -> Dims {
        Dims {
            grid_size: self.cfg.grid_size,
            channels: self.cfg.n_letters + 1,
            max_states: self.cfg.max_states,
            n_tokens: self.cfg.n_letters,
        }
    }

    fn par(&self) -> bool {
        self.n >= PAR_THRESHOLD
    }

    fn check_obs(&self, out: &ObsOut<'_>, prefix: &'static [&'static str; 4]) -> Result<()> {
        let (d, n) = (self.dims(), self.n);
        check_len(prefix[0], out.grid.len(), n * d.grid())?;
        check_len(prefix[1], out.transitions.len(), n * d.transitions())?;
        check_len(prefix[2], out.accepting.len(), n * d.max_states)?;
        check_len(prefix[3], out.n_states.len(), n)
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

    /// Resets the envs selected by `mask` (all if `None`), reseeding them per `seeds`, and writes
    /// **every** env's current observation into `out` (unreset envs keep their episode).
    ///
    /// # Errors
    /// [`Error::Invalid`] for a buffer, mask or seed list of the wrong length; nothing changes.
    pub fn reset(
        &mut self,
        seeds: Seeds<'_>,
        mask: Option<&[bool]>,
        out: ObsOut<'_>,
    ) -> Result<()> {
        self.check_obs(&out, &["grid", "transitions", "accepting", "n_states"])?;
        if let Some(m) = mask {
            check_len("mask", m.len(), self.n)?;
        }
        if let Seeds::PerEnv(s) = seeds {
            check_len("seed", s.len(), self.n)?;
        }
        // Seeding is serial and rare; the fixed map is copied in here and kept afterwards.
        if !matches!(seeds, Seeds::Keep) {
            for i in 0..self.n {
                if !mask.is_none_or(|m| m[i]) {
                    continue;
                }
                let seed = match seeds {
                    Seeds::All(s) => s,
                    Seeds::PerEnv(s) => s[i],
                    Seeds::Keep => unreachable!(),
                };
                let map = self.cfg.fixed_map.then(|| self.fixed_map(seed));
                let chunk = &mut self.chunks[i / CHUNK];
                chunk.rng[i % CHUNK] = rng::stream(seed, self.first_index + i as u64);
                if let Some(map) = map {
                    chunk.set_map(i % CHUNK, &map);
                }
            }
        }
        let ctx = Ctx {
            cfg: &self.cfg,
            geo: &self.geo,
            dims: self.dims(),
        };
        let par = self.par();
        for_chunks(&mut self.chunks, 0, out, &ctx.dims, par, &|c, first, o| {
            c.reset(mask.map(|m| &m[first..first + c.len()]), &ctx, o);
        });
        Ok(())
    }

    /// Steps every env with its action (0 up, 1 down, 2 left, 3 right) and writes every output.
    ///
    /// In [`AutoresetMode::Disabled`] no env is reset: ended envs must be reset by the caller
    /// ([`LetterVec::reset`] with a mask); stepping one before that continues its episode
    /// (truncated stays set, its finished task gives no more reward). In
    /// [`AutoresetMode::NextStep`] an env whose episode ended in the previous step is reset
    /// instead (its action ignored, reward 0, `stepped` false). In [`AutoresetMode::SameStep`]
    /// an env whose episode ends is reset at once, its final observation written to
    /// `out.final_obs` (which must then be given).
    ///
    /// # Errors
    /// [`Error::Invalid`] for an action outside `0..4` or a buffer of the wrong length; nothing
    /// changes then.
    pub fn step(&mut self, actions: &[i64], mode: AutoresetMode, out: StepOut<'_>) -> Result<()> {
        let n = self.n;
        check_len("actions", actions.len(), n)?;
        if let Some(i) = actions
            .iter()
            .position(|&a| !(0..N_ACTIONS as i64).contains(&a))
        {
            return Err(Error::invalid(
                "actions",
                format!(
                    "action {} of env {i} is outside 0..{N_ACTIONS} (0 up, 1 down, 2 left, \
                     3 right)",
                    actions[i]
                ),
            ));
        }
        self.check_obs(&out.obs, &["grid", "transitions", "accepting", "n_states"])?;
        for (name, len) in [
            ("reward", out.reward.len()),
            ("terminated", out.terminated.len()),
            ("truncated", out.truncated.len()),
            ("label", out.label.len()),
            ("task_changed", out.task_changed.len()),
            ("stepped", out.stepped.len()),
            ("episode_return", out.episode_return.len()),
            ("episode_length", out.episode_length.len()),
            ("success", out.success.len()),
        ] {
            check_len(name, len, n)?;
        }
        match &out.final_obs {
            Some(f) => self.check_obs(
                f,
                &[
                    "final_grid",
                    "final_transitions",
                    "final_accepting",
                    "final_n_states",
                ],
            )?,
            None if mode == AutoresetMode::SameStep => {
                return Err(Error::invalid(
                    "final_obs",
                    "same-step autoreset needs buffers for the final observations",
                ))
            }
            None => {}
        }
        let ctx = Ctx {
            cfg: &self.cfg,
            geo: &self.geo,
            dims: self.dims(),
        };
        let par = self.par();
        for_chunks(&mut self.chunks, 0, out, &ctx.dims, par, &|c, first, o| {
            c.step(&actions[first..first + c.len()], mode, &ctx, o);
        });
        Ok(())
    }

    fn env(&self, i: usize) -> (&Chunk, usize) {
        assert!(i < self.n, "env {i} is outside 0..{}", self.n);
        (&self.chunks[i / CHUNK], i % CHUNK)
    }

    /// The map of env `i`: `G²` cells, row-major, each the letter on it or −1.
    ///
    /// # Panics
    /// If `i >= N`.
    #[must_use]
    pub fn cells(&self, i: usize) -> &[i8] {
        let (c, j) = self.env(i);
        let gg = self.geo.gg;
        &c.cells[j * gg..(j + 1) * gg]
    }

    /// The agent's cell `(row, col)` in env `i`.
    ///
    /// # Panics
    /// If `i >= N`.
    #[must_use]
    pub fn agent(&self, i: usize) -> (usize, usize) {
        let (c, j) = self.env(i);
        let p = c.pos[j] as usize;
        (p / self.geo.g, p % self.geo.g)
    }

    /// Steps taken in env `i`'s current episode.
    ///
    /// # Panics
    /// If `i >= N`.
    #[must_use]
    pub fn elapsed(&self, i: usize) -> u32 {
        let (c, j) = self.env(i);
        c.t[j]
    }

    /// Env `i`'s current task.
    ///
    /// # Panics
    /// If `i >= N`.
    #[must_use]
    pub fn task(&self, i: usize) -> Dfa {
        let (c, j) = self.env(i);
        c.tasks.get(j)
    }

    /// Replaces env `i`'s current task (which must be canonical and fit), e.g. to script a test.
    ///
    /// # Errors
    /// [`Error::Invalid`] if the DFA does not fit the task capacity or alphabet, or `i >= N`.
    pub fn set_task(&mut self, i: usize, dfa: &Dfa) -> Result<()> {
        if i >= self.n {
            return Err(Error::invalid(
                "index",
                format!("{i} is outside 0..{}", self.n),
            ));
        }
        check_fits(dfa, self.cfg.max_states, self.cfg.n_letters)?;
        let dfa = dfa.minimize();
        self.chunks[i / CHUNK].tasks.set_canonical(i % CHUNK, &dfa);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(n: usize) -> (LetterVec, Buffers) {
        let v = LetterVec::new(LetterConfig::default(), n, 0).unwrap();
        let b = v.dims().buffers(n);
        (v, b)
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
        v.reset(Seeds::All(5), None, b.obs()).unwrap();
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
    fn fixed_map_depends_on_the_seed_only() {
        let (mut v, mut b) = env(3);
        v.reset(Seeds::All(9), None, b.obs()).unwrap();
        let m0 = v.cells(0).to_vec();
        assert_eq!(v.cells(2), &m0[..]);
        for _ in 0..200 {
            v.step(&[1, 3, 0], AutoresetMode::NextStep, b.step())
                .unwrap();
        }
        assert_eq!(v.cells(1), &m0[..]);
        v.reset(Seeds::All(10), None, b.obs()).unwrap();
        assert_ne!(v.cells(0), &m0[..]);
    }

    #[test]
    fn bad_actions_change_nothing() {
        let (mut v, mut b) = env(2);
        v.reset(Seeds::All(1), None, b.obs()).unwrap();
        let before = (v.agent(0), v.elapsed(0));
        assert!(v.step(&[0, 4], AutoresetMode::NextStep, b.step()).is_err());
        assert!(v.step(&[-1, 0], AutoresetMode::NextStep, b.step()).is_err());
        assert!(v.step(&[0], AutoresetMode::NextStep, b.step()).is_err());
        assert_eq!((v.agent(0), v.elapsed(0)), before);
    }

    #[test]
    fn observation_is_agent_centred() {
        let (mut v, mut b) = env(1);
        v.reset(Seeds::All(3), None, b.obs()).unwrap();
        let d = v.dims();
        for a in [1, 1, 3, 0, 2, 2, 2, 1] {
            v.step(&[a], AutoresetMode::Disabled, b.step()).unwrap();
            let (ar, ac) = v.agent(0);
            let cells = v.cells(0);
            for r in 0..7 {
                for c in 0..7 {
                    let (vr, vc) = ((r + 7 + 3 - ar) % 7, (c + 7 + 3 - ac) % 7);
                    for l in 0..12 {
                        let on = b.grid[l * 49 + vr * 7 + vc] == 1;
                        assert_eq!(on, cells[r * 7 + c] == l as i8);
                    }
                }
            }
            let agent = &b.grid[12 * 49..13 * 49];
            assert_eq!(agent.iter().map(|&x| u32::from(x)).sum::<u32>(), 1);
            assert_eq!(agent[3 * 7 + 3], 1);
            assert_eq!(d.grid(), b.grid.len());
        }
    }

    #[test]
    fn time_limit_truncates_the_75th_step() {
        let (mut v, mut b) = env(1);
        v.reset(Seeds::All(2), None, b.obs()).unwrap();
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
        for k in 1..=80u32 {
            v.set_task(0, &task).unwrap(); // re-arm each step, so only the clock ends it
            v.step(&[k as i64 % 4], AutoresetMode::Disabled, b.step())
                .unwrap();
            assert_eq!(b.truncated[0], k >= 75, "step {k}");
            assert_eq!(v.elapsed(0), k);
        }
    }
}
