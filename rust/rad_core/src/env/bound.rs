//! The best any player can do in the bisimulation game on a pair of conjunctions: a
//! breadth-first search over the game's own states.
//!
//! A game state is a pair of canonical conjunctions `(A, A′)`; the token `σ` moves it to
//! `(A/σ, A′/σ)`, each side progressed as the task layer progresses it ([`Cdfa::advance`],
//! the progression of [`crate::dfa::cdfa::CdfaBatch`]) and rewarded as the game rewards it
//! ([`Cdfa::reward`], rejection 0 with binary rewards); the game ends on the first step where
//! either side's reward is nonzero, with reward `r(A/σ) − r(A′/σ)` ([`crate::env::bisim`]).
//! [`search`] tells whether some word of at most `max_steps` tokens ends the game with a
//! positive reward, else whether one ends it with a negative one.
//!
//! Equal canonical forms are equal game states, so the search visits each state once: every
//! conjunction a side reaches is interned once (a hash map from its canonical form to an id)
//! with its reward and, filled in on demand, its successor on each token. A conjunction recurs
//! along many words, so each is progressed, canonicalised and rewarded (an emptiness search for
//! several conjuncts) once per token at most; the joint search then only pairs ids.
//!
//! # Example
//! ```
//! use rad_core::dfa::cdfa::Cdfa;
//! use rad_core::dfa::Dfa;
//! use rad_core::env::bound::{search, BoundConfig, Outcome};
//! // Left accepts after token 0; right accepts after token 1.
//! let l = Dfa::new(2, vec![1, 0, 1, 1], vec![false, true], 0).unwrap();
//! let r = Dfa::new(2, vec![0, 1, 1, 1], vec![false, true], 0).unwrap();
//! let (l, r) = (Cdfa::new(2, vec![l]).unwrap(), Cdfa::new(2, vec![r]).unwrap());
//! let cfg = BoundConfig::new(1);
//! assert_eq!(search(&l, &r, &cfg).unwrap(), Outcome::Positive);
//! assert_eq!(search(&r, &r.advance(&[0]).unwrap(), &cfg).unwrap(), Outcome::Neither);
//! ```

use std::collections::{HashMap, HashSet};

use rayon::prelude::*;

use crate::dfa::cdfa::{Cdfa, CdfaBatch, DEFAULT_SAMPLER_PRODUCT_STATES};
use crate::dfa::minimize::{self, Interrupt};
use crate::error::{Error, Result};

/// The default bound on the joint game states one pair's search may visit.
pub const DEFAULT_MAX_GAME_STATES: usize = 1 << 22;
/// [`search_batch_with`] asks its interrupt callback after every this many pairs.
const PAIRS_PER_CHECK: usize = 64;

/// The limits and rules of a [`search`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BoundConfig {
    /// The longest word tried (the game's step limit).
    pub max_steps: usize,
    /// Binary rewards: rejection gives 0 and does not end the game.
    pub binary_reward: bool,
    /// Bound on the distinct joint game states one pair's search visits.
    pub max_states: usize,
    /// Bound on the product states of one emptiness test (the sampler's `max_product_states`).
    pub max_product_states: usize,
}

impl BoundConfig {
    /// Ternary rewards, [`DEFAULT_MAX_GAME_STATES`] and the samplers' product bound.
    #[must_use]
    pub fn new(max_steps: usize) -> Self {
        Self {
            max_steps,
            binary_reward: false,
            max_states: DEFAULT_MAX_GAME_STATES,
            max_product_states: DEFAULT_SAMPLER_PRODUCT_STATES,
        }
    }
}

/// The best end of a game within the step limit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Outcome {
    /// Some word ends the game with a positive reward.
    Positive,
    /// No word ends it positively; some word ends it with a negative reward.
    OnlyNegative,
    /// No word ends it with a nonzero reward.
    Neither,
}

/// Sentinel of a successor not computed yet.
const UNKNOWN: u32 = u32::MAX;

