//! Padded struct-of-arrays batches of canonical DFAs, stepped in place.
//!
//! # Buffer contract
//! A batch of `B` DFAs with capacity `S = max_states` states over `K` tokens is three
//! caller-owned buffers:
//! - `transitions: [B * S * K]` `u8`, row-major: DFA `b`, state `q`, token `a`;
//! - `accepting: [B * S]` `bool`;
//! - `n_states: [B]` `i64`.
//!
//! Row `b` holds a DFA in canonical form (start 0) in its first `n_states[b]` states; padding
//! states are non-accepting self-loops. Functions here write only into these buffers and
//! allocate nothing per DFA; large batches run in parallel with one [`Scratch`] per thread.

use rayon::prelude::*;

use super::minimize::{self, Scratch};
use super::sampler::{SampleScratch, Sampler};
use super::Dfa;
use crate::error::{Error, Result};
use crate::rng;

/// Batches of at least this many DFAs are split across threads.
pub const PAR_THRESHOLD: usize = 8192;
/// Rows per parallel work item.
const PAR_CHUNK: usize = 1024;

/// The shape of a padded batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Number of DFAs `B`.
    pub batch: usize,
    /// State capacity `S` of every row, at most 256.
    pub max_states: usize,
    /// Alphabet size `K`.
    pub n_tokens: usize,
}

impl Shape {
    /// Checks the capacity bounds.
    ///
    /// # Errors
    /// [`Error::Invalid`] if `max_states` is not in `1..=256` or `n_tokens` is 0.
    pub fn validate(&self) -> Result<()> {
        if !(1..=256).contains(&self.max_states) {
            return Err(Error::invalid(
                "max_states",
                format!(
                    "must be in 1..=256 (states are stored as uint8), got {}",
                    self.max_states
                ),
            ));
        }
        if self.n_tokens == 0 || self.n_tokens > super::dense::MAX_TOKENS {
            return Err(Error::invalid(
                "n_tokens",
                format!("must be positive, got {}", self.n_tokens),
            ));
        }
        Ok(())
    }

    fn row(&self) -> usize {
        self.max_states * self.n_tokens
    }
}

/// A mutable view of a padded batch.
#[derive(Debug)]
pub struct BatchMut<'a> {
    /// Its shape.
    pub shape: Shape,
    /// `[B * S * K]` transitions.
    pub transitions: &'a mut [u8],
    /// `[B * S]` acceptance.
    pub accepting: &'a mut [bool],
    /// `[B]` state counts.
    pub n_states: &'a mut [i64],
}

/// One DFA of a batch, borrowed mutably.
struct RowMut<'r> {
    transitions: &'r mut [u8],
    accepting: &'r mut [bool],
    n_states: &'r mut i64,
}

