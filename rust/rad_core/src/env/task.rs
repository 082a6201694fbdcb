//! The task layer of the envs: the current task of every env, a single DFA or a conjunction of
//! DFAs, which the world knows only through the labels it produces.
//!
//! # Overview
//! A [`TaskLayer`] is the task storage of one chunk of envs. It owns everything an env does
//! with its task: drawing a new one from the env's stream at reset ([`TaskLayer::draw`]),
//! progressing it by the label of a step and saying what that earned ([`TaskLayer::advance`]),
//! and writing its padded observation row ([`TaskLayer::write`]). Two layers exist:
//!
//! - [`DfaTasks`]: one canonical DFA per env in a [`DfaBatch`]; its rows are `transitions
//!   [S, K]`, `accepting [S]`, `n_states []`.
//! - [`CdfaTasks`]: one canonical conjunction per env in a [`CdfaBatch`]; its rows are the
//!   batch's padding, `transitions [C, S, K]`, `accepting [C, S]`, `n_states [C]` and
//!   `n_conjuncts []`, the unused conjunct rows holding A⊤ (one accepting state).
//!
//! The env drivers are generic over the layer, so each kind of task gets its own monomorphised
//! step loop: the single-DFA loop is the one the envs had before conjunctions existed.
//!
//! # Rewards (`docs/compositional.md#in-the-envs`)
//! Only a change of the task is rewarded: +1 when it now accepts everything, −1 when its
//! language is now empty (for a conjunction: a conjunct's or the product's, decided exactly by
//! [`Cdfa::reward`]), 0 otherwise. A non-zero reward ends the episode.

use crate::dfa::batch::{check_fits, DfaBatch, RowScratch, Shape};
use crate::dfa::cdfa::{Cdfa, CdfaBatch, CdfaSampleScratch, CdfaSampler, CdfaScratch, CdfaShape};
use crate::dfa::sampler::{SampleScratch, Sampler};
use crate::dfa::Dfa;
use crate::error::Error;
use crate::error::Result;
use crate::rng::{self, Rng};

/// The sizes of one env's task observation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TaskDims {
    /// Conjunct capacity `C` for conjunctions, `None` for single DFAs.
    pub max_conjuncts: Option<usize>,
    /// State capacity `S` (of every conjunct).
    pub max_states: usize,
    /// Alphabet size `K`.
    pub n_tokens: usize,
}

impl TaskDims {
    /// The sizes of a task observation: `C` conjuncts (`None`: single DFAs) of `S` states over
    /// `K` tokens.
    #[must_use]
    pub const fn new(max_conjuncts: Option<usize>, max_states: usize, n_tokens: usize) -> Self {
        Self {
            max_conjuncts,
            max_states,
            n_tokens,
        }
    }

    /// DFA rows per env: `C`, or 1.
    #[must_use]
    pub fn rows(&self) -> usize {
        self.max_conjuncts.unwrap_or(1)
    }

    /// Whether the tasks are conjunctions.
    #[must_use]
    pub fn conjunctions(&self) -> bool {
        self.max_conjuncts.is_some()
    }
}

/// One env's task buffers: `transitions [rows * S * K]`, `accepting [rows * S]`, `n_states
/// [rows]` and, for conjunctions, `n_conjuncts` (one entry; empty for single DFAs).
#[derive(Debug)]
pub struct TaskRowMut<'r> {
    /// The padded transition tables.
    pub transitions: &'r mut [u8],
    /// The padded accepting masks.
    pub accepting: &'r mut [bool],
    /// The state counts.
    pub n_states: &'r mut [i64],
    /// The conjunct count (conjunctions only).
    pub n_conjuncts: &'r mut [i64],
}

/// Buffers holding a task row per env (an observation or a saved state).
pub trait TaskRows {
    /// Env `j`'s task row (`j` relative to the buffers' first row).
    fn task_row(&mut self, j: usize, d: &TaskDims) -> TaskRowMut<'_>;
}