/// The conjunctions one side of a game reaches, interned by canonical form.
struct Side {
    ids: HashMap<Cdfa, u32>,
    tasks: Vec<Cdfa>,
    /// The game's reward of each task (with the binary rule applied).
    reward: Vec<i32>,
    /// `next[id * K + a]`: the id of task `id` progressed by `a`, or [`UNKNOWN`].
    next: Vec<u32>,
    n_tokens: usize,
}

impl Side {
    fn new(start: &Cdfa, cfg: &BoundConfig) -> Result<Self> {
        let mut side = Self {
            ids: HashMap::new(),
            tasks: Vec::new(),
            reward: Vec::new(),
            next: Vec::new(),
            n_tokens: start.n_tokens(),
        };
        side.intern(start.clone(), cfg)?;
        Ok(side)
    }

    fn intern(&mut self, task: Cdfa, cfg: &BoundConfig) -> Result<u32> {
        if let Some(&id) = self.ids.get(&task) {
            return Ok(id);
        }
        let id = u32::try_from(self.tasks.len())
            .map_err(|_| Error::invalid("max_states", "more than 2^32 conjunctions on a side"))?;
        // `Cdfa::reward` with `binary` is the ternary reward clipped at 0, the game's rule.
        let reward = task
            .reward(cfg.binary_reward, cfg.max_product_states)
            .map_err(|e| match e {
                Error::TooLarge { bound } => Error::invalid(
                    "max_product_states",
                    format!(
                        "deciding whether a progressed conjunction is empty needs more than \
                         {bound} product states"
                    ),
                ),
                e => e,
            })?;
        self.ids.insert(task.clone(), id);
        self.tasks.push(task);
        self.reward.push(reward);
        self.next
            .extend(std::iter::repeat_n(UNKNOWN, self.n_tokens));
        Ok(id)
    }

    /// The id of task `id` progressed by `token`, computed once.
    fn step(&mut self, id: u32, token: usize, cfg: &BoundConfig) -> Result<u32> {
        let at = id as usize * self.n_tokens + token;
        if self.next[at] == UNKNOWN {
            let task = self.tasks[id as usize].advance(&[token as i64])?;
            self.next[at] = self.intern(task, cfg)?;
        }
        Ok(self.next[at])
    }
}

/// The best end of the game on `(left, right)` within `cfg.max_steps` tokens.
///
/// # Errors
/// [`Error::Invalid`] naming `right` when the alphabets differ, `max_states` when the search
/// meets more than `cfg.max_states` joint states, or `max_product_states` when an emptiness
/// test needs more product states than that bound.
pub fn search(left: &Cdfa, right: &Cdfa, cfg: &BoundConfig) -> Result<Outcome> {
    let k = left.n_tokens();
    if right.n_tokens() != k {
        return Err(Error::invalid(
            "right",
            format!("is over {} tokens, left over {k}", right.n_tokens()),
        ));
    }
    let (mut l, mut r) = (Side::new(left, cfg)?, Side::new(right, cfg)?);
    let key = |a: u32, b: u32| (u64::from(a) << 32) | u64::from(b);
    let mut seen = HashSet::from([key(0, 0)]);
    let mut frontier = vec![(0u32, 0u32)];
    let mut negative = false;
    for _ in 0..cfg.max_steps {
        let mut next = Vec::new();
        for &(p, q) in &frontier {
            for a in 0..k {
                let (p2, q2) = (l.step(p, a, cfg)?, r.step(q, a, cfg)?);
                let (rl, rr) = (l.reward[p2 as usize], r.reward[q2 as usize]);
                if rl != 0 || rr != 0 {
                    if rl > rr {
                        return Ok(Outcome::Positive);
                    }
                    negative |= rl < rr;
                } else if seen.insert(key(p2, q2)) {
                    if seen.len() > cfg.max_states {
                        return Err(Error::invalid(
                            "max_states",
                            format!(
                                "the game has more than {} states within {} steps",
                                cfg.max_states, cfg.max_steps
                            ),
                        ));
                    }
                    next.push((p2, q2));
                }
            }
        }
        if next.is_empty() {
            break;
        }
        frontier = next;
    }
    Ok(if negative {
        Outcome::OnlyNegative
    } else {
        Outcome::Neither
    })
}

