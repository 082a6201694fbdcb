//! Task samplers: Reach, ReachAvoid, RAD (the paper's Algorithm 1), Parity,
//! ReachAvoidRedemption, and uniform draws from a fixed list.
//!
//! Every sampler draws from an explicit [`Rng`], so a seed fixes its output; batches seed DFA `i`
//! with [`rng::stream`](crate::rng::stream)`(seed, i)`. Every output is in canonical form.
//!
//! # Differences from the paper and from dfax
//! RAD follows dfax's `RADSampler` (the authors' newest code), which is Algorithm 1 with:
//! the size `n` of the unmutated chain drawn from `min_size..=max_size` with `P(n) ∝ pⁿ`
//! (Algorithm 1 says "uniform"; dfax's default `p = 0.5` is a truncated geometric law); an avoid
//! token on each step with probability ½; every other token stutters with probability
//! `prob_stutter`, else goes forward or to the rejecting state (½ each); `m ~ U{0..=max_mutations}`
//! mutations, each redirecting a uniform (state, token) to a uniform state, then making accepting
//! states sinks and minimising, and kept only if the result has more than one state. The RNG is
//! ours (xoshiro256++), not JAX's threefry, so individual samples differ from dfax's while the
//! distribution is the same. Because minimisation can merge states, `min_size` bounds the chain
//! that is drawn, not the output: outputs have between 2 and `max_size` states.

use rand::RngExt;

use super::minimize::Scratch;
use super::Dfa;
use crate::error::{Error, Result};
use crate::rng::Rng;

/// The largest `max_size` a sampler accepts.
pub const MAX_SAMPLER_SIZE: usize = 4096;
/// The largest `max_mutations` a RAD sampler accepts (dfax uses 5). Each mutation minimises the
/// candidate once, so this bounds the cost of one sample.
pub const MAX_MUTATIONS: usize = 1000;

/// A family of generated task DFAs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// A chain of `n − 1` steps to an accepting sink; at each step a random token moves on and
    /// every other token stutters with probability `prob_stutter`, else also moves on (dfax
    /// `ReachSampler`).
    Reach,
    /// Reach plus an avoid token per step leading to a rejecting sink; other tokens stutter, or
    /// go forward or to the rejecting sink (dfax `ReachAvoidSampler`).
    ReachAvoid,
    /// ReachAvoidDerived: mutated Reach/ReachAvoid chains (paper Algorithm 1, dfax `RADSampler`).
    Rad,
    /// `L` levels (`2L + 1` states): a reach token moves on; an "odd" token enters a recovery
    /// mode that the same token leaves (cDFA `ParitySampler`, one conjunct).
    Parity,
    /// `L` levels (`2L + 1` states): a reach token moves on; an avoid token enters a recovery mode
    /// left by a third, redemption token (cDFA `ReachAvoidFixSampler`, one conjunct).
    ReachAvoidRedemption,
}

impl Kind {
    /// The snake-case name used by the Python API.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Kind::Reach => "reach",
            Kind::ReachAvoid => "reach_avoid",
            Kind::Rad => "rad",
            Kind::Parity => "parity",
            Kind::ReachAvoidRedemption => "reach_avoid_redemption",
        }
    }

    /// Parses [`Kind::name`].
    ///
    /// # Errors
    /// [`Error::Invalid`] for an unknown name.
    pub fn from_name(name: &str) -> Result<Self> {
        [
            Kind::Reach,
            Kind::ReachAvoid,
            Kind::Rad,
            Kind::Parity,
            Kind::ReachAvoidRedemption,
        ]
        .into_iter()
        .find(|k| k.name() == name)
        .ok_or_else(|| {
            Error::invalid(
                "kind",
                format!(
                    "unknown sampler {name:?}; expected one of reach, reach_avoid, rad, \
                         parity, reach_avoid_redemption"
                ),
            )
        })
    }

    fn min_tokens(self) -> usize {
        match self {
            Kind::Reach => 1,
            Kind::ReachAvoid | Kind::Rad | Kind::Parity => 2,
            Kind::ReachAvoidRedemption => 3,
        }
    }

    fn smallest_size(self) -> usize {
        match self {
            Kind::Reach => 2,
            _ => 3,
        }
    }
}

