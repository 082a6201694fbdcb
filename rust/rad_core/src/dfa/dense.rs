//! [`Dfa`]: a total DFA stored as a dense transition table.

use super::minimize::{self, Algorithm, Interrupt, Scratch};
use crate::error::{Error, Result};

/// The largest number of tokens a DFA may have.
pub const MAX_TOKENS: usize = 1 << 12;
/// The largest number of states a DFA may have.
pub const MAX_STATES: usize = 1 << 24;

/// A total deterministic finite automaton over the tokens `0..n_tokens`.
///
/// States are `0..n_states`; `transitions[s * n_tokens + a]` is the state reached from `s` on
/// token `a`. A `Dfa` is any total DFA; the paper's tasks additionally have accepting states that
/// are sinks ([`Dfa::accepting_are_sinks`]), which the samplers guarantee and the Python
/// constructor checks.
///
/// Equality (`==`, `Hash`) is structural. Two DFAs are bisimilar iff their [`Dfa::minimize`]d
/// forms are structurally equal, because minimisation renumbers states canonically.
#[derive(Debug, PartialEq, Eq, Hash)]
pub struct Dfa {
    n_tokens: usize,
    start: u32,
    transitions: Vec<u32>,
    accepting: Vec<bool>,
}

// By hand for `clone_from`, which reuses the buffers (the derived one allocates new ones):
// samplers and task layers copy DFAs into scratch space on every draw.
impl Clone for Dfa {
    fn clone(&self) -> Self {
        Self {
            n_tokens: self.n_tokens,
            start: self.start,
            transitions: self.transitions.clone(),
            accepting: self.accepting.clone(),
        }
    }

    fn clone_from(&mut self, source: &Self) {
        self.n_tokens = source.n_tokens;
        self.start = source.start;
        self.transitions.clone_from(&source.transitions);
        self.accepting.clone_from(&source.accepting);
    }
}

impl Dfa {
    /// Builds a DFA from a flat row-major table of `accepting.len() * n_tokens` entries.
    ///
    /// # Errors
    /// [`Error::Invalid`] when `n_tokens` is 0, the table does not have `n_states * n_tokens`
    /// entries, there are no states, a target is not a state, or `start` is not a state.
    pub fn new(
        n_tokens: usize,
        transitions: Vec<u32>,
        accepting: Vec<bool>,
        start: usize,
    ) -> Result<Self> {
        let n_states = accepting.len();
        if n_tokens == 0 || n_tokens > MAX_TOKENS {
            return Err(Error::invalid(
                "transitions",
                format!("the alphabet needs 1..={MAX_TOKENS} tokens, got {n_tokens}"),
            ));
        }
        if n_states == 0 || n_states > MAX_STATES {
            return Err(Error::invalid(
                "transitions",
                format!("a DFA needs 1..={MAX_STATES} states, got {n_states}"),
            ));
        }
        if transitions.len() != n_states * n_tokens {
            return Err(Error::invalid(
                "transitions",
                format!(
                    "expected {n_states} x {n_tokens} = {} entries, got {}",
                    n_states * n_tokens,
                    transitions.len()
                ),
            ));
        }
        if let Some((i, &t)) = transitions
            .iter()
            .enumerate()
            .find(|(_, &t)| t as usize >= n_states)
        {
            return Err(Error::invalid(
                "transitions",
                format!(
                    "state {} on token {} goes to {t}, outside 0..{n_states}",
                    i / n_tokens,
                    i % n_tokens
                ),
            ));
        }
        if start >= n_states {
            return Err(Error::invalid(
                "start",
                format!("{start} is outside 0..{n_states}"),
            ));
        }
        Ok(Self {
            n_tokens,
            start: start as u32,
            transitions,
            accepting,
        })
    }

