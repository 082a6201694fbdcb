//! [`Cdfa`]: a conjunction of DFAs over one alphabet, kept as its conjuncts and multiplied out
//! only on demand; [`CdfaBatch`]: padded batches of them stepped in place; [`CdfaSampler`]: the
//! compositional task classes of the cDFA paper.
//!
//! The product of `k` DFAs of `n` states can have `nᵏ` states, so a conjunction is never
//! multiplied out to be progressed or compared: every conjunct is progressed on its own. Only
//! two questions need the product, and both explore it lazily with a bound on the number of
//! product states: whether the conjunction's language is empty ([`Cdfa::is_empty`], which stops
//! at the first word accepted by every conjunct) and the product DFA itself ([`Cdfa::to_dfa`]).
//!
//! # Canonical form
//! Every conjunct is minimised (canonical numbering, [`Dfa::minimize`]); conjuncts that accept
//! everything are dropped (so the conjunction accepting everything has no conjunct); a conjunct
//! with an empty language makes the whole the rejecting task, one conjunct A⊥; duplicates are
//! removed; the rest are sorted by (number of states, transition table, accepting mask).
//! Conjunctions differing only by the order of their conjuncts, by bisimilar copies of a
//! conjunct, or by conjuncts accepting everything have identical canonical forms, so `==` and
//! `Hash` are structural. Two conjunctions whose product languages are equal but whose conjunct
//! sets differ are not equal (compare [`Cdfa::to_dfa`] for that).
//!
//! # Example
//! ```
//! use rad_core::dfa::cdfa::Cdfa;
//! use rad_core::dfa::Dfa;
//! // Reach token 0, and reach token 1, in any order.
//! let a = Dfa::new(2, vec![1, 0, 1, 1], vec![false, true], 0).unwrap();
//! let b = Dfa::new(2, vec![0, 1, 1, 1], vec![false, true], 0).unwrap();
//! let both = Cdfa::new(2, vec![a.clone(), b.clone()]).unwrap();
//! assert_eq!(both, Cdfa::new(2, vec![b, a.clone(), a]).unwrap());
//! assert_eq!(both.reward(false, 1 << 16).unwrap(), 0);
//! assert_eq!(both.advance(&[0]).unwrap().n_conjuncts(), 1);
//! assert!(both.advance(&[0, 1]).unwrap().is_accepting());
//! assert_eq!(both.to_dfa(1 << 16).unwrap().n_states(), 4);
//! ```

use std::borrow::Cow;
use std::cmp::Ordering;
use std::collections::HashMap;

use rayon::prelude::*;

use super::batch::{self, DfaBatch, RowScratch, Shape};
use super::dense::check_word;
use super::minimize::{self, Interrupt};
use super::sampler::{truncated_geometric, SampleScratch, Sampler};
use super::Dfa;
use crate::error::{Error, Result};
use crate::{mem, rng};

/// The largest number of conjuncts a sampler draws or a batch holds.
pub const MAX_CONJUNCTS: usize = 64;
/// A compositional sampler redraws a conjunction with an empty language at most this many times
/// per sample before it reports an error.
pub const MAX_REDRAWS: usize = 1000;
/// Batches of at least this many conjunctions are sampled and rewarded on several threads, in
/// work items of this many slots.
const PAR_SLOTS: usize = 256;
/// Long product searches ask their interrupt callback every this many product states.
const INTERRUPT_EVERY: usize = 1 << 12;

/// The order of conjuncts in the canonical form: number of states, then table, then mask.
fn conjunct_order(l: &Dfa, r: &Dfa) -> Ordering {
    key_order(
        (l.n_states(), l.transitions(), l.accepting()),
        (r.n_states(), r.transitions(), r.accepting()),
    )
}

/// [`conjunct_order`] on the parts of a conjunct; `T` is `u32` for [`Dfa`]s and `u8` for batch
/// rows, whose values below 256 order alike.
fn key_order<T: Ord>(l: (usize, &[T], &[bool]), r: (usize, &[T], &[bool])) -> Ordering {
    l.0.cmp(&r.0)
        .then_with(|| l.1.cmp(r.1))
        .then_with(|| l.2.cmp(r.2))
}

/// Whether a minimal DFA accepts nothing (A⊥, one rejecting state).
fn is_bottom(d: &Dfa) -> bool {
    d.n_states() == 1 && !d.accepting()[0]
}

/// Whether a minimal DFA accepts everything (A⊤, one accepting state).
fn is_top(d: &Dfa) -> bool {
    d.n_states() == 1 && d.accepting()[0]
}

/// A conjunction of DFAs over the tokens `0..n_tokens`, in canonical form (module docs).
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Cdfa {
    n_tokens: usize,
    conjuncts: Vec<Dfa>,
}

impl Cdfa {
    /// The conjunction of `conjuncts`, each over `n_tokens` tokens, in canonical form.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming `n_tokens` when it is 0 or too large, or `dfas` when a
    /// conjunct has another alphabet.
    pub fn new(n_tokens: usize, conjuncts: Vec<Dfa>) -> Result<Self> {
        Self::check_alphabet(n_tokens, &conjuncts)?;
        Ok(Self::from_minimal(
            n_tokens,
            conjuncts.iter().map(Dfa::minimize).collect(),
        ))
    }

    fn check_alphabet(n_tokens: usize, conjuncts: &[Dfa]) -> Result<()> {
        if n_tokens == 0 || n_tokens > super::MAX_TOKENS {
            return Err(Error::invalid(
                "n_tokens",
                format!(
                    "the alphabet needs 1..={} tokens, got {n_tokens}",
                    super::MAX_TOKENS
                ),
            ));
        }
        match conjuncts.iter().position(|d| d.n_tokens() != n_tokens) {
            None => Ok(()),
            Some(i) => Err(Error::invalid(
                "dfas",
                format!(
                    "DFA {i} has {} tokens, the conjunction {n_tokens}; every conjunct needs \
                     the same alphabet",
                    conjuncts[i].n_tokens()
                ),
            )),
        }
    }

    /// The canonical conjunction of conjuncts that are each already in canonical form.
    ///
    /// # Errors
    /// As [`Cdfa::new`].
    pub fn from_canonical(n_tokens: usize, conjuncts: Vec<Dfa>) -> Result<Self> {
        Self::check_alphabet(n_tokens, &conjuncts)?;
        debug_assert!(conjuncts.iter().all(Dfa::is_canonical));
        Ok(Self::from_minimal(n_tokens, conjuncts))
    }

    /// Drops A⊤ conjuncts, collapses to A⊥ on an empty one, sorts and deduplicates.
    fn from_minimal(n_tokens: usize, mut conjuncts: Vec<Dfa>) -> Self {
        let m = canonical_order_in_place(&mut conjuncts);
        conjuncts.truncate(m);
        Self {
            n_tokens,
            conjuncts,
        }
    }

    /// The conjunction of no conjunct: it accepts everything.
    #[must_use]
    pub fn accepting(n_tokens: usize) -> Self {
        Self {
            n_tokens,
            conjuncts: Vec::new(),
        }
    }

    /// The rejecting task: the one conjunct A⊥.
    #[must_use]
    pub fn rejecting(n_tokens: usize) -> Self {
        Self {
            n_tokens,
            conjuncts: vec![Dfa::trivial(n_tokens, false)],
        }
    }

    /// Size of the alphabet.
    #[must_use]
    pub fn n_tokens(&self) -> usize {
        self.n_tokens
    }

    /// The conjuncts, canonical and in canonical order.
    #[must_use]
    pub fn conjuncts(&self) -> &[Dfa] {
        &self.conjuncts
    }

    /// The number of conjuncts (0 for the conjunction accepting everything).
    #[must_use]
    pub fn n_conjuncts(&self) -> usize {
        self.conjuncts.len()
    }

    /// The largest number of states of a conjunct (1 when there is none).
    #[must_use]
    pub fn max_states(&self) -> usize {
        self.conjuncts.iter().map(Dfa::n_states).max().unwrap_or(1)
    }

    /// Whether the conjunction accepts every word (it has no conjunct).
    #[must_use]
    pub fn is_accepting(&self) -> bool {
        self.conjuncts.is_empty()
    }

    /// Whether a conjunct has an empty language (the canonical form is then the one conjunct A⊥).
    #[must_use]
    pub fn has_empty_conjunct(&self) -> bool {
        self.conjuncts.len() == 1 && is_bottom(&self.conjuncts[0])
    }

    /// Whether every conjunct accepts `word`.
    ///
    /// # Errors
    /// [`Error::Invalid`] if a token is outside the alphabet.
    pub fn accepts(&self, word: &[i64]) -> Result<bool> {
        check_word(self.n_tokens, word)?;
        Ok(self.conjuncts.iter().all(|d| d.accepting()[d.run(word)]))
    }

    /// The progression by `word`: every conjunct progressed, in canonical form.
    ///
    /// # Errors
    /// [`Error::Invalid`] if a token is outside the alphabet.
    pub fn advance(&self, word: &[i64]) -> Result<Self> {
        check_word(self.n_tokens, word)?;
        let mut scratch = minimize::Scratch::default();
        let conjuncts = self
            .conjuncts
            .iter()
            .map(|d| {
                // A progression of a minimal DFA is minimal: prune and renumber only.
                let mut out = Dfa::placeholder(self.n_tokens);
                d.renumber_into(d.run(word), &mut scratch, &mut out);
                out
            })
            .collect();
        Ok(Self::from_minimal(self.n_tokens, conjuncts))
    }

    /// Whether no word is accepted by every conjunct.
    ///
    /// Decided without a product when the canonical form tells (no conjunct, an empty one, or a
    /// single one); otherwise by a depth-first search of the product that skips the states where
    /// a conjunct can no longer accept and stops at the first state where all accept.
    ///
    /// # Errors
    /// [`Error::TooLarge`] when the search meets more than `max_states` product states before it
    /// can decide.
    pub fn is_empty(&self, max_states: usize) -> Result<bool> {
        self.is_empty_with(max_states, &mut minimize::never())
    }

    /// [`Cdfa::is_empty`] that asks `interrupt` every so often whether to stop.
    ///
    /// # Errors
    /// As [`Cdfa::is_empty`], and [`Error::Interrupted`] when `interrupt` returns `true`.
    pub fn is_empty_with(&self, max_states: usize, interrupt: Interrupt<'_>) -> Result<bool> {
        is_empty_in(
            &self.conjuncts,
            max_states,
            interrupt,
            &mut SearchScratch::default(),
        )
    }

