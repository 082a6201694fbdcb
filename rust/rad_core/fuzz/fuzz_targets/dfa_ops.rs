//! The DFA constructor, minimisation and operations on DFAs decoded from the fuzzer's bytes,
//! checking their laws: minimise is idempotent and preserves the language (on sampled words),
//! both refinements agree, canonical forms agree iff bisimilar, products, complements and
//! progressions accept what they should, shortest words are right.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rad_core::dfa::minimize::{never, Algorithm};
use rad_core::dfa::ops::{self, BoolOp};
use rad_core::dfa::Dfa;
use rad_core_fuzz::Bytes;

/// A DFA over `k` tokens of at most `max_n` states, targets mostly near the state (long
/// chains), sometimes anywhere.
fn dfa(b: &mut Bytes<'_>, k: usize, max_n: usize) -> Dfa {
    let n = 1 + usize::from(b.next()) % max_n;
    let mut t = Vec::with_capacity(n * k);
    for q in 0..n {
        for _ in 0..k {
            let x = b.next();
            let target = if x & 0x80 == 0 {
                (q + usize::from(x & 3)) % n // next few states: chains and loops
            } else {
                usize::from(x & 0x7f) % n
            };
            t.push(target as u32);
        }
    }
    let acc = (0..n).map(|_| b.next() & 1 == 1).collect();
    let start = usize::from(b.next()) % n;
    Dfa::new(k, t, acc, start).expect("a valid table")
}

fn word(b: &mut Bytes<'_>, k: usize) -> Vec<i64> {
    let len = usize::from(b.next()) % 12;
    (0..len).map(|_| i64::from(b.next()) % k as i64).collect()
}

/// `d` with its states renumbered by `perm` (from the bytes): a bisimilar copy.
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

fuzz_target!(|data: &[u8]| {
    let mut b = Bytes(data);
    let k = 1 + usize::from(b.next()) % 3;
    // Sizes are bounded so that an execution takes well under a millisecond (Moore's
    // refinement needs up to `n` rounds on a chain): both refinements run explicitly on `l`,
    // and the products (up to 16 × 5 states) pass the size where `minimize` switches from
    // Moore's to Valmari-Lehtinen's (64 reachable states).
    let (l, r) = (dfa(&mut b, k, 16), dfa(&mut b, k, 5));
    let l2 = shuffled(&l, &mut b);
    let words: Vec<Vec<i64>> = (0..4).map(|_| word(&mut b, k)).collect();
    let checked = usize::from(b.next()) % 4;

    let ml = l.minimize();
    let mr = r.minimize();
    assert_eq!(ml.minimize(), ml, "minimize is idempotent");
    assert!(ml.is_canonical());
    assert!(ml.n_states() <= l.n_states());
    let moore = l.minimize_by(Algorithm::Moore, &mut never()).unwrap();
    let vl = l
        .minimize_by(Algorithm::ValmariLehtinen, &mut never())
        .unwrap();
    assert_eq!(moore, ml, "Moore's refinement agrees");
    assert_eq!(vl, ml, "Valmari-Lehtinen's refinement agrees");
    assert_eq!(
        l2.minimize(),
        ml,
        "a renumbered copy has the same canonical form"
    );
    assert!(ops::is_bisimilar(&l, &l2));
    let bisim = ops::is_bisimilar(&l, &r);
    assert_eq!(bisim, ml == mr, "canonical forms agree iff bisimilar");
    let dist = ops::shortest_distinguishing_word(&l, &r).unwrap();
    assert_eq!(dist.is_none(), bisim);
    if let Some(w) = &dist {
        assert_ne!(l.accepts(w).unwrap(), r.accepts(w).unwrap());
    }
    match ops::shortest_accepting_word(&l) {
        Some(w) => assert!(l.accepts(&w).unwrap()),
        None => assert!(l.is_rejecting()),
    }
    let ops_ = [BoolOp::And, BoolOp::Or, BoolOp::Xor, BoolOp::Minus];
    let products: Vec<Dfa> = ops_
        .iter()
        .map(|&op| ops::product(&ml, &r, op, 1 << 16).unwrap())
        .collect();
    // One product's canonical form per execution (each check minimises it again).
    assert!(products[checked].is_canonical());
    let not_l = ops::complement(&l);
    for w in &words {
        let (a, c) = (l.accepts(w).unwrap(), r.accepts(w).unwrap());
        assert_eq!(ml.accepts(w).unwrap(), a, "minimize preserves the language");
        assert_eq!(not_l.accepts(w).unwrap(), !a);
        let want = [a && c, a || c, a ^ c, a && !c];
        for (p, &x) in products.iter().zip(&want) {
            assert_eq!(p.accepts(w).unwrap(), x);
        }
        // Progression: A/u accepts v iff A accepts uv, and stays canonical.
        let (u, v) = w.split_at(w.len() / 2);
        let after = l.advance(u).unwrap();
        assert_eq!(after.accepts(v).unwrap(), a);
        assert_eq!(ml.advance_canonical(u).unwrap(), after);
    }
});
