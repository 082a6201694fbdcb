//! The one parallel driver of the vector envs: envs in fixed-size chunks, stepped on rayon's
//! threads once a batch is large enough.
//!
//! A family keeps its per-env state in chunks of [`CHUNK`] envs (struct-of-arrays inside a
//! chunk, so that a chunk's envs share scratch buffers and stay in cache). [`Chunked::run`]
//! hands each chunk its rows of the output buffers. Because every env draws from its own
//! generator and writes only its own rows, results do not depend on how the batch is split or
//! on the number of threads.
//!
//! [`EnvChunk`] is the one generic single-env step of the single-agent families: a family
//! supplies a [`World`] (its reset, its move, which yields a label, and its observation), a
//! [`TaskLayer`] supplies the task, and the chunk owns the rest — the generators, status,
//! autoreset, the time limit and the common step outputs of the [module contract](super).

use super::buffers::StepOut;
use super::task::{TaskDims, TaskLayer, TaskRows};
use super::{AutoresetMode, Status};
use crate::error::Result;
use crate::rng::{self, Rng};

/// Envs per chunk: a chunk is the unit of work of one thread.
pub const CHUNK: usize = 256;

/// Batches of at least this many envs are split across rayon's threads; smaller ones run on
/// the calling thread, where fork/join costs more than it saves. One step of one env costs
/// 0.1–1 µs in every family, so below this size a call takes well under a millisecond.
pub const PAR_MIN_ENVS: usize = 2048;

/// `N` envs' state in chunks of [`CHUNK`] envs (the last one may be shorter).
#[derive(Clone, Debug)]
pub struct Chunked<C> {
    chunks: Vec<C>,
    n: usize,
    par_min_envs: usize,
}

impl<C: Send> Chunked<C> {
    /// `n` envs; `make(first, len)` builds the chunk of envs `first..first + len`.
    ///
    /// # Errors
    /// The first error of `make`.
    pub fn new(n: usize, mut make: impl FnMut(usize, usize) -> Result<C>) -> Result<Self> {
        let chunks = (0..n.div_ceil(CHUNK))
            .map(|c| make(c * CHUNK, CHUNK.min(n - c * CHUNK)))
            .collect::<Result<_>>()?;
        Ok(Self {
            chunks,
            n,
            par_min_envs: PAR_MIN_ENVS,
        })
    }

    /// Number of envs `N`.
    #[must_use]
    pub fn num_envs(&self) -> usize {
        self.n
    }

    /// Sets the batch size from which [`run`](Chunked::run) goes parallel (tests use 1 to check
    /// that parallel and serial runs agree).
    pub fn set_par_min_envs(&mut self, n: usize) {
        self.par_min_envs = n;
    }

    /// The chunk holding env `i`, and `i`'s index in it.
    ///
    /// # Panics
    /// If `i >= N`.
    #[must_use]
    pub fn locate(&self, i: usize) -> (&C, usize) {
        assert!(i < self.n, "env {i} is outside 0..{}", self.n);
        (&self.chunks[i / CHUNK], i % CHUNK)
    }

    /// Mutable [`locate`](Chunked::locate).
    ///
    /// # Panics
    /// If `i >= N`.
    pub fn locate_mut(&mut self, i: usize) -> (&mut C, usize) {
        assert!(i < self.n, "env {i} is outside 0..{}", self.n);
        (&mut self.chunks[i / CHUNK], i % CHUNK)
    }

    /// The chunks in env order.
    pub fn iter(&self) -> impl Iterator<Item = &C> {
        self.chunks.iter()
    }

    /// Runs `op(chunk, first env of the chunk, its rows of out)` on every chunk, in parallel
    /// for large batches; `split(out, envs)` splits buffers after `envs` rows. Allocates
    /// nothing.
    ///
    /// # Errors
    /// The first error of `op` (other chunks may have run).
    pub fn run<B: Send>(
        &mut self,
        out: B,
        split: &(impl Fn(B, usize) -> (B, B) + Sync),
        op: &(impl Fn(&mut C, usize, B) -> Result<()> + Sync),
    ) -> Result<()> {
        let par = self.n >= self.par_min_envs && rayon::current_num_threads() > 1;
        run(&mut self.chunks, 0, out, par, split, op)
    }
}

fn run<C: Send, B: Send>(
    chunks: &mut [C],
    first: usize,
    out: B,
    par: bool,
    split: &(impl Fn(B, usize) -> (B, B) + Sync),
    op: &(impl Fn(&mut C, usize, B) -> Result<()> + Sync),
) -> Result<()> {
    if let [c] = chunks {
        return op(c, first, out);
    }
    let mid = chunks.len() / 2;
    let (a, b) = chunks.split_at_mut(mid);
    // Every chunk but the last is full, so the first half holds `mid * CHUNK` envs.
    let envs = mid * CHUNK;
    let (oa, ob) = split(out, envs);
    if par {
        let (ra, rb) = rayon::join(
            || run(a, first, oa, par, split, op),
            || run(b, first + envs, ob, par, split, op),
        );
        ra.and(rb)
    } else {
        run(a, first, oa, par, split, op)?;
        run(b, first + envs, ob, par, split, op)
    }
}

