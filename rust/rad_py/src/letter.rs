//! `rad_envs._core.LetterVec`: the binding of [`rad_core::env::letter::LetterVec`].
//!
//! `reset`/`step` return fresh numpy arrays (Gymnasium's checker rejects reused buffers);
//! `reset_into`/`step_into` write into caller-owned arrays instead. Every batch call runs with
//! the GIL released.

use std::time::Instant;

use numpy::ndarray::Dim;
use numpy::{
    Element, PyArray, PyArrayDyn, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyReadwriteArrayDyn, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use rad_core::env::letter::{LetterConfig, LetterVec, ObsOut, Seeds, StepOut};
use rad_core::env::AutoresetMode;

use crate::convert;
use crate::dfa::PyDfa;
use crate::error::ToPyResult;
use crate::sampler::PySampler;

fn count(name: &str, v: i64) -> PyResult<usize> {
    usize::try_from(v).map_err(|_| PyValueError::new_err(format!("{name}: must be >= 0, got {v}")))
}

fn mode_of(name: &str) -> PyResult<AutoresetMode> {
    AutoresetMode::from_name(name).py()
}

/// The names of the step outputs, in the order `step` returns them.
const STEP_KEYS: [&str; 13] = [
    "grid",
    "transitions",
    "accepting",
    "n_states",
    "reward",
    "terminated",
    "truncated",
    "label",
    "task_changed",
    "stepped",
    "episode_return",
    "episode_length",
    "success",
];
const FINAL_KEYS: [&str; 4] = [
    "final_grid",
    "final_transitions",
    "final_accepting",
    "final_n_states",
];

/// A fresh zeroed array.
fn fresh<'py, T: Element>(py: Python<'py>, shape: &[usize]) -> Bound<'py, PyArrayDyn<T>> {
    PyArray::zeros(py, Dim(shape.to_vec()), false)
}

/// A fresh uninitialised byte array for an output the core overwrites entirely (the grid and
/// the task table: most of the bytes of a step). Zeroing them first would double the memory
/// traffic of a step.
fn fresh_for_core<'py>(py: Python<'py>, shape: &[usize]) -> Bound<'py, PyArrayDyn<u8>> {
    // SAFETY: `u8` has no invalid bit patterns and no destructor. The array reaches Python only
    // after `LetterVec::reset`/`step` returned `Ok`, and those write every element of the
    // `grid` and `transitions` buffers (the buffer contract of `rad_core::env::letter`); on an
    // error it is dropped unread.
    unsafe { PyArray::new(py, Dim(shape.to_vec()), false) }
}

/// A mutable slice of a C-contiguous numpy array of exactly `shape`, or a clear error naming it.
fn slice_of<'a, T: Element>(
    arr: &'a mut PyReadwriteArrayDyn<'_, T>,
    name: &str,
    shape: &[usize],
) -> PyResult<&'a mut [T]> {
    if arr.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape {shape:?}, got {:?}",
            arr.shape()
        )));
    }
    arr.as_slice_mut()
        .map_err(|_| PyValueError::new_err(format!("{name}: must be C-contiguous")))
}

/// Borrows `buffers[name]` as a writable array of element type `T`.
fn borrow<'py, T: Element>(
    buffers: &Bound<'py, PyDict>,
    name: &str,
) -> PyResult<PyReadwriteArrayDyn<'py, T>> {
    let obj = buffers
        .get_item(name)?
        .ok_or_else(|| PyValueError::new_err(format!("buffers: missing key {name:?}")))?;
    let arr = obj.cast::<PyArrayDyn<T>>().map_err(|_| {
        PyTypeError::new_err(format!(
            "buffers[{name:?}]: expected a numpy array of dtype {}, got {}",
            std::any::type_name::<T>(),
            describe(&obj)
        ))
    })?;
    arr.try_readwrite().map_err(|e| {
        PyValueError::new_err(format!(
            "buffers[{name:?}]: not writable or shared with another buffer ({e})"
        ))
    })
}

fn describe(obj: &Bound<'_, PyAny>) -> String {
    match obj.getattr("dtype") {
        Ok(d) => format!(
            "dtype {}",
            d.str().map_or_else(|_| "?".into(), |s| s.to_string())
        ),
        Err(_) => convert::type_name(obj),
    }
}

