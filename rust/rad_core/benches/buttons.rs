//! Buttons-and-rooms env steps per second (all agents acting once = one step), raw Rust.
//!
//! Run locally: `cargo bench -p rad_core --bench buttons`. Each iteration is 100 batched steps of
//! uniform random actions with next-step autoreset, full observations written into
//! preallocated buffers.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rad_core::env::buttons::{Buffers, ButtonsVec, Config, MapSpec};
use rad_core::env::{Seeds, VecEnv};
use rad_core::grid::layout::Layout;

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("buttons_step");
    for name in ["2buttons_2agents", "4rooms_4agents"] {
        for n in [1usize, 64, 1024] {
            let cfg = Config::new(MapSpec::Layout(Layout::named(name).unwrap())).unwrap();
            let mut env = ButtonsVec::new(cfg, n, 0).unwrap();
            let mut bufs = Buffers::new(n, &env.dims());
            env.reset(None, Seeds::All(0), bufs.obs.view()).unwrap();
            group.throughput(Throughput::Elements(100 * n as u64));
            let mut seed = 0;
            group.bench_with_input(BenchmarkId::new(name, n), &n, |b, _| {
                b.iter(|| {
                    seed += 1;
                    env.run_random(100, seed, &mut bufs).unwrap()
                });
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
