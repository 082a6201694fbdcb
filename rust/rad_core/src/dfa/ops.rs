//! Operations on pairs of DFAs: Boolean products, bisimilarity, and shortest words.

use std::collections::HashMap;
use std::collections::VecDeque;

use super::minimize::{self, Interrupt};
use super::Dfa;
use crate::error::{Error, Result};

/// Long loops ask their interrupt callback every this many product states.
const INTERRUPT_EVERY: usize = 1 << 12;
use crate::mem;

/// The default bound on the number of states a product may reach.
pub const DEFAULT_MAX_PRODUCT_STATES: usize = 1 << 16;

/// How a product combines the acceptance of its two sides.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoolOp {
    /// Both accept (`&`).
    And,
    /// Either accepts (`|`).
    Or,
    /// Exactly one accepts (`^`).
    Xor,
    /// The left accepts and the right does not (`-`).
    Minus,
}

impl BoolOp {
    fn apply(self, l: bool, r: bool) -> bool {
        match self {
            BoolOp::And => l && r,
            BoolOp::Or => l || r,
            BoolOp::Xor => l ^ r,
            BoolOp::Minus => l && !r,
        }
    }
}

fn same_alphabet(l: &Dfa, r: &Dfa) -> Result<()> {
    if l.n_tokens() == r.n_tokens() {
        Ok(())
    } else {
        Err(Error::AlphabetMismatch {
            left: l.n_tokens(),
            right: r.n_tokens(),
        })
    }
}

/// Pair-state ids: a dense table when the full product is small, a hash map otherwise.
enum PairIds {
    Dense(Vec<u32>, usize),
    Sparse(HashMap<(u32, u32), u32>),
}

impl PairIds {
    fn new(n1: usize, n2: usize) -> Self {
        match n1.checked_mul(n2) {
            Some(n) if n <= 1 << 20 => PairIds::Dense(vec![u32::MAX; n], n2),
            _ => PairIds::Sparse(HashMap::new()),
        }
    }

    /// The id of `(p, q)`, or `None` after giving it id `fresh`.
    fn get_or_insert(&mut self, p: usize, q: usize, fresh: u32) -> Option<u32> {
        match self {
            PairIds::Dense(v, n2) => {
                let slot = &mut v[p * *n2 + q];
                if *slot == u32::MAX {
                    *slot = fresh;
                    None
                } else {
                    Some(*slot)
                }
            }
            PairIds::Sparse(m) => match m.entry((p as u32, q as u32)) {
                std::collections::hash_map::Entry::Occupied(e) => Some(*e.get()),
                std::collections::hash_map::Entry::Vacant(e) => {
                    e.insert(fresh);
                    None
                }
            },
        }
    }
}

/// The reachable part of the product of `l` and `r`, accepting by `op`, in canonical form.
///
/// At most `max_states` product states are explored, and never more than
/// [`MAX_STATES`](super::MAX_STATES) (a larger product could not be a [`Dfa`]).
///
/// # Errors
/// [`Error::AlphabetMismatch`] for different alphabets; [`Error::TooLarge`] when more than
/// `max_states` product states are reachable; [`Error::OutOfMemory`] when the table being
/// built cannot grow.
pub fn product(l: &Dfa, r: &Dfa, op: BoolOp, max_states: usize) -> Result<Dfa> {
    product_with(l, r, op, max_states, &mut minimize::never())
}