impl<'a> BatchMut<'a> {
    /// Wraps three buffers after checking that their lengths match `shape`.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the buffer whose length is wrong.
    pub fn new(
        shape: Shape,
        transitions: &'a mut [u8],
        accepting: &'a mut [bool],
        n_states: &'a mut [i64],
    ) -> Result<Self> {
        shape.validate()?;
        let want = |arg: &'static str, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(Error::invalid(
                    arg,
                    format!("expected {want} entries, got {got}"),
                ))
            }
        };
        want("transitions", transitions.len(), shape.batch * shape.row())?;
        want("accepting", accepting.len(), shape.batch * shape.max_states)?;
        want("n_states", n_states.len(), shape.batch)?;
        Ok(Self {
            shape,
            transitions,
            accepting,
            n_states,
        })
    }

    /// Checks every row: `1 <= n_states <= S` and every used transition stays below `n_states`.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the first bad row.
    pub fn validate_rows(&self) -> Result<()> {
        validate_rows(self.shape, self.transitions, self.n_states)
    }

    fn rows(&mut self) -> impl IndexedParallelIterator<Item = RowMut<'_>> {
        let (s, k) = (self.shape.max_states, self.shape.n_tokens);
        self.transitions
            .par_chunks_mut(s * k)
            .zip(self.accepting.par_chunks_mut(s))
            .zip(self.n_states.par_iter_mut())
            .map(|((transitions, accepting), n_states)| RowMut {
                transitions,
                accepting,
                n_states,
            })
    }

    /// Runs `op` on every row, in parallel for large batches; stops at the first error.
    fn try_for_each_row<T: Default + Send>(
        &mut self,
        op: impl Fn(usize, &mut RowMut<'_>, &mut T) -> Result<()> + Send + Sync,
    ) -> Result<()> {
        let shape = self.shape;
        if shape.batch >= PAR_THRESHOLD {
            self.rows()
                .enumerate()
                .with_min_len(PAR_CHUNK)
                .try_for_each_init(T::default, |t, (b, mut row)| op(b, &mut row, t))
        } else {
            let mut t = T::default();
            let (s, k) = (shape.max_states, shape.n_tokens);
            for (b, ((transitions, accepting), n_states)) in self
                .transitions
                .chunks_mut(s * k)
                .zip(self.accepting.chunks_mut(s))
                .zip(self.n_states.iter_mut())
                .enumerate()
            {
                op(
                    b,
                    &mut RowMut {
                        transitions,
                        accepting,
                        n_states,
                    },
                    &mut t,
                )?;
            }
            Ok(())
        }
    }

    /// Progresses every DFA by its token (`tokens[b] < 0` leaves row `b` unchanged), in place.
    ///
    /// Rows must be canonical; they stay canonical, since progression only prunes and renumbers.
    ///
    /// # Errors
    /// [`Error::Invalid`] for a token `>= n_tokens` or a wrong number of tokens; the batch is
    /// then unchanged.
    pub fn advance(&mut self, tokens: &[i64]) -> Result<()> {
        let k = self.shape.n_tokens;
        if tokens.len() != self.shape.batch {
            return Err(Error::invalid(
                "tokens",
                format!(
                    "expected {} tokens (one per DFA), got {}",
                    self.shape.batch,
                    tokens.len()
                ),
            ));
        }
        if let Some(b) = tokens.iter().position(|&a| a >= k as i64) {
            return Err(Error::invalid(
                "tokens",
                format!(
                    "token {} for row {b} is outside 0..{k} (negative means no token)",
                    tokens[b]
                ),
            ));
        }
        let s = self.shape.max_states;
        self.try_for_each_row(|b, row, scratch: &mut RowScratch| {
            // Each token is read once and checked at that read, so a slice that changes under
            // the call gives an error, never an index out of bounds.
            let Ok(token) = usize::try_from(tokens[b]) else {
                return Ok(()); // No token: the row is unchanged.
            };
            if token >= k {
                return Err(Error::invalid(
                    "tokens",
                    format!("token {token} for row {b} is outside 0..{k}"),
                ));
            }
            if row.transitions[token] == 0 {
                return Ok(()); // A stutter: the canonical form is unchanged.
            }
            let n = copy_checked(row, b, s, k, &mut scratch.input)?;
            let t = &scratch.input;
            let start = t[token] as usize;
            let m = minimize::renumber(n, k, start, |q, a| t[q * k + a] as usize, &mut scratch.min);
            write_quotient_from(
                row,
                m,
                s,
                k,
                Some(&scratch.input),
                &scratch.min,
                &mut scratch.out,
            );
            Ok(())
        })
    }

    /// Minimises every row into canonical form, in place (rows may be any DFA started at 0).
    ///
    /// # Errors
    /// [`Error::Invalid`] naming a row that is malformed (see [`BatchMut::validate_rows`]).
    pub fn canonicalize(&mut self) -> Result<()> {
        let (s, k) = (self.shape.max_states, self.shape.n_tokens);
        self.try_for_each_row(|b, row, scratch: &mut RowScratch| {
            let n = copy_checked(row, b, s, k, &mut scratch.input)?;
            let t = &scratch.input;
            let acc = &*row.accepting;
            let m = minimize::canonical(
                n,
                k,
                0,
                |q, a| t[q * k + a] as usize,
                |q| acc[q],
                &mut scratch.min,
            );
            write_quotient_from(
                row,
                m,
                s,
                k,
                Some(&scratch.input),
                &scratch.min,
                &mut scratch.out,
            );
            Ok(())
        })
    }

    /// Fills row `b` with a sample drawn from stream `offset + b` of `seed`.
    ///
    /// # Errors
    /// [`Error::Invalid`] if the sampler's alphabet or largest size does not fit the batch.
    pub fn sample(&mut self, sampler: &Sampler, seed: u64, offset: u64) -> Result<()> {
        let (s, k) = (self.shape.max_states, self.shape.n_tokens);
        if sampler.n_tokens() != k {
            return Err(Error::invalid(
                "n_tokens",
                format!(
                    "the sampler has {} tokens, the batch {k}",
                    sampler.n_tokens()
                ),
            ));
        }
        if sampler.max_states() > s {
            return Err(Error::invalid(
                "max_states",
                format!(
                    "the sampler draws up to {} states, the batch holds {s}",
                    sampler.max_states()
                ),
            ));
        }
        self.try_for_each_row(|b, row, scratch: &mut SampleScratch| {
            let d = sampler.sample_into(&mut rng::stream(seed, offset + b as u64), scratch);
            write_row(d, row, s, k);
            Ok(())
        })
    }

    /// Writes `dfa` in canonical form into row `b`.
    ///
    /// # Errors
    /// [`Error::Invalid`] if the alphabet differs or the canonical form has more than `S` states.
    pub fn set(&mut self, b: usize, dfa: &Dfa) -> Result<()> {
        let (s, k) = (self.shape.max_states, self.shape.n_tokens);
        check_fits(dfa, s, k)?;
        let mut row = RowMut {
            transitions: &mut self.transitions[b * s * k..(b + 1) * s * k],
            accepting: &mut self.accepting[b * s..(b + 1) * s],
            n_states: &mut self.n_states[b],
        };
        write_row(dfa, &mut row, s, k);
        Ok(())
    }
}

