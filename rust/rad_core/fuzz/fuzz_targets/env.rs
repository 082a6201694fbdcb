//! The three env families (LetterWorld, buttons-and-rooms, the bisimulation game) through the
//! common `VecEnv` contract, with options, batch sizes (1–4 envs), seeds, reset masks, actions
//! (out-of-range ones included), autoreset modes, buffer lengths and saved states decoded from
//! the fuzzer's bytes. Checked, besides "no panic":
//! - bad options are an `Err` at construction; bad actions, masks, seed lists and buffers are
//!   an `Err` with nothing changed (the saved state is the same before and after), and exactly
//!   when a model of the episode statuses predicts one;
//! - a twin env fed the same calls writes the same outputs, and writes every element (its
//!   buffers are poisoned before each call, the other's zeroed);
//! - envs `1..N` of a batch equal a batch of `N − 1` envs whose stream indices start one
//!   later (rollouts depend on the seed, the env's index and its actions only);
//! - a reset-step row (next-step autoreset) reports `stepped = false`, reward 0, length 0;
//! - a saved state loads into a fresh env that then continues bit-identically; a corrupted
//!   state loads or is refused, never panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rad_core::dfa::cdfa::CdfaSampler;
use rad_core::dfa::sampler::{Generator, Kind, Sampler};
use rad_core::dfa::Dfa;
use rad_core::env::bisim::{BisimConfig, BisimVec, PairSource};
use rad_core::env::buffers::{Dtype, Field, Rows, SliceMut};
use rad_core::env::buttons::{ButtonsVec, Config, Finished, MapSpec, TaskSpec};
use rad_core::env::letter::{LetterConfig, LetterVec};
use rad_core::env::task::Conjunctions;
use rad_core::env::{AutoresetMode, Seeds, Status, StepOut, VecEnv};
use rad_core::grid::layout::Layout;
use rad_core::grid::Geometry;
use rad_core::{Error, Result};
use rad_core_fuzz::Bytes;

/// A few distinct seeds, so that envs seeded alike (and the fixed-map cache) get exercised.
fn seed(b: &mut Bytes<'_>) -> u64 {
    u64::from(b.next() % 8)
}

fn generator(b: &mut Bytes<'_>, n_tokens: usize) -> Generator {
    let kinds = [
        Kind::Reach,
        Kind::ReachAvoid,
        Kind::Rad,
        Kind::Parity,
        Kind::ReachAvoidRedemption,
    ];
    let mut g = Generator::new(kinds[b.range(0, 4)], n_tokens);
    g.min_size = b.range(0, 6);
    g.max_size = b.range(0, 7);
    g.p = if b.bit() { Some(0.5) } else { None };
    g.prob_stutter = [0.0, 0.5, 0.9, 1.0, 1.5][b.range(0, 4)];
    g.max_mutations = b.range(0, 3);
    g
}

/// A small DFA over `k` tokens (any table, its accepting states made sinks: the game refuses
/// other DFAs, as `PairSource::pairs`'s own tests check).
fn dfa(b: &mut Bytes<'_>, k: usize) -> Dfa {
    let n = b.range(1, 4);
    let t = (0..n * k)
        .map(|_| (usize::from(b.next()) % n) as u32)
        .collect();
    let acc = (0..n).map(|_| b.bit()).collect();
    let mut d = Dfa::new(k, t, acc, 0).expect("a valid table");
    d.make_accepting_sinks();
    d
}

/// The family-specific part: how to build an env of the decoded options, and its actions.
trait Family: VecEnv + Sized {
    /// Actions are `0..n_actions`.
    fn n_actions(&self) -> usize;
    /// The family's `set_par_min_envs`.
    fn par_min(&mut self, n: usize);
}

impl Family for LetterVec {
    fn par_min(&mut self, n: usize) {
        self.set_par_min_envs(n);
    }

    fn n_actions(&self) -> usize {
        rad_core::env::letter::N_ACTIONS
    }
}

impl Family for ButtonsVec {
    fn par_min(&mut self, n: usize) {
        self.set_par_min_envs(n);
    }

