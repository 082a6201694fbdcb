//! LetterWorld through the public API: vector == single envs, seeding independent of batch size
//! and threads, autoreset semantics, task progression.

// Tests index several parallel buffers by env; iterators would hide that.
#![allow(clippy::needless_range_loop)]

use rad_core::dfa::sampler::Sampler;
use rad_core::dfa::Dfa;
use rad_core::env::letter::{Buffers, LetterConfig, LetterVec, Seeds};
use rad_core::env::AutoresetMode;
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
        b.grid.len() / b.n_states.len(),
        b.transitions.len() / b.n_states.len(),
        b.accepting.len() / b.n_states.len(),
    );
    let mut v: Vec<i64> = b.grid[i * g..(i + 1) * g]
        .iter()
        .map(|&x| x.into())
        .collect();
    v.extend(
        b.transitions[i * t..(i + 1) * t]
            .iter()
            .map(|&x| i64::from(x)),
    );
    v.extend(
        b.accepting[i * s..(i + 1) * s]
            .iter()
            .map(|&x| i64::from(x)),
    );
    v.extend([
        b.n_states[i],
        b.reward[i] as i64,
        b.terminated[i].into(),
        b.truncated[i].into(),
        b.label[i],
        b.task_changed[i].into(),
        b.stepped[i].into(),
        b.episode_return[i] as i64,
        b.episode_length[i],
        b.success[i].into(),
    ]);
    if with_final && (b.terminated[i] || b.truncated[i]) {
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
    v.step(a, mode, b.step()).unwrap();
    if mode == AutoresetMode::Disabled {
        let ended: Vec<bool> = (0..a.len())
            .map(|i| b.terminated[i] || b.truncated[i])
            .collect();
        if ended.iter().any(|&e| e) {
            let mut scratch = v.dims().buffers(a.len());
            v.reset(Seeds::Keep, Some(&ended), scratch.obs()).unwrap();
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
            let mut bv = vec.dims().buffers(n);
            let mut bs: Vec<Buffers> = singles.iter().map(|s| s.dims().buffers(1)).collect();
            vec.reset(Seeds::All(42), None, bv.obs()).unwrap();
            for (s, b) in singles.iter_mut().zip(&mut bs) {
                s.reset(Seeds::All(42), None, b.obs()).unwrap();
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
            let mut b = v.dims().buffers(n);
            v.reset(Seeds::All(7), None, b.obs()).unwrap();
            let mut rows = Vec::new();
            for t in 0..90 {
                let mut a = actions(3, t, 2100);
                a.truncate(n);
                v.step(&a, AutoresetMode::SameStep, b.step()).unwrap();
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
    let mut b = v.dims().buffers(16);
    v.reset(Seeds::All(0), None, b.obs()).unwrap();
    let mut pending = [false; 16];
    let mut returns = [0f32; 16];
    let mut ended = 0;
    for t in 0..300 {
        v.step(&actions(2, t, 16), AutoresetMode::NextStep, b.step())
            .unwrap();
        for i in 0..16 {
            if pending[i] {
                assert!(!b.stepped[i] && b.reward[i] == 0.0 && !b.terminated[i]);
                assert!(!b.truncated[i] && b.label[i] == -1);
                assert_eq!(v.elapsed(i), 0);
                assert_eq!(v.agent(i), (0, 0));
                returns[i] = 0.0;
            } else {
                assert!(b.stepped[i]);
                returns[i] += b.reward[i];
            }
            pending[i] = b.terminated[i] || b.truncated[i];
            if pending[i] {
                ended += 1;
                assert_eq!(b.episode_return[i], returns[i]);
                assert_eq!(b.episode_length[i], i64::from(v.elapsed(i)));
                assert_eq!(b.success[i], b.terminated[i] && b.reward[i] > 0.0);
                assert!(b.episode_length[i] <= 75);
            } else {
                assert_eq!((b.episode_return[i], b.episode_length[i]), (0.0, 0));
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
    let (mut bs, mut bo) = (same.dims().buffers(n), off.dims().buffers(n));
    same.reset(Seeds::All(5), None, bs.obs()).unwrap();
    off.reset(Seeds::All(5), None, bo.obs()).unwrap();
    let mut ended = 0;
    for t in 0..200 {
        let a = actions(4, t, n);
        same.step(&a, AutoresetMode::SameStep, bs.step()).unwrap();
        off.step(&a, AutoresetMode::Disabled, bo.step()).unwrap();
        let done: Vec<bool> = (0..n)
            .map(|i| bo.terminated[i] || bo.truncated[i])
            .collect();
        let g = bs.grid.len() / n;
        for i in 0..n {
            assert_eq!(bs.reward[i], bo.reward[i]);
            if done[i] {
                ended += 1;
                // The final observation is what the disabled env returned...
                assert_eq!(
                    &bs.final_obs.grid[i * g..(i + 1) * g],
                    &bo.grid[i * g..(i + 1) * g]
                );
                assert_eq!(bs.final_obs.n_states[i], bo.n_states[i]);
                // ...and the returned one starts a new episode.
                assert_eq!(same.elapsed(i), 0);
            }
        }
        if done.iter().any(|&d| d) {
            let mut scratch = off.dims().buffers(n);
            off.reset(Seeds::Keep, Some(&done), scratch.obs()).unwrap();
            for i in (0..n).filter(|&i| done[i]) {
                assert_eq!(off.task(i), same.task(i));
            }
        }
    }
    assert!(ended > n);
}

#[test]
fn masked_reset_touches_only_masked_envs() {
    let n = 6;
    let mut v = LetterVec::new(cfg(false), n, 0).unwrap();
    let mut b = v.dims().buffers(n);
    v.reset(Seeds::All(1), None, b.obs()).unwrap();
    for t in 0..5 {
        v.step(&actions(9, t, n), AutoresetMode::Disabled, b.step())
            .unwrap();
    }
    let before: Vec<_> = (0..n)
        .map(|i| (v.agent(i), v.elapsed(i), v.task(i), v.cells(i).to_vec()))
        .collect();
    let grid_before = b.grid.clone();
    let mask = [true, false, true, false, false, false];
    let mut o = v.dims().buffers(n);
    v.reset(Seeds::Keep, Some(&mask), o.obs()).unwrap();
    let g = b.grid.len() / n;
    for i in 0..n {
        if mask[i] {
            assert_eq!((v.agent(i), v.elapsed(i)), ((0, 0), 0));
            assert_ne!(v.cells(i), &before[i].3[..]); // a random map is redrawn
        } else {
            let now = (v.agent(i), v.elapsed(i), v.task(i), v.cells(i).to_vec());
            assert_eq!(now, before[i]);
            // Unreset envs report their current observation.
            assert_eq!(
                &o.grid[i * g..(i + 1) * g],
                &grid_before[i * g..(i + 1) * g]
            );
        }
    }
}

#[test]
fn labels_progress_the_task() {
    let n = 8;
    let mut v = LetterVec::new(cfg(true), n, 0).unwrap();
    let mut b = v.dims().buffers(n);
    v.reset(Seeds::All(11), None, b.obs()).unwrap();
    let mut changes = 0;
    for t in 0..300 {
        let before: Vec<Dfa> = (0..n).map(|i| v.task(i)).collect();
        let a = actions(6, t, n);
        v.step(&a, AutoresetMode::Disabled, b.step()).unwrap();
        for i in 0..n {
            let (r, c) = v.agent(i);
            let under = v.cells(i)[r * 7 + c];
            assert_eq!(b.label[i], i64::from(under));
            let want = if under >= 0 {
                before[i].advance(&[i64::from(under)]).unwrap()
            } else {
                before[i].clone()
            };
            assert_eq!(v.task(i), want);
            assert_eq!(b.task_changed[i], want != before[i]);
            changes += usize::from(b.task_changed[i]);
            let want_r = if want != before[i] {
                want.reward(false)
            } else {
                0
            };
            assert_eq!(b.reward[i], want_r as f32);
            assert_eq!(b.terminated[i], want_r != 0);
        }
        let ended: Vec<bool> = (0..n).map(|i| b.terminated[i] || b.truncated[i]).collect();
        if ended.iter().any(|&e| e) {
            let mut o = v.dims().buffers(n);
            v.reset(Seeds::Keep, Some(&ended), o.obs()).unwrap();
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
    let mut b = v.dims().buffers(4);
    v.reset(Seeds::All(3), None, b.obs()).unwrap();
    for i in 0..4 {
        assert_eq!(v.task(i), d.minimize());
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
    let seeds = [4u64, 9, 4];
    let mut v = LetterVec::new(cfg(true), 3, 0).unwrap();
    let mut b = v.dims().buffers(3);
    v.reset(Seeds::PerEnv(&seeds), None, b.obs()).unwrap();
    for (i, &s) in seeds.iter().enumerate() {
        let mut one = LetterVec::new(cfg(true), 1, i as u64).unwrap();
        let mut bo = one.dims().buffers(1);
        one.reset(Seeds::All(s), None, bo.obs()).unwrap();
        assert_eq!(one.cells(0), v.cells(i));
        assert_eq!(one.task(0), v.task(i));
    }
    assert_eq!(v.cells(0), v.cells(2));
    assert_ne!(v.cells(0), v.cells(1));
}
