//! `rad_envs._core.BisimVec`: the binding of [`rad_core::env::bisim::BisimVec`].
//!
//! The default `reset`/`step` return fresh numpy arrays (Gymnasium refuses observations that
//! share memory across calls); `reset_into`/`step_into` write into caller-owned arrays instead.

use numpy::{
    IntoPyArray, PyArrayMethods, PyReadonlyArray1, PyReadwriteArray1, PyReadwriteArray2,
    PyReadwriteArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rad_core::dfa::sampler::{Generator, Kind, Sampler};
use rad_core::env::bisim::{
    BisimConfig, BisimVec, ObsBuffers, ObsMut, PairSource, Seeds, StepBuffers, StepMut,
    TaskBuffers, TaskMut,
};
use rad_core::env::AutoresetMode;

use crate::dfa::PyDfa;
use crate::error::ToPyResult;
use crate::sampler::{seed_of, PySampler};

/// ``N`` automata bisimulation games stepped in Rust (use ``rad_envs.envs.bisim``).
#[pyclass(name = "BisimVec", module = "rad_envs._core")]
pub struct PyBisimVec {
    inner: BisimVec,
}

/// How `reset` seeds, parsed from Python's `None | int | list[int | None]`.
enum SeedArg {
    Keep,
    Base(u64),
    PerEnv(Vec<Option<u64>>),
}

impl SeedArg {
    fn parse(obj: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let Some(obj) = obj.filter(|o| !o.is_none()) else {
            return Ok(SeedArg::Keep);
        };
        if let Ok(list) = obj.cast::<PyList>() {
            let mut seeds = Vec::with_capacity(list.len());
            for (i, item) in list.iter().enumerate() {
                seeds.push(if item.is_none() {
                    None
                } else {
                    Some(seed_of(seed_int(&item).map_err(|_| {
                        PyTypeError::new_err(format!("seed: item {i} is not an int or None"))
                    })?)?)
                });
            }
            return Ok(SeedArg::PerEnv(seeds));
        }
        Ok(SeedArg::Base(seed_of(seed_int(obj)?)?))
    }

    fn seeds(&self) -> Seeds<'_> {
        match self {
            SeedArg::Keep => Seeds::Keep,
            SeedArg::Base(s) => Seeds::Base(*s),
            SeedArg::PerEnv(v) => Seeds::PerEnv(v),
        }
    }
}

fn seed_int(obj: &Bound<'_, PyAny>) -> PyResult<i64> {
    crate::convert::int(obj, "seed")
}

fn mask_vec(mask: Option<PyReadonlyArray1<'_, bool>>) -> PyResult<Option<Vec<bool>>> {
    mask.map(|m| {
        m.as_slice()
            .map(<[bool]>::to_vec)
            .map_err(|_| PyValueError::new_err("reset_mask: must be C-contiguous"))
    })
    .transpose()
}

fn mode_of(name: &str) -> PyResult<AutoresetMode> {
    AutoresetMode::from_name(name).py()
}

fn positive(value: i64, name: &str) -> PyResult<usize> {
    if value < 1 {
        return Err(PyValueError::new_err(format!(
            "{name}: must be at least 1, got {value}"
        )));
    }
    Ok(value as usize)
}

/// A `{"transitions", "accepting", "n_states"}` dict of fresh arrays for `n` DFAs.
fn task_dict<'py>(
    py: Python<'py>,
    t: TaskBuffers,
    n: usize,
    s: usize,
    k: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item(
        "transitions",
        t.transitions.into_pyarray(py).reshape([n, s, k])?,
    )?;
    d.set_item("accepting", t.accepting.into_pyarray(py).reshape([n, s])?)?;
    d.set_item("n_states", t.n_states.into_pyarray(py))?;
    Ok(d)
}

fn obs_dict<'py>(
    py: Python<'py>,
    o: ObsBuffers,
    n: usize,
    s: usize,
    k: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("left", task_dict(py, o.left, n, s, k)?)?;
    d.set_item("right", task_dict(py, o.right, n, s, k)?)?;
    Ok(d)
}

/// Borrowed numpy arrays of one task buffer, taken from a caller's dict.
struct TaskArrays<'py> {
    transitions: PyReadwriteArray3<'py, u8>,
    accepting: PyReadwriteArray2<'py, bool>,
    n_states: PyReadwriteArray1<'py, i64>,
}