/// [`product`] that asks `interrupt` every so often whether to stop (large products).
///
/// # Errors
/// As [`product`], and [`Error::Interrupted`] when `interrupt` returns `true`.
pub fn product_with(
    l: &Dfa,
    r: &Dfa,
    op: BoolOp,
    max_states: usize,
    interrupt: Interrupt<'_>,
) -> Result<Dfa> {
    same_alphabet(l, r)?;
    let bound = max_states.min(super::MAX_STATES);
    let k = l.n_tokens();
    let mut ids = PairIds::new(l.n_states(), r.n_states());
    let mut pairs: Vec<(u32, u32)> = vec![(l.start() as u32, r.start() as u32)];
    ids.get_or_insert(l.start(), r.start(), 0);
    let mut transitions = Vec::new();
    let mut head = 0;
    while head < pairs.len() {
        let (p, q) = pairs[head];
        head += 1;
        if head % INTERRUPT_EVERY == 0 && interrupt() {
            return Err(Error::Interrupted);
        }
        mem::reserve(&mut transitions, k, "max_states")?;
        for a in 0..k {
            let (p2, q2) = (l.next_state(p as usize, a), r.next_state(q as usize, a));
            let fresh = pairs.len() as u32;
            let id = match ids.get_or_insert(p2, q2, fresh) {
                Some(id) => id,
                None => {
                    if pairs.len() >= bound {
                        return Err(Error::TooLarge { bound });
                    }
                    mem::reserve(&mut pairs, 1, "max_states")?;
                    pairs.push((p2 as u32, q2 as u32));
                    fresh
                }
            };
            transitions.push(id);
        }
    }
    let accepting = pairs
        .iter()
        .map(|&(p, q)| op.apply(l.accepting()[p as usize], r.accepting()[q as usize]))
        .collect();
    Dfa::from_parts(k, transitions, accepting, 0).minimize_with(interrupt)
}

/// The complement (`~`): same table, acceptance flipped, in canonical form.
#[must_use]
pub fn complement(d: &Dfa) -> Dfa {
    complement_with(d, &mut minimize::never()).expect("never() does not interrupt")
}

/// [`complement`] that asks `interrupt` every so often whether to stop.
///
/// # Errors
/// [`Error::Interrupted`] when `interrupt` returns `true`.
pub fn complement_with(d: &Dfa, interrupt: Interrupt<'_>) -> Result<Dfa> {
    let accepting = d.accepting().iter().map(|&a| !a).collect();
    Dfa::from_parts(
        d.n_tokens(),
        d.transitions().to_vec(),
        accepting,
        d.start() as u32,
    )
    .minimize_with(interrupt)
}

fn find(parent: &mut [u32], mut x: usize) -> usize {
    while parent[x] as usize != x {
        let up = parent[parent[x] as usize];
        parent[x] = up;
        x = up as usize;
    }
    x
}

/// Whether `l` and `r` are bisimilar (accept the same language), by Hopcroft and Karp's
/// union–find algorithm: `O((n₁ + n₂) k α)` and no product is built.
///
/// DFAs over different alphabets are never bisimilar.
#[must_use]
pub fn is_bisimilar(l: &Dfa, r: &Dfa) -> bool {
    if l.n_tokens() != r.n_tokens() {
        return false;
    }
    let n1 = l.n_states();
    let mut parent: Vec<u32> = (0..(n1 + r.n_states()) as u32).collect();
    let mut stack = vec![(l.start(), r.start())];
    let (a, b) = (
        find(&mut parent, l.start()),
        find(&mut parent, n1 + r.start()),
    );
    parent[a] = b as u32;
    while let Some((p, q)) = stack.pop() {
        if l.accepting()[p] != r.accepting()[q] {
            return false;
        }
        for t in 0..l.n_tokens() {
            let (p2, q2) = (l.next_state(p, t), r.next_state(q, t));
            let (a, b) = (find(&mut parent, p2), find(&mut parent, n1 + q2));
            if a != b {
                parent[a] = b as u32;
                stack.push((p2, q2));
            }
        }
    }
    true
}

/// Breadth-first search over the pairs reachable from the two starts; returns the shortest word
/// (least in token order among the shortest) reaching a pair where `goal` holds.
fn shortest_pair_word(l: &Dfa, r: &Dfa, goal: impl Fn(usize, usize) -> bool) -> Option<Vec<i64>> {
    let mut ids = PairIds::new(l.n_states(), r.n_states());
    // For each discovered pair: (left, right, parent index, token).
    let mut nodes: Vec<(u32, u32, u32, u32)> = vec![(l.start() as u32, r.start() as u32, 0, 0)];
    ids.get_or_insert(l.start(), r.start(), 0);
    let mut queue = VecDeque::from([0usize]);
    while let Some(i) = queue.pop_front() {
        let (p, q, _, _) = nodes[i];
        if goal(p as usize, q as usize) {
            let mut word = Vec::new();
            let mut j = i;
            while j != 0 {
                word.push(i64::from(nodes[j].3));
                j = nodes[j].2 as usize;
            }
            word.reverse();
            return Some(word);
        }
        for a in 0..l.n_tokens() {
            let (p2, q2) = (l.next_state(p as usize, a), r.next_state(q as usize, a));
            let fresh = nodes.len() as u32;
            if ids.get_or_insert(p2, q2, fresh).is_none() {
                nodes.push((p2 as u32, q2 as u32, i as u32, a as u32));
                queue.push_back(fresh as usize);
            }
        }
    }
    None
}

