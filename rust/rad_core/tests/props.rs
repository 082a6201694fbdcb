//! Property tests of the DFA engine's laws, checked against brute-force enumeration of words.

use proptest::prelude::*;
use rad_core::dfa::ops::{self, BoolOp};
use rad_core::dfa::sampler::{Generator, Kind, SampleScratch, Sampler};
use rad_core::dfa::Dfa;
use rad_core::rng;

/// Any total DFA with 1..=5 states over 1..=3 tokens.
fn any_dfa() -> impl Strategy<Value = Dfa> {
    (1usize..=5, 1usize..=3).prop_flat_map(|(n, k)| {
        (
            proptest::collection::vec(0..n as u32, n * k),
            proptest::collection::vec(any::<bool>(), n),
            0..n,
        )
            .prop_map(move |(t, acc, start)| Dfa::new(k, t, acc, start).unwrap())
    })
}

/// A DFA and an isomorphic copy with a duplicated state, so that bisimilar pairs are common.
fn relabelled(d: &Dfa, seed: u64) -> Dfa {
    let n = d.n_states();
    let k = d.n_tokens();
    // A permutation of the states from the seed, plus a copy of the start as state n.
    let mut perm: Vec<usize> = (0..n).collect();
    let mut s = seed;
    for i in (1..n).rev() {
        s = rng::mix64(s);
        perm.swap(i, (s % (i as u64 + 1)) as usize);
    }
    let mut t = vec![0u32; (n + 1) * k];
    let mut acc = vec![false; n + 1];
    for q in 0..n {
        for a in 0..k {
            t[perm[q] * k + a] = perm[d.next_state(q, a)] as u32;
        }
        acc[perm[q]] = d.accepting()[q];
    }
    let start = perm[d.start()];
    for a in 0..k {
        t[n * k + a] = t[start * k + a];
    }
    acc[n] = acc[start];
    Dfa::new(k, t, acc, n).unwrap()
}

/// Every word over `k` tokens of length `0..=max_len`.
fn words(k: usize, max_len: usize) -> Vec<Vec<i64>> {
    let mut all = vec![vec![]];
    let mut frontier = vec![vec![]];
    for _ in 0..max_len {
        let mut next = Vec::new();
        for w in &frontier {
            for a in 0..k as i64 {
                let mut w2: Vec<i64> = w.clone();
                w2.push(a);
                next.push(w2);
            }
        }
        all.extend(next.iter().cloned());
        frontier = next;
    }
    all
}

