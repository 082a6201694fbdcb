//! Every env family's step loop allocates nothing once warmed up, resets and new tasks
//! included, with single DFAs and with conjunctions: a global allocator counts the calls of this
//! thread while a test's loop runs.

use std::alloc::{GlobalAlloc, Layout as AllocLayout, System};
use std::cell::Cell;

use rad_core::dfa::cdfa::CdfaSampler;
use rad_core::dfa::sampler::{Generator, Kind, Sampler};
use rad_core::env::bisim::{self, BisimConfig, BisimVec, PairSource};
use rad_core::env::buttons::{self, ButtonsVec, Config, MapSpec, TaskSpec};
use rad_core::env::letter::{self, LetterConfig, LetterVec};
use rad_core::env::task::Conjunctions;
use rad_core::env::{AutoresetMode, Seeds, VecEnv};
use rad_core::grid::layout::Layout;
use rad_core::rng;
use rand::RngExt;

struct Counting;

thread_local! {
    /// Allocations of this thread while counting (`None`: not counting).
    static COUNT: Cell<Option<usize>> = const { Cell::new(None) };
}

fn note() {
    // `try_with`: the thread-local may already be gone while a thread shuts down.
    let _ = COUNT.try_with(|c| {
        if let Some(n) = c.get() {
            c.set(Some(n + 1));
        }
    });
}

// SAFETY: every call forwards to the system allocator unchanged; counting touches only a
// thread-local `Cell` and never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: AllocLayout) -> *mut u8 {
        note();
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: AllocLayout) -> *mut u8 {
        note();
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: AllocLayout, new_size: usize) -> *mut u8 {
        note();
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: AllocLayout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// The allocations `f` makes on this thread.
fn allocations(f: impl FnOnce()) -> usize {
    COUNT.with(|c| c.set(Some(0)));
    f();
    COUNT.with(|c| c.replace(None)).unwrap()
}

/// `$make()` builds a batch of 8 envs of module `$family` (fewer than the parallel driver's
/// chunk, so every step runs on this thread), whose actions lie in `0..$n_actions`, `$per_env`
/// per env. After a warm-up in which the scratch buffers grow to the largest tasks drawn, 2,000
/// steps with hundreds of resets allocate nothing.
macro_rules! allocates_nothing {
    ($name:ident, $family:ident, $make:expr, $n_actions:expr, $per_env:expr) => {
        #[test]
        fn $name() {
            let n = 8;
            let mut v = $make;
            let mut b = $family::Buffers::new(n, &v.dims());
            let mut r = rng::stream(3, 0);
            let actions: Vec<i64> = (0..64 * n * $per_env)
                .map(|_| r.random_range(0..$n_actions as i64))
                .collect();
            let run = |v: &mut _, b: &mut $family::Buffers, steps: usize| {
                let mut ended = 0;
                for t in 0..steps {
                    let w = n * $per_env;
                    let a = &actions[(t % 64) * w..(t % 64 + 1) * w];
                    VecEnv::step(v, a, AutoresetMode::NextStep, b.out()).unwrap();
                    let s = &b.step;
                    ended += (0..n)
                        .filter(|&i| s.terminated[i] || s.truncated[i])
                        .count();
                }
                ended
            };
            v.reset(None, Seeds::All(5), b.obs.view()).unwrap();
            run(&mut v, &mut b, 50_000);
            let mut ended = 0;
            let count = allocations(|| ended = run(&mut v, &mut b, 2_000));
            assert!(ended > 100, "{ended} episodes ended");
            assert_eq!(count, 0, "allocations in 2,000 steps");
        }
    };
}

fn conjunctions_of(sampler: Sampler) -> Option<Conjunctions> {
    Some(Conjunctions::of(&CdfaSampler::new(sampler)))
}

fn rad(max_size: usize) -> Sampler {
    Sampler::Generated(Generator::new(Kind::Rad, max_size))
}

fn rooms(conjunctions: bool) -> ButtonsVec {
    let mut cfg = Config::new(MapSpec::Layout(Layout::named("2rooms_2agents").unwrap())).unwrap();
    cfg.max_episode_steps = 30;
    if conjunctions {
        let TaskSpec::Sampler { sampler, .. } = &cfg.tasks else {
            unreachable!("Config::new draws its tasks")
        };
        cfg.conjunctions = conjunctions_of(sampler.clone());
    }
    ButtonsVec::new(cfg, 8, 0).unwrap()
}

allocates_nothing!(
    letterworld_single_dfas,
    letter,
    LetterVec::new(LetterConfig::default(), 8, 0).unwrap(),
    4,
    1
);
allocates_nothing!(
    letterworld_conjunctions,
    letter,
    LetterVec::new(
        LetterConfig {
            conjunctions: conjunctions_of(LetterConfig::default().sampler),
            ..LetterConfig::default()
        },
        8,
        0
    )
    .unwrap(),
    4,
    1
);
allocates_nothing!(buttons_single_dfas, buttons, rooms(false), 5, 2);
allocates_nothing!(buttons_conjunctions, buttons, rooms(true), 5, 2);
allocates_nothing!(
    bisim_single_dfas,
    bisim,
    BisimVec::new(
        PairSource::sampler(rad(10)).unwrap(),
        BisimConfig::default(),
        8,
        0
    )
    .unwrap(),
    10,
    1
);
allocates_nothing!(
    bisim_conjunctions,
    bisim,
    BisimVec::new(
        PairSource::conjunctions(CdfaSampler::new(rad(10))).unwrap(),
        BisimConfig::default(),
        8,
        0
    )
    .unwrap(),
    10,
    1
);