/// Implements [`TaskRows`] for a `buffers!` struct with `transitions`, `accepting`, `n_states`
/// and `n_conjuncts` fields whose dims are `$task(d)`.
#[macro_export]
macro_rules! task_rows {
    ($Mut:ident) => {
        impl $crate::env::task::TaskRows for $Mut<'_> {
            #[inline(always)]
            fn task_row(
                &mut self,
                j: usize,
                d: &$crate::env::task::TaskDims,
            ) -> $crate::env::task::TaskRowMut<'_> {
                let r = d.rows();
                let (s, k) = (d.max_states, d.n_tokens);
                let c = usize::from(d.conjunctions());
                $crate::env::task::TaskRowMut {
                    transitions: &mut self.transitions[j * r * s * k..(j + 1) * r * s * k],
                    accepting: &mut self.accepting[j * r * s..(j + 1) * r * s],
                    n_states: &mut self.n_states[j * r..(j + 1) * r],
                    n_conjuncts: &mut self.n_conjuncts[j * c..(j + 1) * c],
                }
            }
        }
    };
}

/// The task storage of one chunk of envs (see the [module docs](self)).
pub trait TaskLayer: Clone + std::fmt::Debug + Send + Sized {
    /// Where tasks come from.
    type Source: std::fmt::Debug + Sync;
    /// One task.
    type Task: Clone + std::fmt::Debug + PartialEq;

    /// Storage for `len` envs.
    ///
    /// # Errors
    /// [`Error::Invalid`] if the dims are out of bounds.
    fn new(len: usize, dims: TaskDims) -> Result<Self>;

    /// Env `j` gets a new task drawn from `rng`.
    fn draw(&mut self, j: usize, src: &Self::Source, rng: &mut Rng);

    /// Progresses env `j`'s task by `token` (in range): `None` if it did not change, else the
    /// reward of the new task.
    fn advance(&mut self, j: usize, token: usize, src: &Self::Source) -> Option<i32>;

    /// Writes env `j`'s task into `out`.
    fn write(&self, j: usize, out: TaskRowMut<'_>);

    /// Every env's task row in env order, contiguous (what [`TaskLayer::write`] copies one row
    /// of): transitions, accepting, state counts and conjunct counts (empty for single DFAs).
    fn rows(&self) -> (&[u8], &[bool], &[i64], &[i64]);

    /// Env `j`'s task becomes the task that accepts everything (ACC-MARL's trivial task).
    fn set_trivial(&mut self, j: usize);

    /// The reward of env `j`'s task as it stands: +1 accepted, −1 rejected, 0 undecided (as
    /// [`TaskLayer::advance`] gives it).
    fn reward(&mut self, j: usize, src: &Self::Source) -> i32;

    /// Whether env `j` holds the same task here as in `other` (tasks are canonical, so this is
    /// structural equality).
    fn same(&self, j: usize, other: &Self) -> bool;

    /// Env `j`'s task.
    fn get(&self, j: usize) -> Self::Task;

    /// Env `j`'s task becomes `task` (which [`TaskLayer::check`] accepted).
    fn set(&mut self, j: usize, task: &Self::Task);

    /// `task` in canonical form, if it is a task the env can run: it fits the dims, its
    /// accepting states are sinks, and every search on it stays within `src`'s bounds.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the capacity or bound it exceeds, or `task`.
    fn check(task: &Self::Task, dims: &TaskDims, src: &Self::Source) -> Result<Self::Task>;

    /// The task saved in `row` (env `b` of a state), which must be canonical and pass
    /// [`TaskLayer::check`].
    ///
    /// # Errors
    /// [`Error::Invalid`] naming `state`.
    fn parse(
        row: TaskRowMut<'_>,
        dims: &TaskDims,
        src: &Self::Source,
        b: usize,
    ) -> Result<Self::Task>;
}

/// One canonical DFA per env.
#[derive(Clone, Debug)]
pub struct DfaTasks {
    tasks: DfaBatch,
    row: RowScratch,
    sample: SampleScratch,
}

impl TaskLayer for DfaTasks {
    type Source = Sampler;
    type Task = Dfa;

    fn new(len: usize, dims: TaskDims) -> Result<Self> {
        Ok(Self {
            tasks: DfaBatch::new(Shape {
                batch: len,
                max_states: dims.max_states,
                n_tokens: dims.n_tokens,
            })?,
            row: RowScratch::default(),
            sample: SampleScratch::default(),
        })
    }