    fn n_actions(&self) -> usize {
        rad_core::grid::action::N_ACTIONS
    }
}

impl Family for BisimVec {
    fn par_min(&mut self, n: usize) {
        self.set_par_min_envs(n);
    }

    fn n_actions(&self) -> usize {
        self.n_tokens()
    }
}

/// One buffer of any dtype (owned).
#[derive(Clone, Debug)]
enum Part {
    U8(Vec<u8>),
    Bool(Vec<bool>),
    I64(Vec<i64>),
    F32(Vec<f32>),
}

impl Part {
    fn slice(&mut self) -> SliceMut<'_> {
        match self {
            Part::U8(v) => SliceMut::U8(v),
            Part::Bool(v) => SliceMut::Bool(v),
            Part::I64(v) => SliceMut::I64(v),
            Part::F32(v) => SliceMut::F32(v),
        }
    }

    /// Entries `range` of `self` and `other` are equal (floats bit for bit).
    fn rows_eq(&self, other: &Part, a: std::ops::Range<usize>, b: std::ops::Range<usize>) -> bool {
        match (self, other) {
            (Part::U8(x), Part::U8(y)) => x[a] == y[b],
            (Part::Bool(x), Part::Bool(y)) => x[a] == y[b],
            (Part::I64(x), Part::I64(y)) => x[a] == y[b],
            (Part::F32(x), Part::F32(y)) => x[a]
                .iter()
                .zip(&y[b])
                .all(|(p, q)| p.to_bits() == q.to_bits()),
            _ => false,
        }
    }
}

/// Owned buffers for every field of a `Rows` type, built from its field list.
#[derive(Clone, Debug)]
struct Bufs {
    fields: Vec<Field>,
    rows: usize,
    parts: Vec<Part>,
}

impl Bufs {
    fn new(fields: Vec<Field>, rows: usize) -> Self {
        let parts = fields
            .iter()
            .map(|f| {
                let len = rows * f.row_len();
                match f.dtype {
                    Dtype::U8 => Part::U8(vec![0; len]),
                    Dtype::Bool => Part::Bool(vec![false; len]),
                    Dtype::I64 => Part::I64(vec![0; len]),
                    Dtype::F32 => Part::F32(vec![0.0; len]),
                }
            })
            .collect();
        Self {
            fields,
            rows,
            parts,
        }
    }

    /// Zeros everywhere (`poison = false`) or values no env writes where it should.
    fn fill(&mut self, poison: bool) {
        for p in &mut self.parts {
            match p {
                Part::U8(v) => v.fill(if poison { 0xA5 } else { 0 }),
                Part::Bool(v) => v.fill(poison),
                Part::I64(v) => v.fill(if poison { -0x5A5A } else { 0 }),
                Part::F32(v) => v.fill(if poison { f32::NAN } else { 0.0 }),
            }
        }
    }

    fn view<'a, R: Rows<'a>>(&'a mut self) -> R {
        R::from_parts(self.parts.iter_mut().map(Part::slice)).expect("parts in field order")
    }

    /// The view of rows `from..` only.
    fn tail<'a, R: Rows<'a>>(&'a mut self, from: usize, d: &R::Dims) -> R {
        self.view::<R>().split_at(from, d).1
    }

    /// Rows `from..` of `self` equal rows `other_from..` of `other`, for `count` rows.
    fn rows_eq(&self, from: usize, other: &Bufs, other_from: usize, count: usize) -> bool {
        self.fields.iter().enumerate().all(|(i, f)| {
            let r = f.row_len();
            self.parts[i].rows_eq(
                &other.parts[i],
                from * r..(from + count) * r,
                other_from * r..(other_from + count) * r,
            )
        })
    }

    fn all_eq(&self, other: &Bufs) -> bool {
        self.rows == other.rows && self.rows_eq(0, other, 0, self.rows)
    }

    fn part(&self, name: &str) -> &Part {
        let i = self
            .fields
            .iter()
            .position(|f| f.name == name)
            .expect("a field of that name");
        &self.parts[i]
    }