    /// The task reward: +1 when the conjunction accepts everything, −1 (0 with `binary`) when
    /// its language is empty, else 0.
    ///
    /// # Errors
    /// As [`Cdfa::is_empty`] (not when `binary`, which needs no product search).
    pub fn reward(&self, binary: bool, max_states: usize) -> Result<i32> {
        self.reward_with(binary, max_states, &mut minimize::never())
    }

    /// [`Cdfa::reward`] that asks `interrupt` every so often whether to stop.
    ///
    /// # Errors
    /// As [`Cdfa::is_empty_with`].
    pub fn reward_with(
        &self,
        binary: bool,
        max_states: usize,
        interrupt: Interrupt<'_>,
    ) -> Result<i32> {
        Ok(if self.is_accepting() {
            1
        } else if !binary && self.is_empty_with(max_states, interrupt)? {
            -1
        } else {
            0
        })
    }

    /// A shortest word on which `self` and `other` disagree (one accepts it, the other does
    /// not), `None` iff their products accept the same language; the first in token order
    /// among the shortest.
    ///
    /// Equal canonical forms answer at once; otherwise a breadth-first search runs over the
    /// joint tuples of both sides' conjunct states without building either product, skipping
    /// the tuples where neither side can still accept.
    ///
    /// # Errors
    /// [`Error::Invalid`] (`other`) for another alphabet; [`Error::TooLarge`] when the search
    /// meets more than `max_states` joint tuples before it can decide.
    pub fn shortest_distinguishing_word(
        &self,
        other: &Cdfa,
        max_states: usize,
    ) -> Result<Option<Vec<i64>>> {
        self.shortest_distinguishing_word_with(other, max_states, &mut minimize::never())
    }

    /// [`Cdfa::shortest_distinguishing_word`] that asks `interrupt` every so often whether to
    /// stop.
    ///
    /// # Errors
    /// As [`Cdfa::shortest_distinguishing_word`], and [`Error::Interrupted`] when `interrupt`
    /// returns `true`.
    pub fn shortest_distinguishing_word_with(
        &self,
        other: &Cdfa,
        max_states: usize,
        interrupt: Interrupt<'_>,
    ) -> Result<Option<Vec<i64>>> {
        if other.n_tokens != self.n_tokens {
            return Err(Error::invalid(
                "other",
                format!(
                    "is over {} tokens, this conjunction over {}",
                    other.n_tokens, self.n_tokens
                ),
            ));
        }
        if self == other {
            return Ok(None);
        }
        let joint: Vec<Dfa> = self
            .conjuncts
            .iter()
            .chain(&other.conjuncts)
            .cloned()
            .collect();
        let mut bufs = DistinguishBufs {
            record: true,
            ..DistinguishBufs::default()
        };
        let found = distinguish(
            &joint,
            self.conjuncts.len(),
            self.n_tokens,
            max_states,
            interrupt,
            &mut SearchScratch::default(),
            &mut bufs,
        )?;
        Ok(found.map(|mut at| {
            let mut word = Vec::new();
            while bufs.parent[at] != u32::MAX {
                word.push(i64::from(bufs.token[at]));
                at = bufs.parent[at] as usize;
            }
            word.reverse();
            word
        }))
    }

    /// The product DFA (the conjunction multiplied out), in canonical form.
    ///
    /// # Errors
    /// [`Error::TooLarge`] when more than `max_states` product states are reachable (the states
    /// where some conjunct can no longer accept count as one); [`Error::OutOfMemory`] when the
    /// table cannot grow.
    pub fn to_dfa(&self, max_states: usize) -> Result<Dfa> {
        self.to_dfa_with(max_states, &mut minimize::never())
    }

    /// [`Cdfa::to_dfa`] that asks `interrupt` every so often whether to stop.
    ///
    /// # Errors
    /// As [`Cdfa::to_dfa`], and [`Error::Interrupted`] when `interrupt` returns `true`.
    pub fn to_dfa_with(&self, max_states: usize, interrupt: Interrupt<'_>) -> Result<Dfa> {
        match self.conjuncts.len() {
            0 => Ok(Dfa::trivial(self.n_tokens, true)),
            1 => Ok(self.conjuncts[0].clone()),
            _ => Product::new(&self.conjuncts).build(self.n_tokens, max_states, interrupt),
        }
    }
}

/// Restores the canonical form of `pool` (canonical conjuncts) in place: A⊥ wins, A⊤
/// conjuncts go, the rest are sorted and deduplicated; returns how many lead `pool` (the rest
/// are spare buffers). Equal keys of [`conjunct_order`] are equal canonical DFAs, so the
/// unstable sort (which allocates nothing) orders as a stable one would.
fn canonical_order_in_place(pool: &mut [Dfa]) -> usize {
    if let Some(j) = pool.iter().position(is_bottom) {
        pool.swap(0, j);
        return 1;
    }
    let mut m = 0;
    for r in 0..pool.len() {
        if !is_top(&pool[r]) {
            pool.swap(m, r);
            m += 1;
        }
    }
    pool[..m].sort_unstable_by(conjunct_order);
    let mut kept = 0;
    for r in 0..m {
        if kept == 0 || pool[r] != pool[kept - 1] {
            pool.swap(kept, r);
            kept += 1;
        }
    }
    kept
}

/// Whether the conjunction of `conjuncts` accepts nothing ([`Cdfa::is_empty_with`]), searching
/// in `scratch`'s buffers. Two or more conjuncts may be any DFAs; a single one must be canonical.
fn is_empty_in(
    conjuncts: &[Dfa],
    max_states: usize,
    interrupt: Interrupt<'_>,
    scratch: &mut SearchScratch,
) -> Result<bool> {
    match conjuncts.len() {
        0 => Ok(false),
        1 => Ok(is_bottom(&conjuncts[0])),
        _ => {
            let SearchScratch { live, pred, bufs } = scratch;
            let product = Product::in_buffers(conjuncts, live, pred);
            Ok(!product.has_common_word(max_states, interrupt, bufs)?)
        }
    }
}

/// The breadth-first search of [`Cdfa::shortest_distinguishing_word`] over the joint tuples of
/// two canonical conjunctions, `joint[..split]` and `joint[split..]` (whose canonical forms
/// differ): the index of the first tuple, in breadth-first order, where one side accepts and the
/// other does not, `None` if there is none. With `bufs.record`, `bufs.parent` and `bufs.token`
/// hold the search tree.
fn distinguish(
    joint: &[Dfa],
    split: usize,
    k: usize,
    max_states: usize,
    interrupt: Interrupt<'_>,
    scratch: &mut SearchScratch,
    bufs: &mut DistinguishBufs,
) -> Result<Option<usize>> {
    let SearchScratch { live, pred, .. } = scratch;
    let product = Product::in_buffers(joint, live, pred);
    let side = |t: &[u32], lo: usize, hi: usize| {
        let (mut live, mut accept) = (true, true);
        for ((&q, d), l) in t[lo..hi]
            .iter()
            .zip(&joint[lo..hi])
            .zip(&product.live[lo..hi])
        {
            live &= l[q as usize];
            accept &= d.accepting()[q as usize];
        }
        (live, accept)
    };
    let c = joint.len();
    let DistinguishBufs {
        record,
        ids,
        tuples,
        tuple,
        next,
        parent,
        token,
    } = bufs;
    ids.reset(joint);
    tuples.clear();
    tuples.extend(joint.iter().map(|d| d.start() as u32));
    ids.get_or_insert(tuples, 0);
    // Breadth first: tuple `i` was reached from `parent[i]` by `token[i]`.
    parent.clear();
    token.clear();
    if *record {
        parent.push(u32::MAX);
        token.push(0);
    }
    next.clear();
    next.resize(c, 0);
    let (mut head, mut n_seen) = (0, 1);
    while head < n_seen {
        if head % INTERRUPT_EVERY == INTERRUPT_EVERY - 1 && interrupt() {
            return Err(Error::Interrupted);
        }
        tuple.clear();
        tuple.extend_from_slice(&tuples[head * c..(head + 1) * c]);
        let (live_l, accept_l) = side(tuple, 0, split);
        let (live_r, accept_r) = side(tuple, split, c);
        if accept_l != accept_r {
            return Ok(Some(head));
        }
        if !live_l && !live_r {
            head += 1;
            continue; // neither side accepts anything from here on
        }
        for a in 0..k {
            product.step(tuple, a, next);
            if ids.get_or_insert(next, n_seen as u32).is_some() {
                continue;
            }
            if n_seen >= max_states {
                return Err(Error::TooLarge { bound: max_states });
            }
            mem::reserve(tuples, c, "max_states")?;
            tuples.extend_from_slice(next);
            if *record {
                parent.push(head as u32);
                token.push(a as u32);
            }
            n_seen += 1;
        }
        head += 1;
    }
    Ok(None)
}

/// The queue and tree of [`distinguish`].
#[derive(Clone, Debug, Default)]
struct DistinguishBufs {
    /// Whether to keep the search tree (to read the word back).
    record: bool,
    ids: TupleIds,
    tuples: Vec<u32>,
    tuple: Vec<u32>,
    next: Vec<u32>,
    parent: Vec<u32>,
    token: Vec<u32>,
}

/// Buffers of the emptiness search over a product, reused across searches so that a search
/// allocates nothing once they have grown to its size.
#[derive(Clone, Debug, Default)]
pub struct SearchScratch {
    live: Vec<Vec<bool>>,
    pred: PredScratch,
    bufs: SearchBufs,
}

/// The predecessor lists of [`live_states_into`].
#[derive(Clone, Debug, Default)]
struct PredScratch {
    start: Vec<u32>,
    fill: Vec<u32>,
    pred: Vec<u32>,
    stack: Vec<usize>,
}

/// The depth-first search's tuples and their ids.
#[derive(Clone, Debug, Default)]
struct SearchBufs {
    ids: TupleIds,
    stack: Vec<u32>,
    tuple: Vec<u32>,
    next: Vec<u32>,
}

/// The lazily explored product of several conjuncts.
struct Product<'a> {
    conjuncts: &'a [Dfa],
    /// `live[j][q]`: state `q` of conjunct `j` can still reach an accepting state.
    live: Cow<'a, [Vec<bool>]>,
}

/// Interned product states (tuples of conjunct states): a mixed-radix `u128` key when the full
/// product fits one (`radix` non-empty; nothing allocated per tuple), else the tuple itself
/// (one allocation per new tuple; lookups of known tuples allocate nothing).
/// [`TupleIds::reset`] keeps the maps' capacity for the next search.
#[derive(Clone, Debug, Default)]
struct TupleIds {
    radix: Vec<u128>,
    by_key: HashMap<u128, u32>,
    by_tuple: HashMap<Box<[u32]>, u32>,
}