/// Parameters of a generated sampler; [`Generator::new`] fills the dfax defaults per kind.
#[derive(Clone, Debug, PartialEq)]
pub struct Generator {
    /// The family.
    pub kind: Kind,
    /// Size of the alphabet.
    pub n_tokens: usize,
    /// Smallest number of states of the generating chain.
    pub min_size: usize,
    /// Largest number of states (of the chain, and of every output).
    pub max_size: usize,
    /// `Some(p)`: `P(n) ∝ pⁿ` on `min_size..=max_size`; `None`: uniform.
    pub p: Option<f64>,
    /// Probability that a non-reach, non-avoid token leaves the state unchanged.
    pub prob_stutter: f64,
    /// RAD only: the number of mutations is uniform on `0..=max_mutations`.
    pub max_mutations: usize,
}

impl Generator {
    /// A sampler of `kind` over `n_tokens` tokens with the dfax defaults: Reach 2–10 states,
    /// ReachAvoid 3–10, RAD 3–10 with `p = 0.5` and up to 5 mutations, Parity and
    /// ReachAvoidRedemption 3–10 (1–4 levels); stutter 0.9.
    #[must_use]
    pub fn new(kind: Kind, n_tokens: usize) -> Self {
        Self {
            kind,
            n_tokens,
            min_size: kind.smallest_size(),
            max_size: 10,
            p: if kind == Kind::Rad { Some(0.5) } else { None },
            prob_stutter: 0.9,
            max_mutations: 5,
        }
    }

    /// Checks every parameter.
    ///
    /// # Errors
    /// [`Error::Invalid`] naming the parameter and its bound.
    pub fn validate(&self) -> Result<()> {
        let k = self.kind;
        if self.n_tokens < k.min_tokens() || self.n_tokens > super::dense::MAX_TOKENS {
            return Err(Error::invalid(
                "n_tokens",
                format!(
                    "{} needs at least {} tokens, got {}",
                    k.name(),
                    k.min_tokens(),
                    self.n_tokens
                ),
            ));
        }
        if self.min_size < k.smallest_size() {
            return Err(Error::invalid(
                "min_size",
                format!(
                    "{} needs min_size >= {}, got {}",
                    k.name(),
                    k.smallest_size(),
                    self.min_size
                ),
            ));
        }
        if self.max_size < self.min_size || self.max_size > MAX_SAMPLER_SIZE {
            return Err(Error::invalid(
                "max_size",
                format!(
                    "must be in min_size..={MAX_SAMPLER_SIZE} ({}), got {}",
                    self.min_size, self.max_size
                ),
            ));
        }
        if matches!(k, Kind::Parity | Kind::ReachAvoidRedemption)
            && self.levels().0 > self.levels().1
        {
            return Err(Error::invalid(
                "max_size",
                format!(
                    "{} DFAs have 2L+1 states; no odd size lies in {}..={}",
                    k.name(),
                    self.min_size,
                    self.max_size
                ),
            ));
        }
        if let Some(p) = self.p {
            if !(p > 0.0 && p.is_finite()) {
                return Err(Error::invalid(
                    "p",
                    format!("must be a positive number, got {p}"),
                ));
            }
        }
        if self.max_mutations > MAX_MUTATIONS {
            return Err(Error::invalid(
                "max_mutations",
                format!("must be in 0..={MAX_MUTATIONS}, got {}", self.max_mutations),
            ));
        }
        if !(0.0..=1.0).contains(&self.prob_stutter) {
            return Err(Error::invalid(
                "prob_stutter",
                format!("must be in [0, 1], got {}", self.prob_stutter),
            ));
        }
        Ok(())
    }

    /// Parity/RAR: the range of levels `L` with `min_size <= 2L + 1 <= max_size`.
    fn levels(&self) -> (usize, usize) {
        (
            self.min_size.saturating_sub(1).div_ceil(2).max(1),
            (self.max_size - 1) / 2,
        )
    }

    fn sample_in(&self, rng: &mut Rng, lo: usize, hi: usize) -> usize {
        truncated_geometric(rng, lo, hi, self.p)
    }

    /// Draws one DFA in canonical form (a clone of [`Generator::sample_into`]'s result).
    ///
    /// The parameters must have passed [`Generator::validate`].
    pub fn sample(&self, rng: &mut Rng, scratch: &mut SampleScratch) -> Dfa {
        self.sample_into(rng, scratch).clone()
    }