/// The seeds argument: `None`, one int, or one int per env.
fn seeds_of(obj: Option<&Bound<'_, PyAny>>, n: usize) -> PyResult<Vec<u64>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(Vec::new());
    };
    let nonneg = |v: i64| {
        u64::try_from(v).map_err(|_| PyValueError::new_err(format!("seed: must be >= 0, got {v}")))
    };
    if let Ok(v) = convert::int(obj, "seed") {
        return Ok(vec![nonneg(v)?]);
    }
    let (values, shape) = convert::int_array(obj, "seed")?;
    if shape != [n] {
        return Err(PyValueError::new_err(format!(
            "seed: expected an int or one int per env (shape ({n},)), got shape {shape:?}"
        )));
    }
    values.into_iter().map(nonneg).collect()
}

fn seeds_view(seeds: &[u64]) -> Seeds<'_> {
    match seeds.len() {
        0 => Seeds::Keep,
        // A list of one seed for one env means the same as that seed.
        1 => Seeds::All(seeds[0]),
        _ => Seeds::PerEnv(seeds),
    }
}

fn mask_of(obj: Option<&Bound<'_, PyAny>>, n: usize) -> PyResult<Option<Vec<bool>>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    let (values, shape) = convert::bool_array(obj, "mask")?;
    if shape != [n] {
        return Err(PyValueError::new_err(format!(
            "mask: expected shape ({n},), got {shape:?}"
        )));
    }
    Ok(Some(values))
}

/// `N` LetterWorld envs stepped in one call (use ``rad_envs.envs.LetterVectorEnv``).
#[pyclass(name = "LetterVec", module = "rad_envs._core")]
pub struct PyLetterVec {
    inner: LetterVec,
    /// Scratch for actions given in another dtype than int64.
    actions: Vec<i64>,
}

impl PyLetterVec {
    /// Reads actions into `self.actions` unless they are already a contiguous int64 vector;
    /// returns them.
    fn with_actions<R>(
        &mut self,
        actions: &Bound<'_, PyAny>,
        f: impl FnOnce(&mut LetterVec, &[i64]) -> PyResult<R>,
    ) -> PyResult<R> {
        let n = self.inner.num_envs();
        if let Ok(arr) = actions.extract::<PyReadonlyArray1<'_, i64>>() {
            if let Ok(s) = arr.as_slice() {
                if s.len() != n {
                    return Err(PyValueError::new_err(format!(
                        "actions: expected shape ({n},), got ({},)",
                        s.len()
                    )));
                }
                return f(&mut self.inner, s);
            }
        }
        let (values, shape) = convert::int_array(actions, "actions")?;
        if shape != [n] {
            return Err(PyValueError::new_err(format!(
                "actions: expected shape ({n},), got {shape:?}"
            )));
        }
        self.actions = values;
        f(&mut self.inner, &self.actions)
    }

    fn obs_shapes(&self) -> [Vec<usize>; 4] {
        let (n, d) = (self.inner.num_envs(), self.inner.dims());
        let g = d.grid_size;
        [
            vec![n, d.channels, g, g],
            vec![n, d.max_states, d.n_tokens],
            vec![n, d.max_states],
            vec![n],
        ]
    }
}

macro_rules! obs_out {
    ($g:expr, $t:expr, $a:expr, $n:expr, $shapes:expr, $names:expr) => {
        ObsOut {
            grid: slice_of(&mut $g, $names[0], &$shapes[0])?,
            transitions: slice_of(&mut $t, $names[1], &$shapes[1])?,
            accepting: slice_of(&mut $a, $names[2], &$shapes[2])?,
            n_states: slice_of(&mut $n, $names[3], &$shapes[3])?,
        }
    };
}