impl TupleIds {
    fn new(conjuncts: &[Dfa]) -> Self {
        let mut ids = Self::default();
        ids.reset(conjuncts);
        ids
    }

    /// Empties the maps for a search over `conjuncts`.
    fn reset(&mut self, conjuncts: &[Dfa]) {
        self.by_key.clear();
        self.by_tuple.clear();
        self.radix.clear();
        let mut total: u128 = 1;
        for d in conjuncts {
            self.radix.push(total);
            match total.checked_mul(d.n_states() as u128) {
                Some(t) => total = t,
                None => {
                    self.radix.clear();
                    return;
                }
            }
        }
    }

    /// The id of `tuple`, or `None` after giving it id `fresh`.
    fn get_or_insert(&mut self, tuple: &[u32], fresh: u32) -> Option<u32> {
        use std::collections::hash_map::Entry;
        if self.radix.is_empty() {
            // Look up by the borrowed tuple: only a new tuple is copied into the map.
            if let Some(&id) = self.by_tuple.get(tuple) {
                return Some(id);
            }
            self.by_tuple.insert(tuple.into(), fresh);
            return None;
        }
        let key = tuple
            .iter()
            .zip(&self.radix)
            .map(|(&q, &r)| u128::from(q) * r)
            .sum();
        match self.by_key.entry(key) {
            Entry::Occupied(e) => Some(*e.get()),
            Entry::Vacant(e) => {
                e.insert(fresh);
                None
            }
        }
    }
}

/// `live[q]`: whether state `q` of `d` reaches an accepting state (a backward search).
fn live_states(d: &Dfa) -> Vec<bool> {
    let mut live = Vec::new();
    live_states_into(d, &mut live, &mut PredScratch::default());
    live
}

/// [`live_states`] into `live`, with the predecessor lists in `s`.
fn live_states_into(d: &Dfa, live: &mut Vec<bool>, s: &mut PredScratch) {
    let (n, k) = (d.n_states(), d.n_tokens());
    // Predecessor lists in compressed form: `start[t]..start[t + 1]` index `pred`.
    let start = &mut s.start;
    start.clear();
    start.resize(n + 1, 0);
    for &t in d.transitions() {
        start[t as usize + 1] += 1;
    }
    for t in 0..n {
        start[t + 1] += start[t];
    }
    s.fill.clone_from(start);
    s.pred.clear();
    s.pred.resize(n * k, 0);
    for (i, &t) in d.transitions().iter().enumerate() {
        s.pred[s.fill[t as usize] as usize] = (i / k) as u32;
        s.fill[t as usize] += 1;
    }
    live.clear();
    live.extend_from_slice(d.accepting());
    s.stack.clear();
    s.stack.extend((0..n).filter(|&q| live[q]));
    while let Some(t) = s.stack.pop() {
        for &p in &s.pred[start[t] as usize..start[t + 1] as usize] {
            if !live[p as usize] {
                live[p as usize] = true;
                s.stack.push(p as usize);
            }
        }
    }
}

impl<'a> Product<'a> {
    fn new(conjuncts: &'a [Dfa]) -> Self {
        Self {
            conjuncts,
            live: Cow::Owned(conjuncts.iter().map(live_states).collect()),
        }
    }

    /// [`Product::new`] with the live sets computed into `live` (grown as needed).
    fn in_buffers(
        conjuncts: &'a [Dfa],
        live: &'a mut Vec<Vec<bool>>,
        pred: &mut PredScratch,
    ) -> Self {
        if live.len() < conjuncts.len() {
            live.resize_with(conjuncts.len(), Vec::new);
        }
        for (d, l) in conjuncts.iter().zip(live.iter_mut()) {
            live_states_into(d, l, pred);
        }
        Self {
            conjuncts,
            live: Cow::Borrowed(&live[..conjuncts.len()]),
        }
    }

    fn start(&self) -> Vec<u32> {
        self.conjuncts.iter().map(|d| d.start() as u32).collect()
    }

    fn is_live(&self, tuple: &[u32]) -> bool {
        tuple
            .iter()
            .zip(self.live.iter())
            .all(|(&q, l)| l[q as usize])
    }

    fn all_accept(&self, tuple: &[u32]) -> bool {
        tuple
            .iter()
            .zip(self.conjuncts)
            .all(|(&q, d)| d.accepting()[q as usize])
    }

    fn step(&self, tuple: &[u32], a: usize, out: &mut [u32]) {
        for ((o, &q), d) in out.iter_mut().zip(tuple).zip(self.conjuncts) {
            *o = d.next_state(q as usize, a) as u32;
        }
    }

    /// Whether some word is accepted by every conjunct: at once when [`Product::satisfiable_in_turn`]
    /// says so, else by a depth-first search over live states.
    fn has_common_word(
        &self,
        max_states: usize,
        interrupt: Interrupt<'_>,
        bufs: &mut SearchBufs,
    ) -> Result<bool> {
        if self.satisfiable_in_turn() {
            return Ok(true);
        }
        self.search_common_word(max_states, interrupt, bufs)
    }

    /// Whether every state of every conjunct can still accept and every accepting state is a
    /// sink. Then the conjuncts can be satisfied one after another: once a conjunct accepts it
    /// stays accepting, and the next one can still accept from wherever the word so far has
    /// led it; so some word is accepted by all (`docs/compositional.md#reward`). Conjunctions of
    /// Reach tasks are such, and their products are the largest to search.
    fn satisfiable_in_turn(&self) -> bool {
        self.conjuncts
            .iter()
            .zip(self.live.iter())
            .all(|(d, live)| {
                let k = d.n_tokens();
                live.iter().all(|&l| l)
                    && (0..d.n_states())
                        .filter(|&q| d.accepting()[q])
                        .all(|q| (0..k).all(|a| d.next_state(q, a) == q))
            })
    }

    /// [`Product::has_common_word`]'s depth-first search, live states only.
    fn search_common_word(
        &self,
        max_states: usize,
        interrupt: Interrupt<'_>,
        bufs: &mut SearchBufs,
    ) -> Result<bool> {
        let c = self.conjuncts.len();
        let k = self.conjuncts[0].n_tokens();
        let SearchBufs {
            ids,
            stack,
            tuple,
            next,
        } = bufs;
        stack.clear();
        stack.extend(self.conjuncts.iter().map(|d| d.start() as u32));
        if !self.is_live(stack) {
            return Ok(false);
        }
        ids.reset(self.conjuncts);
        ids.get_or_insert(stack, 0);
        let mut n_seen = 1usize;
        next.clear();
        next.resize(c, 0);
        while !stack.is_empty() {
            let at = stack.len() - c;
            tuple.clear();
            tuple.extend_from_slice(&stack[at..]);
            stack.truncate(at);
            if self.all_accept(tuple) {
                return Ok(true);
            }
            for a in 0..k {
                self.step(tuple, a, next);
                if !self.is_live(next) || ids.get_or_insert(next, n_seen as u32).is_some() {
                    continue;
                }
                if n_seen >= max_states {
                    return Err(Error::TooLarge { bound: max_states });
                }
                n_seen += 1;
                if n_seen % INTERRUPT_EVERY == 0 && interrupt() {
                    return Err(Error::Interrupted);
                }
                mem::reserve(stack, c, "max_states")?;
                stack.extend_from_slice(next);
            }
        }
        Ok(false)
    }

    /// The product DFA: live tuples breadth first, every dead tuple merged into one sink.
    fn build(&self, k: usize, max_states: usize, interrupt: Interrupt<'_>) -> Result<Dfa> {
        let c = self.conjuncts.len();
        let bound = max_states.min(super::MAX_STATES);
        let mut ids = TupleIds::new(self.conjuncts);
        let mut tuples = self.start();
        let mut dead: Option<u32> = None;
        if self.is_live(&tuples) {
            ids.get_or_insert(&tuples, 0);
        } else {
            return Ok(Dfa::trivial(k, false));
        }
        let mut accepting = Vec::new();
        let mut transitions: Vec<u32> = Vec::new();
        let mut next = vec![0u32; c];
        let mut head = 0;
        // Product states are numbered in discovery order; the dead sink, if met, takes the next
        // free number and its tuple slot holds a placeholder.
        let mut n_states = 1usize;
        let mut is_dead = vec![false];
        while head < n_states {
            if head % INTERRUPT_EVERY == INTERRUPT_EVERY - 1 && interrupt() {
                return Err(Error::Interrupted);
            }
            mem::reserve(&mut transitions, k, "max_states")?;
            if is_dead[head] {
                accepting.push(false);
                transitions.extend(std::iter::repeat_n(head as u32, k));
                head += 1;
                continue;
            }
            let tuple = tuples[head * c..(head + 1) * c].to_vec();
            accepting.push(self.all_accept(&tuple));
            for a in 0..k {
                self.step(&tuple, a, &mut next);
                let fresh = n_states as u32;
                let id = if !self.is_live(&next) {
                    match dead {
                        Some(id) => id,
                        None => {
                            if n_states >= bound {
                                return Err(Error::TooLarge { bound });
                            }
                            dead = Some(fresh);
                            tuples.extend(std::iter::repeat_n(0, c));
                            is_dead.push(true);
                            n_states += 1;
                            fresh
                        }
                    }
                } else {
                    match ids.get_or_insert(&next, fresh) {
                        Some(id) => id,
                        None => {
                            if n_states >= bound {
                                return Err(Error::TooLarge { bound });
                            }
                            mem::reserve(&mut tuples, c, "max_states")?;
                            tuples.extend_from_slice(&next);
                            is_dead.push(false);
                            n_states += 1;
                            fresh
                        }
                    }
                };
                transitions.push(id);
            }
            head += 1;
        }
        Dfa::from_parts(k, transitions, accepting, 0).minimize_with(interrupt)
    }
}

/// The shape of a padded batch of conjunctions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CdfaShape {
    /// Number of conjunctions `B`.
    pub batch: usize,
    /// Conjunct capacity `C` of every conjunction, in `1..=MAX_CONJUNCTS`.
    pub max_conjuncts: usize,
    /// State capacity `S` of every conjunct, in `1..=256`.
    pub max_states: usize,
    /// Alphabet size `K`.
    pub n_tokens: usize,
}

impl CdfaShape {
    /// Checks the capacity bounds.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming `max_conjuncts`, `max_states` or `n_tokens`.
    pub fn validate(&self) -> Result<()> {
        if !(1..=MAX_CONJUNCTS).contains(&self.max_conjuncts) {
            return Err(Error::invalid(
                "max_conjuncts",
                format!("must be in 1..={MAX_CONJUNCTS}, got {}", self.max_conjuncts),
            ));
        }
        self.rows().validate()?;
        mem::len_of(
            "batch",
            &[
                self.batch,
                self.max_conjuncts,
                self.max_states,
                self.n_tokens,
            ],
        )
        .map(|_| ())
    }