    /// Builds a DFA from a caller's raw table, as `DFA(...)` and `DFA.from_dict` receive it:
    /// `transitions` row-major `[n_states * n_tokens]` of any integers, `accepting` one flag
    /// per state, `start` any integer. With `sink_accepting` the accepting states are made
    /// sinks; otherwise, with `require_sinks`, they must already be.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the argument for an empty table or alphabet, a mask of the
    /// wrong length, a target or start outside `0..n_states`, or a size over [`MAX_STATES`] /
    /// [`MAX_TOKENS`]; [`Error::AcceptingNotSink`] when sinks are required and missing;
    /// [`Error::OutOfMemory`] if the table cannot be copied.
    pub fn from_table(
        n_tokens: usize,
        transitions: &[i64],
        accepting: Vec<bool>,
        start: i64,
        sink_accepting: bool,
        require_sinks: bool,
    ) -> Result<Self> {
        let n = accepting.len();
        if n == 0 || transitions.is_empty() && n_tokens > 0 {
            return Err(Error::invalid(
                "transitions",
                "a DFA needs at least one state",
            ));
        }
        if n_tokens == 0 {
            return Err(Error::invalid(
                "transitions",
                "the alphabet is empty (n_tokens = 0)",
            ));
        }
        if transitions.len() / n_tokens != n || transitions.len() % n_tokens != 0 {
            return Err(Error::invalid(
                "accepting",
                format!(
                    "expected a mask of n_states = {} booleans, got {n}",
                    transitions.len() / n_tokens
                ),
            ));
        }
        if let Some((i, v)) = transitions
            .iter()
            .enumerate()
            .find(|(_, &v)| v < 0 || v as u64 >= n as u64)
        {
            return Err(Error::invalid(
                "transitions",
                format!(
                    "state {} on token {} goes to {v}, outside 0..{n}",
                    i / n_tokens,
                    i % n_tokens
                ),
            ));
        }
        if start < 0 || start as u64 >= n as u64 {
            return Err(Error::invalid(
                "start",
                format!("{start} is outside 0..{n}"),
            ));
        }
        let mut t: Vec<u32> = Vec::new();
        crate::mem::reserve(&mut t, transitions.len(), "transitions")?;
        // Every target is in 0..n; `Dfa::new` bounds n by MAX_STATES < 2^32.
        t.extend(transitions.iter().map(|&v| v as u32));
        let mut dfa = Dfa::new(n_tokens, t, accepting, start as usize)?;
        if sink_accepting {
            dfa.make_accepting_sinks();
        } else if require_sinks {
            dfa.check_sinks()?;
        }
        Ok(dfa)
    }

    /// Builds a DFA from parts already known to be valid (ops inside the crate).
    pub(crate) fn from_parts(
        n_tokens: usize,
        transitions: Vec<u32>,
        accepting: Vec<bool>,
        start: u32,
    ) -> Self {
        debug_assert_eq!(transitions.len(), accepting.len() * n_tokens);
        debug_assert!((start as usize) < accepting.len());
        Self {
            n_tokens,
            start,
            transitions,
            accepting,
        }
    }

    /// Makes this an `n_states` × `n_tokens` DFA starting at 0 with an all-zero table and no
    /// accepting state, reusing the buffers, and hands them out to be filled (samplers).
    pub(crate) fn reset(&mut self, n_tokens: usize, n_states: usize) -> (&mut [u32], &mut [bool]) {
        self.n_tokens = n_tokens;
        self.start = 0;
        self.transitions.clear();
        self.transitions.resize(n_states * n_tokens, 0);
        self.accepting.clear();
        self.accepting.resize(n_states, false);
        (&mut self.transitions, &mut self.accepting)
    }

    /// An empty DFA to be filled by the `*_into` functions, which reuse its buffers.
    #[must_use]
    pub fn placeholder(n_tokens: usize) -> Self {
        Self {
            n_tokens,
            start: 0,
            transitions: vec![0; n_tokens],
            accepting: vec![false],
        }
    }

    /// The one-state DFA that accepts everything (`accepting = true`, A⊤) or nothing (A⊥).
    #[must_use]
    pub fn trivial(n_tokens: usize, accepting: bool) -> Self {
        Self {
            n_tokens,
            start: 0,
            transitions: vec![0; n_tokens],
            accepting: vec![accepting],
        }
    }

    /// Number of states, reachable or not.
    #[must_use]
    pub fn n_states(&self) -> usize {
        self.accepting.len()
    }