    fn bools(&self, name: &str) -> &[bool] {
        match self.part(name) {
            Part::Bool(v) => v,
            _ => panic!("{name} is not bool"),
        }
    }

    fn has(&self, name: &str) -> bool {
        self.fields.iter().any(|f| f.name == name)
    }

    /// Overwrites byte `at` (of every byte of every part, in order) with `value`.
    fn poke(&mut self, at: usize, value: u8) {
        let total: usize = self.parts.iter().map(part_len).sum();
        if total == 0 {
            return;
        }
        let mut at = at % total;
        for p in &mut self.parts {
            let len = part_len(p);
            if at < len {
                match p {
                    Part::U8(v) => v[at] = value,
                    Part::Bool(v) => v[at] = value & 1 == 1,
                    Part::I64(v) => v[at] = i64::from(value as i8),
                    Part::F32(v) => v[at] = f32::from(value as i8) / 2.0,
                }
                return;
            }
            at -= len;
        }
    }
}

fn part_len(p: &Part) -> usize {
    match p {
        Part::U8(v) => v.len(),
        Part::Bool(v) => v.len(),
        Part::I64(v) => v.len(),
        Part::F32(v) => v.len(),
    }
}

fn obs_fields<E: VecEnv>(d: &E::Dims) -> Vec<Field> {
    <E::Obs<'static> as Rows<'static>>::fields(d)
}

fn step_fields<E: VecEnv>(d: &E::Dims) -> Vec<Field> {
    <E::Step<'static> as Rows<'static>>::fields(d)
}

fn state_fields<E: VecEnv>(d: &E::Dims) -> Vec<Field> {
    <E::State<'static> as Rows<'static>>::fields(d)
}

fn saved<E: VecEnv>(env: &E) -> Bufs {
    let d = env.dims();
    let mut s = Bufs::new(state_fields::<E>(&d), env.num_envs());
    env.save(s.view()).expect("buffers of the right length");
    s
}

/// Everything one step writes, owned.
#[derive(Clone, Debug)]
struct Out {
    obs: Bufs,
    step: Bufs,
    final_obs: Bufs,
}

impl Out {
    fn new<E: VecEnv>(d: &E::Dims, rows: usize) -> Self {
        Self {
            obs: Bufs::new(obs_fields::<E>(d), rows),
            step: Bufs::new(step_fields::<E>(d), rows),
            final_obs: Bufs::new(obs_fields::<E>(d), rows),
        }
    }

    fn fill(&mut self, poison: bool) {
        self.obs.fill(poison);
        self.step.fill(poison);
        self.final_obs.fill(poison);
    }

    fn rows_eq(
        &self,
        from: usize,
        other: &Out,
        other_from: usize,
        count: usize,
        fin: bool,
    ) -> bool {
        self.obs.rows_eq(from, &other.obs, other_from, count)
            && self.step.rows_eq(from, &other.step, other_from, count)
            && (!fin
                || self
                    .final_obs
                    .rows_eq(from, &other.final_obs, other_from, count))
    }
}

/// One step into `out`'s rows `from..` (`from` = 0: all of them).
fn step_into<E: VecEnv>(
    env: &mut E,
    actions: &[i64],
    mode: AutoresetMode,
    with_final: bool,
    out: &mut Out,
    from: usize,
) -> Result<()> {
    let d = env.dims();
    let final_obs = with_final.then(|| out.final_obs.tail(from, &d));
    env.step(
        actions,
        mode,
        StepOut {
            obs: out.obs.tail(from, &d),
            step: out.step.tail(from, &d),
            final_obs,
        },
    )
}

/// The env under test `a`, its twin `b`, the shifted batch `c` (envs `1..N` of `a`), and the
/// model of `a`'s episode statuses.
struct Harness<E, M> {
    make: M,
    n: usize,
    first_index: u64,
    a: E,
    b: E,
    c: Option<E>,
    status: Vec<Status>,
    out_a: Out,
    out_b: Out,
    out_c: Out,
}