/// Checks every row of a batch's buffers: `1 <= n_states <= S` and every used transition stays
/// below `n_states`. Buffer lengths must match `shape`.
///
/// # Errors
/// [`Error::Invalid`] naming the first bad row.
pub fn validate_rows(shape: Shape, transitions: &[u8], n_states: &[i64]) -> Result<()> {
    let (s, k) = (shape.max_states, shape.n_tokens);
    for (b, &n) in n_states.iter().enumerate().take(shape.batch) {
        let n = checked_n(n, b, s)?;
        check_targets(&transitions[b * s * k..(b * s + n) * k], b, n, k)?;
    }
    Ok(())
}

/// Checks the whole layout of every row (the [buffer contract](self)): [`validate_rows`], every
/// accepting state a sink, and every padding state a non-accepting self-loop.
///
/// # Errors
/// [`Error::Invalid`] naming the first bad row and state.
pub fn validate_layout(
    shape: Shape,
    transitions: &[u8],
    accepting: &[bool],
    n_states: &[i64],
) -> Result<()> {
    validate_rows(shape, transitions, n_states)?;
    let (s, k) = (shape.max_states, shape.n_tokens);
    for (b, &n) in n_states.iter().enumerate().take(shape.batch) {
        let t = &transitions[b * s * k..(b + 1) * s * k];
        let acc = &accepting[b * s..(b + 1) * s];
        for q in 0..s {
            let padding = q >= n as usize;
            if padding && acc[q] {
                return Err(Error::invalid(
                    "accepting",
                    format!("row {b}: padding state {q} (n_states = {n}) is accepting"),
                ));
            }
            if !(padding || acc[q]) {
                continue;
            }
            let row = &t[q * k..(q + 1) * k];
            if let Some(a) = row.iter().position(|&x| usize::from(x) != q) {
                let what = if padding {
                    format!("padding state {q} (n_states = {n})")
                } else {
                    format!("accepting state {q}")
                };
                return Err(Error::invalid(
                    "transitions",
                    format!(
                        "row {b}: {what} goes to {} on token {a}; it must loop to itself",
                        row[a]
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// `n_states` of row `b`, checked to lie in `1..=s`.
fn checked_n(n: i64, b: usize, s: usize) -> Result<usize> {
    if n < 1 || n as usize > s {
        return Err(Error::invalid(
            "n_states",
            format!("row {b} has n_states {n}, outside 1..={s}"),
        ));
    }
    Ok(n as usize)
}

/// Checks that a canonical `dfa` fits a row of capacity `s` over `k` tokens.
///
/// # Errors
/// [`Error::Invalid`] naming the bound.
pub fn check_fits(dfa: &Dfa, s: usize, k: usize) -> Result<()> {
    if dfa.n_tokens() != k {
        return Err(Error::invalid(
            "dfas",
            format!("a DFA has {} tokens, the batch {k}", dfa.n_tokens()),
        ));
    }
    if dfa.n_states() > s {
        return Err(Error::invalid(
            "max_states",
            format!(
                "a DFA has {} states, more than max_states = {s}",
                dfa.n_states()
            ),
        ));
    }
    Ok(())
}

/// Reads row `b` of a batch back as a [`Dfa`].
///
/// # Errors
/// [`Error::Invalid`] if the row is malformed.
pub fn get(
    shape: Shape,
    transitions: &[u8],
    accepting: &[bool],
    n_states: &[i64],
    b: usize,
) -> Result<Dfa> {
    let (s, k) = (shape.max_states, shape.n_tokens);
    let n = checked_n(n_states[b], b, s)?;
    let t = transitions[b * s * k..(b * s + n) * k]
        .iter()
        .map(|&x| u32::from(x))
        .collect();
    Dfa::new(k, t, accepting[b * s..b * s + n].to_vec(), 0)
}

/// Whether the used part of a valid row (`transitions` of its `n` states over `k` tokens,
/// `accepting` of its `n` states, `n = accepting.len()`) is a canonical DFA: minimisation
/// merges no state and the breadth-first numbering is the row's own (module docs of
/// [`minimize`]), so [`Dfa::is_canonical`] holds for the row read back.
#[must_use]
pub fn row_is_canonical(
    k: usize,
    transitions: &[u8],
    accepting: &[bool],
    scratch: &mut Scratch,
) -> bool {
    let n = accepting.len();
    let next = |q: usize, a: usize| usize::from(transitions[q * k + a]);
    let m = minimize::canonical(n, k, 0, next, |q| accepting[q], scratch);
    m == n
        && scratch.rep[..n]
            .iter()
            .enumerate()
            .all(|(i, &q)| q as usize == i)
}

/// Scratch for progressing one row at a time (one per thread).
#[derive(Default, Debug, Clone)]
pub struct RowScratch {
    min: Scratch,
    /// A checked private copy of a caller's row (see [`copy_checked`]).
    input: Vec<u8>,
    out: Quotient,
}

/// The rewritten row, built before it is copied back.
#[derive(Default, Debug, Clone)]
struct Quotient {
    table: Vec<u8>,
    accepting: Vec<bool>,
}

/// Copies the used part of a caller's row into `copy` and checks it there.
///
/// The caller's buffers may be written by another thread while we work without the GIL, so
/// everything read as an index comes from this private, checked copy: a racing writer can make
/// the call fail or leave a row from either version, never index out of bounds.
fn copy_checked(
    row: &RowMut<'_>,
    b: usize,
    s: usize,
    k: usize,
    copy: &mut Vec<u8>,
) -> Result<usize> {
    let n = checked_n(*row.n_states, b, s)?;
    copy.clear();
    copy.extend_from_slice(&row.transitions[..n * k]);
    check_targets(copy, b, n, k)?;
    Ok(n)
}

/// Checks that every transition of a row's `n` used states stays below `n`.
fn check_targets(used: &[u8], b: usize, n: usize, k: usize) -> Result<()> {
    match used.iter().position(|&t| usize::from(t) >= n) {
        None => Ok(()),
        Some(i) => Err(Error::invalid(
            "transitions",
            format!(
                "row {b}: state {} on token {} goes to {}, outside 0..{n}",
                i / k,
                i % k,
                used[i]
            ),
        )),
    }
}

fn advance_row(row: &mut RowMut<'_>, token: usize, s: usize, k: usize, scratch: &mut RowScratch) {
    let start = row.transitions[token] as usize;
    if start == 0 {
        return; // A stutter: the canonical form is unchanged.
    }
    let n = *row.n_states as usize;
    let t = &*row.transitions;
    let m = minimize::renumber(n, k, start, |q, a| t[q * k + a] as usize, &mut scratch.min);
    write_quotient_from(row, m, s, k, None, &scratch.min, &mut scratch.out);
}

/// Rewrites a row from `min` (`rep`, `map`) into `m` states plus padding; the old table is read
/// from `input` when given (a checked copy), else from the row itself.
fn write_quotient_from(
    row: &mut RowMut<'_>,
    m: usize,
    s: usize,
    k: usize,
    input: Option<&[u8]>,
    min: &Scratch,
    out: &mut Quotient,
) {
    out.table.clear();
    out.accepting.clear();
    {
        let t = input.unwrap_or(&*row.transitions);
        for &rep in &min.rep[..m] {
            let rep = rep as usize;
            out.accepting.push(row.accepting[rep]);
            for a in 0..k {
                out.table.push(min.map[t[rep * k + a] as usize] as u8);
            }
        }
    }
    row.transitions[..m * k].copy_from_slice(&out.table);
    row.accepting[..m].copy_from_slice(&out.accepting);
    pad(row, m, s, k);
}

fn pad(row: &mut RowMut<'_>, m: usize, s: usize, k: usize) {
    for q in m..s {
        row.transitions[q * k..(q + 1) * k].fill(q as u8);
    }
    row.accepting[m..].fill(false);
    *row.n_states = m as i64;
}

fn write_row(dfa: &Dfa, row: &mut RowMut<'_>, s: usize, k: usize) {
    for (dst, &src) in row.transitions.iter_mut().zip(dfa.transitions()) {
        *dst = src as u8;
    }
    row.accepting[..dfa.n_states()].copy_from_slice(dfa.accepting());
    pad(row, dfa.n_states(), s, k);
}

/// An owned padded batch: the task storage of the environments.
///
/// Environments keep their current tasks here, progress one row per label, and copy rows into
/// their observation buffers.
#[derive(Clone, Debug)]
pub struct DfaBatch {
    shape: Shape,
    transitions: Vec<u8>,
    accepting: Vec<bool>,
    n_states: Vec<i64>,
}

impl DfaBatch {
    /// `batch` one-state rejecting DFAs.
    ///
    /// # Errors
    /// [`Error::Invalid`] if the shape's capacity is out of bounds.
    pub fn new(shape: Shape) -> Result<Self> {
        shape.validate()?;
        let mut b = Self {
            shape,
            transitions: vec![0; shape.batch * shape.row()],
            accepting: vec![false; shape.batch * shape.max_states],
            n_states: vec![1; shape.batch],
        };
        for i in 0..shape.batch {
            b.set_trivial(i, false);
        }
        Ok(b)
    }

    /// Its shape.
    #[must_use]
    pub fn shape(&self) -> Shape {
        self.shape
    }

    fn row(&mut self, b: usize) -> RowMut<'_> {
        let (s, k) = (self.shape.max_states, self.shape.n_tokens);
        RowMut {
            transitions: &mut self.transitions[b * s * k..(b + 1) * s * k],
            accepting: &mut self.accepting[b * s..(b + 1) * s],
            n_states: &mut self.n_states[b],
        }
    }

    /// Row `b` becomes A⊤ (`accepting`) or A⊥.
    pub fn set_trivial(&mut self, b: usize, accepting: bool) {
        let (s, k) = (self.shape.max_states, self.shape.n_tokens);
        let mut row = self.row(b);
        pad(&mut row, 0, s, k);
        row.accepting[0] = accepting;
        *row.n_states = 1;
    }

    /// Row `b` becomes `dfa`, which must be canonical and fit ([`check_fits`]).
    pub fn set_canonical(&mut self, b: usize, dfa: &Dfa) {
        debug_assert!(check_fits(dfa, self.shape.max_states, self.shape.n_tokens).is_ok());
        let (s, k) = (self.shape.max_states, self.shape.n_tokens);
        write_row(dfa, &mut self.row(b), s, k);
    }

    /// Whether row `b` holds exactly the canonical DFA `dfa` (for canonical DFAs: whether the
    /// two are bisimilar).
    #[must_use]
    pub fn row_is(&self, b: usize, dfa: &Dfa) -> bool {
        let (s, k) = (self.shape.max_states, self.shape.n_tokens);
        let n = dfa.n_states();
        dfa.n_tokens() == k
            && self.n_states[b] == n as i64
            && self.accepting[b * s..b * s + n] == *dfa.accepting()
            && self.transitions[b * s * k..(b * s + n) * k]
                .iter()
                .zip(dfa.transitions())
                .all(|(&x, &y)| u32::from(x) == y)
    }

    /// Progresses row `b` by `token` (canonical in, canonical out); returns whether it changed.
    ///
    /// # Panics
    /// If `token >= n_tokens`.
    pub fn advance_row(&mut self, b: usize, token: usize, scratch: &mut RowScratch) -> bool {
        let (s, k) = (self.shape.max_states, self.shape.n_tokens);
        let mut row = self.row(b);
        let changed = row.transitions[token] != 0;
        advance_row(&mut row, token, s, k, scratch);
        changed
    }

    /// The reward of row `b` ([`row_reward`]).
    #[must_use]
    pub fn reward(&self, b: usize, binary: bool) -> i32 {
        row_reward(
            self.n_states[b],
            self.accepting[b * self.shape.max_states],
            binary,
        )
    }

    /// The number of states of row `b`.
    #[must_use]
    pub fn n_states(&self, b: usize) -> i64 {
        self.n_states[b]
    }

    /// Copies row `b` into observation slices of one row's size.
    pub fn copy_row(
        &self,
        b: usize,
        transitions: &mut [u8],
        accepting: &mut [bool],
        n_states: &mut i64,
    ) {
        let (s, k) = (self.shape.max_states, self.shape.n_tokens);
        transitions.copy_from_slice(&self.transitions[b * s * k..(b + 1) * s * k]);
        accepting.copy_from_slice(&self.accepting[b * s..(b + 1) * s]);
        *n_states = self.n_states[b];
    }

    /// The whole batch as `(transitions [B*S*K], accepting [B*S], n_states [B])`, for copying
    /// several consecutive rows at once.
    #[must_use]
    pub fn buffers(&self) -> (&[u8], &[bool], &[i64]) {
        (&self.transitions, &self.accepting, &self.n_states)
    }

    /// Copies whole rows, starting at row `first`, from caller buffers of whole rows that
    /// hold a valid layout ([`validate_layout`]; the caller checked them).
    pub(crate) fn copy_rows_from(
        &mut self,
        first: usize,
        transitions: &[u8],
        accepting: &[bool],
        n_states: &[i64],
    ) {
        let (s, k) = (self.shape.max_states, self.shape.n_tokens);
        let rows = n_states.len();
        self.transitions[first * s * k..(first + rows) * s * k].copy_from_slice(transitions);
        self.accepting[first * s..(first + rows) * s].copy_from_slice(accepting);
        self.n_states[first..first + rows].copy_from_slice(n_states);
    }

    /// Row `b` as a [`Dfa`].
    #[must_use]
    pub fn get(&self, b: usize) -> Dfa {
        get(
            self.shape,
            &self.transitions,
            &self.accepting,
            &self.n_states,
            b,
        )
        .expect("rows of a DfaBatch are valid")
    }

    /// Whether row `b` holds the same DFA as row `b2` of `other` (same shape).
    #[must_use]
    pub fn rows_equal(&self, b: usize, other: &DfaBatch, b2: usize) -> bool {
        let (s, k) = (self.shape.max_states, self.shape.n_tokens);
        let n = self.n_states[b] as usize;
        n == other.n_states[b2] as usize
            && self.accepting[b * s..b * s + n] == other.accepting[b2 * s..b2 * s + n]
            && self.transitions[b * s * k..(b * s + n) * k]
                == other.transitions[b2 * s * k..(b2 * s + n) * k]
    }

    /// Row `b` into `out`, reusing its buffers ([`DfaBatch::get`] without allocating).
    pub fn get_into(&self, b: usize, out: &mut Dfa) {
        let (s, k) = (self.shape.max_states, self.shape.n_tokens);
        let n = self.n_states[b] as usize;
        let (t, a) = out.reset(k, n);
        for (o, &x) in t
            .iter_mut()
            .zip(&self.transitions[b * s * k..(b * s + n) * k])
        {
            *o = u32::from(x);
        }
        a.copy_from_slice(&self.accepting[b * s..b * s + n]);
    }
}

/// The ternary reward of a canonical row of `n` states whose state 0 accepts or not.
#[inline]
#[must_use]
pub fn row_reward(n_states: i64, start_accepting: bool, binary: bool) -> i32 {
    match (n_states, start_accepting) {
        (1, true) => 1,
        (1, false) if !binary => -1,
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dfa::sampler::{Generator, Kind};

    #[test]
    fn batch_advance_matches_dfa_advance() {
        let g = Sampler::Generated(Generator::new(Kind::Rad, 10));
        let shape = Shape {
            batch: 64,
            max_states: 10,
            n_tokens: 10,
        };
        let (mut t, mut acc, mut n) = (vec![0u8; 6400], vec![false; 640], vec![0i64; 64]);
        let mut batch = BatchMut::new(shape, &mut t, &mut acc, &mut n).unwrap();
        batch.sample(&g, 11, 0).unwrap();
        batch.validate_rows().unwrap();
        let before: Vec<Dfa> = (0..64)
            .map(|b| get(shape, batch.transitions, batch.accepting, batch.n_states, b).unwrap())
            .collect();
        let tokens: Vec<i64> = (0..64).map(|b| (b % 11) as i64 - 1).collect();
        batch.advance(&tokens).unwrap();
        for b in 0..64 {
            let want = if tokens[b] < 0 {
                before[b].clone()
            } else {
                before[b].advance(&[tokens[b]]).unwrap()
            };
            let got = get(shape, batch.transitions, batch.accepting, batch.n_states, b).unwrap();
            assert_eq!(got, want, "row {b}");
        }
        assert!(batch.advance(&vec![10; 64]).is_err());
    }

    #[test]
    fn bad_rows_are_errors_not_panics() {
        // Rows are re-checked on a private copy, so rows that skipped `validate_rows` (or changed
        // after it) give an error.
        let shape = Shape {
            batch: 2,
            max_states: 3,
            n_tokens: 2,
        };
        let mut t = vec![1u8, 0, 1, 1, 2, 2, 1, 0, 255, 1, 2, 2];
        let (mut acc, mut n) = (vec![false, true, false, false, true, false], vec![2i64, 2]);
        let mut batch = BatchMut::new(shape, &mut t, &mut acc, &mut n).unwrap();
        assert!(matches!(
            batch.canonicalize(),
            Err(Error::Invalid {
                arg: "transitions",
                ..
            })
        ));
        assert!(batch.advance(&[-1, 0]).is_err());
        batch.n_states[1] = 7;
        assert!(matches!(
            batch.advance(&[-1, 0]),
            Err(Error::Invalid {
                arg: "n_states",
                ..
            })
        ));
    }
}
