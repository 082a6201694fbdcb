//! `rad_envs._core.BisimVec`: the binding of [`rad_core::env::bisim::BisimVec`].
//!
//! `reset`/`step` return dicts of fresh numpy arrays named by the core's buffer declarations;
//! `reset_into`/`step_into` write into caller-owned arrays (see [`crate::args`]).

use numpy::IntoPyArray;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use pyo3::IntoPyObjectExt;
use rad_core::dfa::sampler::{Generator, Kind, Sampler};
use rad_core::env::bisim::{BisimConfig, BisimVec, PairSource};
use rad_core::env::VecEnv;

use crate::args::{self, count};
use crate::cdfa::{PyCdfa, PyCdfaSampler};
use crate::dfa::PyDfa;
use crate::error::ToPyResult;
use crate::sampler::PySampler;

/// ``N`` automata bisimulation games stepped in Rust (use ``rad_envs.engines.BisimEngine``).
#[pyclass(name = "BisimVec", module = "rad_envs._core")]
pub struct PyBisimVec {
    inner: BisimVec,
    actions: Vec<i64>,
}

#[pymethods]
impl PyBisimVec {
    /// ``BisimVec(num_envs, *, sampler=None, pairs=None, max_states=None, max_conjuncts=None,
    /// binary_reward=False, max_episode_steps=100, first_index=0)``; the default sampler is
    /// ``RADSampler()``; a ``CDFASampler`` makes the games conjunction pairs.
    #[new]
    #[pyo3(signature = (num_envs, *, sampler = None, pairs = None, max_states = None,
                        max_conjuncts = None, binary_reward = false,
                        max_episode_steps = Some(100), first_index = 0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        num_envs: i64,
        sampler: Option<&Bound<'_, PyAny>>,
        pairs: Option<&Bound<'_, PyAny>>,
        max_states: Option<i64>,
        max_conjuncts: Option<i64>,
        binary_reward: bool,
        max_episode_steps: Option<i64>,
        first_index: i64,
    ) -> PyResult<Self> {
        let max_states = max_states.map(|s| count("max_states", s)).transpose()?;
        let max_conjuncts = max_conjuncts
            .map(|c| count("max_conjuncts", c))
            .transpose()?;
        let source = match (sampler, pairs) {
            (Some(_), Some(_)) => {
                return Err(PyValueError::new_err(
                    "sampler / pairs: give one source of pairs, not both",
                ))
            }
            (Some(s), None) => {
                if let Ok(c) = s.cast::<PyCdfaSampler>() {
                    let c = c.get().inner.clone();
                    py.detach(|| PairSource::conjunctions(c)).py()?
                } else {
                    let s = s.cast::<PySampler>().map_err(|_| {
                        PyTypeError::new_err(
                            "sampler: expected a rad_envs sampler or compositional sampler \
                             (its .native)",
                        )
                    })?;
                    PairSource::sampler(s.get().inner.clone()).py()?
                }
            }
            (None, Some(p)) => PairSource::pairs(&pair_list(p)?).py()?,
            (None, None) => {
                PairSource::sampler(Sampler::Generated(Generator::new(Kind::Rad, 10))).py()?
            }
        };
        let cfg = BisimConfig {
            max_states,
            max_conjuncts,
            binary_reward,
            max_episode_steps: args::time_limit(max_episode_steps)?,
        };
        let first = u64::try_from(first_index).map_err(|_| {
            PyValueError::new_err(format!("first_index: must be >= 0, got {first_index}"))
        })?;
        Ok(Self {
            inner: BisimVec::new(source, cfg, count("num_envs", num_envs)?, first).py()?,
            actions: Vec::new(),
        })
    }

    /// Number of games.
    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }

    /// State capacity of each observed DFA.
    #[getter]
    fn max_states(&self) -> usize {
        self.inner.max_states()
    }

    /// Size of the alphabet (the number of actions).
    #[getter]
    fn n_tokens(&self) -> usize {
        self.inner.n_tokens()
    }

    /// Whether rewards are binary.
    #[getter]
    fn binary_reward(&self) -> bool {
        self.inner.config().binary_reward
    }

    /// Episodes are truncated after this many steps (None: never).
    #[getter]
    fn max_episode_steps(&self) -> Option<u32> {
        args::time_limit_value(self.inner.config().max_episode_steps)
    }

    /// The stream index of env 0.
    #[getter]
    fn first_index(&self) -> u64 {
        self.inner.first_index()
    }

    /// Resets the games of ``reset_mask`` (all if None); returns every game's observation as a
    /// dict of fresh arrays. ``seed``: None keeps each game's generator, an int seeds game
    /// ``i`` with stream ``first_index + i`` of it, a list gives one seed (or None) per game.
    #[pyo3(signature = (seed = None, reset_mask = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
        reset_mask: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        args::reset(py, &mut self.inner, seed, reset_mask, None)
    }

    /// Like ``reset``, writing into ``buffers``.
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

    /// Plays ``actions[i]`` (a token) in game ``i``; returns a dict of fresh arrays (see
    /// ``buffers()``).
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

    /// Like ``step``, writing into caller-owned ``buffers``.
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

    /// Every buffer: ``{name: (dtype, shape, group)}``.
    fn buffers<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        args::layout(py, &self.inner)
    }

    /// Benchmark helper: steps once per row of ``actions`` (``int64 (T, N)``) in Rust.
    #[pyo3(signature = (actions, autoreset_mode = "next_step"))]
    fn bench(
        &mut self,
        py: Python<'_>,
        actions: &Bound<'_, PyAny>,
        autoreset_mode: &str,
    ) -> PyResult<f64> {
        args::bench(py, &mut self.inner, actions, autoreset_mode)
    }

    /// ``(episode_return float32 [N], episode_length int64 [N])`` of the current episodes.
    fn episode_stats<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let n = self.inner.num_envs();
        let (mut ret, mut len) = (vec![0f32; n], vec![0i64; n]);
        self.inner.episode_stats(&mut ret, &mut len).py()?;
        Ok((
            ret.into_pyarray(py).into_any(),
            len.into_pyarray(py).into_any(),
        ))
    }

    /// Conjunct capacity of conjunction games (None: DFA pairs).
    #[getter]
    fn max_conjuncts(&self) -> Option<usize> {
        self.inner.max_conjuncts()
    }

    /// The current left task of game ``i``: a DFA, or a CDFA in conjunction games.
    fn left<'py>(&self, py: Python<'py>, i: i64) -> PyResult<Bound<'py, PyAny>> {
        self.side(py, i, true)
    }

    /// The current right task of game ``i``: a DFA, or a CDFA in conjunction games.
    fn right<'py>(&self, py: Python<'py>, i: i64) -> PyResult<Bound<'py, PyAny>> {
        self.side(py, i, false)
    }

    /// Steps taken in the current episode of game ``i``.
    fn elapsed(&self, i: i64) -> PyResult<u32> {
        let i = self.check_index(i)?;
        Ok(self.inner.elapsed(i))
    }

    /// Whether game ``i``'s last step ended its episode and it has not been reset since.
    fn is_ended(&self, i: i64) -> PyResult<bool> {
        let i = self.check_index(i)?;
        Ok(self.inner.is_ended(i))
    }
}