impl<E: Family, M: Fn(usize, u64) -> Result<E>> Harness<E, M> {
    fn new(make: M, n: usize, first_index: u64) -> Option<Self> {
        let a = match make(n, first_index) {
            Ok(a) => a,
            Err(e) => {
                assert!(!e.to_string().is_empty());
                return None;
            }
        };
        let b = make(n, first_index).expect("the same options build again");
        let c = (n > 1).then(|| make(n - 1, first_index + 1).expect("a smaller batch builds"));
        let d = a.dims();
        Some(Self {
            out_a: Out::new::<E>(&d, n),
            out_b: Out::new::<E>(&d, n),
            out_c: Out::new::<E>(&d, n),
            make,
            n,
            first_index,
            a,
            b,
            c,
            status: vec![Status::Fresh; n],
        })
    }

    fn agents(&self) -> usize {
        self.a.action_shape().iter().product()
    }

    fn reset(&mut self, bytes: &mut Bytes<'_>) {
        let n = self.n;
        let mask: Option<Vec<bool>> = bytes.bit().then(|| (0..n).map(|_| bytes.bit()).collect());
        let per_env: Vec<Option<u64>> = (0..n).map(|_| bytes.bit().then(|| seed(bytes))).collect();
        let (seeds, bad_seeds) = match bytes.range(0, 7) {
            0..=1 => (Seeds::Keep, false),
            2..=4 => (Seeds::All(seed(bytes)), false),
            5..=6 => (Seeds::PerEnv(&per_env), false),
            // A list of the wrong length.
            _ => (Seeds::PerEnv(&per_env[1..]), true),
        };
        let bad_mask = mask
            .as_ref()
            .is_some_and(|m| (0..n).any(|i| !m[i] && self.status[i] == Status::Fresh));
        let before = saved(&self.a);
        self.out_a.fill(false);
        self.out_b.fill(true);
        let ra = self.a.reset(mask.as_deref(), seeds, self.out_a.obs.view());
        let rb = self.b.reset(mask.as_deref(), seeds, self.out_b.obs.view());
        assert_eq!(ra, rb, "the twin resets alike");
        if bad_mask || bad_seeds {
            let e = ra.expect_err("a bad mask or seed list is refused");
            assert!(
                matches!(
                    e,
                    Error::Invalid {
                        arg: "reset_mask" | "seed",
                        ..
                    }
                ),
                "{e}"
            );
            assert!(
                saved(&self.a).all_eq(&before),
                "a refused reset changes nothing"
            );
            return;
        }
        ra.expect("a valid reset succeeds");
        assert!(
            self.out_a.obs.all_eq(&self.out_b.obs),
            "reset writes every element alike"
        );
        for i in 0..n {
            if mask.as_ref().is_none_or(|m| m[i]) {
                self.status[i] = Status::Running;
            }
        }
        if let Some(c) = &mut self.c {
            let seeds_c = match seeds {
                Seeds::PerEnv(s) => Seeds::PerEnv(&s[1..]),
                s => s,
            };
            self.out_c.fill(true);
            let mask_c = mask.as_ref().map(|m| &m[1..]);
            let d = c.dims();
            c.reset(mask_c, seeds_c, self.out_c.obs.tail(1, &d))
                .expect("the shifted batch resets too");
            assert!(
                self.out_c.obs.rows_eq(1, &self.out_a.obs, 1, n - 1),
                "env i's reset depends on its index, not on the batch"
            );
        }
    }

