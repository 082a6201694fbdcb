//! The one parallel driver of the vector envs: envs in fixed-size chunks, stepped on rayon's
//! threads once a batch is large enough.
//!
//! A family keeps its per-env state in chunks of [`CHUNK`] envs (struct-of-arrays inside a
//! chunk, so that a chunk's envs share scratch buffers and stay in cache). [`Chunked::run`]
//! hands each chunk its rows of the output buffers. Because every env draws from its own
//! generator and writes only its own rows, results do not depend on how the batch is split or
//! on the number of threads.

use crate::error::Result;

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
