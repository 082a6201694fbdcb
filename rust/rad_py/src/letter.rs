//! `rad_envs._core.LetterVec`: the binding of [`rad_core::env::letter::LetterVec`].
//!
//! `reset`/`step` return dicts of fresh numpy arrays named by the core's buffer declarations
//! (Gymnasium's checker rejects reused buffers); `reset_into`/`step_into` write into
//! caller-owned arrays instead (see [`crate::args`]). Every batch call runs with the GIL
//! released.

use numpy::{PyArray, PyArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use pyo3::IntoPyObjectExt;
use rad_core::dfa::sampler::Sampler;
use rad_core::env::letter::{LetterConfig, LetterVec};
use rad_core::env::task::Conjunctions;
use rad_core::env::VecEnv;

use crate::args::{self, count};
use crate::cdfa::{PyCdfa, PyCdfaSampler};
use crate::convert;
use crate::dfa::PyDfa;
use crate::error::ToPyResult;
use crate::sampler::PySampler;

/// The task source of an env's `sampler` argument: a DFA sampler, or a conjunction sampler with
/// the conjunct capacity `max_conjuncts` (default: its largest draw).
///
/// # Errors
/// `TypeError` naming `sampler` for another object; `ValueError` naming `max_conjuncts`.
pub(crate) fn task_source(
    sampler: &Bound<'_, PyAny>,
    max_conjuncts: Option<i64>,
) -> PyResult<(Sampler, Option<Conjunctions>)> {
    if let Ok(s) = sampler.cast::<PySampler>() {
        if max_conjuncts.is_some() {
            return Err(PyValueError::new_err(
                "max_conjuncts: only conjunction tasks have conjuncts; pass a compositional \
                 sampler or leave max_conjuncts out",
            ));
        }
        return Ok((s.get().inner.clone(), None));
    }
    if let Ok(s) = sampler.cast::<PyCdfaSampler>() {
        let inner = &s.get().inner;
        let mut law = Conjunctions::of(inner);
        if let Some(c) = max_conjuncts {
            law.capacity = count("max_conjuncts", c)?;
        }
        return Ok((inner.conjunct.clone(), Some(law)));
    }
    Err(PyTypeError::new_err(format!(
        "sampler: expected a Sampler or a CDFASampler, got {}",
        convert::type_name(sampler)
    )))
}

/// `N` LetterWorld envs stepped in one call (use ``rad_envs.engines.LetterEngine``).
#[pyclass(name = "LetterVec", module = "rad_envs._core")]
pub struct PyLetterVec {
    inner: LetterVec,
    /// Scratch for actions given in another dtype than int64.
    actions: Vec<i64>,
}

#[pymethods]
impl PyLetterVec {
    #[new]
    #[pyo3(signature = (
        num_envs, sampler, *, grid_size = 7, n_letters = 12, repeats = 2, fixed_map = true,
        max_episode_steps = 75, max_states = None, max_conjuncts = None, first_index = 0
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        num_envs: i64,
        sampler: &Bound<'_, PyAny>,
        grid_size: i64,
        n_letters: i64,
        repeats: i64,
        fixed_map: bool,
        max_episode_steps: Option<i64>,
        max_states: Option<i64>,
        max_conjuncts: Option<i64>,
        first_index: i64,
    ) -> PyResult<Self> {
        let (sampler, conjunctions) = task_source(sampler, max_conjuncts)?;
        let max_states = match max_states {
            Some(s) => count("max_states", s)?,
            None => sampler.max_states(),
        };
        let cfg = LetterConfig {
            grid_size: count("grid_size", grid_size)?,
            n_letters: count("n_letters", n_letters)?,
            repeats: count("repeats", repeats)?,
            fixed_map,
            max_episode_steps: args::time_limit(max_episode_steps)?,
            max_states,
            sampler,
            conjunctions,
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

    /// Conjunct capacity of the task observation (None for single-DFA tasks).
    #[getter]
    fn max_conjuncts(&self) -> Option<usize> {
        self.inner.dims().max_conjuncts
    }

    /// Episodes are truncated on this step.
    #[getter]
    fn max_episode_steps(&self) -> Option<u32> {
        args::time_limit_value(self.inner.config().max_episode_steps)
    }

    /// The stream index of env 0.
    #[getter]
    fn first_index(&self) -> u64 {
        self.inner.first_index()
    }

    /// Whether the map is fixed per seed.
    #[getter]
    fn fixed_map(&self) -> bool {
        self.inner.config().fixed_map
    }

    /// Resets the envs selected by ``reset_mask`` (all if None), reseeding them if ``seed`` is
    /// given (an int, or one int or None per env); returns every env's observation as a dict
    /// of fresh arrays (``buffers()`` lists the names).
    #[pyo3(signature = (seed = None, reset_mask = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
        reset_mask: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        args::reset(py, &mut self.inner, seed, reset_mask, None)
    }

    /// Like ``reset``, writing into ``buffers`` (a dict holding at least the observation keys).
    #[pyo3(signature = (buffers, seed = None, reset_mask = None))]
    fn reset_into<'py>(
        &mut self,
        py: Python<'py>,
        buffers: &Bound<'py, PyDict>,
        seed: Option<&Bound<'py, PyAny>>,
        reset_mask: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<()> {
        args::reset(py, &mut self.inner, seed, reset_mask, Some(buffers)).map(drop)
    }

    /// Steps every env (actions: integers in 0..4, one per env); returns a dict of fresh
    /// arrays: the observation, the step outputs and, for ``autoreset_mode="same_step"``, the
    /// final observations (``final_*``, valid in the rows of ended envs).
    #[pyo3(signature = (actions, autoreset_mode = "next_step"))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
        autoreset_mode: &str,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        args::step(
            py,
            &mut self.inner,
            actions,
            autoreset_mode,
            None,
            &mut self.actions,
        )
    }

    /// Like ``step``, writing into caller-owned arrays: ``buffers`` maps each output name to a
    /// C-contiguous array of its dtype and shape (``buffers()``); nothing is allocated.
    #[pyo3(signature = (actions, buffers, autoreset_mode = "next_step"))]
    fn step_into<'py>(
        &mut self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
        buffers: &Bound<'py, PyDict>,
        autoreset_mode: &str,
    ) -> PyResult<()> {
        let (inner, scratch) = (&mut self.inner, &mut self.actions);
        args::step(py, inner, actions, autoreset_mode, Some(buffers), scratch).map(drop)
    }

    /// Every env's state (generators included) as a dict of fresh arrays, for pickling.
    fn save_state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        args::save(py, &self.inner)
    }

    /// Restores a state from ``save_state`` of a batch built alike; a malformed state raises
    /// ``ValueError`` and changes nothing.
    fn load_state<'py>(&mut self, py: Python<'py>, state: &Bound<'py, PyDict>) -> PyResult<()> {
        args::load(py, &mut self.inner, state)
    }

    /// Every buffer: ``{name: (dtype, shape, group)}`` with group ``"obs"``, ``"step"`` or
    /// ``"final"``.
    fn buffers<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        args::layout(py, &self.inner)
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

    /// Env ``i``'s current task: a DFA, or a CDFA for conjunction tasks.
    fn task<'py>(&self, py: Python<'py>, i: i64) -> PyResult<Bound<'py, PyAny>> {
        let i = count("i", i)?;
        if i >= self.inner.num_envs() {
            return Err(PyValueError::new_err(format!(
                "i: {i} is outside 0..{}",
                self.inner.num_envs()
            )));
        }
        if self.inner.has_conjunctions() {
            PyCdfa {
                cdfa: self.inner.conjunction(i).py()?,
            }
            .into_bound_py_any(py)
        } else {
            PyDfa::canonical(self.inner.task(i).py()?).into_bound_py_any(py)
        }
    }

    /// Replaces env ``i``'s current task (a DFA, or a CDFA for conjunction tasks; for scripted
    /// tests).
    fn set_task(&mut self, i: i64, task: &Bound<'_, PyAny>) -> PyResult<()> {
        let i = count("i", i)?;
        if let Ok(d) = task.cast::<PyDfa>() {
            return self.inner.set_task(i, d.get().canon()).py();
        }
        if let Ok(c) = task.cast::<PyCdfa>() {
            return self.inner.set_conjunction(i, &c.get().cdfa).py();
        }
        Err(PyTypeError::new_err(format!(
            "task: expected a DFA or a CDFA, got {}",
            convert::type_name(task)
        )))
    }

    /// Benchmark helper: steps once per row of ``actions`` (``int64 (T, N)``) into buffers
    /// allocated once, in Rust with the GIL released; returns the seconds it took.
    #[pyo3(signature = (actions, autoreset_mode = "next_step"))]
    fn bench(
        &mut self,
        py: Python<'_>,
        actions: &Bound<'_, PyAny>,
        autoreset_mode: &str,
    ) -> PyResult<f64> {
        args::bench(py, &mut self.inner, actions, autoreset_mode)
    }

    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!(
            "LetterVec(num_envs={}, grid_size={}, n_letters={}, repeats={}, fixed_map={}, \
             max_episode_steps={}, max_states={}{})",
            self.inner.num_envs(),
            c.grid_size,
            c.n_letters,
            c.repeats,
            c.fixed_map,
            c.max_episode_steps,
            c.max_states,
            c.conjunctions
                .map_or_else(String::new, |c| format!(", max_conjuncts={}", c.capacity))
        )
    }
}