    fn step(&mut self, bytes: &mut Bytes<'_>, valid_only: bool) {
        let (n, per) = (self.n, self.agents());
        let k = self.a.n_actions() as i64;
        let mut bad_action = false;
        let actions: Vec<i64> = (0..n * per)
            .map(|_| {
                let b = bytes.next();
                if valid_only || b < 0xF0 {
                    i64::from(b) % k
                } else {
                    bad_action = true;
                    [-1, k, k + 1, i64::MIN, i64::MAX, 255, -256, 1 << 40][usize::from(b & 7)]
                }
            })
            .collect();
        let mode = [
            AutoresetMode::NextStep,
            AutoresetMode::SameStep,
            AutoresetMode::Disabled,
        ][bytes.range(0, 2)];
        let same = mode == AutoresetMode::SameStep;
        // Same-step autoreset needs the final observations; leave them out now and then.
        let with_final = same && (valid_only || bytes.next() >= 0x10);
        let needs_reset = (0..n).any(|i| match self.status[i] {
            Status::Fresh => true,
            Status::Ended => mode != AutoresetMode::NextStep,
            Status::Running => false,
        });
        let before = saved(&self.a);
        self.out_a.fill(false);
        self.out_b.fill(true);
        let ra = step_into(&mut self.a, &actions, mode, with_final, &mut self.out_a, 0);
        let rb = step_into(&mut self.b, &actions, mode, with_final, &mut self.out_b, 0);
        assert_eq!(ra, rb, "the twin steps alike");
        if bad_action || needs_reset || (same && !with_final) {
            let e = ra.expect_err("a step the model refuses is refused");
            if bad_action {
                assert!(matches!(e, Error::Invalid { arg: "actions", .. }), "{e}");
            } else if needs_reset {
                assert!(
                    matches!(e, Error::ResetNeeded { .. }) || same && !with_final,
                    "{e}"
                );
            }
            assert!(
                saved(&self.a).all_eq(&before),
                "a refused step changes nothing"
            );
            return;
        }
        ra.expect("a step the model allows succeeds");
        assert!(
            self.out_a.rows_eq(0, &self.out_b, 0, n, same),
            "step writes every element alike"
        );
        self.check_step_rows(mode);
        if let Some(c) = &mut self.c {
            self.out_c.fill(true);
            step_into(c, &actions[per..], mode, with_final, &mut self.out_c, 1)
                .expect("the shifted batch steps too");
            assert!(
                self.out_c.rows_eq(1, &self.out_a, 1, n - 1, same),
                "env i's step depends on its index, not on the batch"
            );
        }
    }

    /// Checks the step outputs against the model and advances it.
    fn check_step_rows(&mut self, mode: AutoresetMode) {
        let s = &self.out_a.step;
        let stepped = s.bools("stepped");
        let (term, trunc) = if s.has("env_terminated") {
            (s.bools("env_terminated"), s.bools("env_truncated"))
        } else {
            (s.bools("terminated"), s.bools("truncated"))
        };
        let lengths = match s.part("episode_length") {
            Part::I64(v) => v.clone(),
            _ => panic!("episode_length is i64"),
        };
        let rewards = match s.part("reward") {
            Part::F32(v) => v.clone(),
            _ => panic!("reward is f32"),
        };
        let per = rewards.len() / self.n;
        for i in 0..self.n {
            if self.status[i] == Status::Ended {
                // Only next-step autoreset steps an ended env: this step resets it.
                assert!(!stepped[i], "a reset step is not a step");
                assert_eq!(lengths[i], 0);
                assert!(rewards[i * per..(i + 1) * per].iter().all(|&r| r == 0.0));
                assert!(!term[i] && !trunc[i]);
                self.status[i] = Status::Running;
                continue;
            }
            assert!(stepped[i]);
            assert!(lengths[i] >= 1);
            assert!(rewards[i * per..(i + 1) * per]
                .iter()
                .all(|r| r.is_finite()));
            if term[i] || trunc[i] {
                self.status[i] = if mode == AutoresetMode::SameStep {
                    Status::Running
                } else {
                    Status::Ended
                };
            }
        }
    }

