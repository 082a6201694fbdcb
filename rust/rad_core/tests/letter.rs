//! LetterWorld through the public API: vector == single envs, seeding independent of batch size
//! and threads, autoreset semantics, task progression.

// Tests index several parallel buffers by env; iterators would hide that.
#![allow(clippy::needless_range_loop)]

use rad_core::dfa::sampler::Sampler;
use rad_core::dfa::Dfa;
use rad_core::env::letter::{Buffers, LetterConfig, LetterVec};
use rad_core::env::{AutoresetMode, Seeds, VecEnv};
use rad_core::rng;
use rand::RngExt;

const MODES: [AutoresetMode; 3] = [
    AutoresetMode::NextStep,
    AutoresetMode::SameStep,
    AutoresetMode::Disabled,
];

fn actions(seed: u64, t: u64, n: usize) -> Vec<i64> {
    let mut r = rng::stream(seed, t);
    (0..n).map(|_| r.random_range(0..4)).collect()
}

/// Row `i` of every buffer, as one comparable record.
fn row(b: &Buffers, i: usize, with_final: bool) -> Vec<i64> {
    let (g, t, s) = (
        b.obs.grid.len() / b.obs.n_states.len(),
        b.obs.transitions.len() / b.obs.n_states.len(),
        b.obs.accepting.len() / b.obs.n_states.len(),
    );
    let mut v: Vec<i64> = b.obs.grid[i * g..(i + 1) * g]
        .iter()
        .map(|&x| x.into())
        .collect();
    v.extend(
        b.obs.transitions[i * t..(i + 1) * t]
            .iter()
            .map(|&x| i64::from(x)),
    );
    v.extend(
        b.obs.accepting[i * s..(i + 1) * s]
            .iter()
            .map(|&x| i64::from(x)),
    );
    v.extend([
        b.obs.n_states[i],
        b.step.reward[i] as i64,
        b.step.terminated[i].into(),
        b.step.truncated[i].into(),
        b.step.label[i],
        b.step.task_changed[i].into(),
        b.step.stepped[i].into(),
        b.step.episode_return[i] as i64,
        b.step.episode_length[i],
        b.step.success[i].into(),
    ]);
    if with_final && (b.step.terminated[i] || b.step.truncated[i]) {
        let f = &b.final_obs;
        v.extend(f.grid[i * g..(i + 1) * g].iter().map(|&x| i64::from(x)));
        v.extend(
            f.transitions[i * t..(i + 1) * t]
                .iter()
                .map(|&x| i64::from(x)),
        );
        v.push(f.n_states[i]);
    }
    v
}

fn cfg(fixed_map: bool) -> LetterConfig {
    LetterConfig {
        fixed_map,
        ..LetterConfig::default()
    }
}

/// Disabled mode needs resets by hand: reset ended envs after each step.
fn step_and_reset(v: &mut LetterVec, a: &[i64], mode: AutoresetMode, b: &mut Buffers) {
    v.step(a, mode, b.out()).unwrap();
    if mode == AutoresetMode::Disabled {
        let ended: Vec<bool> = (0..a.len())
            .map(|i| b.step.terminated[i] || b.step.truncated[i])
            .collect();
        if ended.iter().any(|&e| e) {
            let mut scratch = Buffers::new(a.len(), &v.dims());
            v.reset(Some(&ended), Seeds::Keep, scratch.obs.view())
                .unwrap();
        }
    }
}

#[test]
fn vector_equals_single_envs() {
    for fixed in [true, false] {
        for mode in MODES {
            let n = 5;
            let mut vec = LetterVec::new(cfg(fixed), n, 0).unwrap();
            let mut singles: Vec<LetterVec> = (0..n)
                .map(|i| LetterVec::new(cfg(fixed), 1, i as u64).unwrap())
                .collect();
            let mut bv = Buffers::new(n, &vec.dims());
            let mut bs: Vec<Buffers> = singles.iter().map(|s| Buffers::new(1, &s.dims())).collect();
            vec.reset(None, Seeds::All(42), bv.obs.view()).unwrap();
            for (s, b) in singles.iter_mut().zip(&mut bs) {
                s.reset(None, Seeds::All(42), b.obs.view()).unwrap();
            }
            for t in 0..400 {
                let a = actions(1, t, n);
                step_and_reset(&mut vec, &a, mode, &mut bv);
                for i in 0..n {
                    step_and_reset(&mut singles[i], &a[i..=i], mode, &mut bs[i]);
                    assert_eq!(
                        row(&bv, i, mode == AutoresetMode::SameStep),
                        row(&bs[i], 0, mode == AutoresetMode::SameStep),
                        "{mode:?} fixed={fixed} step {t} env {i}"
                    );
                    assert_eq!(vec.cells(i), singles[i].cells(0));
                }
            }
        }
    }
}

