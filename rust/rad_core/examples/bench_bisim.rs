//! Raw-Rust throughput of the bisimulation game (`rad_core::env::bisim`), no Python involved.
//!
//! Run: `cargo run --release -p rad_core --example bench_bisim -- [SECONDS] [N ...]`
//! (defaults: 2 s each at 16, 256 and 1024 envs). RAD pairs, ternary reward, NextStep
//! autoreset, uniformly random actions drawn in Rust. Prints one JSON object per line:
//! `{"num_envs": N, "steps_per_s": ..., "steps_per_cpu_s": ..., "threads": T}`, where
//! `steps_per_cpu_s` divides by the process's CPU time (Linux `/proc/self/stat`), a figure that
//! other load on the machine disturbs less than wall time.

use std::time::Instant;

use rad_core::dfa::sampler::{Generator, Kind, Sampler};
use rad_core::env::bisim::{BisimConfig, BisimVec, Buffers, PairSource};
use rad_core::env::{AutoresetMode, Seeds, VecEnv};
use rad_core::rng;
use rand::RngExt;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seconds: f64 = args.first().map_or(2.0, |s| s.parse().expect("SECONDS"));
    let sizes: Vec<usize> = if args.len() > 1 {
        args[1..].iter().map(|s| s.parse().expect("N")).collect()
    } else {
        vec![16, 256, 1024]
    };
    let sampler = Sampler::Generated(Generator::new(Kind::Rad, 10));
    for n in sizes {
        let source = PairSource::sampler(sampler.clone()).expect("RAD sampler");
        let mut env = BisimVec::new(source, BisimConfig::default(), n, 0).expect("config");
        let k = env.n_tokens();
        let mut buf = Buffers::new(n, &env.dims());
        env.reset(None, Seeds::All(0), buf.obs.view())
            .expect("reset");
        let mut actions = vec![0i64; n];
        let mut g = rng::stream(1, 0);
        let mut step = |env: &mut BisimVec| {
            for a in &mut actions {
                *a = g.random_range(0..k as i64);
            }
            env.step(&actions, AutoresetMode::NextStep, buf.out())
                .expect("step");
        };
        for _ in 0..20 {
            step(&mut env);
        }
        let cpu0 = cpu_seconds();
        let start = Instant::now();
        let mut calls = 0u64;
        while start.elapsed().as_secs_f64() < seconds {
            for _ in 0..10 {
                step(&mut env);
            }
            calls += 10;
        }
        let steps = calls as f64 * n as f64;
        let rate = steps / start.elapsed().as_secs_f64();
        let cpu = match (cpu0, cpu_seconds()) {
            (Some(a), Some(b)) if b > a => format!("{:.0}", steps / (b - a)),
            _ => "null".into(),
        };
        println!(
            "{{\"num_envs\": {n}, \"steps_per_s\": {rate:.0}, \"steps_per_cpu_s\": {cpu}, \
             \"threads\": {}}}",
            rayon::current_num_threads()
        );
    }
}

/// User + system CPU time of this process so far (Linux; `None` elsewhere).
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0) // USER_HZ is 100 on Linux
}