    /// Size of the alphabet.
    #[must_use]
    pub fn n_tokens(&self) -> usize {
        self.n_tokens
    }

    /// The initial state.
    #[must_use]
    pub fn start(&self) -> usize {
        self.start as usize
    }

    /// The row-major table `[n_states * n_tokens]`.
    #[must_use]
    pub fn transitions(&self) -> &[u32] {
        &self.transitions
    }

    /// `accepting[s]` tells whether state `s` is accepting.
    #[must_use]
    pub fn accepting(&self) -> &[bool] {
        &self.accepting
    }

    /// The state reached from `state` on `token`.
    ///
    /// # Panics
    /// If `state` or `token` is out of range.
    #[inline]
    #[must_use]
    pub fn next_state(&self, state: usize, token: usize) -> usize {
        self.transitions[state * self.n_tokens + token] as usize
    }

    /// Whether every transition of `state` loops back to it.
    #[must_use]
    pub fn is_sink(&self, state: usize) -> bool {
        let row = &self.transitions[state * self.n_tokens..(state + 1) * self.n_tokens];
        row.iter().all(|&t| t as usize == state)
    }

    /// Whether every accepting state is a sink (the paper's assumption on task DFAs).
    #[must_use]
    pub fn accepting_are_sinks(&self) -> bool {
        self.check_sinks().is_ok()
    }

    /// Why not every accepting state is a sink ("state 0 is accepting but token 1 leads to
    /// state 2", the first such transition), or `None` if every one is.
    #[must_use]
    pub fn sink_violation(&self) -> Option<String> {
        match self.check_sinks() {
            Err(Error::AcceptingNotSink {
                state,
                token,
                target,
            }) => Some(format!(
                "state {state} is accepting but token {token} leads to state {target}"
            )),
            _ => None,
        }
    }

    /// Checks that every accepting state is a sink.
    ///
    /// # Errors
    /// [`Error::AcceptingNotSink`] naming the first accepting state with a leaving transition.
    pub fn check_sinks(&self) -> Result<()> {
        for (s, _) in self.accepting.iter().enumerate().filter(|(_, &a)| a) {
            for a in 0..self.n_tokens {
                let t = self.next_state(s, a);
                if t != s {
                    return Err(Error::AcceptingNotSink {
                        state: s,
                        token: a,
                        target: t,
                    });
                }
            }
        }
        Ok(())
    }

    /// Makes every accepting state a sink, in place (dfax's `sink_accepts`).
    pub fn make_accepting_sinks(&mut self) {
        let k = self.n_tokens;
        for (s, _) in self.accepting.iter().enumerate().filter(|(_, &a)| a) {
            self.transitions[s * k..(s + 1) * k].fill(s as u32);
        }
    }

    /// Checks that every token of `word` is in the alphabet.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the position of the first bad token.
    pub fn check_word(&self, word: &[i64]) -> Result<()> {
        check_word(self.n_tokens, word)
    }

    /// The state reached from the start by `word` (tokens must be in range).
    #[must_use]
    pub fn run(&self, word: &[i64]) -> usize {
        word.iter()
            .fold(self.start(), |s, &a| self.next_state(s, a as usize))
    }

    /// Whether the DFA accepts `word`.
    ///
    /// # Errors
    /// [`Error::Invalid`] if a token is outside the alphabet.
    pub fn accepts(&self, word: &[i64]) -> Result<bool> {
        self.check_word(word)?;
        Ok(self.accepting[self.run(word)])
    }

    /// `reach[s]` tells whether `s` is reachable from the start.
    #[must_use]
    pub fn reachable(&self) -> Vec<bool> {
        let mut seen = vec![false; self.n_states()];
        let mut stack = vec![self.start()];
        seen[self.start()] = true;
        while let Some(s) = stack.pop() {
            for a in 0..self.n_tokens {
                let t = self.next_state(s, a);
                if !seen[t] {
                    seen[t] = true;
                    stack.push(t);
                }
            }
        }
        seen
    }