    /// Draws one DFA in canonical form into `scratch` and returns a reference to it; nothing is
    /// allocated once the scratch buffers have grown to the sampler's size.
    ///
    /// The parameters must have passed [`Generator::validate`].
    pub fn sample_into<'s>(&self, rng: &mut Rng, scratch: &'s mut SampleScratch) -> &'s Dfa {
        let k = self.n_tokens;
        let s = scratch;
        self.draw_chain(rng, s);
        s.mutant.minimize_into(0, &mut s.min, &mut s.candidate);
        if self.kind == Kind::Rad {
            let n_mut = rng.random_range(0..=self.max_mutations);
            for _ in 0..n_mut {
                let m = s.candidate.n_states();
                s.mutant.clone_from(&s.candidate);
                let (q, a, t) = (
                    rng.random_range(0..m),
                    rng.random_range(0..k),
                    rng.random_range(0..m),
                );
                s.mutant.set_transition(q, a, t);
                s.mutant.make_accepting_sinks();
                s.mutant.minimize_into(0, &mut s.min, &mut s.out);
                if s.out.n_states() > 1 {
                    std::mem::swap(&mut s.candidate, &mut s.out);
                }
            }
        }
        &s.candidate
    }

    /// Whether [`Generator::sample_into`] draws all its randomness before it minimises, so
    /// that [`Generator::sample_chain_into`] can stand for it (every kind but RAD, whose
    /// mutations are drawn on the minimised DFA).
    pub(crate) fn draws_before_minimizing(&self) -> bool {
        self.kind != Kind::Rad
    }

    /// [`Generator::sample_into`]'s DFA before it is minimised (the same language), from the
    /// same draws; [`SampleScratch::minimize`] then gives the sample itself. Only for the kinds
    /// of [`Generator::draws_before_minimizing`].
    pub(crate) fn sample_chain_into<'s>(&self, rng: &mut Rng, s: &'s mut SampleScratch) -> &'s Dfa {
        debug_assert!(self.draws_before_minimizing());
        self.draw_chain(rng, s);
        &s.mutant
    }

    /// Builds the unminimised chain of a draw in `s.mutant`.
    fn draw_chain(&self, rng: &mut Rng, s: &mut SampleScratch) {
        let k = self.n_tokens;
        let n = match self.kind {
            Kind::Parity | Kind::ReachAvoidRedemption => {
                let (lo, hi) = self.levels();
                2 * self.sample_in(rng, lo, hi) + 1
            }
            _ => self.sample_in(rng, self.min_size, self.max_size),
        };
        s.perm.clear();
        s.perm.extend(0..k as u32);
        // The chain is built in `mutant`'s buffers (`sample_into` minimises it into `candidate`).
        let (table, accepting) = s.mutant.reset(k, n);
        let mut set = |q: usize, a: u32, t: usize| table[q * k + a as usize] = t as u32;
        match self.kind {
            Kind::Reach => {
                let success = n - 1;
                for i in 0..success {
                    shuffle(&mut s.perm, rng);
                    set(i, s.perm[0], i + 1);
                    for &a in &s.perm[1..] {
                        let stay = rng.random_bool(self.prob_stutter);
                        set(i, a, if stay { i } else { i + 1 });
                    }
                }
                for a in 0..k as u32 {
                    set(success, a, success);
                }
                accepting[success] = true;
            }
            Kind::ReachAvoid | Kind::Rad => {
                let (success, fail) = (n - 2, n - 1);
                for i in 0..success {
                    shuffle(&mut s.perm, rng);
                    set(i, s.perm[0], i + 1);
                    let avoid = self.kind == Kind::ReachAvoid || rng.random_bool(0.5);
                    set(i, s.perm[1], if avoid { fail } else { i });
                    for &a in &s.perm[2..] {
                        let t = if rng.random_bool(self.prob_stutter) {
                            i
                        } else if rng.random_bool(0.5) {
                            i + 1
                        } else {
                            fail
                        };
                        set(i, a, t);
                    }
                }
                for a in 0..k as u32 {
                    set(success, a, success);
                    set(fail, a, fail);
                }
                accepting[success] = true;
            }
            Kind::Parity | Kind::ReachAvoidRedemption => {
                // State 2i: level i; 2i + 1: level i in recovery; 2L: done.
                let done = n - 1;
                for q in 0..n {
                    for a in 0..k as u32 {
                        set(q, a, q);
                    }
                }
                for i in 0..done / 2 {
                    shuffle(&mut s.perm, rng);
                    let (normal, recovery) = (2 * i, 2 * i + 1);
                    let next = if 2 * i + 2 == done { done } else { 2 * i + 2 };
                    set(normal, s.perm[0], next);
                    set(normal, s.perm[1], recovery);
                    let leave = if self.kind == Kind::Parity {
                        s.perm[1]
                    } else {
                        s.perm[2]
                    };
                    set(recovery, leave, normal);
                }
                accepting[done] = true;
            }
        }
    }
}