/// [`search`] on every pair `(left[b], right[b])`, pairs in parallel.
///
/// # Errors
/// As [`search_batch_with`].
pub fn search_batch(
    left: &CdfaBatch,
    right: &CdfaBatch,
    cfg: &BoundConfig,
) -> Result<Vec<Outcome>> {
    search_batch_with(left, right, cfg, &mut minimize::never())
}

/// [`search_batch`] that asks `interrupt` between runs of pairs whether to stop.
///
/// Each pair is searched on its own, so the outcomes do not depend on the number of threads;
/// of several failing pairs, the first one's error is reported.
///
/// # Errors
/// [`Error::Invalid`] naming `right` when the batches' sizes or alphabets differ; the errors of
/// [`search`], prefixed with the pair; [`Error::Interrupted`] when `interrupt` returns `true`.
pub fn search_batch_with(
    left: &CdfaBatch,
    right: &CdfaBatch,
    cfg: &BoundConfig,
    interrupt: Interrupt<'_>,
) -> Result<Vec<Outcome>> {
    let (ls, rs) = (left.shape(), right.shape());
    if ls.batch != rs.batch || ls.n_tokens != rs.n_tokens {
        return Err(Error::invalid(
            "right",
            format!(
                "holds {} conjunctions over {} tokens, left {} over {}; the pairs need one \
                 conjunction on each side over one alphabet",
                rs.batch, rs.n_tokens, ls.batch, ls.n_tokens
            ),
        ));
    }
    let one = |b: usize| {
        search(&left.get(b)?, &right.get(b)?, cfg).map_err(|e| match e {
            Error::Invalid { arg, msg } => Error::invalid(arg, format!("pair {b}: {msg}")),
            e => e,
        })
    };
    let mut out = Vec::with_capacity(ls.batch);
    let step = PAIRS_PER_CHECK * rayon::current_num_threads();
    for lo in (0..ls.batch).step_by(step.max(1)) {
        if interrupt() {
            return Err(Error::Interrupted);
        }
        let hi = (lo + step).min(ls.batch);
        let run: Vec<Result<Outcome>> = (lo..hi).into_par_iter().map(one).collect();
        for r in run {
            out.push(r?);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dfa::cdfa::CdfaShape;
    use crate::dfa::Dfa;

    /// Over tokens {0, 1, 2}: accepts once `good` is seen, rejects for good once `bad` is seen
    /// first.
    fn reach_avoid(good: u32, bad: u32) -> Dfa {
        // State 0 starts, 1 is the accepting sink, 2 the rejecting one.
        let row = |a: u32| {
            if a == good {
                1
            } else if a == bad {
                2
            } else {
                0
            }
        };
        let t = vec![row(0), row(1), row(2), 1, 1, 1, 2, 2, 2];
        Dfa::new(3, t, vec![false, true, false], 0).unwrap()
    }

    /// Accepts once it has seen `a` and later `b` (a sequence, no rejection).
    fn then(a: u32, b: u32) -> Dfa {
        let step = |q: u32, x: u32| match q {
            0 if x == a => 1,
            1 if x == b => 2,
            q => q,
        };
        let t = (0..3)
            .flat_map(|q| (0..3).map(move |x| step(q, x)))
            .collect();
        Dfa::new(3, t, vec![false, false, true], 0).unwrap()
    }

    fn cdfa(ds: Vec<Dfa>) -> Cdfa {
        Cdfa::new(3, ds).unwrap()
    }

    #[test]
    fn hand_made_pairs_have_their_known_outcomes() {
        // Left: "0 then 1" and "avoid 2 until 1"; right: "0 then 1" alone. Any word accepted by
        // right first is accepted by left at the same step unless 2 came before the 1, which
        // makes left reject (ternary): with 2 tokens "2 0" left rejects, right does not.
        let l = cdfa(vec![then(0, 1), reach_avoid(1, 2)]);
        let r = cdfa(vec![then(0, 1)]);
        let mut cfg = BoundConfig::new(1);
        assert_eq!(search(&l, &r, &cfg).unwrap(), Outcome::OnlyNegative); // "2"
        cfg.binary_reward = true;
        // Binary: the left rejection does not end the game; "0 1" is 2 tokens, 1 is too short.
        assert_eq!(search(&l, &r, &cfg).unwrap(), Outcome::Neither);
        // "2 0 1": right accepts, left has rejected (0): a negative end, never a positive one
        // (left's language is inside right's).
        cfg.max_steps = 3;
        assert_eq!(search(&l, &r, &cfg).unwrap(), Outcome::OnlyNegative);
        // Swapped: the same word ends it positively.
        assert_eq!(search(&r, &l, &cfg).unwrap(), Outcome::Positive);
        cfg.max_steps = 2;
        assert_eq!(search(&r, &l, &cfg).unwrap(), Outcome::Neither);
        // Ternary, swapped: "2" makes left (now the right side) reject at once: positive.
        cfg.binary_reward = false;
        cfg.max_steps = 1;
        assert_eq!(search(&r, &l, &cfg).unwrap(), Outcome::Positive);
        // The same language on both sides (a bisimilar copy): never a nonzero end.
        let copy = cdfa(vec![reach_avoid(1, 2), then(0, 1), then(0, 1)]);
        cfg.max_steps = 6;
        assert_eq!(search(&l, &copy, &cfg).unwrap(), Outcome::Neither);
        // Zero steps: nothing is played.
        cfg.max_steps = 0;
        assert_eq!(search(&r, &l, &cfg).unwrap(), Outcome::Neither);
    }

    #[test]
    fn bounds_are_clear_errors() {
        let l = cdfa(vec![then(0, 1), then(1, 2), then(2, 0)]);
        let r = cdfa(vec![then(1, 0), then(2, 1), then(0, 2)]);
        let mut cfg = BoundConfig::new(8);
        cfg.max_states = 3;
        let e = search(&l, &r, &cfg).unwrap_err().to_string();
        assert!(
            e.starts_with("max_states:") && e.contains("more than 3 states"),
            "{e}"
        );
        // Conjuncts that can reject need a product search to tell emptiness.
        let l = cdfa(vec![reach_avoid(0, 2), reach_avoid(1, 2)]);
        cfg.max_states = DEFAULT_MAX_GAME_STATES;
        cfg.max_product_states = 2;
        let e = search(&l, &r, &cfg).unwrap_err().to_string();
        assert!(e.starts_with("max_product_states:"), "{e}");
        let other = Cdfa::new(2, vec![]).unwrap();
        assert!(search(&l, &other, &cfg).is_err());
    }

    #[test]
    fn batch_search_is_the_pairwise_search_on_any_thread_count() {
        let tasks = [
            cdfa(vec![then(0, 1), reach_avoid(1, 2)]),
            cdfa(vec![then(0, 1)]),
            cdfa(vec![reach_avoid(0, 2), then(2, 1)]),
            cdfa(vec![reach_avoid(2, 0)]),
        ];
        let shape = CdfaShape {
            batch: 16,
            max_conjuncts: 2,
            max_states: 3,
            n_tokens: 3,
        };
        let (mut left, mut right) = (
            CdfaBatch::new(shape).unwrap(),
            CdfaBatch::new(shape).unwrap(),
        );
        for b in 0..16 {
            left.set(b, &tasks[b % 4]).unwrap();
            right.set(b, &tasks[b / 4]).unwrap();
        }
        let cfg = BoundConfig::new(4);
        let want: Vec<Outcome> = (0..16)
            .map(|b| search(&tasks[b % 4], &tasks[b / 4], &cfg).unwrap())
            .collect();
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let got = pool.install(|| search_batch(&left, &right, &cfg)).unwrap();
            assert_eq!(got, want);
        }
        assert!(want.contains(&Outcome::Positive) && want.contains(&Outcome::Neither));
        let short = CdfaBatch::new(CdfaShape { batch: 3, ..shape }).unwrap();
        let e = search_batch(&left, &short, &cfg).unwrap_err().to_string();
        assert!(e.starts_with("right:"), "{e}");
    }
}