    #[inline(always)]
    fn draw(&mut self, j: usize, src: &Sampler, rng: &mut Rng) {
        let d = src.sample_into(rng, &mut self.sample);
        self.tasks.set_canonical(j, d);
    }

    #[inline(always)]
    fn advance(&mut self, j: usize, token: usize, _: &Sampler) -> Option<i32> {
        self.tasks
            .advance_row(j, token, &mut self.row)
            .then(|| self.tasks.reward(j, false))
    }

    #[inline(always)]
    fn write(&self, j: usize, out: TaskRowMut<'_>) {
        self.tasks
            .copy_row(j, out.transitions, out.accepting, &mut out.n_states[0]);
    }

    #[inline(always)]
    fn rows(&self) -> (&[u8], &[bool], &[i64], &[i64]) {
        let (t, a, n) = self.tasks.buffers();
        (t, a, n, &[])
    }

    fn set_trivial(&mut self, j: usize) {
        self.tasks.set_trivial(j, true);
    }

    #[inline(always)]
    fn reward(&mut self, j: usize, _: &Sampler) -> i32 {
        self.tasks.reward(j, false)
    }

    #[inline(always)]
    fn same(&self, j: usize, other: &Self) -> bool {
        let sh = self.tasks.shape();
        let (s, k) = (sh.max_states, sh.n_tokens);
        let ((t, a, n), (ot, oa, on)) = (self.tasks.buffers(), other.tasks.buffers());
        // Rows past a task's state count are padding: compare its states only.
        let m = n[j] as usize;
        n[j] == on[j]
            && a[j * s..j * s + m] == oa[j * s..j * s + m]
            && t[j * s * k..(j * s + m) * k] == ot[j * s * k..(j * s + m) * k]
    }

    fn get(&self, j: usize) -> Dfa {
        self.tasks.get(j)
    }

    fn set(&mut self, j: usize, task: &Dfa) {
        self.tasks.set_canonical(j, task);
    }

    fn check(task: &Dfa, dims: &TaskDims, _: &Sampler) -> Result<Dfa> {
        check_fits(task, dims.max_states, dims.n_tokens)?;
        check_sinks(task).map_err(|msg| Error::invalid("task", msg))?;
        Ok(task.minimize())
    }