    /// A buffer of the wrong length is refused, with nothing changed.
    fn wrong_buffers(&mut self, bytes: &mut Bytes<'_>) {
        let d = self.a.dims();
        let rows = if bytes.bit() { self.n + 1 } else { self.n - 1 };
        let mut out = Out::new::<E>(&d, rows);
        let before = saved(&self.a);
        let e = if bytes.bit() {
            self.a.reset(None, Seeds::Keep, out.obs.view())
        } else {
            let actions = vec![0; self.n * self.agents()];
            step_into(
                &mut self.a,
                &actions,
                AutoresetMode::NextStep,
                bytes.bit(),
                &mut out,
                0,
            )
        }
        .expect_err("buffers of another length are refused");
        assert!(matches!(e, Error::Invalid { .. }), "{e}");
        assert!(
            saved(&self.a).all_eq(&before),
            "a refused call changes nothing"
        );
    }

    /// `a`'s saved state loads into a fresh env that then stands in for the twin.
    fn save_load(&mut self) {
        let state = saved(&self.a);
        let mut fresh = (self.make)(self.n, self.first_index).expect("builds again");
        let mut s = state.clone();
        fresh.load(s.view()).expect("a saved state loads");
        assert!(saved(&fresh).all_eq(&state), "load(save()) is the identity");
        self.b = fresh;
    }

    /// A corrupted saved state is loaded or refused (with nothing changed), then stepped.
    fn corrupt_load(&mut self, bytes: &mut Bytes<'_>) {
        let mut state = saved(&self.a);
        for _ in 0..bytes.range(1, 3) {
            let at = usize::from(bytes.next()) << 8 | usize::from(bytes.next());
            state.poke(at, bytes.next());
        }
        let mut env = (self.make)(self.n, self.first_index).expect("builds again");
        let before = saved(&env);
        match env.load(state.view()) {
            Ok(()) => {
                let d = env.dims();
                let mut out = Out::new::<E>(&d, self.n);
                let actions = vec![0; self.n * self.agents()];
                for mode in [AutoresetMode::NextStep, AutoresetMode::SameStep] {
                    let _ = step_into(&mut env, &actions, mode, true, &mut out, 0);
                }
                let _ = env.reset(None, Seeds::Keep, out.obs.view());
            }
            Err(e) => {
                assert!(matches!(e, Error::Invalid { .. }), "{e}");
                assert!(
                    saved(&env).all_eq(&before),
                    "a refused load changes nothing"
                );
            }
        }
    }

    fn run(mut self, bytes: &mut Bytes<'_>) {
        for _ in 0..48 {
            if bytes.is_empty() {
                break;
            }
            match bytes.next() % 16 {
                0..=2 => self.reset(bytes),
                3..=8 => self.step(bytes, false),
                9..=11 => self.step(bytes, true),
                12 if self.n > 1 => self.wrong_buffers(bytes),
                13 => self.save_load(),
                14 => self.corrupt_load(bytes),
                _ => {
                    let threads = bytes.bit();
                    // Steps on rayon's threads must give what one thread gives.
                    self.a.par_min(if threads { 1 } else { usize::MAX });
                }
            }
        }
    }
}

/// Both task layers: single DFAs, or conjunctions (capacity and bound may be too small, which
/// the constructor must refuse cleanly).
fn conjunctions(b: &mut Bytes<'_>) -> Option<Conjunctions> {
    if b.bit() {
        let max_conjuncts = b.range(1, 3);
        Some(Conjunctions {
            min_conjuncts: b.range(1, max_conjuncts),
            max_conjuncts,
            p: b.bit().then_some(0.5),
            max_product_states: 1 << b.range(0, 12),
            capacity: b.range(1, 4),
        })
    } else {
        None
    }
}

fn letter(b: &mut Bytes<'_>, n: usize, first: u64) {
    let n_letters = b.range(0, 6);
    let k = if b.next() < 0xF0 {
        n_letters
    } else {
        n_letters + 1
    };
    let gen = generator(b, k);
    let cfg = LetterConfig {
        grid_size: [3, 5, 7, 4, 9][b.range(0, 4)],
        n_letters,
        repeats: b.range(0, 2),
        fixed_map: b.bit(),
        max_episode_steps: b.range(0, 8) as u32,
        max_states: b.range(1, 12),
        sampler: Sampler::Generated(gen),
        conjunctions: conjunctions(b),
    };
    if let Some(h) = Harness::new(|n, f| LetterVec::new(cfg.clone(), n, f), n, first) {
        h.run(b);
    }
}