/// A draw from `lo..=hi` with `P(n) ∝ pⁿ` (`Some(p)`, a truncated geometric law) or uniform
/// (`None`).
pub(crate) fn truncated_geometric(rng: &mut Rng, lo: usize, hi: usize, p: Option<f64>) -> usize {
    match p {
        None => rng.random_range(lo..=hi),
        Some(p) => {
            // P(n) ∝ pⁿ, computed relative to p^lo to stay finite.
            let total: f64 = (0..=hi - lo).map(|j| p.powi(j as i32)).sum();
            let mut u = rng.random::<f64>() * total;
            for j in 0..=hi - lo {
                u -= p.powi(j as i32);
                if u < 0.0 {
                    return lo + j;
                }
            }
            hi
        }
    }
}

/// Fisher–Yates with our own draws, so the order is fixed by the seed alone.
fn shuffle(v: &mut [u32], rng: &mut Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
}

/// Buffers reused across [`Generator::sample_into`] calls.
#[derive(Debug, Clone)]
pub struct SampleScratch {
    perm: Vec<u32>,
    min: Scratch,
    candidate: Dfa,
    mutant: Dfa,
    out: Dfa,
}

impl SampleScratch {
    /// Replaces `d` by its canonical form, in these buffers.
    pub(crate) fn minimize(&mut self, d: &mut Dfa) {
        d.minimize_into(d.start(), &mut self.min, &mut self.candidate);
        std::mem::swap(d, &mut self.candidate);
    }
}

impl Default for SampleScratch {
    fn default() -> Self {
        Self {
            perm: Vec::new(),
            min: Scratch::default(),
            candidate: Dfa::placeholder(1),
            mutant: Dfa::placeholder(1),
            out: Dfa::placeholder(1),
        }
    }
}

/// Any source of task DFAs: a generated family, a fixed list, or a mixture of sources.
#[derive(Clone, Debug, PartialEq)]
pub enum Sampler {
    /// One of the generated families.
    Generated(Generator),
    /// Uniform draws from a non-empty list (stored in canonical form).
    List(Vec<Dfa>),
    /// Each draw picks a component with probability proportional to its weight, then draws
    /// from it (see [`Sampler::mixture`]).
    Mixture(Mixture),
}

/// The checks of [`Sampler::list`]: non-empty, one alphabet, accepting states that are sinks.
fn check_list(dfas: &[Dfa]) -> Result<()> {
    let k = dfas
        .first()
        .ok_or_else(|| Error::invalid("dfas", "the list is empty"))?
        .n_tokens();
    for (i, d) in dfas.iter().enumerate() {
        if d.n_tokens() != k {
            return Err(Error::invalid(
                "dfas",
                format!("DFA {i} has {} tokens, DFA 0 has {k}", d.n_tokens()),
            ));
        }
        if let Some(why) = d.sink_violation() {
            return Err(Error::invalid(
                "dfas",
                format!("DFA {i}: {why}; accepting states must be sinks"),
            ));
        }
    }
    Ok(())
}

/// The components of a [`Sampler::Mixture`] and their cumulative weights.
#[derive(Clone, Debug, PartialEq)]
pub struct Mixture {
    components: Vec<Sampler>,
    /// `cumulative[i]`: the sum of the weights of components `0..=i`.
    cumulative: Vec<f64>,
}

impl Mixture {
    /// The components, in order.
    #[must_use]
    pub fn components(&self) -> &[Sampler] {
        &self.components
    }

    /// The weights, in the order of the components (normalised to sum to 1).
    #[must_use]
    pub fn weights(&self) -> Vec<f64> {
        let total = self.cumulative.last().copied().unwrap_or(1.0);
        let mut prev = 0.0;
        self.cumulative
            .iter()
            .map(|&c| {
                let w = (c - prev) / total;
                prev = c;
                w
            })
            .collect()
    }

    fn pick(&self, rng: &mut Rng) -> &Sampler {
        let total = *self.cumulative.last().expect("a mixture is never empty");
        let u = rng.random::<f64>() * total;
        let i = self.cumulative.partition_point(|&c| c <= u);
        &self.components[i.min(self.components.len() - 1)]
    }
}