#[test]
fn rollouts_ignore_batch_size_and_threads() {
    let run = |n: usize, threads: usize| -> Vec<Vec<i64>> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            // Fixed maps: per-episode maps are covered above and cost much in debug builds.
            let mut v = LetterVec::new(cfg(true), n, 0).unwrap();
            let mut b = Buffers::new(n, &v.dims());
            v.reset(None, Seeds::All(7), b.obs.view()).unwrap();
            let mut rows = Vec::new();
            for t in 0..90 {
                let mut a = actions(3, t, 2100);
                a.truncate(n);
                v.step(&a, AutoresetMode::SameStep, b.out()).unwrap();
                rows.extend((0..300).step_by(7).map(|i| row(&b, i, true)));
            }
            rows
        })
    };
    // 2100 envs run in parallel chunks (above the threshold); 300 stay serial.
    let base = run(300, 1);
    assert_eq!(run(2100, 1), base);
    assert_eq!(run(2100, 2), base);
}

#[test]
fn next_step_resets_after_the_end() {
    let mut v = LetterVec::new(cfg(true), 16, 0).unwrap();
    let mut b = Buffers::new(16, &v.dims());
    v.reset(None, Seeds::All(0), b.obs.view()).unwrap();
    let mut pending = [false; 16];
    let mut returns = [0f32; 16];
    let mut ended = 0;
    for t in 0..300 {
        v.step(&actions(2, t, 16), AutoresetMode::NextStep, b.out())
            .unwrap();
        for i in 0..16 {
            if pending[i] {
                assert!(!b.step.stepped[i] && b.step.reward[i] == 0.0 && !b.step.terminated[i]);
                assert!(!b.step.truncated[i] && b.step.label[i] == -1);
                assert_eq!(v.elapsed(i), 0);
                assert_eq!(v.agent(i), (0, 0));
                returns[i] = 0.0;
            } else {
                assert!(b.step.stepped[i]);
                returns[i] += b.step.reward[i];
            }
            pending[i] = b.step.terminated[i] || b.step.truncated[i];
            if pending[i] {
                ended += 1;
                assert_eq!(b.step.episode_return[i], returns[i]);
                assert_eq!(b.step.episode_length[i], i64::from(v.elapsed(i)));
                assert_eq!(
                    b.step.success[i],
                    b.step.terminated[i] && b.step.reward[i] > 0.0
                );
                assert!(b.step.episode_length[i] <= 75);
            } else if b.step.stepped[i] {
                // Episode statistics so far, this step included.
                assert_eq!(b.step.episode_return[i], returns[i]);
                assert_eq!(b.step.episode_length[i], i64::from(v.elapsed(i)));
            } else {
                assert_eq!(
                    (b.step.episode_return[i], b.step.episode_length[i]),
                    (0.0, 0)
                );
            }
        }
    }
    assert!(ended > 16);
}

#[test]
fn same_step_keeps_the_final_observation() {
    let n = 32;
    let mut same = LetterVec::new(cfg(true), n, 0).unwrap();
    let mut off = LetterVec::new(cfg(true), n, 0).unwrap();
    let (mut bs, mut bo) = (Buffers::new(n, &same.dims()), Buffers::new(n, &off.dims()));
    same.reset(None, Seeds::All(5), bs.obs.view()).unwrap();
    off.reset(None, Seeds::All(5), bo.obs.view()).unwrap();
    let mut ended = 0;
    for t in 0..200 {
        let a = actions(4, t, n);
        same.step(&a, AutoresetMode::SameStep, bs.out()).unwrap();
        off.step(&a, AutoresetMode::Disabled, bo.out()).unwrap();
        let done: Vec<bool> = (0..n)
            .map(|i| bo.step.terminated[i] || bo.step.truncated[i])
            .collect();
        let g = bs.obs.grid.len() / n;
        for i in 0..n {
            assert_eq!(bs.step.reward[i], bo.step.reward[i]);
            if done[i] {
                ended += 1;
                // The final observation is what the disabled env returned...
                assert_eq!(
                    &bs.final_obs.grid[i * g..(i + 1) * g],
                    &bo.obs.grid[i * g..(i + 1) * g]
                );
                assert_eq!(bs.final_obs.n_states[i], bo.obs.n_states[i]);
                // ...and the returned one starts a new episode.
                assert_eq!(same.elapsed(i), 0);
            }
        }
        if done.iter().any(|&d| d) {
            let mut scratch = Buffers::new(n, &off.dims());
            off.reset(Some(&done), Seeds::Keep, scratch.obs.view())
                .unwrap();
            for i in (0..n).filter(|&i| done[i]) {
                assert_eq!(off.task(i).unwrap(), same.task(i).unwrap());
            }
        }
    }
    assert!(ended > n);
}

