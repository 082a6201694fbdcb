//! Criterion benchmarks of minimisation on large DFAs: chains (the worst case of Moore's
//! refinement), random DFAs and products, from 10³ to 10⁶ states.
//!
//! Run locally: `cargo bench -p rad_core --bench minimize`. Moore's refinement (the old
//! algorithm, [`Algorithm::Moore`]) is measured beside the default up to 10⁴ states, where it
//! still finishes in seconds.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rad_core::dfa::minimize::{never, Algorithm};
use rad_core::dfa::ops::{self, BoolOp};
use rad_core::dfa::Dfa;
use rad_core::rng;

/// `0 -a-> 1 -a-> … -a-> n-1` (accepting); token `b` stays: minimal, `n` Moore rounds.
fn chain(n: usize) -> Dfa {
    let t = (0..n)
        .flat_map(|q| [(q + 1).min(n - 1) as u32, q as u32])
        .collect();
    let mut acc = vec![false; n];
    acc[n - 1] = true;
    Dfa::new(2, t, acc, 0).unwrap()
}

/// A uniformly random DFA over 10 tokens with a quarter of its states accepting.
fn random(n: usize, seed: u64) -> Dfa {
    let k = 10;
    let mut s = seed;
    let mut draw = |m: usize| {
        s = rng::mix64(s);
        (s % m as u64) as usize
    };
    let t = (0..n * k).map(|_| draw(n) as u32).collect();
    let acc = (0..n).map(|_| draw(4) == 0).collect();
    Dfa::new(k, t, acc, 0).unwrap()
}

/// The unminimised product of two chains of lengths `p` and `q` over tokens {a, b}: the
/// reachable `p × q` grid (accepting when both are done), built without minimising.
fn grid(p: usize, q: usize) -> Dfa {
    let n = p * q;
    let mut t = Vec::with_capacity(2 * n);
    for i in 0..p {
        for j in 0..q {
            t.push(((i + 1).min(p - 1) * q + j) as u32); // a moves the first chain
            t.push((i * q + (j + 1).min(q - 1)) as u32); // b moves the second
        }
    }
    let mut acc = vec![false; n];
    acc[n - 1] = true;
    Dfa::new(2, t, acc, 0).unwrap()
}

fn bench_minimize(c: &mut Criterion) {
    let mut g = c.benchmark_group("minimize");
    g.sample_size(10);
    let sizes = [1_000usize, 10_000, 100_000, 1_000_000];
    let cases: Vec<(&str, usize, Dfa)> = sizes
        .iter()
        .flat_map(|&n| {
            let side = (n as f64).sqrt() as usize;
            [
                ("chain", n, chain(n)),
                ("random", n, random(n, n as u64)),
                ("grid", side * side, grid(side, side)),
            ]
        })
        .collect();
    for (name, n, d) in &cases {
        g.throughput(Throughput::Elements(*n as u64));
        g.bench_with_input(BenchmarkId::new(*name, n), d, |b, d| {
            b.iter(|| d.minimize_by(Algorithm::Auto, &mut never()).unwrap());
        });
        if *n <= 10_000 {
            g.bench_with_input(BenchmarkId::new(format!("{name}_moore"), n), d, |b, d| {
                b.iter(|| d.minimize_by(Algorithm::Moore, &mut never()).unwrap());
            });
        }
    }
    // A product built by `ops::product` (pairs explored, then minimised): two random DFAs.
    let (l, r) = (random(1000, 1), random(1000, 2));
    g.bench_function("product_random_1000x1000", |b| {
        b.iter(|| ops::product(&l, &r, BoolOp::And, 2_000_000).unwrap());
    });
    g.finish();
}

criterion_group!(benches, bench_minimize);
criterion_main!(benches);
