//! Conjunctions of DFAs decoded from the fuzzer's bytes, checked against their product built
//! pairwise by `ops::product`: the canonical form ignores order, bisimilar copies and conjuncts
//! accepting everything; acceptance, progression, emptiness, reward and `to_dfa` agree with the
//! product; a `CdfaBatch` stepped token by token agrees with `Cdfa::advance`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rad_core::dfa::cdfa::{Cdfa, CdfaBatch, CdfaScratch, CdfaShape};
use rad_core::dfa::ops::{self, BoolOp};
use rad_core::dfa::Dfa;
use rad_core_fuzz::Bytes;

/// Bound on product states: 4 conjuncts of at most 6 states reach at most 6⁴ = 1296.
const BOUND: usize = 1 << 12;

/// A DFA over `k` tokens of at most 6 states, with accepting sinks when `sinks`.
fn dfa(b: &mut Bytes<'_>, k: usize, sinks: bool) -> Dfa {
    let n = b.range(1, 6);
    let t = (0..n * k)
        .map(|_| (usize::from(b.next()) % n) as u32)
        .collect();
    let acc = (0..n).map(|_| b.next() % 3 == 0).collect();
    let start = usize::from(b.next()) % n;
    let mut d = Dfa::new(k, t, acc, start).expect("a valid table");
    if sinks {
        d.make_accepting_sinks();
    }
    d
}

/// `d` with its states renumbered by a permutation drawn from the bytes.
fn shuffled(d: &Dfa, b: &mut Bytes<'_>) -> Dfa {
    let (n, k) = (d.n_states(), d.n_tokens());
    let mut perm: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        perm.swap(i, usize::from(b.next()) % (i + 1));
    }
    let mut t = vec![0u32; n * k];
    let mut acc = vec![false; n];
    for q in 0..n {
        for a in 0..k {
            t[perm[q] * k + a] = perm[d.next_state(q, a)] as u32;
        }
        acc[perm[q]] = d.accepting()[q];
    }
    Dfa::new(k, t, acc, perm[d.start()]).expect("a permuted valid table")
}

fn word(b: &mut Bytes<'_>, k: usize) -> Vec<i64> {
    let len = b.range(0, 10);
    (0..len).map(|_| i64::from(b.next()) % k as i64).collect()
}

fuzz_target!(|data: &[u8]| {
    let mut b = Bytes(data);
    let k = b.range(1, 3);
    let sinks = b.bit();
    let n = b.range(1, 4);
    let dfas: Vec<Dfa> = (0..n).map(|_| dfa(&mut b, k, sinks)).collect();
    let words: Vec<Vec<i64>> = (0..3).map(|_| word(&mut b, k)).collect();

    let c = Cdfa::new(k, dfas.clone()).unwrap();
    assert!(c.conjuncts().iter().all(Dfa::is_canonical));
    // Order, a bisimilar copy and a conjunct accepting everything change nothing.
    let mut other: Vec<Dfa> = dfas.iter().rev().cloned().collect();
    let pick = usize::from(b.next()) % n;
    other.push(shuffled(&dfas[pick], &mut b));
    other.push(Dfa::trivial(k, true));
    assert_eq!(Cdfa::new(k, other).unwrap(), c, "canonical form");

    let mut product = dfas[0].minimize();
    for d in &dfas[1..] {
        product = ops::product(&product, d, BoolOp::And, BOUND).unwrap();
    }
    assert_eq!(c.to_dfa(BOUND).unwrap(), product, "to_dfa is the product");
    assert_eq!(c.is_empty(BOUND).unwrap(), product.is_rejecting());
    assert_eq!(c.reward(false, BOUND).unwrap(), product.reward(false));
    assert_eq!(c.reward(true, BOUND).unwrap(), product.reward(true));

    let shape = CdfaShape {
        batch: 1,
        max_conjuncts: 4,
        max_states: 6,
        n_tokens: k,
    };
    let mut batch = CdfaBatch::new(shape).unwrap();
    let mut scratch = CdfaScratch::default();
    for w in &words {
        let a = product.accepts(w).unwrap();
        assert_eq!(c.accepts(w).unwrap(), a, "acceptance");
        let (u, v) = w.split_at(w.len() / 2);
        let after = c.advance(u).unwrap();
        assert_eq!(after.accepts(v).unwrap(), a, "progression");
        assert_eq!(after.to_dfa(BOUND).unwrap(), product.advance(u).unwrap());
        batch.set(0, &c).unwrap();
        let mut want = c.clone();
        for &t in w {
            batch.advance(&[t], &mut scratch).unwrap();
            want = want.advance(&[t]).unwrap();
            assert_eq!(batch.get(0).unwrap(), want, "batch progression");
            assert_eq!(
                batch.reward(0, false, BOUND).unwrap(),
                want.reward(false, BOUND).unwrap()
            );
        }
    }
});