    /// Whether the language is everything (the DFA is bisimilar to A⊤).
    #[must_use]
    pub fn is_accepting(&self) -> bool {
        self.reachable()
            .iter()
            .zip(&self.accepting)
            .all(|(&r, &acc)| !r || acc)
    }

    /// Whether the language is empty (the DFA is bisimilar to A⊥).
    #[must_use]
    pub fn is_rejecting(&self) -> bool {
        self.reachable()
            .iter()
            .zip(&self.accepting)
            .all(|(&r, &acc)| !r || !acc)
    }

    /// The paper's task reward: +1 for A⊤, −1 for A⊥ (0 with `binary`), 0 otherwise.
    ///
    /// It depends on the language only, so it is the same for every bisimilar DFA. (dfax reads
    /// the start row instead, which agrees on minimised DFAs only.)
    #[must_use]
    pub fn reward(&self, binary: bool) -> i32 {
        if self.is_accepting() {
            1
        } else if !binary && self.is_rejecting() {
            -1
        } else {
            0
        }
    }

    /// The canonical minimal DFA: minimal, states numbered by breadth-first search from the start
    /// visiting tokens in order. Bisimilar DFAs have identical canonical forms.
    #[must_use]
    pub fn minimize(&self) -> Dfa {
        let mut out = Dfa::placeholder(self.n_tokens);
        self.minimize_into(self.start(), &mut Scratch::default(), &mut out);
        out
    }

    /// [`Dfa::minimize`] that asks `interrupt` every so often whether to stop (long DFAs).
    ///
    /// # Errors
    /// [`Error::Interrupted`] when `interrupt` returns `true`.
    pub fn minimize_with(&self, interrupt: Interrupt<'_>) -> Result<Dfa> {
        self.minimize_by(Algorithm::Auto, interrupt)
    }

    /// [`Dfa::minimize_with`] by a chosen refinement (tests and benchmarks compare them).
    ///
    /// # Errors
    /// [`Error::Interrupted`] when `interrupt` returns `true`.
    pub fn minimize_by(&self, algorithm: Algorithm, interrupt: Interrupt<'_>) -> Result<Dfa> {
        let k = self.n_tokens;
        let mut scratch = Scratch::default();
        let m = minimize::canonical_by(
            algorithm,
            self.n_states(),
            k,
            self.start(),
            |s, a| self.transitions[s * k + a] as usize,
            |s| self.accepting[s],
            &mut scratch,
            interrupt,
        )?;
        let mut out = Dfa::placeholder(k);
        self.write_quotient(m, &scratch, &mut out);
        Ok(out)
    }

    /// [`Dfa::minimize`] of this DFA started at `start`, written into `out` (its buffers reused).
    pub fn minimize_into(&self, start: usize, scratch: &mut Scratch, out: &mut Dfa) {
        let k = self.n_tokens;
        let m = minimize::canonical(
            self.n_states(),
            k,
            start,
            |s, a| self.transitions[s * k + a] as usize,
            |s| self.accepting[s],
            scratch,
        );
        self.write_quotient(m, scratch, out);
    }

    /// Prunes the states unreachable from `start` and renumbers the rest canonically, without
    /// merging states: the progression of a *minimal* DFA is minimal, so this is all it needs.
    pub fn renumber_into(&self, start: usize, scratch: &mut Scratch, out: &mut Dfa) {
        let k = self.n_tokens;
        let m = minimize::renumber(
            self.n_states(),
            k,
            start,
            |s, a| self.transitions[s * k + a] as usize,
            scratch,
        );
        self.write_quotient(m, scratch, out);
    }

    fn write_quotient(&self, m: usize, scratch: &Scratch, out: &mut Dfa) {
        let k = self.n_tokens;
        out.n_tokens = k;
        out.start = 0;
        out.transitions.resize(m * k, 0);
        out.accepting.resize(m, false);
        for (j, &rep) in scratch.rep[..m].iter().enumerate() {
            let rep = rep as usize;
            out.accepting[j] = self.accepting[rep];
            let src = &self.transitions[rep * k..(rep + 1) * k];
            for (dst, &t) in out.transitions[j * k..(j + 1) * k].iter_mut().zip(src) {
                *dst = scratch.map[t as usize];
            }
        }
    }