    /// The shape of the underlying DFA batch: one row per conjunct slot.
    fn rows(&self) -> Shape {
        Shape {
            batch: self.batch * self.max_conjuncts,
            max_states: self.max_states,
            n_tokens: self.n_tokens,
        }
    }
}

/// An owned padded batch of conjunctions: the task storage a task layer steps.
///
/// Conjunction `b` has `n_conjuncts[b]` conjuncts in rows `b * C .. b * C + n_conjuncts[b]` of a
/// [`DfaBatch`] of `B * C` rows (tables `[B, C, S, K]`, masks `[B, C, S]`, state counts
/// `[B, C]`), in canonical form and order; the unused rows hold A⊤, the neutral element of ∧, so
/// a reader that ignores the counts still reads the right language.
#[derive(Clone, Debug)]
pub struct CdfaBatch {
    shape: CdfaShape,
    rows: DfaBatch,
    n_conjuncts: Vec<i64>,
}

/// Buffers reused while stepping and rewarding a [`CdfaBatch`]: once they have grown to the
/// batch's largest conjunctions, neither allocates.
#[derive(Default, Debug, Clone)]
pub struct CdfaScratch {
    row: RowScratch,
    order: Vec<usize>,
    /// A slot's conjuncts copied out of the rows; entries past the slot's count are spare.
    conjuncts: Vec<Dfa>,
    search: SearchScratch,
    distinguish: DistinguishBufs,
}

/// `pool[..n]`, growing `pool` with placeholders over `n_tokens` tokens as needed.
fn pool_of(pool: &mut Vec<Dfa>, n: usize, n_tokens: usize) -> &mut [Dfa] {
    if pool.len() < n {
        pool.resize_with(n, || Dfa::placeholder(n_tokens));
    }
    &mut pool[..n]
}

impl CdfaBatch {
    /// `batch` conjunctions accepting everything.
    ///
    /// # Errors
    /// [`Error::Invalid`] if the shape is out of bounds; [`Error::OutOfMemory`] if its buffers
    /// cannot be allocated.
    pub fn new(shape: CdfaShape) -> Result<Self> {
        shape.validate()?;
        // DfaBatch allocates infallibly: ask the allocator first, so that a huge shape is an
        // error rather than an abort (the probe is never touched, so it costs no memory).
        let s = shape.rows();
        let bytes = mem::len_of("batch", &[s.batch, s.max_states, s.n_tokens + 1])?;
        mem::reserve(&mut Vec::<u8>::new(), bytes, "batch")?;
        let mut rows = DfaBatch::new(shape.rows())?;
        for r in 0..shape.batch * shape.max_conjuncts {
            rows.set_trivial(r, true);
        }
        Ok(Self {
            shape,
            rows,
            n_conjuncts: vec![0; shape.batch],
        })
    }

    /// Its shape.
    #[must_use]
    pub fn shape(&self) -> CdfaShape {
        self.shape
    }

    /// Checks that `cdfa` fits a slot of this batch.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming `n_tokens`, `max_conjuncts` or `max_states`.
    pub fn check_fits(&self, cdfa: &Cdfa) -> Result<()> {
        self.check_conjuncts_fit(cdfa.n_tokens(), cdfa.conjuncts())
    }

    /// [`CdfaBatch::check_fits`] for the conjuncts of a conjunction over `n_tokens` tokens.
    fn check_conjuncts_fit(&self, n_tokens: usize, conjuncts: &[Dfa]) -> Result<()> {
        let s = self.shape;
        if n_tokens != s.n_tokens || conjuncts.iter().any(|d| d.n_tokens() != n_tokens) {
            return Err(Error::invalid(
                "n_tokens",
                format!(
                    "a conjunction has {n_tokens} tokens, the batch {}",
                    s.n_tokens
                ),
            ));
        }
        if conjuncts.len() > s.max_conjuncts {
            return Err(Error::invalid(
                "max_conjuncts",
                format!(
                    "a conjunction has {} conjuncts, more than max_conjuncts = {}",
                    conjuncts.len(),
                    s.max_conjuncts
                ),
            ));
        }
        let most = conjuncts.iter().map(Dfa::n_states).max().unwrap_or(0);
        if most > s.max_states {
            return Err(Error::invalid(
                "max_states",
                format!(
                    "a conjunct has {most} states, more than max_states = {}",
                    s.max_states
                ),
            ));
        }
        Ok(())
    }

    /// Slot `b` becomes `cdfa`.
    ///
    /// # Errors
    /// As [`CdfaBatch::check_fits`]; [`Error::Invalid`] naming `index` when `b` is out of range.
    pub fn set(&mut self, b: usize, cdfa: &Cdfa) -> Result<()> {
        self.write_slot(b, cdfa.n_tokens(), cdfa.conjuncts())
    }

    fn check_index(&self, b: usize) -> Result<()> {
        if b < self.shape.batch {
            Ok(())
        } else {
            Err(Error::invalid(
                "index",
                format!("{b} is outside 0..{}", self.shape.batch),
            ))
        }
    }

    /// Slot `b` as a [`Cdfa`].
    ///
    /// # Errors
    /// [`Error::Invalid`] naming `index` when `b` is out of range.
    pub fn get(&self, b: usize) -> Result<Cdfa> {
        self.check_index(b)?;
        let c = self.shape.max_conjuncts;
        let conjuncts = (0..self.n_conjuncts[b] as usize)
            .map(|j| self.rows.get(b * c + j))
            .collect();
        // The rows are canonical and in canonical order already.
        Ok(Cdfa {
            n_tokens: self.shape.n_tokens,
            conjuncts,
        })
    }

    /// Progresses every conjunction by its token (`tokens[b] < 0` leaves slot `b` unchanged),
    /// in place, keeping the canonical form.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming `tokens` for a token `>= n_tokens` or a wrong number of tokens;
    /// the batch is then unchanged.
    pub fn advance(&mut self, tokens: &[i64], scratch: &mut CdfaScratch) -> Result<()> {
        let (bs, k) = (self.shape.batch, self.shape.n_tokens);
        if tokens.len() != bs {
            return Err(Error::invalid(
                "tokens",
                format!(
                    "expected {bs} tokens (one per conjunction), got {}",
                    tokens.len()
                ),
            ));
        }
        if let Some(b) = tokens.iter().position(|&a| a >= k as i64) {
            return Err(Error::invalid(
                "tokens",
                format!(
                    "token {} for conjunction {b} is outside 0..{k} (negative means no token)",
                    tokens[b]
                ),
            ));
        }
        for (b, &a) in tokens.iter().enumerate() {
            if a >= 0 {
                self.advance_slot(b, a as usize, scratch);
            }
        }
        Ok(())
    }

    /// Progresses slot `b` by `token` (in range); returns whether it changed.
    pub fn advance_slot(&mut self, b: usize, token: usize, scratch: &mut CdfaScratch) -> bool {
        let c = self.shape.max_conjuncts;
        let m = self.n_conjuncts[b] as usize;
        let mut changed = false;
        for j in 0..m {
            changed |= self.rows.advance_row(b * c + j, token, &mut scratch.row);
        }
        if changed {
            self.normalize_slot(b, scratch);
        }
        changed
    }

    /// Restores the canonical form of slot `b` after its rows were progressed (each row is
    /// canonical): A⊥ wins, A⊤ rows go, the rest are sorted and deduplicated.
    fn normalize_slot(&mut self, b: usize, scratch: &mut CdfaScratch) {
        let (c, s, k) = (
            self.shape.max_conjuncts,
            self.shape.max_states,
            self.shape.n_tokens,
        );
        let m = self.n_conjuncts[b] as usize;
        let (t, acc, n) = self.rows.buffers();
        let key = |j: usize| {
            let r = b * c + j;
            let ns = n[r] as usize;
            (ns, &t[r * s * k..(r * s + ns) * k], &acc[r * s..r * s + ns])
        };
        let trivial = |j: usize, accepting: bool| key(j).0 == 1 && key(j).2[0] == accepting;
        if (0..m).any(|j| trivial(j, false)) {
            self.rows.set_trivial(b * c, false);
            for j in 1..c {
                self.rows.set_trivial(b * c + j, true);
            }
            self.n_conjuncts[b] = 1;
            return;
        }
        scratch.order.clear();
        scratch.order.extend((0..m).filter(|&j| !trivial(j, true)));
        scratch.order.sort_by(|&x, &y| key_order(key(x), key(y)));
        scratch
            .order
            .dedup_by(|x, y| key_order(key(*x), key(*y)) == Ordering::Equal);
        if scratch.order.len() == m && scratch.order.iter().enumerate().all(|(i, &j)| i == j) {
            return; // Already in canonical order.
        }
        let kept = pool_of(&mut scratch.conjuncts, scratch.order.len(), k);
        for (d, &j) in kept.iter_mut().zip(&scratch.order) {
            self.rows.get_into(b * c + j, d);
        }
        for j in 0..c {
            match kept.get(j) {
                Some(d) => self.rows.set_canonical(b * c + j, d),
                None => self.rows.set_trivial(b * c + j, true),
            }
        }
        self.n_conjuncts[b] = kept.len() as i64;
    }

    /// The reward of every conjunction ([`Cdfa::reward`]) into `out`.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming `out` for a wrong length; [`Error::TooLarge`] as
    /// [`Cdfa::is_empty`].
    pub fn rewards(&self, binary: bool, max_states: usize, out: &mut [i32]) -> Result<()> {
        crate::error::check_len("out", out.len(), self.shape.batch)?;
        let one = |(b, r): (usize, &mut i32)| {
            *r = self.reward(b, binary, max_states)?;
            Ok(())
        };
        if self.shape.batch >= PAR_SLOTS {
            out.par_iter_mut()
                .enumerate()
                .with_min_len(PAR_SLOTS)
                .try_for_each(one)
        } else {
            out.iter_mut().enumerate().try_for_each(one)
        }
    }

    /// The reward of slot `b` ([`Cdfa::reward`]).
    ///
    /// # Errors
    /// [`Error::TooLarge`] as [`Cdfa::is_empty`].
    pub fn reward(&self, b: usize, binary: bool, max_states: usize) -> Result<i32> {
        self.reward_in(b, binary, max_states, &mut CdfaScratch::default())
    }

