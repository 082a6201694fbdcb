//! Buttons-and-rooms through the public API: same seed ⇒ same rollout whatever the batch size
//! or the number of threads, and the episode bookkeeping of the buttons module docs.

use rad_core::env::buttons::{Buffers, ButtonsVec, Config, Finished, MapSpec};
use rad_core::env::{AutoresetMode, Seeds, VecEnv};
use rad_core::grid::layout::Layout;
use rad_core::grid::Geometry;
use rad_core::rng;
use rand::RngExt;

/// Copy 0's observations and rewards over `steps` steps, its actions drawn from one stream and
/// the other copies' from another, resetting every ended copy by mask (`mode` Disabled) or by
/// autoreset.
fn trace(
    cfg: &Config,
    n: usize,
    steps: usize,
    mode: AutoresetMode,
) -> Vec<(Vec<u8>, Vec<u8>, Vec<f32>)> {
    let mut env = ButtonsVec::new(cfg.clone(), n, 0).unwrap();
    env.set_par_min_envs(2);
    let d = env.dims();
    let a = d.n_agents;
    let mut b = Buffers::new(n, &d);
    env.reset(None, Seeds::All(42), b.obs.view()).unwrap();
    let row = |b: &Buffers, r: Vec<f32>| {
        let g = b.obs.grid.len() / n;
        let t = b.obs.transitions.len() / n;
        (b.obs.grid[..g].to_vec(), b.obs.transitions[..t].to_vec(), r)
    };
    let mut out = vec![row(&b, vec![])];
    let (mut mine, mut rest) = (rng::stream(1, 0), rng::stream(2, n as u64));
    let mut actions = vec![0i64; n * a];
    for _ in 0..steps {
        for (k, x) in actions.iter_mut().enumerate() {
            let r = if k < a { &mut mine } else { &mut rest };
            *x = r.random_range(0..5);
        }
        env.step(&actions, mode, b.out()).unwrap();
        out.push(row(&b, b.step.reward[..a].to_vec()));
        let mask: Vec<bool> = (0..n).map(|i| env.is_ended(i)).collect();
        if mode == AutoresetMode::Disabled && mask.iter().any(|&m| m) {
            env.reset(Some(&mask), Seeds::Keep, b.obs.view()).unwrap();
            if mask[0] {
                out.push(row(&b, vec![]));
            }
        }
    }
    out
}

fn configs() -> Vec<Config> {
    let mut acc = Config::new(MapSpec::Layout(Layout::named("4buttons_4agents").unwrap())).unwrap();
    acc.max_episode_steps = 25;
    acc.finished = Finished::Stop;
    acc.gamma = Some(0.9);
    let mut random = Config::new(MapSpec::Random {
        geometry: Geometry {
            height: 6,
            width: 5,
        },
        n_agents: 3,
        n_tokens: 5,
        n_token_repeat: 2,
    })
    .unwrap();
    random.max_episode_steps = 25;
    vec![acc, random]
}

#[test]
fn same_seed_same_rollout_whatever_the_batch_size() {
    for cfg in configs() {
        for mode in [AutoresetMode::Disabled, AutoresetMode::NextStep] {
            let one = trace(&cfg, 1, 80, mode);
            assert_eq!(one, trace(&cfg, 5, 80, mode));
            assert_eq!(one, trace(&cfg, 600, 80, mode));
        }
    }
}

#[test]
fn same_seed_same_rollout_whatever_the_thread_count() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    for cfg in configs() {
        let many = trace(&cfg, 600, 40, AutoresetMode::Disabled);
        assert_eq!(
            pool.install(|| trace(&cfg, 600, 40, AutoresetMode::Disabled)),
            many
        );
    }
}

#[test]
fn run_random_ends_episodes_and_keeps_buffers_valid() {
    let cfg = Config::new(MapSpec::Layout(Layout::named("2buttons_2agents").unwrap())).unwrap();
    let mut env = ButtonsVec::new(cfg, 64, 0).unwrap();
    let mut b = Buffers::new(64, &env.dims());
    env.reset(None, Seeds::All(0), b.obs.view()).unwrap();
    let episodes = env.run_random(250, 7, &mut b).unwrap();
    assert!(episodes >= 128, "{episodes}"); // 100-step limit: at least two per copy
    assert!(b.obs.grid.iter().all(|&x| x <= 1));
    assert!(b.obs.n_states.iter().all(|&s| (1..=5).contains(&s)));
}