    /// The progression A/w in canonical form (minimises this DFA started at the reached state).
    ///
    /// # Errors
    /// [`Error::Invalid`] if a token is outside the alphabet.
    pub fn advance(&self, word: &[i64]) -> Result<Dfa> {
        self.check_word(word)?;
        let mut out = Dfa::placeholder(self.n_tokens);
        self.minimize_into(self.run(word), &mut Scratch::default(), &mut out);
        Ok(out)
    }

    /// The progression of a DFA already in canonical form: prune and renumber only.
    ///
    /// The result is canonical only if `self` is (then it equals [`Dfa::advance`]).
    ///
    /// # Errors
    /// [`Error::Invalid`] if a token is outside the alphabet.
    pub fn advance_canonical(&self, word: &[i64]) -> Result<Dfa> {
        self.check_word(word)?;
        let mut out = Dfa::placeholder(self.n_tokens);
        self.renumber_into(self.run(word), &mut Scratch::default(), &mut out);
        Ok(out)
    }

    /// Whether this DFA is already its own canonical minimal form.
    #[must_use]
    pub fn is_canonical(&self) -> bool {
        *self == self.minimize()
    }

    /// Redirects the transition of `state` on `token` to `target`, in place.
    ///
    /// # Panics
    /// If an argument is out of range.
    pub fn set_transition(&mut self, state: usize, token: usize, target: usize) {
        assert!(target < self.n_states());
        self.transitions[state * self.n_tokens + token] = target as u32;
    }
}

/// Checks that every token of `word` is in `0..n_tokens`.
///
/// # Errors
/// [`Error::Invalid`] naming the position of the first bad token.
pub(crate) fn check_word(n_tokens: usize, word: &[i64]) -> Result<()> {
    match word.iter().position(|&a| a < 0 || a as usize >= n_tokens) {
        None => Ok(()),
        Some(i) => Err(Error::invalid(
            "word",
            format!("token {} at position {i} is outside 0..{n_tokens}", word[i]),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chain() -> Dfa {
        // 0 --a--> 1 --b--> 2 (accepting); other tokens stay.
        Dfa::new(2, vec![1, 0, 1, 2, 2, 2], vec![false, false, true], 0).unwrap()
    }

    #[test]
    fn new_rejects_bad_shapes() {
        assert!(Dfa::new(0, vec![], vec![false], 0).is_err());
        assert!(Dfa::new(2, vec![0], vec![false], 0).is_err());
        assert!(Dfa::new(1, vec![1], vec![false], 0).is_err());
        assert!(Dfa::new(1, vec![0], vec![false], 1).is_err());
        assert!(Dfa::new(1, vec![], vec![], 0).is_err());
    }

    #[test]
    fn check_sinks_names_the_state() {
        let d = Dfa::new(2, vec![1, 0, 0, 1], vec![false, true], 0).unwrap();
        assert_eq!(
            d.check_sinks(),
            Err(Error::AcceptingNotSink {
                state: 1,
                token: 0,
                target: 0
            })
        );
        let mut d = d;
        d.make_accepting_sinks();
        assert!(d.accepting_are_sinks());
    }

    #[test]
    fn accepts_and_reward() {
        let d = chain();
        assert!(d.accepts(&[0, 1]).unwrap());
        assert!(!d.accepts(&[1, 0]).unwrap());
        assert!(d.accepts(&[2]).is_err());
        assert_eq!(d.reward(false), 0);
        assert_eq!(d.advance(&[0, 1]).unwrap().reward(false), 1);
        assert_eq!(Dfa::trivial(2, false).reward(false), -1);
        assert_eq!(Dfa::trivial(2, false).reward(true), 0);
    }

    #[test]
    fn reward_ignores_unreachable_states() {
        // State 1 accepts but cannot be reached: the language is empty.
        let d = Dfa::new(1, vec![0, 1], vec![false, true], 0).unwrap();
        assert!(d.is_rejecting());
        assert_eq!(d.reward(false), -1);
    }
}