impl Sampler {
    /// A sampler drawing uniformly from `dfas`, canonicalised.
    ///
    /// # Errors
    /// [`Error::Invalid`] if the list is empty, mixes alphabets, or holds a DFA with an
    /// accepting state that is not a sink (no task layout or env can hold one).
    pub fn list(dfas: &[Dfa]) -> Result<Self> {
        check_list(dfas)?;
        Ok(Sampler::List(dfas.iter().map(Dfa::minimize).collect()))
    }

    /// A mixture: each draw picks `components[i]` with probability `weights[i] / Σ weights`
    /// (one draw from the generator), then draws from it with the same generator. Pairs of the
    /// bisimulation game are two independent draws, so their sides may come from different
    /// components.
    ///
    /// # Errors
    /// [`Error::Invalid`] if there are no components, the lengths differ, a weight is not a
    /// positive finite number, or the components' alphabets differ.
    pub fn mixture(components: Vec<Sampler>, weights: &[f64]) -> Result<Self> {
        if components.is_empty() {
            return Err(Error::invalid(
                "samplers",
                "a mixture needs at least one sampler",
            ));
        }
        if weights.len() != components.len() {
            return Err(Error::invalid(
                "weights",
                format!(
                    "expected {} weights (one per sampler), got {}",
                    components.len(),
                    weights.len()
                ),
            ));
        }
        if let Some(w) = weights.iter().find(|w| !(**w > 0.0 && w.is_finite())) {
            return Err(Error::invalid(
                "weights",
                format!("must be positive finite numbers, got {w}"),
            ));
        }
        let k = components[0].n_tokens();
        if let Some(i) = components.iter().position(|c| c.n_tokens() != k) {
            return Err(Error::invalid(
                "samplers",
                format!(
                    "sampler {i} draws DFAs over {} tokens, sampler 0 over {k}",
                    components[i].n_tokens()
                ),
            ));
        }
        let mut total = 0.0;
        let cumulative = weights
            .iter()
            .map(|w| {
                total += w;
                total
            })
            .collect();
        Ok(Sampler::Mixture(Mixture {
            components,
            cumulative,
        }))
    }

    /// Checks a sampler that may have been built field by field (the enum's variants are
    /// public): every generator's parameters, and lists that are non-empty over one alphabet.
    /// An env validates its sampler with this before drawing from it.
    ///
    /// # Errors
    /// [`Error::Invalid`] from [`Generator::validate`], or naming `dfas` for a bad list.
    pub fn validate(&self) -> Result<()> {
        match self {
            Sampler::Generated(g) => g.validate(),
            Sampler::List(l) => check_list(l),
            Sampler::Mixture(m) => m.components.iter().try_for_each(Sampler::validate),
        }
    }

    /// The DFAs of every list this sampler draws from, mixtures' components included, in
    /// order.
    #[must_use]
    pub fn listed(&self) -> Vec<&Dfa> {
        match self {
            Sampler::Generated(_) => Vec::new(),
            Sampler::List(l) => l.iter().collect(),
            Sampler::Mixture(m) => m.components.iter().flat_map(Sampler::listed).collect(),
        }
    }

    /// Size of the alphabet of every sample.
    #[must_use]
    pub fn n_tokens(&self) -> usize {
        match self {
            Sampler::Generated(g) => g.n_tokens,
            Sampler::List(l) => l[0].n_tokens(),
            Sampler::Mixture(m) => m.components[0].n_tokens(),
        }
    }

    /// The largest number of states a sample can have.
    #[must_use]
    pub fn max_states(&self) -> usize {
        match self {
            Sampler::Generated(g) => g.max_size,
            Sampler::List(l) => l.iter().map(Dfa::n_states).max().unwrap_or(1),
            Sampler::Mixture(m) => m
                .components
                .iter()
                .map(Sampler::max_states)
                .max()
                .unwrap_or(1),
        }
    }

    /// Draws one canonical DFA.
    pub fn sample(&self, rng: &mut Rng, scratch: &mut SampleScratch) -> Dfa {
        self.sample_into(rng, scratch).clone()
    }