/// Language equality by enumeration: DFAs of `n1` and `n2` states that agree on every word
/// shorter than `n1 + n2` accept the same language.
fn same_language(a: &Dfa, b: &Dfa) -> bool {
    words(a.n_tokens(), a.n_states() + b.n_states() - 1)
        .iter()
        .all(|w| a.accepts(w).unwrap() == b.accepts(w).unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn prop_minimize_preserves_language(d in any_dfa()) {
        let m = d.minimize();
        prop_assert!(same_language(&d, &m));
        prop_assert!(m.n_states() <= d.n_states());
        prop_assert_eq!(m.start(), 0);
        prop_assert_eq!(m.minimize(), m.clone(), "minimisation is idempotent");
    }

    #[test]
    fn prop_canonical_forms_equal_iff_bisimilar(d in any_dfa(), e in any_dfa(), seed in any::<u64>(), copy in any::<bool>()) {
        let e = if copy || e.n_tokens() != d.n_tokens() { relabelled(&d, seed) } else { e };
        let same = same_language(&d, &e);
        prop_assert_eq!(d.minimize() == e.minimize(), same);
        prop_assert_eq!(ops::is_bisimilar(&d, &e), same);
        let w = ops::shortest_distinguishing_word(&d, &e).unwrap();
        prop_assert_eq!(w.is_none(), same);
        if let Some(w) = w {
            prop_assert_ne!(d.accepts(&w).unwrap(), e.accepts(&w).unwrap());
            // No shorter word distinguishes them.
            let shorter = words(d.n_tokens(), w.len().saturating_sub(1));
            prop_assert!(w.is_empty() || shorter.iter().all(|v| d.accepts(v).unwrap() == e.accepts(v).unwrap()));
        }
    }

    #[test]
    fn prop_progression_composes(d in any_dfa(), w1 in proptest::collection::vec(0i64..3, 0..4), w2 in proptest::collection::vec(0i64..3, 0..4)) {
        let k = d.n_tokens() as i64;
        let (w1, w2): (Vec<i64>, Vec<i64>) = (w1.iter().map(|a| a % k).collect(), w2.iter().map(|a| a % k).collect());
        let both: Vec<i64> = w1.iter().chain(&w2).copied().collect();
        let step = d.advance(&w1).unwrap();
        prop_assert_eq!(step.advance(&w2).unwrap(), d.advance(&both).unwrap());
        // On a canonical DFA, pruning and renumbering is the whole progression.
        prop_assert_eq!(step.advance_canonical(&w2).unwrap(), step.advance(&w2).unwrap());
        prop_assert!(step.advance_canonical(&w2).unwrap().is_canonical());
    }

    #[test]
    fn prop_products_are_pointwise(d in any_dfa(), e in any_dfa(), seed in any::<u64>()) {
        let e = if e.n_tokens() == d.n_tokens() { e } else { relabelled(&d, seed) };
        // Words up to the product's size, capped so that at most a few thousand are enumerated.
        let k = d.n_tokens();
        let cap = if k == 1 { 30 } else { (1..12).take_while(|&l| k.pow(l) <= 3000).last().unwrap_or(1) as usize };
        let ws = words(k, (d.n_states() * e.n_states()).min(cap));
        for op in [BoolOp::And, BoolOp::Or, BoolOp::Xor, BoolOp::Minus] {
            let p = ops::product(&d, &e, op, 1 << 10).unwrap();
            prop_assert!(p.is_canonical());
            for w in &ws {
                let (x, y) = (d.accepts(w).unwrap(), e.accepts(w).unwrap());
                let want = match op { BoolOp::And => x && y, BoolOp::Or => x || y, BoolOp::Xor => x ^ y, BoolOp::Minus => x && !y };
                prop_assert_eq!(p.accepts(w).unwrap(), want, "{:?} on {:?}", op, w);
            }
        }
        let c = ops::complement(&d);
        for w in &ws {
            prop_assert_eq!(c.accepts(w).unwrap(), !d.accepts(w).unwrap());
        }
    }

    #[test]
    fn prop_shortest_accepting_word(d in any_dfa()) {
        match ops::shortest_accepting_word(&d) {
            Some(w) => {
                prop_assert!(d.accepts(&w).unwrap());
                let shorter = words(d.n_tokens(), w.len().saturating_sub(1));
                prop_assert!(w.is_empty() || shorter.iter().all(|v| !d.accepts(v).unwrap()));
            }
            None => {
                prop_assert!(d.is_rejecting());
                prop_assert!(words(d.n_tokens(), d.n_states()).iter().all(|v| !d.accepts(v).unwrap()));
            }
        }
    }

    #[test]
    fn prop_samplers_give_valid_minimal_bounded_dfas(
        kind in prop::sample::select(vec![Kind::Reach, Kind::ReachAvoid, Kind::Rad, Kind::Parity, Kind::ReachAvoidRedemption]),
        n_tokens in 3usize..12,
        min_size in 3usize..8,
        extra in 0usize..10,
        seed in any::<u64>(),
    ) {
        let mut g = Generator::new(kind, n_tokens);
        g.min_size = min_size;
        g.max_size = min_size + extra + 2;
        prop_assume!(g.validate().is_ok());
        let sampler = Sampler::Generated(g.clone());
        let mut scratch = SampleScratch::default();
        for i in 0..8 {
            let d = sampler.sample(&mut rng::stream(seed, i), &mut scratch);
            prop_assert!(d.is_canonical());
            prop_assert!(d.accepting_are_sinks());
            prop_assert!(d.n_states() >= 2 && d.n_states() <= g.max_size);
            prop_assert!(!d.is_rejecting() && !d.is_accepting());
            if matches!(kind, Kind::Parity | Kind::ReachAvoidRedemption) {
                prop_assert!(d.n_states() >= g.min_size);
            }
        }
    }
}

/// A larger total DFA (up to 300 states, so both refinements of `minimize` run), with few
/// distinct targets per state so that many states merge.
fn any_big_dfa() -> impl Strategy<Value = Dfa> {
    (1usize..=300, 1usize..=4, 1usize..=6).prop_flat_map(|(n, k, spread)| {
        (
            proptest::collection::vec(0..spread.min(n) as u32, n * k),
            proptest::collection::vec(0..n as u32, n),
            proptest::collection::vec(any::<bool>(), n),
            0..n,
        )
            .prop_map(move |(offsets, jumps, acc, start)| {
                // Targets near a per-state jump: chains, cycles and shared suffixes.
                let t = offsets
                    .iter()
                    .enumerate()
                    .map(|(i, &o)| (jumps[i / k] + o) % n as u32)
                    .collect();
                Dfa::new(k, t, acc, start).unwrap()
            })
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Valmari–Lehtinen's refinement and Moore's (the old algorithm, kept as the oracle) give
    /// the identical canonical table, on DFAs on both sides of the size threshold.
    #[test]
    fn prop_minimize_algorithms_agree(d in prop_oneof![any_dfa(), any_big_dfa()]) {
        use rad_core::dfa::minimize::{never, Algorithm};
        let moore = d.minimize_by(Algorithm::Moore, &mut never()).unwrap();
        let vl = d.minimize_by(Algorithm::ValmariLehtinen, &mut never()).unwrap();
        prop_assert_eq!(&vl, &moore);
        prop_assert_eq!(&d.minimize(), &moore);
        prop_assert_eq!(&vl.minimize(), &vl);
        prop_assert!(ops::is_bisimilar(&d, &vl));
    }
}

#[test]
fn minimize_long_chain_both_ways() {
    use rad_core::dfa::minimize::{never, Algorithm};
    // A chain of 2000 states: the worst case of Moore's refinement (one round per state).
    let n = 2000usize;
    let t = (0..n)
        .flat_map(|q| [(q + 1).min(n - 1) as u32, q as u32])
        .collect();
    let mut acc = vec![false; n];
    acc[n - 1] = true;
    let d = Dfa::new(2, t, acc, 0).unwrap();
    let vl = d
        .minimize_by(Algorithm::ValmariLehtinen, &mut never())
        .unwrap();
    assert_eq!(vl.n_states(), n);
    assert_eq!(vl, d.minimize_by(Algorithm::Moore, &mut never()).unwrap());
    assert_eq!(vl, d, "a chain is its own canonical form");
    let mut calls = 0;
    let mut stop = || {
        calls += 1;
        true
    };
    let big: Vec<u32> = (0..200_000usize)
        .flat_map(|q| [(q + 1).min(199_999) as u32, q as u32])
        .collect();
    let mut acc = vec![false; 200_000];
    acc[199_999] = true;
    let big = Dfa::new(2, big, acc, 0).unwrap();
    assert_eq!(
        big.minimize_with(&mut stop),
        Err(rad_core::Error::Interrupted)
    );
    assert_eq!(calls, 1);
}