fn item<'py>(d: &Bound<'py, PyDict>, key: &str, ctx: &str) -> PyResult<Bound<'py, PyAny>> {
    d.get_item(key)?
        .ok_or_else(|| PyValueError::new_err(format!("{ctx}: missing key {key:?}")))
}

fn array<'py, T: FromPyObjectOwned<'py>>(
    d: &Bound<'py, PyDict>,
    key: &str,
    ctx: &str,
    want: &str,
) -> PyResult<T> {
    item(d, key, ctx)?.extract::<T>().map_err(|_| {
        PyTypeError::new_err(format!(
            "{ctx}[{key:?}]: expected a writeable {want} numpy array"
        ))
    })
}

impl<'py> TaskArrays<'py> {
    fn from_dict(obj: &Bound<'py, PyAny>, ctx: &str) -> PyResult<Self> {
        let d = obj
            .cast::<PyDict>()
            .map_err(|_| PyTypeError::new_err(format!("{ctx}: expected a dict of arrays")))?;
        Ok(Self {
            transitions: array(d, "transitions", ctx, "3-D uint8")?,
            accepting: array(d, "accepting", ctx, "2-D bool")?,
            n_states: array(d, "n_states", ctx, "1-D int64")?,
        })
    }

    fn view(&mut self, ctx: &str, (n, s, k): (usize, usize, usize)) -> PyResult<TaskMut<'_>> {
        let shapes = (
            self.transitions.shape().to_vec(),
            self.accepting.shape().to_vec(),
            self.n_states.shape().to_vec(),
        );
        if shapes != (vec![n, s, k], vec![n, s], vec![n]) {
            return Err(PyValueError::new_err(format!(
                "{ctx}: expected shapes [{n}, {s}, {k}], [{n}, {s}], [{n}], got {:?}, {:?}, {:?}",
                shapes.0, shapes.1, shapes.2
            )));
        }
        let contiguous = |ok: bool| {
            if ok {
                Ok(())
            } else {
                Err(PyValueError::new_err(format!(
                    "{ctx}: arrays must be C-contiguous"
                )))
            }
        };
        contiguous(
            self.transitions.is_c_contiguous()
                && self.accepting.is_c_contiguous()
                && self.n_states.is_c_contiguous(),
        )?;
        Ok(TaskMut {
            transitions: self.transitions.as_slice_mut().expect("contiguous"),
            accepting: self.accepting.as_slice_mut().expect("contiguous"),
            n_states: self.n_states.as_slice_mut().expect("contiguous"),
        })
    }
}

struct ObsArrays<'py> {
    left: TaskArrays<'py>,
    right: TaskArrays<'py>,
}

impl<'py> ObsArrays<'py> {
    fn from_dict(obj: &Bound<'py, PyAny>, ctx: &str) -> PyResult<Self> {
        let d = obj
            .cast::<PyDict>()
            .map_err(|_| PyTypeError::new_err(format!("{ctx}: expected a dict")))?;
        Ok(Self {
            left: TaskArrays::from_dict(&item(d, "left", ctx)?, &format!("{ctx}[\"left\"]"))?,
            right: TaskArrays::from_dict(&item(d, "right", ctx)?, &format!("{ctx}[\"right\"]"))?,
        })
    }

    fn view(&mut self, ctx: &str, dims: (usize, usize, usize)) -> PyResult<ObsMut<'_>> {
        Ok(ObsMut {
            left: self.left.view(&format!("{ctx}[\"left\"]"), dims)?,
            right: self.right.view(&format!("{ctx}[\"right\"]"), dims)?,
        })
    }
}

fn flat<'a, T: numpy::Element>(
    a: &'a mut PyReadwriteArray1<'_, T>,
    name: &str,
) -> PyResult<&'a mut [T]> {
    a.as_slice_mut()
        .map_err(|_| PyValueError::new_err(format!("{name}: must be a C-contiguous 1-D array")))
}