    fn parse(row: TaskRowMut<'_>, dims: &TaskDims, _: &Sampler, b: usize) -> Result<Dfa> {
        let shape = Shape {
            batch: 1,
            max_states: dims.max_states,
            n_tokens: dims.n_tokens,
        };
        parse_dfa(shape, &row, 0, &format!("task {b}"))
    }
}

/// Row `r` of a task row as a canonical DFA, its padding and sinks as the layout has them
/// (`what` names it in errors).
fn parse_dfa(shape: Shape, row: &TaskRowMut<'_>, r: usize, what: &str) -> Result<Dfa> {
    // The row as the observation layout has it, padding states included.
    let (s, k) = (shape.max_states, shape.n_tokens);
    let one = Shape { batch: 1, ..shape };
    let (t, a) = (
        &row.transitions[r * s * k..(r + 1) * s * k],
        &row.accepting[r * s..(r + 1) * s],
    );
    crate::dfa::batch::validate_layout(one, t, a, &row.n_states[r..=r])
        .map_err(|e| Error::invalid("state", format!("{what}: {e}")))?;
    super::load_row(shape, row.transitions, row.accepting, row.n_states, r, what)
}

/// Refuses a DFA with an accepting state that is not a sink: an env's task is accepted once
/// and for all on reaching one.
fn check_sinks(d: &Dfa) -> std::result::Result<(), String> {
    d.sink_violation().map_or(Ok(()), |why| {
        Err(format!("{why}; a task's accepting states must be sinks"))
    })
}

/// Refuses a conjunction on which an emptiness search could pass `src.max_product_states`:
/// the product of its conjuncts' sizes bounds the search on it and on every progression of it
/// (a progressed conjunct is minimal and no larger), as [`check_conjunctions`] bounds a
/// sampler's draws.
fn check_product_bound(task: &Cdfa, src: &CdfaSampler) -> std::result::Result<(), String> {
    let product = product_states(task.conjuncts().iter().map(Dfa::n_states));
    if product.is_some_and(|p| p <= src.max_product_states as u128) {
        return Ok(());
    }
    Err(format!(
        "its conjuncts' sizes multiply to {}, more than the sampler's max_product_states = {}, \
         so the env could not decide whether a progression of it is empty",
        shown(product),
        src.max_product_states
    ))
}

/// The number of joint states of conjuncts of these sizes (`None` past `u128`).
fn product_states(mut sizes: impl Iterator<Item = usize>) -> Option<u128> {
    sizes.try_fold(1u128, |acc, n| acc.checked_mul(n as u128))
}

/// A [`product_states`] count for a message.
fn shown(count: Option<u128>) -> String {
    count.map_or_else(|| "more than 2^128".to_string(), |c| c.to_string())
}

/// Conjunction tasks of an env: the law of [`CdfaSampler`] without its conjunct sampler (the
/// env's `sampler` draws every conjunct), and the conjunct capacity of the observation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Conjunctions {
    /// Smallest number of conjuncts drawn.
    pub min_conjuncts: usize,
    /// Largest number of conjuncts drawn.
    pub max_conjuncts: usize,
    /// `Some(p)`: `P(k) ∝ pᵏ`; `None`: uniform.
    pub p: Option<f64>,
    /// Bound on the product states explored to decide emptiness.
    pub max_product_states: usize,
    /// Conjunct capacity `C` of the task observation (at least `max_conjuncts`).
    pub capacity: usize,
}

impl Conjunctions {
    /// The law of `s`, with the capacity its largest draw needs.
    #[must_use]
    pub fn of(s: &CdfaSampler) -> Self {
        Self {
            min_conjuncts: s.min_conjuncts,
            max_conjuncts: s.max_conjuncts,
            p: s.p,
            max_product_states: s.max_product_states,
            capacity: s.max_conjuncts,
        }
    }

    /// The sampler of conjunctions of `conjunct`'s DFAs under this law.
    #[must_use]
    pub fn sampler(&self, conjunct: &Sampler) -> CdfaSampler {
        CdfaSampler {
            conjunct: conjunct.clone(),
            min_conjuncts: self.min_conjuncts,
            max_conjuncts: self.max_conjuncts,
            p: self.p,
            max_product_states: self.max_product_states,
        }
    }
}

/// Checks a compositional task source against the task capacity: the law is valid, `C` holds
/// its largest draw, every emptiness test of a progressed conjunction stays under the product
/// bound (at most `Sᵐᵃˣ` product states exist), and a conjunction can be drawn at all (so that
/// redrawing at reset ends with probability 1).
///
/// # Errors
/// [`Error::Invalid`] naming `max_conjuncts`, `max_product_states` or `sampler`.
pub fn check_conjunctions(src: &CdfaSampler, dims: &TaskDims) -> Result<()> {
    src.validate()?;
    let c = dims.max_conjuncts.unwrap_or(0);
    if !(src.max_conjuncts..=crate::dfa::cdfa::MAX_CONJUNCTS).contains(&c) {
        return Err(Error::invalid(
            "max_conjuncts",
            format!(
                "must be in {}..={} (the sampler draws up to {} conjuncts), got {c}",
                src.max_conjuncts,
                crate::dfa::cdfa::MAX_CONJUNCTS,
                src.max_conjuncts
            ),
        ));
    }
    let worst = product_states((0..src.max_conjuncts).map(|_| src.max_states()));
    if worst.is_none_or(|w| w > src.max_product_states as u128) {
        return Err(Error::invalid(
            "max_product_states",
            format!(
                "an env must decide exactly whether a progressed conjunction is empty: {} \
                 conjuncts of up to {} states can need {} product states, more than \
                 max_product_states = {}; raise it or draw fewer or smaller conjuncts",
                src.max_conjuncts,
                src.max_states(),
                shown(worst),
                src.max_product_states
            ),
        ));
    }
    src.sample(&mut rng::stream(0, 0), &mut SampleScratch::default())
        .map(drop)
}