#[test]
fn masked_reset_touches_only_masked_envs() {
    let n = 6;
    let mut v = LetterVec::new(cfg(false), n, 0).unwrap();
    let mut b = Buffers::new(n, &v.dims());
    v.reset(None, Seeds::All(1), b.obs.view()).unwrap();
    for t in 0..5 {
        step_and_reset(&mut v, &actions(9, t, n), AutoresetMode::Disabled, &mut b);
    }
    let before: Vec<_> = (0..n)
        .map(|i| {
            (
                v.agent(i),
                v.elapsed(i),
                v.task(i).unwrap(),
                v.cells(i).to_vec(),
            )
        })
        .collect();
    let grid_before = b.obs.grid.clone();
    let mask = [true, false, true, false, false, false];
    let mut o = Buffers::new(n, &v.dims());
    v.reset(Some(&mask), Seeds::Keep, o.obs.view()).unwrap();
    let g = b.obs.grid.len() / n;
    for i in 0..n {
        if mask[i] {
            assert_eq!((v.agent(i), v.elapsed(i)), ((0, 0), 0));
            assert_ne!(v.cells(i), &before[i].3[..]); // a random map is redrawn
        } else {
            let now = (
                v.agent(i),
                v.elapsed(i),
                v.task(i).unwrap(),
                v.cells(i).to_vec(),
            );
            assert_eq!(now, before[i]);
            // Unreset envs report their current observation.
            assert_eq!(
                &o.obs.grid[i * g..(i + 1) * g],
                &grid_before[i * g..(i + 1) * g]
            );
        }
    }
}

#[test]
fn labels_progress_the_task() {
    let n = 8;
    let mut v = LetterVec::new(cfg(true), n, 0).unwrap();
    let mut b = Buffers::new(n, &v.dims());
    v.reset(None, Seeds::All(11), b.obs.view()).unwrap();
    let mut changes = 0;
    for t in 0..300 {
        let before: Vec<Dfa> = (0..n).map(|i| v.task(i).unwrap()).collect();
        let a = actions(6, t, n);
        v.step(&a, AutoresetMode::Disabled, b.out()).unwrap();
        for i in 0..n {
            let (r, c) = v.agent(i);
            let under = v.cells(i)[r * 7 + c];
            assert_eq!(b.step.label[i], i64::from(under));
            let want = if under >= 0 {
                before[i].advance(&[i64::from(under)]).unwrap()
            } else {
                before[i].clone()
            };
            assert_eq!(v.task(i).unwrap(), want);
            assert_eq!(b.step.task_changed[i], want != before[i]);
            changes += usize::from(b.step.task_changed[i]);
            let want_r = if want != before[i] {
                want.reward(false)
            } else {
                0
            };
            assert_eq!(b.step.reward[i], want_r as f32);
            assert_eq!(b.step.terminated[i], want_r != 0);
        }
        let ended: Vec<bool> = (0..n)
            .map(|i| b.step.terminated[i] || b.step.truncated[i])
            .collect();
        if ended.iter().any(|&e| e) {
            let mut o = Buffers::new(n, &v.dims());
            v.reset(Some(&ended), Seeds::Keep, o.obs.view()).unwrap();
        }
    }
    assert!(changes > 20);
}

#[test]
fn a_fixed_task_list_is_used() {
    // Reach letter 0 then letter 1 (others stutter).
    let mut t = vec![0u32; 36];
    t[0] = 1;
    t[12 + 1] = 2;
    for a in 0..12 {
        if a != 1 {
            t[12 + a] = 1;
        }
        t[24 + a] = 2;
    }
    let d = Dfa::new(12, t, vec![false, false, true], 0).unwrap();
    let cfg = LetterConfig {
        sampler: Sampler::list(std::slice::from_ref(&d)).unwrap(),
        max_states: 3,
        ..LetterConfig::default()
    };
    let mut v = LetterVec::new(cfg, 4, 0).unwrap();
    let mut b = Buffers::new(4, &v.dims());
    v.reset(None, Seeds::All(3), b.obs.view()).unwrap();
    for i in 0..4 {
        assert_eq!(v.task(i).unwrap(), d.minimize());
    }
    // A decided task is refused: it could never give a reward.
    let bad = LetterConfig {
        sampler: Sampler::list(&[Dfa::trivial(12, true)]).unwrap(),
        ..LetterConfig::default()
    };
    assert!(LetterVec::new(bad, 1, 0).is_err());
}

#[test]
fn per_env_seeds_match_single_envs() {
    let seeds = [Some(4u64), Some(9), Some(4)];
    let mut v = LetterVec::new(cfg(true), 3, 0).unwrap();
    let mut b = Buffers::new(3, &v.dims());
    v.reset(None, Seeds::PerEnv(&seeds), b.obs.view()).unwrap();
    for (i, s) in seeds.iter().map(|s| s.unwrap()).enumerate() {
        let mut one = LetterVec::new(cfg(true), 1, i as u64).unwrap();
        let mut bo = Buffers::new(1, &one.dims());
        one.reset(None, Seeds::All(s), bo.obs.view()).unwrap();
        assert_eq!(one.cells(0), v.cells(i));
        assert_eq!(one.task(0).unwrap(), v.task(i).unwrap());
    }
    assert_eq!(v.cells(0), v.cells(2));
    assert_ne!(v.cells(0), v.cells(1));
}