    /// Draws one canonical DFA without allocating: a reference into `scratch` or into the list.
    pub fn sample_into<'s>(&'s self, rng: &mut Rng, scratch: &'s mut SampleScratch) -> &'s Dfa {
        match self {
            Sampler::Generated(g) => g.sample_into(rng, scratch),
            Sampler::List(l) => &l[rng.random_range(0..l.len())],
            Sampler::Mixture(m) => m.pick(rng).sample_into(rng, scratch),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng;

    #[test]
    fn samples_are_canonical_and_bounded() {
        for kind in [
            Kind::Reach,
            Kind::ReachAvoid,
            Kind::Rad,
            Kind::Parity,
            Kind::ReachAvoidRedemption,
        ] {
            let g = Generator::new(kind, 10);
            g.validate().unwrap();
            let mut s = SampleScratch::default();
            for i in 0..300 {
                let d = g.sample(&mut rng::stream(7, i), &mut s);
                assert!(d.is_canonical(), "{kind:?} sample {i} not canonical");
                assert!(d.accepting_are_sinks());
                assert!(
                    d.n_states() >= 2 && d.n_states() <= g.max_size,
                    "{kind:?}: {}",
                    d.n_states()
                );
                assert!(
                    !d.is_rejecting(),
                    "{kind:?} sample {i} has an empty language"
                );
            }
        }
    }

    #[test]
    fn same_seed_same_sample() {
        let g = Generator::new(Kind::Rad, 10);
        let mut s = SampleScratch::default();
        let a = g.sample(&mut rng::stream(3, 5), &mut s);
        let b = g.sample(&mut rng::stream(3, 5), &mut SampleScratch::default());
        assert_eq!(a, b);
    }

    #[test]
    fn parity_and_rar_have_odd_sizes() {
        for kind in [Kind::Parity, Kind::ReachAvoidRedemption] {
            let mut g = Generator::new(kind, 12);
            g.min_size = 11;
            g.max_size = 20;
            g.validate().unwrap();
            let mut s = SampleScratch::default();
            for i in 0..50 {
                let n = g.sample(&mut rng::stream(1, i), &mut s).n_states();
                assert!([11, 13, 15, 17, 19].contains(&n), "{kind:?}: {n}");
            }
        }
    }

    #[test]
    fn mixture_draws_every_component_in_proportion() {
        let reach = Sampler::Generated(Generator::new(Kind::Reach, 6));
        let mut parity = Generator::new(Kind::Parity, 6);
        parity.min_size = 11;
        parity.max_size = 11;
        let m = Sampler::mixture(vec![reach, Sampler::Generated(parity)], &[3.0, 1.0]).unwrap();
        assert_eq!(m.max_states(), 11);
        assert_eq!(m.n_tokens(), 6);
        let mut s = SampleScratch::default();
        let big = (0..4000)
            .filter(|&i| m.sample(&mut rng::stream(2, i), &mut s).n_states() == 11)
            .count();
        // Reach has at most 10 states, so the 11-state draws are the parity ones: about 1/4.
        assert!((900..1100).contains(&big), "{big}");
        let a = m.sample(&mut rng::stream(9, 1), &mut s);
        assert_eq!(
            a,
            m.sample(&mut rng::stream(9, 1), &mut SampleScratch::default())
        );
    }

    #[test]
    fn mixture_checks_its_arguments() {
        let g = |k| Sampler::Generated(Generator::new(Kind::Rad, k));
        let arg = |r: Result<Sampler>| match r {
            Err(Error::Invalid { arg, .. }) => arg,
            other => panic!("{other:?}"),
        };
        assert_eq!(arg(Sampler::mixture(vec![], &[])), "samplers");
        assert_eq!(arg(Sampler::mixture(vec![g(4)], &[1.0, 2.0])), "weights");
        assert_eq!(arg(Sampler::mixture(vec![g(4)], &[0.0])), "weights");
        assert_eq!(arg(Sampler::mixture(vec![g(4)], &[f64::NAN])), "weights");
        assert_eq!(
            arg(Sampler::mixture(vec![g(4), g(5)], &[1.0, 1.0])),
            "samplers"
        );
    }

    #[test]
    fn validate_names_the_parameter() {
        let mut g = Generator::new(Kind::ReachAvoidRedemption, 2);
        assert!(matches!(
            g.validate(),
            Err(Error::Invalid {
                arg: "n_tokens",
                ..
            })
        ));
        g.n_tokens = 5;
        g.max_size = 2;
        assert!(matches!(
            g.validate(),
            Err(Error::Invalid {
                arg: "max_size",
                ..
            })
        ));
    }
}