/// One canonical conjunction per env.
#[derive(Clone, Debug)]
pub struct CdfaTasks {
    tasks: CdfaBatch,
    scratch: CdfaScratch,
    sample: CdfaSampleScratch,
    /// The slot before a progression: conjuncts may only trade places.
    before: (Vec<u8>, Vec<bool>, Vec<i64>),
}

/// Slot `j`'s buffers `(transitions, accepting, n_states, n_conjuncts)`.
fn slot(tasks: &CdfaBatch, j: usize) -> (&[u8], &[bool], &[i64], i64) {
    let sh = tasks.shape();
    let (c, s, k) = (sh.max_conjuncts, sh.max_states, sh.n_tokens);
    let (t, a, n, m) = tasks.buffers();
    (
        &t[j * c * s * k..(j + 1) * c * s * k],
        &a[j * c * s..(j + 1) * c * s],
        &n[j * c..(j + 1) * c],
        m[j],
    )
}

impl CdfaTasks {
    /// Whether env `j`'s conjunction here and in `other` accept different languages
    /// ([`CdfaBatch::languages_differ_in`], in this layer's scratch).
    ///
    /// # Errors
    /// As [`CdfaBatch::languages_differ_in`].
    pub fn languages_differ(&mut self, other: &Self, j: usize, src: &CdfaSampler) -> Result<bool> {
        self.tasks
            .languages_differ_in(&other.tasks, j, src.max_product_states, &mut self.scratch)
    }
}

impl TaskLayer for CdfaTasks {
    type Source = CdfaSampler;
    type Task = Cdfa;

    fn new(len: usize, dims: TaskDims) -> Result<Self> {
        Ok(Self {
            tasks: CdfaBatch::new(CdfaShape {
                batch: len,
                max_conjuncts: dims.rows(),
                max_states: dims.max_states,
                n_tokens: dims.n_tokens,
            })?,
            scratch: CdfaScratch::default(),
            sample: CdfaSampleScratch::default(),
            before: Default::default(),
        })
    }

    fn draw(&mut self, j: usize, src: &CdfaSampler, rng: &mut Rng) {
        // `check_conjunctions` drew a conjunction and bounded every product search, so the only
        // error left is a run of empty draws, and redrawing ends with probability 1.
        let conjuncts = loop {
            if let Ok(c) = src.sample_into(rng, &mut self.sample) {
                break c;
            }
        };
        self.tasks
            .set_canonical(j, conjuncts)
            .expect("check_conjunctions bounds the sampler by the capacity");
    }

    #[inline(always)]
    fn advance(&mut self, j: usize, token: usize, src: &CdfaSampler) -> Option<i32> {
        let sh = self.tasks.shape();
        let (s, k) = (sh.max_states, sh.n_tokens);
        let (t, _, _, m) = slot(&self.tasks, j);
        // A conjunct changes iff its start state moves on `token`.
        if !(0..m as usize).any(|r| t[r * s * k + token] != 0) {
            return None;
        }
        let (t, a, n, _) = slot(&self.tasks, j);
        let (bt, ba, bn) = &mut self.before;
        bt.clear();
        ba.clear();
        bn.clear();
        bt.extend_from_slice(t);
        ba.extend_from_slice(a);
        bn.extend_from_slice(n);
        let before_m = m;
        self.tasks.advance_slot(j, token, &mut self.scratch);
        let (t, a, n, m) = slot(&self.tasks, j);
        let (bt, ba, bn) = &self.before;
        if m == before_m && t == bt.as_slice() && a == ba.as_slice() && n == bn.as_slice() {
            return None; // the conjuncts only traded places: the same conjunction
        }
        Some(
            self.tasks
                .reward_in(j, false, src.max_product_states, &mut self.scratch)
                .expect("check_conjunctions bounds every product search"),
        )
    }