fn bisim(b: &mut Bytes<'_>, n: usize, first: u64) {
    let k = b.range(1, 3);
    let source = match b.range(0, 2) {
        0 => PairSource::sampler(Sampler::Generated(generator(b, k))),
        1 => {
            let pairs: Vec<(Dfa, Dfa)> =
                (0..b.range(0, 3)).map(|_| (dfa(b, k), dfa(b, k))).collect();
            PairSource::pairs(&pairs)
        }
        _ => {
            // Conjunction games: the redraw of equivalent pairs and the product bounds.
            let max_conjuncts = b.range(1, 3);
            PairSource::conjunctions(CdfaSampler {
                conjunct: Sampler::Generated(generator(b, k)),
                min_conjuncts: b.range(1, max_conjuncts),
                max_conjuncts,
                p: b.bit().then_some(0.5),
                max_product_states: 1 << b.range(0, 12),
            })
        }
    };
    let source = match source {
        Ok(s) => s,
        Err(e) => {
            assert!(matches!(e, Error::Invalid { .. }), "{e}");
            return;
        }
    };
    let cfg = BisimConfig {
        max_states: b.bit().then(|| b.range(1, 12)),
        binary_reward: b.bit(),
        max_episode_steps: b.range(0, 8) as u32,
        max_conjuncts: b.bit().then(|| b.range(1, 4)),
    };
    if let Some(h) = Harness::new(|n, f| BisimVec::new(source.clone(), cfg, n, f), n, first) {
        h.run(b);
    }
}

fn buttons(b: &mut Bytes<'_>, n: usize, first: u64) {
    let map = match b.range(0, 4) {
        0 => MapSpec::Layout(Layout::named("2buttons_2agents").expect("a named layout")),
        1 => MapSpec::Layout(Layout::named("2rooms_2agents").expect("a named layout")),
        2 => match Layout::parse("[ A ][   ][ 0 ][ 1 ]\n[ B ][ #,a ][ 2 ][ a ]") {
            Ok(l) => MapSpec::Layout(l),
            Err(e) => panic!("the small layout parses: {e}"),
        },
        _ => MapSpec::Random {
            geometry: Geometry {
                height: b.range(1, 6),
                width: b.range(1, 6),
            },
            n_agents: b.range(0, 3),
            n_tokens: b.range(0, 4),
            n_token_repeat: b.range(0, 2),
        },
    };
    let mut cfg = match Config::new(map) {
        Ok(c) => c,
        Err(e) => {
            assert!(matches!(e, Error::Invalid { .. }), "{e}");
            return;
        }
    };
    cfg.max_episode_steps = b.range(0, 8) as u32;
    cfg.binary_reward = b.bit();
    cfg.gamma = b.bit().then_some(0.9);
    cfg.finished = if b.bit() {
        Finished::Act
    } else {
        Finished::Stop
    };
    cfg.phantom_padding = b.bit();
    cfg.wall_channels = b.bit();
    if b.bit() {
        let k = match &cfg.map {
            MapSpec::Layout(l) => l.n_tokens(),
            MapSpec::Random { n_tokens, .. } => *n_tokens,
        };
        let gen = generator(b, k);
        cfg.max_states = b.range(1, 8);
        cfg.tasks = TaskSpec::Sampler {
            sampler: Sampler::Generated(gen),
            trivial: b.bit(),
        };
    }
    cfg.conjunctions = conjunctions(b);
    if let Some(h) = Harness::new(|n, f| ButtonsVec::new(cfg.clone(), n, f), n, first) {
        h.run(b);
    }
}

fuzz_target!(|data: &[u8]| {
    let mut b = Bytes(data);
    let family = b.next();
    let n = b.range(1, 4);
    let first = u64::from(b.next() % 4);
    match family % 3 {
        0 => letter(&mut b, n, first),
        1 => bisim(&mut b, n, first),
        _ => buttons(&mut b, n, first),
    }
});