impl PyBisimVec {
    fn side<'py>(&self, py: Python<'py>, i: i64, left: bool) -> PyResult<Bound<'py, PyAny>> {
        let i = self.check_index(i)?;
        if self.inner.max_conjuncts().is_some() {
            let (l, r) = self.inner.pair(i).py()?;
            PyCdfa {
                cdfa: if left { l } else { r },
            }
            .into_bound_py_any(py)
        } else {
            let d = if left {
                self.inner.left(i)
            } else {
                self.inner.right(i)
            };
            PyDfa::canonical(d.py()?).into_bound_py_any(py)
        }
    }

    /// `i` as a game index, or a `ValueError` naming it.
    fn check_index(&self, i: i64) -> PyResult<usize> {
        let i = count("i", i)?;
        if i >= self.inner.num_envs() {
            return Err(PyValueError::new_err(format!(
                "i: {i} is outside 0..{}",
                self.inner.num_envs()
            )));
        }
        Ok(i)
    }
}

/// `pairs` as a list of `(DFA, DFA)`.
fn pair_list(obj: &Bound<'_, PyAny>) -> PyResult<Vec<(rad_core::dfa::Dfa, rad_core::dfa::Dfa)>> {
    let mut out = Vec::new();
    for (i, p) in obj
        .try_iter()
        .map_err(|_| PyTypeError::new_err("pairs: expected a sequence of (DFA, DFA) pairs"))?
        .enumerate()
    {
        let p = p?;
        let bad = || PyTypeError::new_err(format!("pairs: item {i} is not a pair of DFAs"));
        let (l, r): (Bound<'_, PyAny>, Bound<'_, PyAny>) = p.extract().map_err(|_| bad())?;
        let l = l.cast::<PyDfa>().map_err(|_| bad())?;
        let r = r.cast::<PyDfa>().map_err(|_| bad())?;
        out.push((l.get().canon().clone(), r.get().canon().clone()));
    }
    Ok(out)
}