#[pymethods]
impl PyBisimVec {
    /// ``BisimVec(num_envs, *, sampler=None, pairs=None, max_states=None, binary_reward=False,
    /// max_episode_steps=100)``; the default sampler is ``RADSampler()``.
    #[new]
    #[pyo3(signature = (num_envs, *, sampler = None, pairs = None, max_states = None,
                        binary_reward = false, max_episode_steps = 100))]
    fn new(
        num_envs: i64,
        sampler: Option<&Bound<'_, PyAny>>,
        pairs: Option<&Bound<'_, PyAny>>,
        max_states: Option<i64>,
        binary_reward: bool,
        max_episode_steps: i64,
    ) -> PyResult<Self> {
        let num_envs = positive(num_envs, "num_envs")?;
        let max_steps = positive(max_episode_steps, "max_episode_steps")?;
        let max_episode_steps = u32::try_from(max_steps).map_err(|_| {
            PyValueError::new_err(format!(
                "max_episode_steps: must be below 2**32, got {max_steps}"
            ))
        })?;
        let max_states = max_states.map(|s| positive(s, "max_states")).transpose()?;
        let source = match (sampler, pairs) {
            (Some(_), Some(_)) => {
                return Err(PyValueError::new_err(
                    "sampler / pairs: give one source of pairs, not both",
                ))
            }
            (Some(s), None) => {
                let s = s.cast::<PySampler>().map_err(|_| {
                    PyTypeError::new_err("sampler: expected a rad_envs sampler (its ._core)")
                })?;
                PairSource::sampler(s.get().inner.clone()).py()?
            }
            (None, Some(p)) => PairSource::pairs(&pair_list(p)?).py()?,
            (None, None) => {
                PairSource::sampler(Sampler::Generated(Generator::new(Kind::Rad, 10))).py()?
            }
        };
        let cfg = BisimConfig {
            num_envs,
            max_states,
            binary_reward,
            max_episode_steps,
        };
        Ok(Self {
            inner: BisimVec::new(source, cfg).py()?,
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

    /// Episodes are truncated after this many steps.
    #[getter]
    fn max_episode_steps(&self) -> u32 {
        self.inner.config().max_episode_steps
    }

    /// Reseeds every env (env ``i`` draws its next pairs from stream ``i`` of ``seed``).
    fn seed(&mut self, seed: &Bound<'_, PyAny>) -> PyResult<()> {
        let seed = seed_of(seed_int(seed)?)?;
        self.inner.seed(seed);
        Ok(())
    }

    /// Resets the envs of ``mask`` (all if None) and returns the observation of every env as
    /// ``{"left": {...}, "right": {...}}`` of fresh arrays. ``seed``: None keeps each env's
    /// generator, an int seeds env ``i`` with stream ``i`` of it, a list gives one seed per env.
    #[pyo3(signature = (seed = None, mask = None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
        mask: Option<PyReadonlyArray1<'py, bool>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let seeds = SeedArg::parse(seed)?;
        let mask = mask_vec(mask)?;
        let (n, s, k) = self.dims();
        let mut obs = ObsBuffers::new(n, s, k);
        let inner = &mut self.inner;
        py.detach(|| inner.reset(mask.as_deref(), seeds.seeds(), obs.view()))
            .py()?;
        obs_dict(py, obs, n, s, k)
    }

    /// ``reset`` writing into ``out``, a dict shaped like ``reset``'s result.
    #[pyo3(signature = (out, seed = None, mask = None))]
    fn reset_into<'py>(
        &mut self,
        py: Python<'py>,
        out: &Bound<'py, PyAny>,
        seed: Option<&Bound<'py, PyAny>>,
        mask: Option<PyReadonlyArray1<'py, bool>>,
    ) -> PyResult<()> {
        let seeds = SeedArg::parse(seed)?;
        let mask = mask_vec(mask)?;
        let dims = self.dims();
        let mut arrays = ObsArrays::from_dict(out, "out")?;
        let obs = arrays.view("out", dims)?;
        let inner = &mut self.inner;
        py.detach(|| inner.reset(mask.as_deref(), seeds.seeds(), obs))
            .py()
    }

    /// Steps every game; returns ``(obs, reward, terminated, truncated, episode_return,
    /// episode_length, final_obs)`` in fresh arrays (``final_obs`` is None unless
    /// ``autoreset_mode`` is ``"same_step"``).
    #[pyo3(signature = (actions, autoreset_mode = "next_step"))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
        autoreset_mode: &str,
    ) -> PyResult<Bound<'py, pyo3::types::PyTuple>> {
        let mode = mode_of(autoreset_mode)?;
        let actions = actions
            .as_slice()
            .map_err(|_| PyValueError::new_err("actions: must be C-contiguous"))?;
        let (n, s, k) = self.dims();
        let mut out = StepBuffers::new(n, s, k, mode == AutoresetMode::SameStep);
        let inner = &mut self.inner;
        py.detach(|| inner.step(actions, mode, out.view())).py()?;
        let final_obs = match out.final_obs {
            Some(f) => obs_dict(py, f, n, s, k)?.into_any(),
            None => py.None().into_bound(py),
        };
        pyo3::types::PyTuple::new(
            py,
            [
                obs_dict(py, out.obs, n, s, k)?.into_any(),
                out.reward.into_pyarray(py).into_any(),
                out.terminated.into_pyarray(py).into_any(),
                out.truncated.into_pyarray(py).into_any(),
                out.episode_return.into_pyarray(py).into_any(),
                out.episode_length.into_pyarray(py).into_any(),
                final_obs,
            ],
        )
    }

    /// ``step`` writing into caller-owned arrays: ``out`` holds ``"obs"`` (shaped like
    /// ``reset``'s result), ``"reward"`` (float32), ``"terminated"``, ``"truncated"`` (bool),
    /// ``"episode_return"`` (float32), ``"episode_length"`` (int64), and for ``"same_step"``
    /// also ``"final_obs"``.
    #[pyo3(signature = (actions, out, autoreset_mode = "next_step"))]
    fn step_into<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
        out: &Bound<'py, PyAny>,
        autoreset_mode: &str,
    ) -> PyResult<()> {
        let mode = mode_of(autoreset_mode)?;
        let actions = actions
            .as_slice()
            .map_err(|_| PyValueError::new_err("actions: must be C-contiguous"))?;
        let dims = self.dims();
        let d = out
            .cast::<PyDict>()
            .map_err(|_| PyTypeError::new_err("out: expected a dict of arrays"))?;
        let mut obs = ObsArrays::from_dict(&item(d, "obs", "out")?, "out[\"obs\"]")?;
        let mut fin = match d.get_item("final_obs")? {
            Some(f) if !f.is_none() => Some(ObsArrays::from_dict(&f, "out[\"final_obs\"]")?),
            _ => None,
        };
        let mut reward: PyReadwriteArray1<'py, f32> = array(d, "reward", "out", "1-D float32")?;
        let mut term: PyReadwriteArray1<'py, bool> = array(d, "terminated", "out", "1-D bool")?;
        let mut trunc: PyReadwriteArray1<'py, bool> = array(d, "truncated", "out", "1-D bool")?;
        let mut ret: PyReadwriteArray1<'py, f32> =
            array(d, "episode_return", "out", "1-D float32")?;
        let mut len: PyReadwriteArray1<'py, i64> = array(d, "episode_length", "out", "1-D int64")?;
        let view = StepMut {
            obs: obs.view("out[\"obs\"]", dims)?,
            reward: flat(&mut reward, "out[\"reward\"]")?,
            terminated: flat(&mut term, "out[\"terminated\"]")?,
            truncated: flat(&mut trunc, "out[\"truncated\"]")?,
            episode_return: flat(&mut ret, "out[\"episode_return\"]")?,
            episode_length: flat(&mut len, "out[\"episode_length\"]")?,
            final_obs: match fin.as_mut() {
                Some(f) => Some(f.view("out[\"final_obs\"]", dims)?),
                None => None,
            },
        };
        let inner = &mut self.inner;
        py.detach(|| inner.step(actions, mode, view)).py()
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

    /// The current left DFA of game ``i``.
    fn left(&self, i: usize) -> PyResult<PyDfa> {
        self.check_index(i)?;
        Ok(PyDfa::canonical(self.inner.left(i)))
    }

    /// The current right DFA of game ``i``.
    fn right(&self, i: usize) -> PyResult<PyDfa> {
        self.check_index(i)?;
        Ok(PyDfa::canonical(self.inner.right(i)))
    }

    /// Steps taken in the current episode of game ``i``.
    fn elapsed(&self, i: usize) -> PyResult<u32> {
        self.check_index(i)?;
        Ok(self.inner.elapsed(i))
    }

    /// Whether game ``i``'s last step ended its episode and it has not been reset since.
    fn is_ended(&self, i: usize) -> PyResult<bool> {
        self.check_index(i)?;
        Ok(self.inner.is_ended(i))
    }
}

impl PyBisimVec {
    fn dims(&self) -> (usize, usize, usize) {
        (
            self.inner.num_envs(),
            self.inner.max_states(),
            self.inner.n_tokens(),
        )
    }

    fn check_index(&self, i: usize) -> PyResult<()> {
        if i >= self.inner.num_envs() {
            return Err(PyValueError::new_err(format!(
                "i: {i} is outside 0..{}",
                self.inner.num_envs()
            )));
        }
        Ok(())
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
