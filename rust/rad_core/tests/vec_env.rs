//! The env contract through the public API, the same checks for every family: a saved and
//! loaded batch continues bit-identically, a malformed state is refused with nothing changed,
//! and stepping needs a reset first.

use rad_core::dfa::sampler::{Generator, Kind, Sampler};
use rad_core::env::bisim::{self, BisimConfig, BisimVec, PairSource};
use rad_core::env::buttons::{self, ButtonsVec, Config, MapSpec};
use rad_core::env::letter::{self, LetterConfig, LetterVec};
use rad_core::env::{AutoresetMode, Seeds, VecEnv};
use rad_core::grid::layout::Layout;
use rad_core::grid::Geometry;
use rad_core::rng;
use rad_core::Error;
use rand::RngExt;

/// The tests of one family: `$make(n)` builds a batch of `n` envs of module `$family`, whose
/// actions lie in `0..$n_actions`, `$per_env` per env; `$n_states` names a task's state-count
/// field of its saved state.
macro_rules! contract_tests {
    ($name:ident, $family:ident, $make:expr, $n_actions:expr, $per_env:expr, $n_states:ident) => {
        mod $name {
            use super::*;

            fn actions(t: u64, n: usize) -> Vec<i64> {
                let mut r = rng::stream(77, t);
                (0..n * $per_env)
                    .map(|_| r.random_range(0..$n_actions as i64))
                    .collect()
            }

            #[test]
            fn a_loaded_state_continues_bit_identically() {
                for mode in [AutoresetMode::NextStep, AutoresetMode::SameStep] {
                    let n = 5;
                    let mut a = $make(n);
                    let d = a.dims();
                    let mut ba = $family::Buffers::new(n, &d);
                    a.reset(None, Seeds::All(3), ba.obs.view()).unwrap();
                    for t in 0..40 {
                        a.step(&actions(t, n), mode, ba.out()).unwrap();
                    }
                    let mut saved = $family::StateBuffers::new(n, &d);
                    a.save(saved.view()).unwrap();
                    // A fresh batch with other seeds becomes the saved one.
                    let mut b = $make(n);
                    let mut bb = $family::Buffers::new(n, &d);
                    b.reset(None, Seeds::All(999), bb.obs.view()).unwrap();
                    b.load(saved.clone().view()).unwrap();
                    let mut again = $family::StateBuffers::new(n, &d);
                    b.save(again.view()).unwrap();
                    assert_eq!(saved, again);
                    for t in 40..200 {
                        a.step(&actions(t, n), mode, ba.out()).unwrap();
                        b.step(&actions(t, n), mode, bb.out()).unwrap();
                        assert_eq!(ba.obs, bb.obs, "{mode:?} step {t}");
                        assert_eq!(ba.step, bb.step, "{mode:?} step {t}");
                    }
                }
            }

            #[test]
            fn a_malformed_state_is_refused_and_changes_nothing() {
                let n = 3;
                let mut env = $make(n);
                let d = env.dims();
                let mut b = $family::Buffers::new(n, &d);
                env.reset(None, Seeds::All(1), b.obs.view()).unwrap();
                let mut before = $family::StateBuffers::new(n, &d);
                env.save(before.view()).unwrap();
                let mut bad = before.clone();
                bad.status[2] = 7;
                assert!(matches!(
                    env.load(bad.view()),
                    Err(Error::Invalid { arg: "state", .. })
                ));
                let mut bad = before.clone();
                bad.$n_states[n - 1] = 0;
                assert!(env.load(bad.view()).is_err());
                let mut after = $family::StateBuffers::new(n, &d);
                env.save(after.view()).unwrap();
                assert_eq!(before, after);
            }

            #[test]
            fn same_step_final_obs_is_every_envs_observation_before_autoreset() {
                let n = 6;
                let (mut same, mut off) = ($make(n), $make(n));
                let d = same.dims();
                let (mut bs, mut bo) = ($family::Buffers::new(n, &d), $family::Buffers::new(n, &d));
                same.reset(None, Seeds::All(8), bs.obs.view()).unwrap();
                off.reset(None, Seeds::All(8), bo.obs.view()).unwrap();
                let mut ended = 0;
                for t in 0..150 {
                    let a = actions(t, n);
                    same.step(&a, AutoresetMode::SameStep, bs.out()).unwrap();
                    off.step(&a, AutoresetMode::Disabled, bo.out()).unwrap();
                    assert_eq!(bs.final_obs, bo.obs, "step {t}");
                    let done: Vec<bool> = (0..n).map(|i| off.save_ended(i)).collect();
                    if done.iter().any(|&x| x) {
                        ended += 1;
                        off.reset(Some(&done), Seeds::Keep, bo.obs.view()).unwrap();
                        assert_eq!(bs.obs, bo.obs, "step {t}: the new episodes");
                    }
                }
                assert!(ended > 0);
            }

            #[test]
            fn stepping_needs_a_reset_first() {
                let n = 2;
                let mut env = $make(n);
                let mut b = $family::Buffers::new(n, &env.dims());
                assert_eq!(
                    env.step(&actions(0, n), AutoresetMode::NextStep, b.out()),
                    Err(Error::ResetNeeded {
                        env: 0,
                        ended: false
                    })
                );
            }
        }
    };
}

/// Whether env `i`'s episode has ended, read through the saved state (every family has it).
trait Ended {
    fn save_ended(&self, i: usize) -> bool;
}

macro_rules! ended_via_state {
    ($ty:ty, $family:ident) => {
        impl Ended for $ty {
            fn save_ended(&self, i: usize) -> bool {
                let mut st = $family::StateBuffers::new(self.num_envs(), &self.dims());
                self.save(st.view()).unwrap();
                st.status[i] == 2
            }
        }
    };
}
ended_via_state!(LetterVec, letter);
ended_via_state!(BisimVec, bisim);
ended_via_state!(ButtonsVec, buttons);

fn letterworld(n: usize) -> LetterVec {
    let cfg = LetterConfig {
        fixed_map: false,
        max_episode_steps: 20,
        ..LetterConfig::default()
    };
    LetterVec::new(cfg, n, 0).unwrap()
}

fn game(n: usize) -> BisimVec {
    let source = PairSource::sampler(Sampler::Generated(Generator::new(Kind::Rad, 10))).unwrap();
    BisimVec::new(source, BisimConfig::default(), n, 0).unwrap()
}

fn rooms(n: usize) -> ButtonsVec {
    let mut cfg = Config::new(MapSpec::Layout(Layout::named("2rooms_2agents").unwrap())).unwrap();
    cfg.max_episode_steps = 15;
    cfg.gamma = Some(0.9);
    ButtonsVec::new(cfg, n, 0).unwrap()
}

fn random_maps(n: usize) -> ButtonsVec {
    let mut cfg = Config::new(MapSpec::Random {
        geometry: Geometry {
            height: 5,
            width: 6,
        },
        n_agents: 2,
        n_tokens: 4,
        n_token_repeat: 2,
    })
    .unwrap();
    cfg.max_episode_steps = 15;
    ButtonsVec::new(cfg, n, 0).unwrap()
}

contract_tests!(letterworld_contract, letter, letterworld, 4, 1, n_states);
contract_tests!(bisim_contract, bisim, game, 10, 1, right_n_states);
contract_tests!(layout_contract, buttons, rooms, 5, 2, n_states);
contract_tests!(random_map_contract, buttons, random_maps, 5, 2, n_states);
