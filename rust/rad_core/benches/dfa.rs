//! Criterion benchmarks of the DFA engine on RAD tasks (10 tokens, up to 10 states).
//!
//! Run locally: `cargo bench -p rad_core --bench dfa` (one thread: `RAYON_NUM_THREADS=1`).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use rad_core::dfa::batch::{BatchMut, Shape};
use rad_core::dfa::minimize::Scratch;
use rad_core::dfa::sampler::{Generator, Kind, SampleScratch, Sampler};
use rad_core::dfa::Dfa;
use rad_core::rng;

fn rad() -> Sampler {
    Sampler::Generated(Generator::new(Kind::Rad, 10))
}

fn bench_sample(c: &mut Criterion) {
    let sampler = rad();
    let mut g = c.benchmark_group("rad_sample");
    g.throughput(Throughput::Elements(1));
    let mut scratch = SampleScratch::default();
    let mut i = 0;
    g.bench_function("single", |b| {
        b.iter(|| {
            i += 1;
            sampler.sample(&mut rng::stream(0, i), &mut scratch)
        });
    });
    for n in [1024usize, 4096] {
        let shape = Shape {
            batch: n,
            max_states: 10,
            n_tokens: 10,
        };
        let (mut t, mut a, mut s) = (vec![0u8; n * 100], vec![false; n * 10], vec![1i64; n]);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(format!("batch_{n}"), |b| {
            b.iter(|| {
                BatchMut::new(shape, &mut t, &mut a, &mut s)
                    .unwrap()
                    .sample(&sampler, 1, 0)
            });
        });
    }
    g.finish();
}

fn bench_advance(c: &mut Criterion) {
    let sampler = rad();
    let mut g = c.benchmark_group("advance_canonical");
    for n in [1024usize, 4096] {
        let shape = Shape {
            batch: n,
            max_states: 10,
            n_tokens: 10,
        };
        let (mut t, mut a, mut s) = (vec![0u8; n * 100], vec![false; n * 10], vec![1i64; n]);
        BatchMut::new(shape, &mut t, &mut a, &mut s)
            .unwrap()
            .sample(&sampler, 1, 0)
            .unwrap();
        let tokens: Vec<i64> = (0..n as i64).map(|i| i % 10).collect();
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(format!("batch_{n}"), |b| {
            b.iter_batched_ref(
                || (t.clone(), a.clone(), s.clone()),
                |(t, a, s)| BatchMut::new(shape, t, a, s).unwrap().advance(&tokens),
                BatchSize::LargeInput,
            );
        });
    }
    let d = sampler.sample(&mut rng::stream(0, 0), &mut SampleScratch::default());
    let (mut scratch, mut out) = (Scratch::default(), Dfa::placeholder(10));
    g.throughput(Throughput::Elements(1));
    g.bench_function("single", |b| {
        b.iter(|| d.renumber_into(d.next_state(0, 1), &mut scratch, &mut out))
    });
    g.bench_function("minimize_single", |b| {
        b.iter(|| d.minimize_into(0, &mut scratch, &mut out))
    });
    g.finish();
}

criterion_group!(benches, bench_sample, bench_advance);
criterion_main!(benches);