    /// [`CdfaBatch::reward`] searching in `scratch`'s buffers (no allocation once they have
    /// grown to the product searched, unless the product overflows a `u128` numbering).
    ///
    /// # Errors
    /// As [`CdfaBatch::reward`].
    pub fn reward_in(
        &self,
        b: usize,
        binary: bool,
        max_states: usize,
        scratch: &mut CdfaScratch,
    ) -> Result<i32> {
        let c = self.shape.max_conjuncts;
        let (_, acc, n) = self.rows.buffers();
        let s = self.shape.max_states;
        match self.n_conjuncts[b] {
            0 => Ok(1),
            1 if n[b * c] == 1 && !acc[b * c * s] => Ok(if binary { 0 } else { -1 }),
            1 => Ok(0),
            _ if binary => Ok(0),
            m => {
                let conjuncts = pool_of(&mut scratch.conjuncts, m as usize, self.shape.n_tokens);
                for (j, d) in conjuncts.iter_mut().enumerate() {
                    self.rows.get_into(b * c + j, d);
                }
                let empty = is_empty_in(
                    conjuncts,
                    max_states,
                    &mut minimize::never(),
                    &mut scratch.search,
                )?;
                Ok(if empty { -1 } else { 0 })
            }
        }
    }

    /// Whether slot `b` of `self` and slot `b` of `other` (same shape) accept different
    /// languages: whether [`Cdfa::shortest_distinguishing_word`] of the two finds a word, with
    /// the same bound and errors, searching in `scratch`'s buffers.
    ///
    /// # Errors
    /// As [`Cdfa::shortest_distinguishing_word`].
    pub fn languages_differ_in(
        &self,
        other: &CdfaBatch,
        b: usize,
        max_states: usize,
        scratch: &mut CdfaScratch,
    ) -> Result<bool> {
        self.check_index(b)?;
        other.check_index(b)?;
        if other.shape != self.shape {
            return Err(Error::invalid(
                "other",
                format!("has shape {:?}, this batch {:?}", other.shape, self.shape),
            ));
        }
        let c = self.shape.max_conjuncts;
        let (ml, mr) = (self.n_conjuncts[b] as usize, other.n_conjuncts[b] as usize);
        if ml == mr && (0..ml).all(|j| self.rows.rows_equal(b * c + j, &other.rows, b * c + j)) {
            return Ok(false); // equal canonical forms
        }
        let joint = pool_of(&mut scratch.conjuncts, ml + mr, self.shape.n_tokens);
        let (l, r) = joint.split_at_mut(ml);
        for (j, d) in l.iter_mut().enumerate() {
            self.rows.get_into(b * c + j, d);
        }
        for (j, d) in r.iter_mut().enumerate() {
            other.rows.get_into(b * c + j, d);
        }
        scratch.distinguish.record = false;
        let found = distinguish(
            joint,
            ml,
            self.shape.n_tokens,
            max_states,
            &mut minimize::never(),
            &mut scratch.search,
            &mut scratch.distinguish,
        )?;
        Ok(found.is_some())
    }

    /// Slot `b` becomes the conjunction of `conjuncts`, which must be a canonical conjunction's
    /// (as [`CdfaSampler::sample_into`] returns them).
    ///
    /// # Errors
    /// As [`CdfaBatch::set`].
    pub(crate) fn set_canonical(&mut self, b: usize, conjuncts: &[Dfa]) -> Result<()> {
        self.write_slot(b, self.shape.n_tokens, conjuncts)
    }

    fn write_slot(&mut self, b: usize, n_tokens: usize, conjuncts: &[Dfa]) -> Result<()> {
        self.check_index(b)?;
        self.check_conjuncts_fit(n_tokens, conjuncts)?;
        let c = self.shape.max_conjuncts;
        for j in 0..c {
            match conjuncts.get(j) {
                Some(d) => self.rows.set_canonical(b * c + j, d),
                None => self.rows.set_trivial(b * c + j, true),
            }
        }
        self.n_conjuncts[b] = conjuncts.len() as i64;
        Ok(())
    }

    /// Fills slot `b` with a sample drawn from stream `offset + b` of `seed`.
    ///
    /// # Errors
    /// [`Error::Invalid`] if the sampler's alphabet, conjunct count or conjunct size does not fit
    /// the batch; errors of [`CdfaSampler::sample`].
    pub fn sample(&mut self, sampler: &CdfaSampler, seed: u64, offset: u64) -> Result<()> {
        let sh = self.shape;
        if sampler.n_tokens() != sh.n_tokens {
            return Err(Error::invalid(
                "n_tokens",
                format!(
                    "the sampler has {} tokens, the batch {}",
                    sampler.n_tokens(),
                    sh.n_tokens
                ),
            ));
        }
        if sampler.max_conjuncts > sh.max_conjuncts {
            return Err(Error::invalid(
                "max_conjuncts",
                format!(
                    "the sampler draws up to {} conjuncts, the batch holds {}",
                    sampler.max_conjuncts, sh.max_conjuncts
                ),
            ));
        }
        if sampler.max_states() > sh.max_states {
            return Err(Error::invalid(
                "max_states",
                format!(
                    "the sampler draws conjuncts of up to {} states, the batch holds {}",
                    sampler.max_states(),
                    sh.max_states
                ),
            ));
        }
        // Slot b draws from its own stream, so the split across threads changes nothing; the
        // error is the first failing slot's, in slot order, for the same reason.
        let draw = |scratch: &mut SampleScratch, b: usize| {
            sampler.sample(&mut rng::stream(seed, offset + b as u64), scratch)
        };
        let drawn: Vec<Cdfa> = if sh.batch >= PAR_SLOTS {
            (0..sh.batch)
                .into_par_iter()
                .with_min_len(PAR_SLOTS)
                .map_init(SampleScratch::default, draw)
                .collect::<Vec<_>>()
                .into_iter()
                .collect::<Result<_>>()?
        } else {
            let mut scratch = SampleScratch::default();
            (0..sh.batch)
                .map(|b| draw(&mut scratch, b))
                .collect::<Result<_>>()?
        };
        for (b, cdfa) in drawn.iter().enumerate() {
            self.set(b, cdfa)?;
        }
        Ok(())
    }

    /// A batch holding copies of caller buffers in the layout of [`CdfaBatch::buffers`].
    ///
    /// Every used conjunct row (`j < n_conjuncts[b]`) must be valid in the [`DfaBatch`]
    /// layout ([`batch::validate_layout`]); rows need not be minimal nor in canonical order,
    /// since each conjunction is brought to its canonical form. Rows already canonical, as every
    /// env's observations are, are recognised (each row's minimisation finds nothing to merge
    /// or renumber, the rows are in strictly increasing canonical order, none is trivial) and
    /// copied as they are; the result is the same either way. Every unused row must hold A⊤ as
    /// the layout pads it: one accepting state, every transition a self-loop, the padding
    /// states rejecting.
    ///
    /// # Errors
    /// [`Error::Invalid`] if the shape is out of bounds, naming the buffer whose length is
    /// wrong, naming `n_conjuncts` for a count outside `0..=max_conjuncts`, or naming the
    /// conjunction and slot of the first bad row.
    pub fn from_arrays(
        shape: CdfaShape,
        transitions: &[u8],
        accepting: &[bool],
        n_states: &[i64],
        n_conjuncts: &[i64],
    ) -> Result<Self> {
        Self::from_arrays_by(shape, transitions, accepting, n_states, n_conjuncts, true)
    }

    /// [`CdfaBatch::from_arrays`]; without `keep_canonical`, every conjunction is rebuilt by
    /// [`Cdfa::new`] (the reference the fast path is tested against).
    fn from_arrays_by(
        shape: CdfaShape,
        transitions: &[u8],
        accepting: &[bool],
        n_states: &[i64],
        n_conjuncts: &[i64],
        keep_canonical: bool,
    ) -> Result<Self> {
        let mut out = Self::new(shape)?;
        let (c, s, k) = (shape.max_conjuncts, shape.max_states, shape.n_tokens);
        let rows = shape.batch * c;
        crate::error::check_len("transitions", transitions.len(), rows * s * k)?;
        crate::error::check_len("accepting", accepting.len(), rows * s)?;
        crate::error::check_len("n_states", n_states.len(), rows)?;
        crate::error::check_len("n_conjuncts", n_conjuncts.len(), shape.batch)?;
        let one = Shape {
            batch: 1,
            max_states: s,
            n_tokens: k,
        };
        let mut top = DfaBatch::new(one)?;
        top.set_trivial(0, true);
        let (top_t, top_a, _) = top.buffers();
        let mut conjuncts = Vec::with_capacity(c);
        let mut scratch = minimize::Scratch::default();
        for (b, &m) in n_conjuncts.iter().enumerate() {
            if !(0..=c as i64).contains(&m) {
                return Err(Error::invalid(
                    "n_conjuncts",
                    format!("conjunction {b} has n_conjuncts {m}, outside 0..={c}"),
                ));
            }
            let slot_t = &transitions[b * c * s * k..(b + 1) * c * s * k];
            let slot_a = &accepting[b * c * s..(b + 1) * c * s];
            let slot_n = &n_states[b * c..(b + 1) * c];
            for j in 0..c {
                let t = &slot_t[j * s * k..(j + 1) * s * k];
                let a = &slot_a[j * s..(j + 1) * s];
                let n = &slot_n[j..=j];
                if (j as i64) < m {
                    batch::validate_layout(one, t, a, n).map_err(|e| in_slot(e, b, j))?;
                } else if n[0] != 1 || a != top_a || t != top_t {
                    return Err(Error::invalid(
                        "transitions",
                        format!(
                            "conjunction {b}, slot {j}: an unused slot (n_conjuncts = {m}) must \
                             hold the DFA accepting everything as the layout pads it (n_states \
                             1, state 0 accepting, every transition a self-loop)"
                        ),
                    ));
                }
            }
            let m = m as usize;
            if keep_canonical && slot_is_canonical(one, slot_t, slot_a, slot_n, m, &mut scratch) {
                // The layout is validated, so the padding is exactly what `set` writes.
                out.rows.copy_rows_from(b * c, slot_t, slot_a, slot_n);
                out.n_conjuncts[b] = m as i64;
                continue;
            }
            conjuncts.clear();
            for j in 0..m {
                let (t, a) = (&slot_t[j * s * k..], &slot_a[j * s..]);
                let n = &slot_n[j..=j];
                conjuncts.push(batch::get(one, t, a, n, 0).map_err(|e| in_slot(e, b, j))?);
            }
            let cdfa = Cdfa::new(k, std::mem::take(&mut conjuncts))?;
            out.set(b, &cdfa)?;
        }
        Ok(out)
    }