/// The world of a single-agent family: everything of an env but its task, for a chunk of envs.
pub trait World: Clone + std::fmt::Debug + Send {
    /// The read-only parts shared by every chunk (options, geometry, buffer sizes).
    type Ctx<'c>: Sync;
    /// The observation buffers; the task part is written by the task layer.
    type Obs<'a>: TaskRows + Send;

    /// Env `j` starts a new episode, drawing from `rng` (before its task is drawn).
    fn reset(&mut self, j: usize, rng: &mut Rng, ctx: &Self::Ctx<'_>);

    /// Env `j` takes `action` (in range); returns the label it reads (a token in range, or −1).
    fn act(&mut self, j: usize, action: usize, ctx: &Self::Ctx<'_>) -> i64;

    /// Writes the world part of env `j`'s observation into row `j` of `out`.
    fn observe(&self, j: usize, ctx: &Self::Ctx<'_>, out: &mut Self::Obs<'_>);

    /// Copies row `j` of every observation buffer of `src` into `dst`.
    fn copy_obs(ctx: &Self::Ctx<'_>, dst: &mut Self::Obs<'_>, src: &Self::Obs<'_>, j: usize);

    /// The sizes of the task observation.
    fn task_dims(ctx: &Self::Ctx<'_>) -> TaskDims;

    /// Episodes are truncated on this step.
    fn max_episode_steps(ctx: &Self::Ctx<'_>) -> u32;
}

/// The common outputs of one env's step (the [module contract](super)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepRow {
    /// The reward.
    pub reward: f32,
    /// The task became accepting or rejecting.
    pub terminated: bool,
    /// The time limit was reached.
    pub truncated: bool,
    /// The label read, −1 for none.
    pub label: i64,
    /// The task changed.
    pub task_changed: bool,
    /// False on a next-step reset.
    pub stepped: bool,
    /// The episode ended with its task accepted.
    pub success: bool,
    /// The episode's return so far.
    pub episode_return: f32,
    /// The episode's length so far.
    pub episode_length: i64,
}

impl StepRow {
    /// The row of an env reset instead of stepped.
    pub const RESET: Self = Self {
        reward: 0.0,
        terminated: false,
        truncated: false,
        label: -1,
        task_changed: false,
        stepped: false,
        success: false,
        episode_return: 0.0,
        episode_length: 0,
    };
}

/// Step buffers holding the common outputs, one row per env.
pub trait StepRows {
    /// Writes row `j`.
    fn set_row(&mut self, j: usize, row: &StepRow);
}

/// Implements [`StepRows`] for a `buffers!` struct with the common step outputs, one per env.
#[macro_export]
macro_rules! step_rows {
    ($Mut:ident) => {
        impl $crate::env::driver::StepRows for $Mut<'_> {
            #[inline(always)]
            fn set_row(&mut self, j: usize, r: &$crate::env::driver::StepRow) {
                self.reward[j] = r.reward;
                self.terminated[j] = r.terminated;
                self.truncated[j] = r.truncated;
                self.label[j] = r.label;
                self.task_changed[j] = r.task_changed;
                self.stepped[j] = r.stepped;
                self.success[j] = r.success;
                self.episode_return[j] = r.episode_return;
                self.episode_length[j] = r.episode_length;
            }
        }
    };
}

/// Up to [`CHUNK`] consecutive envs of a single-agent family: their world, their tasks and
/// their episodes.
#[derive(Clone, Debug)]
pub struct EnvChunk<W, T> {
    /// The world part of every env.
    pub world: W,
    /// The task of every env.
    pub tasks: T,
    /// Each env's generator.
    pub rng: Vec<Rng>,
    /// Each env's status.
    pub status: Vec<Status>,
    /// Steps taken in each env's episode.
    pub t: Vec<u32>,
    /// Each env's return so far.
    pub ret: Vec<f32>,
}

impl<W: World, T: TaskLayer> EnvChunk<W, T> {
    /// The chunk of envs `first..first + len`, env `i` drawing from stream `first_index + i` of
    /// seed 0 until a reset reseeds it.
    ///
    /// # Errors
    /// [`Error::Invalid`](crate::Error::Invalid) from [`TaskLayer::new`].
    pub fn new(world: W, len: usize, first: u64, dims: TaskDims) -> Result<Self> {
        Ok(Self {
            world,
            tasks: T::new(len, dims)?,
            rng: (0..len as u64).map(|j| rng::stream(0, first + j)).collect(),
            status: vec![Status::Fresh; len],
            t: vec![0; len],
            ret: vec![0.0; len],
        })
    }

    /// Number of envs.
    #[must_use]
    pub fn len(&self) -> usize {
        self.status.len()
    }

    /// Whether the chunk has no env.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.status.is_empty()
    }

    /// Starts a new episode of env `j`: its world, then its task.
    #[inline(always)]
    pub fn reset_env(&mut self, j: usize, ctx: &W::Ctx<'_>, src: &T::Source) {
        self.world.reset(j, &mut self.rng[j], ctx);
        self.tasks.draw(j, src, &mut self.rng[j]);
        self.t[j] = 0;
        self.ret[j] = 0.0;
        self.status[j] = Status::Running;
    }

    /// Moves env `j` and progresses its task by the label read.
    #[inline(always)]
    fn step_env(&mut self, j: usize, action: usize, ctx: &W::Ctx<'_>, src: &T::Source) -> StepRow {
        let label = self.world.act(j, action, ctx);
        self.t[j] = self.t[j].saturating_add(1); // an ended env stepped forever must not overflow
        let reward = if label >= 0 {
            self.tasks.advance(j, label as usize, src)
        } else {
            None
        };
        let r = reward.unwrap_or(0) as f32;
        self.ret[j] += r;
        let terminated = r != 0.0;
        let truncated = self.t[j] >= W::max_episode_steps(ctx);
        StepRow {
            reward: r,
            terminated,
            truncated,
            label,
            task_changed: reward.is_some(),
            stepped: true,
            success: (terminated || truncated) && r > 0.0,
            episode_return: self.ret[j],
            episode_length: i64::from(self.t[j]),
        }
    }

    /// Writes env `j`'s observation (world and task) into row `j` of `out`.
    #[inline(always)]
    pub fn write_obs(&self, j: usize, ctx: &W::Ctx<'_>, out: &mut W::Obs<'_>) {
        self.world.observe(j, ctx, out);
        self.tasks.write(j, out.task_row(j, &W::task_dims(ctx)));
    }

    /// Resets the envs of `mask` (all if `None`) and writes every env's observation.
    pub fn reset(
        &mut self,
        mask: Option<&[bool]>,
        ctx: &W::Ctx<'_>,
        src: &T::Source,
        mut out: W::Obs<'_>,
    ) {
        for j in 0..self.len() {
            if mask.is_none_or(|m| m[j]) {
                self.reset_env(j, ctx, src);
            }
            self.write_obs(j, ctx, &mut out);
        }
    }

    /// Steps every env of the chunk under `mode` (statuses checked by the caller): an ended env
    /// is reset instead under next-step autoreset, and reset after writing its final
    /// observation under same-step autoreset.
    pub fn step<S: StepRows>(
        &mut self,
        actions: &[i64],
        mode: AutoresetMode,
        ctx: &W::Ctx<'_>,
        src: &T::Source,
        mut out: StepOut<W::Obs<'_>, S>,
    ) {
        for (j, &action) in actions.iter().enumerate().take(self.len()) {
            if self.status[j] == Status::Ended {
                // Only next-step autoreset gets here (checked): reset, ignoring the action.
                self.reset_env(j, ctx, src);
                out.step.set_row(j, &StepRow::RESET);
                self.write_obs(j, ctx, &mut out.obs);
                continue;
            }
            let row = self.step_env(j, action as usize, ctx, src);
            out.step.set_row(j, &row);
            let done = row.terminated || row.truncated;
            if done {
                self.status[j] = Status::Ended;
                if mode == AutoresetMode::SameStep {
                    if let Some(fin) = out.final_obs.as_mut() {
                        self.write_obs(j, ctx, fin);
                    }
                    self.reset_env(j, ctx, src);
                }
            }
            self.write_obs(j, ctx, &mut out.obs);
            if !done && mode == AutoresetMode::SameStep {
                if let Some(fin) = out.final_obs.as_mut() {
                    W::copy_obs(ctx, fin, &out.obs, j);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fill(n: usize, par_min: usize) -> Vec<usize> {
        let mut c = Chunked::new(n, |first, len| Ok((first, len))).unwrap();
        c.set_par_min_envs(par_min);
        let mut out = vec![0usize; n];
        c.run(
            out.as_mut_slice(),
            &|o: &mut [usize], k| o.split_at_mut(k),
            &|&mut (first, len), at, o: &mut [usize]| {
                assert_eq!((first, len), (at, o.len()));
                for (j, x) in o.iter_mut().enumerate() {
                    *x = at + j;
                }
                Ok(())
            },
        )
        .unwrap();
        out
    }

    #[test]
    fn every_env_gets_its_own_row_serial_or_parallel() {
        for n in [1, CHUNK - 1, CHUNK, CHUNK + 1, 5 * CHUNK + 7] {
            let want: Vec<usize> = (0..n).collect();
            assert_eq!(fill(n, usize::MAX), want);
            assert_eq!(fill(n, 1), want);
        }
    }

    #[test]
    fn locate_finds_the_chunk_and_offset() {
        let c = Chunked::new(CHUNK + 3, |first, len| Ok((first, len))).unwrap();
        assert_eq!(c.locate(CHUNK + 2), (&(CHUNK, 3), 2));
        assert_eq!(c.iter().count(), 2);
    }
}