#[pymethods]
impl PyLetterVec {
    #[new]
    #[pyo3(signature = (
        num_envs, sampler, *, grid_size = 7, n_letters = 12, repeats = 2, fixed_map = true,
        max_episode_steps = 75, max_states = None, first_index = 0
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        num_envs: i64,
        sampler: PyRef<'_, PySampler>,
        grid_size: i64,
        n_letters: i64,
        repeats: i64,
        fixed_map: bool,
        max_episode_steps: i64,
        max_states: Option<i64>,
        first_index: i64,
    ) -> PyResult<Self> {
        let sampler = sampler.inner.clone();
        let max_states = match max_states {
            Some(s) => count("max_states", s)?,
            None => sampler.max_states(),
        };
        let cfg = LetterConfig {
            grid_size: count("grid_size", grid_size)?,
            n_letters: count("n_letters", n_letters)?,
            repeats: count("repeats", repeats)?,
            fixed_map,
            max_episode_steps: u32::try_from(max_episode_steps).map_err(|_| {
                PyValueError::new_err(format!(
                    "max_episode_steps: must be in 1..2^32, got {max_episode_steps}"
                ))
            })?,
            max_states,
            sampler,
        };
        let first = u64::try_from(first_index).map_err(|_| {
            PyValueError::new_err(format!("first_index: must be >= 0, got {first_index}"))
        })?;
        let inner = LetterVec::new(cfg, count("num_envs", num_envs)?, first).py()?;
        Ok(Self {
            inner,
            actions: Vec::new(),
        })
    }

    /// Number of envs.
    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }

    /// Side of the torus.
    #[getter]
    fn grid_size(&self) -> usize {
        self.inner.config().grid_size
    }

    /// Number of letters (the task alphabet).
    #[getter]
    fn n_letters(&self) -> usize {
        self.inner.config().n_letters
    }

    /// Cells per letter.
    #[getter]
    fn repeats(&self) -> usize {
        self.inner.config().repeats
    }

    /// Channels of the grid observation (letters, then the agent).
    #[getter]
    fn n_channels(&self) -> usize {
        self.inner.dims().channels
    }

    /// State capacity of the task observation.
    #[getter]
    fn max_states(&self) -> usize {
        self.inner.config().max_states
    }

    /// Episodes are truncated on this step.
    #[getter]
    fn max_episode_steps(&self) -> u32 {
        self.inner.config().max_episode_steps
    }

    /// Whether the map is fixed per seed.
    #[getter]
    fn fixed_map(&self) -> bool {
        self.inner.config().fixed_map
    }

    /// Resets the envs selected by ``mask`` (all if None), reseeding them if ``seed`` is given
    /// (an int, or one int per env); returns every env's observation as fresh arrays
    /// ``(grid, transitions, accepting, n_states)``.
    #[pyo3(signature = (seed = None, mask = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
        mask: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let n = self.inner.num_envs();
        let seeds = seeds_of(seed, n)?;
        let mask = mask_of(mask, n)?;
        let sh = self.obs_shapes();
        let arrs = (
            fresh_for_core(py, &sh[0]),
            fresh_for_core(py, &sh[1]),
            fresh::<bool>(py, &sh[2]),
            fresh::<i64>(py, &sh[3]),
        );
        {
            let (mut g, mut t, mut a, mut c) = (
                arrs.0.readwrite(),
                arrs.1.readwrite(),
                arrs.2.readwrite(),
                arrs.3.readwrite(),
            );
            let out = obs_out!(g, t, a, c, sh, STEP_KEYS);
            let inner = &mut self.inner;
            py.detach(|| inner.reset(seeds_view(&seeds), mask.as_deref(), out))
                .py()?;
        }
        PyTuple::new(
            py,
            [
                arrs.0.into_any(),
                arrs.1.into_any(),
                arrs.2.into_any(),
                arrs.3.into_any(),
            ],
        )
    }

    /// Like ``reset``, writing into ``buffers`` (a dict with the keys ``grid``,
    /// ``transitions``, ``accepting`` and ``n_states``).
    #[pyo3(signature = (buffers, seed = None, mask = None))]
    fn reset_into<'py>(
        &mut self,
        py: Python<'py>,
        buffers: &Bound<'py, PyDict>,
        seed: Option<&Bound<'py, PyAny>>,
        mask: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<()> {
        let n = self.inner.num_envs();
        let seeds = seeds_of(seed, n)?;
        let mask = mask_of(mask, n)?;
        let sh = self.obs_shapes();
        let mut g = borrow::<u8>(buffers, "grid")?;
        let mut t = borrow::<u8>(buffers, "transitions")?;
        let mut a = borrow::<bool>(buffers, "accepting")?;
        let mut c = borrow::<i64>(buffers, "n_states")?;
        let out = obs_out!(g, t, a, c, sh, STEP_KEYS);
        let inner = &mut self.inner;
        py.detach(|| inner.reset(seeds_view(&seeds), mask.as_deref(), out))
            .py()
    }

    /// Steps every env (actions: integers in 0..4, one per env) and returns fresh arrays, in
    /// this order: grid, transitions, accepting, n_states, reward, terminated, truncated, label,
    /// task_changed, stepped, episode_return, episode_length, success, and for
    /// ``autoreset_mode="same_step"`` also final_grid, final_transitions, final_accepting,
    /// final_n_states (rows valid where the episode ended).
    #[pyo3(signature = (actions, autoreset_mode = "next_step"))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
        autoreset_mode: &str,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let mode = mode_of(autoreset_mode)?;
        let n = self.inner.num_envs();
        let sh = self.obs_shapes();
        let obs = (
            fresh_for_core(py, &sh[0]),
            fresh_for_core(py, &sh[1]),
            fresh::<bool>(py, &sh[2]),
            fresh::<i64>(py, &sh[3]),
        );
        let v = [n];
        let reward = fresh::<f32>(py, &v);
        let flags: [Bound<'py, PyArrayDyn<bool>>; 4] = std::array::from_fn(|_| fresh(py, &v));
        let label = fresh::<i64>(py, &v);
        let ep_ret = fresh::<f32>(py, &v);
        let ep_len = fresh::<i64>(py, &v);
        let success = fresh::<bool>(py, &v);
        let fin = (mode == AutoresetMode::SameStep).then(|| {
            (
                fresh::<u8>(py, &sh[0]),
                fresh::<u8>(py, &sh[1]),
                fresh::<bool>(py, &sh[2]),
                fresh::<i64>(py, &sh[3]),
            )
        });
        {
            let (mut g, mut t, mut a, mut c) = (
                obs.0.readwrite(),
                obs.1.readwrite(),
                obs.2.readwrite(),
                obs.3.readwrite(),
            );
            let mut rw = reward.readwrite();
            let mut fl = flags.each_ref().map(|f| f.readwrite());
            let mut lb = label.readwrite();
            let (mut er, mut el, mut su) =
                (ep_ret.readwrite(), ep_len.readwrite(), success.readwrite());
            let mut fin_rw = fin.as_ref().map(|f| {
                (
                    f.0.readwrite(),
                    f.1.readwrite(),
                    f.2.readwrite(),
                    f.3.readwrite(),
                )
            });
            let final_obs = match fin_rw.as_mut() {
                Some((g, t, a, c)) => Some(obs_out!(*g, *t, *a, *c, sh, FINAL_KEYS)),
                None => None,
            };
            let [te, tr, tc, st] = &mut fl;
            let out = StepOut {
                obs: obs_out!(g, t, a, c, sh, STEP_KEYS),
                reward: slice_of(&mut rw, "reward", &v)?,
                terminated: slice_of(te, "terminated", &v)?,
                truncated: slice_of(tr, "truncated", &v)?,
                label: slice_of(&mut lb, "label", &v)?,
                task_changed: slice_of(tc, "task_changed", &v)?,
                stepped: slice_of(st, "stepped", &v)?,
                episode_return: slice_of(&mut er, "episode_return", &v)?,
                episode_length: slice_of(&mut el, "episode_length", &v)?,
                success: slice_of(&mut su, "success", &v)?,
                final_obs,
            };
            self.with_actions(actions, |inner, acts| {
                py.detach(|| inner.step(acts, mode, out)).py()
            })?;
        }
        let [te, tr, tc, st] = flags;
        let mut items = vec![
            obs.0.into_any(),
            obs.1.into_any(),
            obs.2.into_any(),
            obs.3.into_any(),
            reward.into_any(),
            te.into_any(),
            tr.into_any(),
            label.into_any(),
            tc.into_any(),
            st.into_any(),
            ep_ret.into_any(),
            ep_len.into_any(),
            success.into_any(),
        ];
        if let Some(f) = fin {
            items.extend([
                f.0.into_any(),
                f.1.into_any(),
                f.2.into_any(),
                f.3.into_any(),
            ]);
        }
        PyTuple::new(py, items)
    }

    /// Like ``step``, writing into caller-owned arrays: ``buffers`` maps each output name (see
    /// ``step``; the ``final_*`` keys are needed for same-step autoreset only) to a
    /// C-contiguous array of the right dtype and shape. Nothing is allocated.
    #[pyo3(signature = (actions, buffers, autoreset_mode = "next_step"))]
    fn step_into<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
        buffers: &Bound<'py, PyDict>,
        autoreset_mode: &str,
    ) -> PyResult<()> {
        let mode = mode_of(autoreset_mode)?;
        let n = self.inner.num_envs();
        let sh = self.obs_shapes();
        let v = [n];
        let k = STEP_KEYS;
        let mut g = borrow::<u8>(buffers, k[0])?;
        let mut t = borrow::<u8>(buffers, k[1])?;
        let mut a = borrow::<bool>(buffers, k[2])?;
        let mut c = borrow::<i64>(buffers, k[3])?;
        let mut rw = borrow::<f32>(buffers, k[4])?;
        let mut te = borrow::<bool>(buffers, k[5])?;
        let mut tr = borrow::<bool>(buffers, k[6])?;
        let mut lb = borrow::<i64>(buffers, k[7])?;
        let mut tc = borrow::<bool>(buffers, k[8])?;
        let mut st = borrow::<bool>(buffers, k[9])?;
        let mut er = borrow::<f32>(buffers, k[10])?;
        let mut el = borrow::<i64>(buffers, k[11])?;
        let mut su = borrow::<bool>(buffers, k[12])?;
        let mut fin = if mode == AutoresetMode::SameStep {
            Some((
                borrow::<u8>(buffers, FINAL_KEYS[0])?,
                borrow::<u8>(buffers, FINAL_KEYS[1])?,
                borrow::<bool>(buffers, FINAL_KEYS[2])?,
                borrow::<i64>(buffers, FINAL_KEYS[3])?,
            ))
        } else {
            None
        };
        let final_obs = match fin.as_mut() {
            Some((g, t, a, c)) => Some(obs_out!(*g, *t, *a, *c, sh, FINAL_KEYS)),
            None => None,
        };
        let out = StepOut {
            obs: obs_out!(g, t, a, c, sh, k),
            reward: slice_of(&mut rw, k[4], &v)?,
            terminated: slice_of(&mut te, k[5], &v)?,
            truncated: slice_of(&mut tr, k[6], &v)?,
            label: slice_of(&mut lb, k[7], &v)?,
            task_changed: slice_of(&mut tc, k[8], &v)?,
            stepped: slice_of(&mut st, k[9], &v)?,
            episode_return: slice_of(&mut er, k[10], &v)?,
            episode_length: slice_of(&mut el, k[11], &v)?,
            success: slice_of(&mut su, k[12], &v)?,
            final_obs,
        };
        self.with_actions(actions, |inner, acts| {
            py.detach(|| inner.step(acts, mode, out)).py()
        })
    }

    /// The maps: ``int8 [N, G, G]``, the letter on each cell or -1.
    fn cells<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let (n, g) = (self.inner.num_envs(), self.inner.config().grid_size);
        let mut v = Vec::with_capacity(n * g * g);
        for i in 0..n {
            v.extend_from_slice(self.inner.cells(i));
        }
        Ok(PyArray::from_vec(py, v).reshape([n, g, g])?.into_any())
    }

    /// The agents' cells: ``int64 [N, 2]`` as (row, col).
    fn agents<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let n = self.inner.num_envs();
        let mut v = Vec::with_capacity(2 * n);
        for i in 0..n {
            let (r, c) = self.inner.agent(i);
            v.extend([r as i64, c as i64]);
        }
        Ok(PyArray::from_vec(py, v).reshape([n, 2])?.into_any())
    }

    /// Steps taken in each env's current episode: ``int64 [N]``.
    fn elapsed<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        let v: Vec<i64> = (0..self.inner.num_envs())
            .map(|i| i64::from(self.inner.elapsed(i)))
            .collect();
        PyArray::from_vec(py, v).into_any()
    }

    /// Env ``i``'s current task as a DFA.
    fn task(&self, i: i64) -> PyResult<PyDfa> {
        let i = count("i", i)?;
        if i >= self.inner.num_envs() {
            return Err(PyValueError::new_err(format!(
                "i: {i} is outside 0..{}",
                self.inner.num_envs()
            )));
        }
        Ok(PyDfa::canonical(self.inner.task(i)))
    }

    /// Replaces env ``i``'s current task (for scripted tests).
    fn set_task(&mut self, i: i64, dfa: PyRef<'_, PyDfa>) -> PyResult<()> {
        let i = count("i", i)?;
        self.inner.set_task(i, dfa.canon()).py()
    }

    /// Benchmark helper: steps ``actions.shape[0]`` times (row ``t`` holds step ``t``'s actions)
    /// into internal buffers, in Rust with the GIL released; returns the seconds it took.
    #[pyo3(signature = (actions, autoreset_mode = "next_step"))]
    fn bench(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray2<'_, i64>,
        autoreset_mode: &str,
    ) -> PyResult<f64> {
        let mode = mode_of(autoreset_mode)?;
        let n = self.inner.num_envs();
        if actions.shape()[1] != n {
            return Err(PyValueError::new_err(format!(
                "actions: expected shape (T, {n}), got {:?}",
                actions.shape()
            )));
        }
        let acts = actions
            .as_slice()
            .map_err(|_| PyValueError::new_err("actions: must be C-contiguous"))?;
        let mut buf = self.inner.dims().buffers(n);
        let inner = &mut self.inner;
        py.detach(|| {
            let start = Instant::now();
            for row in acts.chunks_exact(n) {
                inner.step(row, mode, buf.step())?;
            }
            Ok(start.elapsed().as_secs_f64())
        })
        .py()
    }

    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!(
            "LetterVec(num_envs={}, grid_size={}, n_letters={}, repeats={}, fixed_map={}, \
             max_episode_steps={}, max_states={})",
            self.inner.num_envs(),
            c.grid_size,
            c.n_letters,
            c.repeats,
            c.fixed_map,
            c.max_episode_steps,
            c.max_states
        )
    }
}