    /// The buffers `(transitions [B*C*S*K], accepting [B*C*S], n_states [B*C], n_conjuncts
    /// [B])`.
    #[must_use]
    pub fn buffers(&self) -> (&[u8], &[bool], &[i64], &[i64]) {
        let (t, a, n) = self.rows.buffers();
        (t, a, n, &self.n_conjuncts)
    }
}

/// `e`, an error about row 0 of a one-row batch, as one about slot `j` of conjunction `b`.
fn in_slot(e: Error, b: usize, j: usize) -> Error {
    match e {
        Error::Invalid { arg, msg } => match msg.strip_prefix("row 0") {
            Some(rest) => Error::invalid(arg, format!("conjunction {b}, slot {j}{rest}")),
            None => Error::invalid(arg, format!("conjunction {b}, slot {j}: {msg}")),
        },
        Error::AcceptingNotSink {
            state,
            token,
            target,
        } => Error::invalid(
            "accepting",
            format!(
                "conjunction {b}, slot {j}: state {state} is accepting but token {token} leads \
                 to state {target}; accepting states must be sinks"
            ),
        ),
        e => e,
    }
}

/// Whether the first `m` rows of one conjunction (validated rows of capacity `one`) are its
/// canonical form already: each row canonical ([`batch::row_is_canonical`]), the rows in
/// strictly increasing [`conjunct_order`] (so no duplicate), none trivial, except A⊥ alone.
fn slot_is_canonical(
    one: Shape,
    t: &[u8],
    a: &[bool],
    n: &[i64],
    m: usize,
    scratch: &mut minimize::Scratch,
) -> bool {
    let (s, k) = (one.max_states, one.n_tokens);
    let key = |j: usize| {
        let ns = n[j] as usize;
        (ns, &t[j * s * k..(j * s + ns) * k], &a[j * s..j * s + ns])
    };
    if m == 1 && key(0).0 == 1 {
        return !key(0).2[0]; // A⊥ is the rejecting task; A⊤ alone is no conjunct at all.
    }
    (0..m).all(|j| {
        let (ns, tj, aj) = key(j);
        ns > 1
            && (j == 0 || key_order(key(j - 1), key(j)) == Ordering::Less)
            && batch::row_is_canonical(k, tj, aj, scratch)
    })
}

/// Buffers reused across [`CdfaSampler::sample_into`] calls.
#[derive(Clone, Debug, Default)]
pub struct CdfaSampleScratch {
    sample: SampleScratch,
    /// The draw's conjuncts; entries past its count are spare buffers.
    conjuncts: Vec<Dfa>,
    search: SearchScratch,
}

/// The default bound on the product states a compositional sampler explores to reject an
/// empty conjunction.
pub const DEFAULT_SAMPLER_PRODUCT_STATES: usize = 1 << 20;

/// The cDFA paper's compositional task classes: `k` conjuncts drawn from one sampler, with
/// `P(k) ∝ pᵏ` on `min_conjuncts..=max_conjuncts` (uniform when `p` is `None`); a conjunction
/// whose language is empty is redrawn (docs/semantics.md#compositional-samplers).
#[derive(Clone, Debug, PartialEq)]
pub struct CdfaSampler {
    /// The sampler of every conjunct.
    pub conjunct: Sampler,
    /// Smallest number of conjuncts drawn.
    pub min_conjuncts: usize,
    /// Largest number of conjuncts drawn.
    pub max_conjuncts: usize,
    /// `Some(p)`: `P(k) ∝ pᵏ`; `None`: uniform.
    pub p: Option<f64>,
    /// Bound on the product states explored to decide emptiness.
    pub max_product_states: usize,
}

impl CdfaSampler {
    /// A sampler of `1..=5` conjuncts of `conjunct` with `P(k) ∝ 0.5ᵏ` (the cDFA paper's law).
    #[must_use]
    pub fn new(conjunct: Sampler) -> Self {
        Self {
            conjunct,
            min_conjuncts: 1,
            max_conjuncts: 5,
            p: Some(0.5),
            max_product_states: DEFAULT_SAMPLER_PRODUCT_STATES,
        }
    }

    /// Checks every parameter.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the parameter and its bound.
    pub fn validate(&self) -> Result<()> {
        self.conjunct.validate()?;
        if !(1..=MAX_CONJUNCTS).contains(&self.min_conjuncts) {
            return Err(Error::invalid(
                "min_conjuncts",
                format!("must be in 1..={MAX_CONJUNCTS}, got {}", self.min_conjuncts),
            ));
        }
        if !(self.min_conjuncts..=MAX_CONJUNCTS).contains(&self.max_conjuncts) {
            return Err(Error::invalid(
                "max_conjuncts",
                format!(
                    "must be in min_conjuncts..={MAX_CONJUNCTS} ({}), got {}",
                    self.min_conjuncts, self.max_conjuncts
                ),
            ));
        }
        if let Some(p) = self.p {
            if !(p > 0.0 && p.is_finite()) {
                return Err(Error::invalid(
                    "p_conjuncts",
                    format!("must be a positive number, got {p}"),
                ));
            }
        }
        if self.max_product_states == 0 {
            return Err(Error::invalid(
                "max_product_states",
                "must be positive, got 0",
            ));
        }
        Ok(())
    }

    /// Size of the alphabet.
    #[must_use]
    pub fn n_tokens(&self) -> usize {
        self.conjunct.n_tokens()
    }

    /// The largest number of states of a conjunct.
    #[must_use]
    pub fn max_states(&self) -> usize {
        self.conjunct.max_states()
    }

    /// Draws one conjunction in canonical form. Drawn conjuncts that are bisimilar count once,
    /// so a sample may have fewer than the `k` conjuncts drawn.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming `max_product_states` when deciding emptiness needs a larger
    /// product, or `sampler` when [`MAX_REDRAWS`] draws in a row had an empty language.
    pub fn sample(&self, rng: &mut rng::Rng, scratch: &mut SampleScratch) -> Result<Cdfa> {
        let mut s = CdfaSampleScratch {
            sample: std::mem::take(scratch),
            ..CdfaSampleScratch::default()
        };
        let drawn = self.sample_into(rng, &mut s).map(<[Dfa]>::to_vec);
        *scratch = s.sample;
        Ok(Cdfa {
            n_tokens: self.n_tokens(),
            conjuncts: drawn?,
        })
    }