    #[inline(always)]
    fn write(&self, j: usize, out: TaskRowMut<'_>) {
        let (t, a, n, m) = self.tasks.buffers();
        let (rt, ra, rn) = (
            out.transitions.len(),
            out.accepting.len(),
            out.n_states.len(),
        );
        out.transitions.copy_from_slice(&t[j * rt..(j + 1) * rt]);
        out.accepting.copy_from_slice(&a[j * ra..(j + 1) * ra]);
        out.n_states.copy_from_slice(&n[j * rn..(j + 1) * rn]);
        out.n_conjuncts[0] = m[j];
    }

    #[inline(always)]
    fn rows(&self) -> (&[u8], &[bool], &[i64], &[i64]) {
        self.tasks.buffers()
    }

    fn set_trivial(&mut self, j: usize) {
        let top = Cdfa::from_canonical(self.tasks.shape().n_tokens, Vec::new())
            .expect("the empty conjunction is canonical");
        self.tasks.set(j, &top).expect("the empty conjunction fits");
    }

    fn reward(&mut self, j: usize, src: &CdfaSampler) -> i32 {
        self.tasks
            .reward_in(j, false, src.max_product_states, &mut self.scratch)
            .expect("check_conjunctions bounds every product search")
    }

    fn same(&self, j: usize, other: &Self) -> bool {
        slot(&self.tasks, j) == slot(&other.tasks, j)
    }

    fn get(&self, j: usize) -> Cdfa {
        self.tasks.get(j).expect("j is in range")
    }

    fn set(&mut self, j: usize, task: &Cdfa) {
        self.tasks
            .set(j, task)
            .expect("checked by TaskLayer::check");
    }

    fn check(task: &Cdfa, dims: &TaskDims, src: &CdfaSampler) -> Result<Cdfa> {
        let probe = CdfaBatch::new(CdfaShape {
            batch: 0,
            max_conjuncts: dims.rows(),
            max_states: dims.max_states,
            n_tokens: dims.n_tokens,
        })?;
        probe.check_fits(task)?;
        for (r, d) in task.conjuncts().iter().enumerate() {
            check_sinks(d).map_err(|msg| Error::invalid("task", format!("conjunct {r}: {msg}")))?;
        }
        check_product_bound(task, src).map_err(|msg| Error::invalid("task", msg))?;
        Ok(task.clone())
    }