/// A shortest word accepted by exactly one of `l` and `r`; `None` iff they are bisimilar.
///
/// # Errors
/// [`Error::AlphabetMismatch`] for different alphabets.
pub fn shortest_distinguishing_word(l: &Dfa, r: &Dfa) -> Result<Option<Vec<i64>>> {
    same_alphabet(l, r)?;
    Ok(shortest_pair_word(l, r, |p, q| {
        l.accepting()[p] != r.accepting()[q]
    }))
}

/// A shortest word the DFA accepts (the empty word when the start accepts); `None` iff the
/// language is empty. Fixes both bugs of dfax's `find_word` (`docs/semantics.md#shortest-words`).
#[must_use]
pub fn shortest_accepting_word(d: &Dfa) -> Option<Vec<i64>> {
    let one = Dfa::trivial(d.n_tokens(), false);
    shortest_pair_word(d, &one, |p, _| d.accepting()[p])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reach(k: usize, token: u32) -> Dfa {
        let mut t = vec![0; 2 * k];
        t[token as usize] = 1;
        t[k..].fill(1);
        Dfa::new(k, t, vec![false, true], 0).unwrap()
    }

    #[test]
    fn product_and_needs_both() {
        let (a, b) = (reach(3, 0), reach(3, 1));
        let both = product(&a, &b, BoolOp::And, 100).unwrap();
        assert!(both.accepts(&[0, 1]).unwrap());
        assert!(both.accepts(&[1, 0]).unwrap());
        assert!(!both.accepts(&[0, 0]).unwrap());
        assert!(both.accepting_are_sinks());
        let either = product(&a, &b, BoolOp::Or, 100).unwrap();
        assert!(either.accepting_are_sinks());
        assert_eq!(either.n_states(), 2);
    }

    #[test]
    fn product_respects_bound() {
        let (a, b) = (reach(3, 0), reach(3, 1));
        assert_eq!(
            product(&a, &b, BoolOp::And, 3),
            Err(Error::TooLarge { bound: 3 })
        );
        assert!(matches!(
            product(&a, &reach(2, 0), BoolOp::And, 10),
            Err(Error::AlphabetMismatch { .. })
        ));
    }

    #[test]
    fn bisimilar_ignores_numbering_and_duplicates() {
        let a = reach(2, 0);
        // Same language, an extra copy of the start state.
        let b = Dfa::new(2, vec![2, 1, 2, 0, 2, 2], vec![false, false, true], 1).unwrap();
        assert!(is_bisimilar(&a, &b));
        assert!(!is_bisimilar(&a, &reach(2, 1)));
        assert_eq!(shortest_distinguishing_word(&a, &b).unwrap(), None);
        assert_eq!(
            shortest_distinguishing_word(&a, &reach(2, 1)).unwrap(),
            Some(vec![0])
        );
    }

    #[test]
    fn accepting_word_regressions() {
        // dfax bug 1: an accepting start has the empty word.
        assert_eq!(
            shortest_accepting_word(&Dfa::trivial(3, true)),
            Some(vec![])
        );
        // dfax bug 2: an empty language has no word, even with a reachable last state.
        let empty = Dfa::new(1, vec![1, 2, 2], vec![false; 3], 0).unwrap();
        assert_eq!(shortest_accepting_word(&empty), None);
        assert_eq!(shortest_accepting_word(&reach(3, 2)), Some(vec![2]));
    }
}