    /// [`CdfaSampler::sample`] into `scratch`: returns the canonical conjuncts of the draw
    /// (the same draw from the same stream); nothing is allocated once the buffers have grown
    /// to the sampler's largest conjunctions, unless a product overflows a `u128` numbering.
    ///
    /// # Errors
    /// As [`CdfaSampler::sample`].
    pub fn sample_into<'s>(
        &self,
        rng: &mut rng::Rng,
        scratch: &'s mut CdfaSampleScratch,
    ) -> Result<&'s [Dfa]> {
        let k = self.n_tokens();
        let CdfaSampleScratch {
            sample,
            conjuncts,
            search,
        } = scratch;
        let chains = match &self.conjunct {
            Sampler::Generated(g) if g.draws_before_minimizing() => Some(g),
            _ => None,
        };
        // Once a draw was empty, expect more: decide emptiness on the unminimised conjuncts
        // and minimise only the draw kept; the same draws and errors either way
        // (`docs/compositional.md#samplers`).
        let mut rejected = false;
        for _ in 0..MAX_REDRAWS {
            let n = truncated_geometric(rng, self.min_conjuncts, self.max_conjuncts, self.p);
            let pool = pool_of(conjuncts, n, k);
            match chains {
                Some(g) if rejected => {
                    for d in pool.iter_mut() {
                        d.clone_from(g.sample_chain_into(rng, sample));
                    }
                    // (A search past the bound, or an error, takes the usual path.)
                    let (bound, never) = (self.max_product_states, &mut minimize::never());
                    if n > 1 && is_empty_in(pool, bound, never, search).unwrap_or(false) {
                        continue;
                    }
                    for d in pool.iter_mut() {
                        sample.minimize(d);
                    }
                }
                _ => {
                    for d in pool.iter_mut() {
                        d.clone_from(self.conjunct.sample_into(rng, sample));
                    }
                }
            }
            let m = canonical_order_in_place(pool);
            match is_empty_in(
                &pool[..m],
                self.max_product_states,
                &mut minimize::never(),
                search,
            ) {
                Ok(false) => return Ok(&conjuncts[..m]),
                Ok(true) => rejected = true,
                Err(Error::TooLarge { bound }) => {
                    return Err(Error::invalid(
                        "max_product_states",
                        format!(
                            "deciding whether a sampled conjunction is empty needs more than \
                             {bound} product states; raise the bound or draw smaller conjuncts"
                        ),
                    ))
                }
                Err(e) => return Err(e),
            }
        }
        Err(Error::invalid(
            "sampler",
            format!(
                "{MAX_REDRAWS} conjunctions in a row had an empty language; the conjunct \
                 sampler's tasks cannot be satisfied together"
            ),
        ))
    }

    /// Draws a number of conjuncts as [`CdfaSampler::sample`] does (for tests of the law).
    pub fn sample_count(&self, rng: &mut rng::Rng) -> usize {
        truncated_geometric(rng, self.min_conjuncts, self.max_conjuncts, self.p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dfa::ops::{self, BoolOp};
    use crate::dfa::sampler::{Generator, Kind};
    use proptest::prelude::*;

    fn reach(k: usize, token: u32) -> Dfa {
        let mut t = vec![0; 2 * k];
        t[token as usize] = 1;
        t[k..].fill(1);
        Dfa::new(k, t, vec![false, true], 0).unwrap()
    }

    /// Reach `good` without ever seeing `bad`.
    fn reach_avoid(k: usize, good: u32, bad: u32) -> Dfa {
        let mut t = vec![0; 3 * k];
        t[good as usize] = 1;
        t[bad as usize] = 2;
        t[k..2 * k].fill(1);
        t[2 * k..].fill(2);
        Dfa::new(k, t, vec![false, true, false], 0).unwrap()
    }

    #[test]
    fn from_arrays_round_trips_and_canonicalises() {
        let k = 3;
        let shape = CdfaShape {
            batch: 3,
            max_conjuncts: 3,
            max_states: 4,
            n_tokens: k,
        };
        let mut batch = CdfaBatch::new(shape).unwrap();
        let both = Cdfa::new(k, vec![reach(k, 0), reach_avoid(k, 1, 2)]).unwrap();
        batch.set(0, &both).unwrap();
        batch.set(1, &Cdfa::rejecting(k)).unwrap();
        let (t, a, n, nc) = batch.buffers();
        let copy = CdfaBatch::from_arrays(shape, t, a, n, nc).unwrap();
        assert_eq!(copy.buffers(), batch.buffers());
        for b in 0..3 {
            assert_eq!(copy.get(b).unwrap(), batch.get(b).unwrap());
        }
        // Conjuncts out of order: the same conjunction, in canonical form.
        let (mut t, a, mut n, nc) = (t.to_vec(), a.to_vec(), n.to_vec(), nc.to_vec());
        let (row, mut acc) = (4 * k, a.clone());
        let (r0, r1) = (t[..row].to_vec(), t[row..2 * row].to_vec());
        t[..row].copy_from_slice(&r1);
        t[row..2 * row].copy_from_slice(&r0);
        acc[..4].copy_from_slice(&a[4..8]);
        acc[4..8].copy_from_slice(&a[..4]);
        n.swap(0, 1);
        let swapped = CdfaBatch::from_arrays(shape, &t, &acc, &n, &nc).unwrap();
        assert_eq!(swapped.get(0).unwrap(), both);
        assert_eq!(swapped.buffers(), batch.buffers());
        // An unused slot that is not A⊤, and a count past the capacity.
        let mut bad = n.clone();
        bad[2] = 2;
        let err = CdfaBatch::from_arrays(shape, &t, &acc, &bad, &nc).unwrap_err();
        assert!(err.to_string().contains("conjunction 0, slot 2"), "{err}");
        let err = CdfaBatch::from_arrays(shape, &t, &acc, &n, &[4, 0, 0]).unwrap_err();
        assert!(
            err.to_string().starts_with("n_conjuncts: conjunction 0"),
            "{err}"
        );
        // A used row whose transition leaves its states.
        t[2] = 3;
        let err = CdfaBatch::from_arrays(shape, &t, &acc, &n, &nc).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("transitions: conjunction 0, slot 0: state 0"),
            "{err}"
        );
    }

    /// At least `m` zeros over two tokens (`m + 1` states, a chain).
    fn at_least_zeros(m: usize) -> Dfa {
        let t = (0..=m)
            .flat_map(|q| [(q + 1).min(m) as u32, q as u32])
            .collect();
        let acc = (0..=m).map(|q| q == m).collect();
        Dfa::new(2, t, acc, 0).unwrap()
    }

    #[test]
    fn searches_past_a_u128_numbering_of_the_product() {
        // 2·3·…·46 = 46! > 2^128 product tuples: the search interns the tuples themselves.
        // "Never a one" has a dead state, so emptiness takes the search, not the shortcut.
        let never_one = Dfa::new(2, vec![0, 1, 1, 1], vec![true, false], 0).unwrap();
        let mut conjuncts: Vec<Dfa> = (1..=45).map(at_least_zeros).collect();
        conjuncts.push(never_one);
        let c = Cdfa::new(2, conjuncts.clone()).unwrap();
        assert_eq!(c.n_conjuncts(), 46);
        assert!(!c.is_empty(1000).unwrap());
        assert_eq!(c.reward(false, 1000).unwrap(), 0);
        let product = c.to_dfa(1000).unwrap();
        assert!(product.accepts(&[0; 45]).unwrap() && !product.accepts(&[0; 44]).unwrap());
        assert_eq!(product.n_states(), 47); // 0..45 zeros seen, and the dead state
        conjuncts.push(reach(2, 1));
        let empty = Cdfa::new(2, conjuncts).unwrap();
        assert!(empty.is_empty(1000).unwrap());
        assert_eq!(empty.reward(false, 1000).unwrap(), -1);
        // The same search again through a batch's reused scratch.
        let shape = CdfaShape {
            batch: 1,
            max_conjuncts: 47,
            max_states: 46,
            n_tokens: 2,
        };
        let mut batch = CdfaBatch::new(shape).unwrap();
        let mut scratch = CdfaScratch::default();
        for (task, want) in [(&c, 0), (&empty, -1), (&c, 0)] {
            batch.set(0, task).unwrap();
            assert_eq!(batch.reward_in(0, false, 1000, &mut scratch).unwrap(), want);
        }
    }

    #[test]
    fn canonical_form_drops_sorts_and_dedups() {
        let (a, b) = (reach(3, 0), reach(3, 1));
        let c1 = Cdfa::new(3, vec![a.clone(), b.clone(), Dfa::trivial(3, true)]).unwrap();
        let c2 = Cdfa::new(3, vec![b.clone(), a.clone(), b.clone()]).unwrap();
        assert_eq!(c1, c2);
        assert_eq!(c1.n_conjuncts(), 2);
        let empty = Cdfa::new(3, vec![a, Dfa::trivial(3, false)]).unwrap();
        assert_eq!(empty, Cdfa::rejecting(3));
        assert!(empty.has_empty_conjunct());
        assert_eq!(empty.reward(false, 10).unwrap(), -1);
        assert_eq!(empty.reward(true, 10).unwrap(), 0);
        assert!(matches!(
            Cdfa::new(3, vec![reach(2, 0)]),
            Err(Error::Invalid { arg: "dfas", .. })
        ));
    }

    #[test]
    fn empty_product_is_found_and_bounded() {
        // Reach 0 avoiding 1, and reach 1 avoiding 0: no word does both.
        let c = Cdfa::new(3, vec![reach_avoid(3, 0, 1), reach_avoid(3, 1, 0)]).unwrap();
        assert!(!c.has_empty_conjunct());
        assert!(c.is_empty(100).unwrap());
        assert_eq!(c.reward(false, 100).unwrap(), -1);
        assert_eq!(c.to_dfa(100).unwrap(), Dfa::trivial(3, false));
        let ok = Cdfa::new(3, vec![reach_avoid(3, 0, 2), reach_avoid(3, 1, 2)]).unwrap();
        assert!(!ok.is_empty(100).unwrap());
        assert_eq!(ok.reward(false, 100).unwrap(), 0);
        assert_eq!(ok.to_dfa(1), Err(Error::TooLarge { bound: 1 }));
        assert_eq!(ok.is_empty(1), Err(Error::TooLarge { bound: 1 }));
    }

    #[test]
    fn conjunctions_satisfiable_in_turn_need_no_search() {
        // Five tasks "see tokens j..j+18 in order" over 20 tokens: a product of 20^5 tuples, and
        // the first common word has 95 tokens. Every state can accept and acceptance is a sink.
        let chain = |j: usize| {
            let (n, k) = (20usize, 20usize);
            let mut t = vec![0u32; n * k];
            for q in 0..n {
                for a in 0..k {
                    let step = q + 1 < n && a == (j + q) % k;
                    t[q * k + a] = if step { q as u32 + 1 } else { q as u32 };
                }
            }
            let mut acc = vec![false; n];
            acc[n - 1] = true;
            Dfa::new(k, t, acc, 0).unwrap().minimize()
        };
        let c = Cdfa::new(20, (0..5).map(chain).collect()).unwrap();
        assert_eq!(c.n_conjuncts(), 5);
        assert!(Product::new(c.conjuncts()).satisfiable_in_turn());
        assert!(!c.is_empty(1).unwrap());
        assert_eq!(c.reward(false, 1).unwrap(), 0);
        // A conjunct with a rejecting sink (reach 0 avoiding 1) needs the search again.
        let avoid = Cdfa::new(3, vec![reach_avoid(3, 0, 1), reach(3, 2)]).unwrap();
        assert!(!Product::new(avoid.conjuncts()).satisfiable_in_turn());
        assert_eq!(avoid.is_empty(1), Err(Error::TooLarge { bound: 1 }));
        assert!(!avoid.is_empty(100).unwrap());
    }

    #[test]
    fn batch_matches_cdfa() {
        let g = Sampler::Generated(Generator::new(Kind::Rad, 6));
        let s = CdfaSampler::new(g);
        s.validate().unwrap();
        let shape = CdfaShape {
            batch: 40,
            max_conjuncts: 5,
            max_states: 10,
            n_tokens: 6,
        };
        let mut batch = CdfaBatch::new(shape).unwrap();
        batch.sample(&s, 3, 0).unwrap();
        let mut want: Vec<Cdfa> = (0..40).map(|b| batch.get(b).unwrap()).collect();
        let mut scratch = CdfaScratch::default();
        for step in 0..12 {
            let tokens: Vec<i64> = (0..40)
                .map(|b| ((b * 7 + step * 3) % 7) as i64 - 1)
                .collect();
            batch.advance(&tokens, &mut scratch).unwrap();
            for b in 0..40 {
                if tokens[b] >= 0 {
                    want[b] = want[b].advance(&[tokens[b]]).unwrap();
                }
                assert_eq!(batch.get(b).unwrap(), want[b], "step {step}, slot {b}");
                assert_eq!(
                    batch.reward(b, false, 1 << 16).unwrap(),
                    want[b].reward(false, 1 << 16).unwrap()
                );
            }
        }
        assert!(batch.advance(&[6; 40], &mut scratch).is_err());
    }

    fn arb_dfa(k: usize) -> impl Strategy<Value = Dfa> {
        (1usize..6).prop_flat_map(move |n| {
            (
                proptest::collection::vec(0..n as u32, n * k),
                proptest::collection::vec(any::<bool>(), n),
            )
                .prop_map(move |(t, acc)| {
                    let mut d = Dfa::new(k, t, acc, 0).unwrap();
                    d.make_accepting_sinks();
                    d
                })
        })
    }

    proptest! {
        #[test]
        fn prop_cdfa_agrees_with_product(
            dfas in proptest::collection::vec(arb_dfa(3), 1..4),
            words in proptest::collection::vec(proptest::collection::vec(0i64..3, 0..8), 4),
            order in any::<u64>(),
        ) {
            let c = Cdfa::new(3, dfas.clone()).unwrap();
            let mut product = dfas[0].clone();
            for d in &dfas[1..] {
                product = ops::product(&product, d, BoolOp::And, 1 << 16).unwrap();
            }
            let product = product.minimize();
            prop_assert_eq!(c.to_dfa(1 << 16).unwrap(), product.clone());
            prop_assert_eq!(c.is_empty(1 << 16).unwrap(), product.is_rejecting());
            prop_assert_eq!(c.reward(false, 1 << 16).unwrap(), product.reward(false));
            for w in &words {
                prop_assert_eq!(c.accepts(w).unwrap(), product.accepts(w).unwrap());
                let (u, v) = w.split_at(w.len() / 2);
                prop_assert_eq!(c.advance(u).unwrap().accepts(v).unwrap(), product.accepts(w).unwrap());
            }
            // Any order of the conjuncts gives the same canonical form.
            let mut shuffled = dfas.clone();
            shuffled.rotate_left((order as usize) % dfas.len());
            prop_assert_eq!(Cdfa::new(3, shuffled).unwrap(), c);
        }

        #[test]
        fn prop_from_arrays_keeps_exactly_the_canonical_slots(
            slots in proptest::collection::vec(
                (0usize..=3, any::<bool>(), proptest::collection::vec((arb_dfa(2), any::<bool>()), 3)),
                1..6,
            ),
            corrupt in proptest::option::of((any::<usize>(), any::<u8>())),
        ) {
            // Slots canonical by construction (a Cdfa written by `set`), or raw rows (each a
            // random DFA, or its minimal form), in any order, with duplicates and trivial rows.
            let (c, s, k) = (3, 5, 2);
            let shape = CdfaShape { batch: slots.len(), max_conjuncts: c, max_states: s, n_tokens: k };
            let mut canon = CdfaBatch::new(shape).unwrap();
            let (mut t, mut a, mut n, mut nc) = (vec![], vec![], vec![], vec![]);
            for (b, (m, whole, rows)) in slots.iter().enumerate() {
                let dfas: Vec<Dfa> = rows[..*m]
                    .iter()
                    .map(|(d, min)| if *min { d.minimize() } else { d.clone() })
                    .collect();
                if *whole {
                    canon.set(b, &Cdfa::new(k, dfas).unwrap()).unwrap();
                    let (ct, ca, cn, cc) = canon.buffers();
                    t.extend_from_slice(&ct[b * c * s * k..(b + 1) * c * s * k]);
                    a.extend_from_slice(&ca[b * c * s..(b + 1) * c * s]);
                    n.extend_from_slice(&cn[b * c..(b + 1) * c]);
                    nc.push(cc[b]);
                    continue;
                }
                for j in 0..c {
                    let d = dfas.get(j).cloned().unwrap_or_else(|| Dfa::trivial(k, true));
                    for q in 0..s {
                        for x in 0..k {
                            t.push(if q < d.n_states() { d.transitions()[q * k + x] as u8 } else { q as u8 });
                        }
                        a.push(q < d.n_states() && d.accepting()[q]);
                    }
                    n.push(d.n_states() as i64);
                }
                nc.push(*m as i64);
            }
            if let Some((i, v)) = corrupt {
                let i = i % t.len();
                t[i] = v % 6;
            }
            let fast = CdfaBatch::from_arrays(shape, &t, &a, &n, &nc);
            let slow = CdfaBatch::from_arrays_by(shape, &t, &a, &n, &nc, false);
            match (&fast, &slow) {
                (Ok(f), Ok(w)) => {
                    prop_assert_eq!(f.buffers(), w.buffers());
                    let one = Shape { batch: 1, max_states: s, n_tokens: k };
                    let (wt, wa, wn, wc) = w.buffers();
                    let mut scratch = minimize::Scratch::default();
                    for b in 0..shape.batch {
                        let (rt, ra) = (b * c * s * k..(b + 1) * c * s * k, b * c * s..(b + 1) * c * s);
                        let rn = b * c..(b + 1) * c;
                        let kept = (&t[rt.clone()], &a[ra.clone()], &n[rn.clone()], nc[b])
                            == (&wt[rt.clone()], &wa[ra.clone()], &wn[rn.clone()], wc[b]);
                        let m = nc[b] as usize;
                        let seen = slot_is_canonical(one, &t[rt], &a[ra], &n[rn], m, &mut scratch);
                        prop_assert_eq!(seen, kept, "slot {}", b);
                        prop_assert!(!slots[b].1 || kept || corrupt.is_some());
                    }
                }
                (Err(f), Err(w)) => prop_assert_eq!(f.to_string(), w.to_string()),
                _ => prop_assert!(false, "fast {:?} slow {:?}", fast.is_ok(), slow.is_ok()),
            }
        }

        #[test]
        fn prop_satisfiable_in_turn_agrees_with_the_search(
            dfas in proptest::collection::vec(arb_dfa(3), 2..5),
        ) {
            let c = Cdfa::new(3, dfas).unwrap();
            if c.n_conjuncts() >= 2 {
                let p = Product::new(c.conjuncts());
                if p.satisfiable_in_turn() {
                    prop_assert!(p
                        .search_common_word(1 << 16, &mut minimize::never(), &mut SearchBufs::default())
                        .unwrap());
                }
            }
        }

        #[test]
        fn prop_distinguishing_word_is_the_products(
            left in proptest::collection::vec(arb_dfa(2), 0..4),
            right in proptest::collection::vec(arb_dfa(2), 0..4),
            share in any::<bool>(),
        ) {
            // Half the pairs share their conjuncts (order changed), so equal languages occur.
            let l = Cdfa::new(2, left.clone()).unwrap();
            let r = if share {
                Cdfa::new(2, left.iter().rev().cloned().chain(right).collect()).unwrap()
            } else {
                Cdfa::new(2, right).unwrap()
            };
            let (pl, pr) = (l.to_dfa(1 << 16).unwrap(), r.to_dfa(1 << 16).unwrap());
            let want = ops::shortest_distinguishing_word(&pl, &pr).unwrap();
            let got = l.shortest_distinguishing_word(&r, 1 << 16).unwrap();
            prop_assert_eq!(got.clone(), want);
            prop_assert_eq!(got.is_none(), pl == pr);
            prop_assert_eq!(r.shortest_distinguishing_word(&l, 1 << 16).unwrap(), got.clone());
            // The batch's search, in reused buffers, answers the same (and twice alike).
            let shape = CdfaShape { batch: 2, max_conjuncts: 8, max_states: 8, n_tokens: 2 };
            let (mut bl, mut br) = (CdfaBatch::new(shape).unwrap(), CdfaBatch::new(shape).unwrap());
            bl.set(1, &l).unwrap();
            br.set(1, &r).unwrap();
            let mut scratch = CdfaScratch::default();
            for _ in 0..2 {
                let differ = bl.languages_differ_in(&br, 1, 1 << 16, &mut scratch).unwrap();
                prop_assert_eq!(differ, got.is_some());
                let reward = bl.reward_in(1, false, 1 << 16, &mut scratch).unwrap();
                prop_assert_eq!(reward, l.reward(false, 1 << 16).unwrap());
            }
        }

        #[test]
        fn prop_sample_into_reuses_buffers_without_changing_draws(seed in any::<u64>()) {
            // One scratch for every draw gives the draws of a fresh scratch per draw.
            let sampler = CdfaSampler::new(Sampler::Generated(Generator::new(Kind::Rad, 6)));
            let mut shared = CdfaSampleScratch::default();
            let (mut r1, mut r2) = (rng::stream(seed, 0), rng::stream(seed, 0));
            for _ in 0..8 {
                let a = sampler.sample_into(&mut r1, &mut shared).unwrap().to_vec();
                let b = sampler.sample(&mut r2, &mut SampleScratch::default()).unwrap();
                prop_assert_eq!(Cdfa::from_canonical(6, a).unwrap(), b);
            }
        }
    }

    /// [`CdfaSampler::sample_into`] without its shortcut: every conjunct minimised as it is
    /// drawn, emptiness decided on the canonical conjuncts; `Err` names the argument.
    fn sample_minimising_each(
        s: &CdfaSampler,
        rng: &mut rng::Rng,
    ) -> std::result::Result<Vec<Dfa>, &'static str> {
        let (mut scratch, mut search) = (SampleScratch::default(), SearchScratch::default());
        for _ in 0..MAX_REDRAWS {
            let n = truncated_geometric(rng, s.min_conjuncts, s.max_conjuncts, s.p);
            let mut pool: Vec<Dfa> = (0..n)
                .map(|_| s.conjunct.sample(rng, &mut scratch))
                .collect();
            let m = canonical_order_in_place(&mut pool);
            let never = &mut minimize::never();
            match is_empty_in(&pool[..m], s.max_product_states, never, &mut search) {
                Ok(false) => return Ok(pool[..m].to_vec()),
                Ok(true) => {}
                Err(_) => return Err("max_product_states"),
            }
        }
        Err("sampler")
    }

    proptest! {
        #[test]
        fn prop_sampler_draws_as_if_it_minimised_each_conjunct(
            kind in 0..4usize,
            n_tokens in 2..5usize,
            max_size in 3..9usize,
            stutter in 0..4usize,
            conjuncts in (1..4usize, 0..3usize),
            uniform in any::<bool>(),
            bound in 0..3usize,
            seed in any::<u64>(),
        ) {
            let kinds = [Kind::Reach, Kind::ReachAvoid, Kind::Parity, Kind::ReachAvoidRedemption];
            let kind = kinds[kind];
            let mut g = Generator::new(kind, n_tokens);
            g.max_size = max_size;
            g.prob_stutter = [0.0, 0.5, 0.9, 1.0][stutter];
            prop_assume!(g.validate().is_ok());
            let sampler = CdfaSampler {
                conjunct: Sampler::Generated(g),
                min_conjuncts: conjuncts.0,
                max_conjuncts: conjuncts.0 + conjuncts.1,
                p: if uniform { None } else { Some(0.5) },
                max_product_states: [8, 64, 1 << 12][bound],
            };
            sampler.validate().unwrap();
            let (mut r1, mut r2) = (rng::stream(seed, 0), rng::stream(seed, 0));
            let mut scratch = CdfaSampleScratch::default();
            for _ in 0..4 {
                let got = sampler.sample_into(&mut r1, &mut scratch).map(<[Dfa]>::to_vec);
                let got = got.map_err(|e| match e {
                    Error::Invalid { arg, .. } => arg,
                    _ => "other",
                });
                prop_assert_eq!(got, sample_minimising_each(&sampler, &mut r2));
            }
        }
    }

    #[test]
    fn distinguishing_word_bounds_and_alphabet() {
        let (a, b) = (reach(3, 0), reach(3, 1));
        let both = Cdfa::new(3, vec![a.clone(), b.clone()]).unwrap();
        let product = Cdfa::new(3, vec![ops::product(&a, &b, BoolOp::And, 100).unwrap()]).unwrap();
        // Different canonical forms, one language.
        assert_ne!(both, product);
        assert_eq!(
            both.shortest_distinguishing_word(&product, 100).unwrap(),
            None
        );
        let only_a = Cdfa::new(3, vec![a]).unwrap();
        assert_eq!(
            both.shortest_distinguishing_word(&only_a, 100).unwrap(),
            Some(vec![0])
        );
        assert!(matches!(
            both.shortest_distinguishing_word(&product, 2),
            Err(Error::TooLarge { bound: 2 })
        ));
        let other = Cdfa::new(2, vec![reach(2, 0)]).unwrap();
        assert!(both.shortest_distinguishing_word(&other, 100).is_err());
    }
}