    fn parse(row: TaskRowMut<'_>, dims: &TaskDims, src: &CdfaSampler, b: usize) -> Result<Cdfa> {
        let c = dims.rows();
        let m = row.n_conjuncts[0];
        let m = usize::try_from(m).ok().filter(|&m| m <= c).ok_or_else(|| {
            Error::invalid(
                "state",
                format!("task {b}: n_conjuncts {m} is outside 0..={c}"),
            )
        })?;
        let shape = Shape {
            batch: c,
            max_states: dims.max_states,
            n_tokens: dims.n_tokens,
        };
        let conjuncts = (0..m)
            .map(|r| parse_dfa(shape, &row, r, &format!("task {b}, conjunct {r}")))
            .collect::<Result<Vec<_>>>()?;
        // The whole slot as the observation layout has it, unused rows included.
        let one = CdfaShape {
            batch: 1,
            max_conjuncts: c,
            max_states: dims.max_states,
            n_tokens: dims.n_tokens,
        };
        CdfaBatch::from_arrays(
            one,
            row.transitions,
            row.accepting,
            row.n_states,
            row.n_conjuncts,
        )
        .map_err(|e| Error::invalid("state", format!("task {b}: {e}")))?;
        let cdfa = Cdfa::from_canonical(dims.n_tokens, conjuncts.clone())?;
        if cdfa.conjuncts() != conjuncts.as_slice() {
            return Err(Error::invalid(
                "state",
                format!("task {b}: the conjunction is not in canonical form"),
            ));
        }
        check_product_bound(&cdfa, src)
            .map_err(|msg| Error::invalid("state", format!("task {b}: {msg}")))?;
        Ok(cdfa)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dfa::sampler::{Generator, Kind};
    use rand::RngExt;

    #[test]
    fn conjunction_tasks_follow_cdfa_progression_and_reward() {
        let src = CdfaSampler::new(Sampler::Generated(Generator::new(Kind::Rad, 6)));
        let dims = TaskDims {
            max_conjuncts: Some(5),
            max_states: src.max_states(),
            n_tokens: 6,
        };
        check_conjunctions(&src, &dims).unwrap();
        let mut tasks = CdfaTasks::new(4, dims).unwrap();
        let mut r = rng::stream(3, 0);
        let mut ended = [0, 0];
        for round in 0..300 {
            let j = round % 4;
            tasks.draw(j, &src, &mut r);
            let mut want = tasks.get(j);
            assert_eq!(
                want.reward(false, 1 << 20).unwrap(),
                0,
                "undecided at reset"
            );
            for _ in 0..40 {
                let token = r.random_range(0..6usize);
                let after = want.advance(&[token as i64]).unwrap();
                let expect = (after != want).then(|| after.reward(false, 1 << 20).unwrap());
                assert_eq!(tasks.advance(j, token, &src), expect);
                want = after;
                assert_eq!(tasks.get(j), want);
                match expect {
                    Some(1) => ended[0] += 1,
                    Some(-1) => ended[1] += 1,
                    _ => continue,
                }
                break;
            }
        }
        assert!(ended[0] > 10 && ended[1] > 10, "{ended:?}");
    }

    #[test]
    fn unbounded_emptiness_tests_are_refused() {
        let mut src = CdfaSampler::new(Sampler::Generated(Generator::new(Kind::Rad, 6)));
        src.max_product_states = 1000;
        let dims = TaskDims {
            max_conjuncts: Some(5),
            max_states: src.max_states(),
            n_tokens: 6,
        };
        let e = check_conjunctions(&src, &dims).unwrap_err();
        assert!(e.to_string().contains("max_product_states"), "{e}");
        let small = TaskDims {
            max_conjuncts: Some(4),
            ..dims
        };
        src.max_product_states = 1 << 20;
        let e = check_conjunctions(&src, &small).unwrap_err();
        assert!(e.to_string().contains("max_conjuncts"), "{e}");
    }

    /// Token `goal` before token `avoid`, over 12 tokens: 3 states.
    fn reach_avoid(goal: u32, avoid: u32) -> Dfa {
        let row = (0..12).map(|a| match a {
            _ if a == goal => 1,
            _ if a == avoid => 2,
            _ => 0,
        });
        let t = row.chain([1; 12]).chain([2; 12]).collect();
        Dfa::new(12, t, vec![false, true, false], 0).unwrap()
    }

    #[test]
    fn tasks_the_env_cannot_run_are_refused() {
        let mut src = CdfaSampler::new(Sampler::Generated(Generator::new(Kind::Reach, 12)));
        src.max_product_states = 100;
        let dims = TaskDims {
            max_conjuncts: Some(5),
            max_states: 10,
            n_tokens: 12,
        };
        let conj = |n: u32| Cdfa::new(12, (0..n).map(|i| reach_avoid(2 * i, 2 * i + 1)).collect());
        // 3⁴ = 81 product states fit the bound; 3⁵ = 243 do not, though 5 conjuncts fit the
        // observation.
        assert!(CdfaTasks::check(&conj(4).unwrap(), &dims, &src).is_ok());
        let e = CdfaTasks::check(&conj(5).unwrap(), &dims, &src).unwrap_err();
        assert!(e.to_string().contains("243, more than"), "{e}");
        // "Never token 0": an accepting start state that leaves on token 0.
        let never_0 = Dfa::new(
            12,
            [1].into_iter().chain([0; 11]).chain([1; 12]).collect(),
            vec![true, false],
            0,
        )
        .unwrap();
        let e = CdfaTasks::check(&Cdfa::new(12, vec![never_0.clone()]).unwrap(), &dims, &src)
            .unwrap_err();
        let want = "conjunct 0: state 0 is accepting but token 0 leads to state 1";
        assert!(e.to_string().contains(want), "{e}");
        let single = TaskDims {
            max_conjuncts: None,
            ..dims
        };
        let e = DfaTasks::check(&never_0, &single, &src.conjunct).unwrap_err();
        assert!(e.to_string().contains("must be sinks"), "{e}");
    }
}
