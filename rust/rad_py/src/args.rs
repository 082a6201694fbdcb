//! What every env binding shares: seeds, reset masks, autoreset modes, actions, and the numpy
//! arrays of a [`VecEnv`]'s buffers, with one generic `reset`/`step` for every family.
//!
//! Outputs are returned as a dict keyed by the buffer names the core declares
//! ([`Rows::fields`]); the final observations of same-step autoreset are the observation
//! names with a `final_` prefix. Caller-owned buffers follow the one rule of
//! [`convert::c_slice_mut`] (C-contiguous, aligned, native byte order, exact dtype and shape,
//! writable).

use numpy::{Element, PyArray, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rad_core::env::buffers::{Dtype, Field, Rows, SliceMut};
use rad_core::env::{AutoresetMode, Seeds, StepOut, VecEnv, NO_TIME_LIMIT};

use crate::convert::{self, CSliceMut};
use crate::error::ToPyResult;

/// The autoreset mode named `name` (Gymnasium's `"next_step"`, `"same_step"`, `"disabled"`).
pub fn mode(name: &str) -> PyResult<AutoresetMode> {
    AutoresetMode::from_name(name).py()
}

/// A shape as Python writes it: `(4,)`, `(2, 3)`.
pub fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

/// A non-negative count (a size or an option) as `usize`.
pub fn count(name: &str, v: i64) -> PyResult<usize> {
    usize::try_from(v).map_err(|_| PyValueError::new_err(format!("{name}: must be >= 0, got {v}")))
}

/// A time limit in steps (`None`: no limit, [`NO_TIME_LIMIT`]).
pub fn time_limit(v: Option<i64>) -> PyResult<u32> {
    match v {
        None => Ok(NO_TIME_LIMIT),
        Some(v) => u32::try_from(v)
            .ok()
            .filter(|&v| (1..NO_TIME_LIMIT).contains(&v))
            .ok_or_else(|| {
                PyValueError::new_err(format!(
                    "max_episode_steps: must be in 1..{NO_TIME_LIMIT} or None, got {v}"
                ))
            }),
    }
}

/// The Python value of a time limit (`None` for [`NO_TIME_LIMIT`]).
pub fn time_limit_value(v: u32) -> Option<u32> {
    (v != NO_TIME_LIMIT).then_some(v)
}

/// The seeds of a reset: `None` (keep), one int (every env), or one int or `None` per env.
pub enum SeedArg {
    /// Keep every generator.
    Keep,
    /// One seed for all.
    All(u64),
    /// One entry per env.
    PerEnv(Vec<Option<u64>>),
}

impl SeedArg {
    /// Parses the `seed` argument for `n` envs.
    pub fn parse(obj: Option<&Bound<'_, PyAny>>, n: usize) -> PyResult<Self> {
        let Some(obj) = obj.filter(|o| !o.is_none()) else {
            return Ok(Self::Keep);
        };
        if convert::is_int(obj) {
            return Ok(Self::All(convert::seed(obj, "seed")?));
        }
        let items: Vec<Bound<'_, PyAny>> = obj
            .try_iter()
            .map_err(|_| {
                PyTypeError::new_err(format!(
                    "seed: expected an int, None or one per env, got {}",
                    convert::type_name(obj)
                ))
            })?
            .collect::<PyResult<_>>()?;
        if items.len() != n {
            return Err(PyValueError::new_err(format!(
                "seed: expected an int or one seed per env ({n}), got {}",
                items.len()
            )));
        }
        let seeds = items
            .iter()
            .map(|s| (!s.is_none()).then(|| convert::seed(s, "seed")).transpose())
            .collect::<PyResult<Vec<_>>>()?;
        Ok(Self::PerEnv(seeds))
    }

    /// The core's view.
    pub fn view(&self) -> Seeds<'_> {
        match self {
            Self::Keep => Seeds::Keep,
            Self::All(s) => Seeds::All(*s),
            Self::PerEnv(v) => Seeds::PerEnv(v),
        }
    }
}

/// The reset mask: `None` (all envs) or one bool per env.
pub fn mask(obj: Option<&Bound<'_, PyAny>>, n: usize) -> PyResult<Option<Vec<bool>>> {
    let Some(obj) = obj.filter(|o| !o.is_none()) else {
        return Ok(None);
    };
    let (values, shape) = convert::bool_array(obj, "reset_mask")?;
    if shape != [n] {
        return Err(PyValueError::new_err(format!(
            "reset_mask: expected shape ({n},), got {}",
            shape_str(&shape)
        )));
    }
    Ok(Some(values))
}

/// Reads `actions` of shape `shape` as int64 into `scratch` and runs `f` on them. Always a
/// copy (into `scratch`'s reused allocation): the step reads them without the GIL, while
/// another thread may rewrite the caller's array (`convert` module docs).
pub fn with_actions<R>(
    actions: &Bound<'_, PyAny>,
    shape: &[usize],
    scratch: &mut Vec<i64>,
    f: impl FnOnce(&[i64]) -> PyResult<R>,
) -> PyResult<R> {
    let want = shape.iter().product::<usize>();
    if let Ok(arr) = actions.cast::<PyArrayDyn<i64>>() {
        if arr.shape() == shape && arr.is_c_contiguous() {
            let ro = arr.readonly();
            scratch.clear();
            scratch.extend_from_slice(ro.as_slice().expect("C-contiguous"));
            return f(scratch);
        }
    }
    let (values, got) = convert::int_array(actions, "actions")?;
    if got != shape {
        return Err(PyValueError::new_err(format!(
            "actions: expected shape {}, got {}",
            shape_str(shape),
            shape_str(&got)
        )));
    }
    debug_assert_eq!(values.len(), want);
    *scratch = values;
    f(scratch)
}

/// `buffers[name]` as a caller buffer of element type `T` and exactly `shape`, under the one
/// rule of [`convert::c_slice_mut`].
pub fn writable<'py, T: Element>(
    buffers: &Bound<'py, PyDict>,
    name: &str,
    shape: &[usize],
) -> PyResult<CSliceMut<'py, T>> {
    let obj = buffers
        .get_item(name)?
        .ok_or_else(|| PyValueError::new_err(format!("buffers: missing key {name:?}")))?;
    let dims: Vec<Option<usize>> = shape.iter().copied().map(Some).collect();
    convert::c_slice_mut(&obj, &format!("buffers[{name:?}]"), dims.as_slice())
}

/// A numpy array lent to the core as one buffer.
enum Lent<'py> {
    U8(CSliceMut<'py, u8>),
    Bool(CSliceMut<'py, bool>),
    I64(CSliceMut<'py, i64>),
    F32(CSliceMut<'py, f32>),
}

impl Lent<'_> {
    fn part(&mut self) -> SliceMut<'_> {
        match self {
            Lent::U8(a) => SliceMut::U8(a),
            Lent::Bool(a) => SliceMut::Bool(a),
            Lent::I64(a) => SliceMut::I64(a),
            Lent::F32(a) => SliceMut::F32(a),
        }
    }
}

/// A fresh array lent as a caller buffer (it passes the rule by construction).
fn lend<'py, T: Element>(a: &Bound<'py, PyArrayDyn<T>>) -> PyResult<CSliceMut<'py, T>> {
    convert::c_slice_mut(a.as_any(), "output", convert::Dims::Any)
}

/// One group of buffers (the observation, the step outputs, the final observations): the
/// arrays, under their Python names, and their lent views.
struct Group<'py> {
    arrays: Vec<(String, Bound<'py, PyAny>)>,
    lent: Vec<Lent<'py>>,
}

fn full_shape(n: usize, f: &Field) -> Vec<usize> {
    let mut shape = Vec::with_capacity(f.shape.len() + 1);
    shape.push(n);
    shape.extend_from_slice(&f.shape);
    shape
}

/// A fresh array for a buffer the core overwrites entirely. Bytes, integers and floats start
/// uninitialised (every bit pattern is a valid value, and zeroing would double the memory
/// traffic of a step); booleans start zeroed, since only 0 and 1 are valid.
fn fresh<'py, T: Element + Copy + Default>(
    py: Python<'py>,
    shape: Vec<usize>,
    zeroed: bool,
) -> Bound<'py, PyArrayDyn<T>> {
    if zeroed {
        PyArray::zeros(py, shape, false)
    } else {
        // SAFETY: callers pass `zeroed = false` only for u8, i64 and f32, which have no invalid
        // bit patterns and no destructor. The array reaches Python only after the core call
        // returned `Ok`, and the core writes every element of the buffers of a reset or step
        // (the contract of `rad_core::env`); final observations are read only in ended rows.
        unsafe { PyArray::new(py, shape, false) }
    }
}

impl<'py> Group<'py> {
    /// Fresh arrays for `fields` of `n` envs, named `prefix` + field name.
    fn fresh(py: Python<'py>, fields: &[Field], n: usize, prefix: &str) -> PyResult<Self> {
        let mut g = Self {
            arrays: Vec::with_capacity(fields.len()),
            lent: Vec::with_capacity(fields.len()),
        };
        for f in fields {
            let shape = full_shape(n, f);
            let (any, lent) = match f.dtype {
                Dtype::U8 => {
                    let a = fresh::<u8>(py, shape, false);
                    (a.clone().into_any(), Lent::U8(lend(&a)?))
                }
                Dtype::Bool => {
                    let a = fresh::<bool>(py, shape, true);
                    (a.clone().into_any(), Lent::Bool(lend(&a)?))
                }
                Dtype::I64 => {
                    let a = fresh::<i64>(py, shape, false);
                    (a.clone().into_any(), Lent::I64(lend(&a)?))
                }
                Dtype::F32 => {
                    let a = fresh::<f32>(py, shape, false);
                    (a.clone().into_any(), Lent::F32(lend(&a)?))
                }
            };
            g.arrays.push((format!("{prefix}{}", f.name), any));
            g.lent.push(lent);
        }
        Ok(g)
    }

    /// The caller's arrays for `fields`, looked up in `buffers` as `prefix` + field name.
    fn borrowed(
        buffers: &Bound<'py, PyDict>,
        fields: &[Field],
        n: usize,
        prefix: &str,
    ) -> PyResult<Self> {
        let mut g = Self {
            arrays: Vec::new(),
            lent: Vec::with_capacity(fields.len()),
        };
        for f in fields {
            let (name, shape) = (format!("{prefix}{}", f.name), full_shape(n, f));
            g.lent.push(match f.dtype {
                Dtype::U8 => Lent::U8(writable(buffers, &name, &shape)?),
                Dtype::Bool => Lent::Bool(writable(buffers, &name, &shape)?),
                Dtype::I64 => Lent::I64(writable(buffers, &name, &shape)?),
                Dtype::F32 => Lent::F32(writable(buffers, &name, &shape)?),
            });
        }
        Ok(g)
    }

    fn view<'a, R: Rows<'a>>(&'a mut self) -> PyResult<R> {
        R::from_parts(self.lent.iter_mut().map(Lent::part)).py()
    }

    fn into_dict(self, dict: &Bound<'py, PyDict>) -> PyResult<()> {
        drop(self.lent);
        for (k, v) in self.arrays {
            dict.set_item(k, v)?;
        }
        Ok(())
    }
}

/// The outputs of a `reset`/`step` call: fresh arrays, or the caller's `buffers`.
fn groups<'py>(
    py: Python<'py>,
    buffers: Option<&Bound<'py, PyDict>>,
    specs: &[(&[Field], &str)],
    n: usize,
) -> PyResult<Vec<Group<'py>>> {
    specs
        .iter()
        .map(|&(fields, prefix)| match buffers {
            None => Group::fresh(py, fields, n, prefix),
            Some(b) => Group::borrowed(b, fields, n, prefix),
        })
        .collect()
}

/// The prefix of the final observations' names.
pub const FINAL: &str = "final_";

/// Resets `env` (the generic body of every binding's `reset` and `reset_into`): with
/// `buffers`, writes the observation into them and returns `None`; else returns a dict of
/// fresh arrays. Runs with the GIL released.
pub fn reset<'py, E: VecEnv + Send>(
    py: Python<'py>,
    env: &mut E,
    seed: Option<&Bound<'py, PyAny>>,
    reset_mask: Option<&Bound<'py, PyAny>>,
    buffers: Option<&Bound<'py, PyDict>>,
) -> PyResult<Option<Bound<'py, PyDict>>> {
    let n = env.num_envs();
    let seeds = SeedArg::parse(seed, n)?;
    let mask = mask(reset_mask, n)?;
    let d = env.dims();
    let obs_fields = E::Obs::fields(&d);
    let mut g = groups(py, buffers, &[(&obs_fields, "")], n)?;
    {
        let out: E::Obs<'_> = g[0].view()?;
        py.detach(|| env.reset(mask.as_deref(), seeds.view(), out))
            .py()?;
    }
    finish(py, buffers, g)
}

/// Steps `env` (the generic body of every binding's `step` and `step_into`); outputs as in
/// [`reset`], with the final observations under `final_*` names for same-step autoreset.
pub fn step<'py, E: VecEnv + Send>(
    py: Python<'py>,
    env: &mut E,
    actions: &Bound<'py, PyAny>,
    autoreset_mode: &str,
    buffers: Option<&Bound<'py, PyDict>>,
    scratch: &mut Vec<i64>,
) -> PyResult<Option<Bound<'py, PyDict>>> {
    let mode = mode(autoreset_mode)?;
    let n = env.num_envs();
    let d = env.dims();
    let (obs_fields, step_fields) = (E::Obs::fields(&d), E::Step::fields(&d));
    let mut specs: Vec<(&[Field], &str)> = vec![(&obs_fields, ""), (&step_fields, "")];
    if mode == AutoresetMode::SameStep {
        specs.push((&obs_fields, FINAL));
    }
    let mut g = groups(py, buffers, &specs, n)?;
    let mut shape = vec![n];
    shape.extend(env.action_shape());
    with_actions(actions, &shape, scratch, |acts| {
        let (obs_g, rest) = g.split_at_mut(1);
        let (step_g, fin_g) = rest.split_at_mut(1);
        let out = StepOut {
            obs: obs_g[0].view::<E::Obs<'_>>()?,
            step: step_g[0].view::<E::Step<'_>>()?,
            final_obs: match fin_g.first_mut() {
                Some(f) => Some(f.view::<E::Obs<'_>>()?),
                None => None,
            },
        };
        py.detach(|| env.step(acts, mode, out)).py()
    })?;
    finish(py, buffers, g)
}

fn finish<'py>(
    py: Python<'py>,
    buffers: Option<&Bound<'py, PyDict>>,
    groups: Vec<Group<'py>>,
) -> PyResult<Option<Bound<'py, PyDict>>> {
    if buffers.is_some() {
        return Ok(None);
    }
    let dict = PyDict::new(py);
    for g in groups {
        g.into_dict(&dict)?;
    }
    Ok(Some(dict))
}

/// Every env's state as a dict of fresh arrays named by the core's declaration (the generic
/// body of every binding's `save_state`).
pub fn save<'py, E: VecEnv>(py: Python<'py>, env: &E) -> PyResult<Bound<'py, PyDict>> {
    let (n, d) = (env.num_envs(), env.dims());
    let fields = E::State::fields(&d);
    let mut g = groups(py, None, &[(&fields, "")], n)?;
    env.save(g[0].view::<E::State<'_>>()?).py()?;
    Ok(finish(py, None, g)?.expect("fresh arrays"))
}

/// Sets every env's state from `state` (as [`save`] returned it), checked by the core first
/// (the generic body of every binding's `load_state`).
pub fn load<'py, E: VecEnv>(
    py: Python<'py>,
    env: &mut E,
    state: &Bound<'py, PyDict>,
) -> PyResult<()> {
    let (n, d) = (env.num_envs(), env.dims());
    let fields = E::State::fields(&d);
    let mut g = groups(py, Some(state), &[(&fields, "")], n)?;
    let view = g[0].view::<E::State<'_>>()?;
    env.load(view).py()
}

/// A benchmark loop (the generic body of every binding's `bench`): steps `env` once per row of
/// `actions` (shape `(T, N, ...)`, row `t` holding step `t`'s actions) into buffers allocated
/// once, in Rust with the GIL released; returns the seconds the steps took.
pub fn bench<E: VecEnv + Send>(
    py: Python<'_>,
    env: &mut E,
    actions: &Bound<'_, PyAny>,
    autoreset_mode: &str,
) -> PyResult<f64> {
    let mode = mode(autoreset_mode)?;
    let (n, d) = (env.num_envs(), env.dims());
    let arr = actions.cast::<PyArrayDyn<i64>>().map_err(|_| {
        PyTypeError::new_err("actions: expected an int64 array of shape (T, N, ...)")
    })?;
    let mut want = vec![n];
    want.extend(env.action_shape());
    if arr.ndim() < 1 || arr.shape()[1..] != want[..] || !arr.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "actions: expected a C-contiguous array of shape (T, {})",
            want.iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    // Copied: the loop reads them without the GIL (`convert` module docs).
    let acts = convert::to_vec(arr.readonly().as_slice().expect("C-contiguous"), "actions")?;
    let (obs_fields, step_fields) = (E::Obs::fields(&d), E::Step::fields(&d));
    let specs: [(&[Field], &str); 3] =
        [(&obs_fields, ""), (&step_fields, ""), (&obs_fields, FINAL)];
    let mut g = groups(py, None, &specs, n)?;
    let per_step = want.iter().product::<usize>();
    let mut parts: Vec<Vec<SliceMut<'_>>> = g
        .iter_mut()
        .map(|grp| grp.lent.iter_mut().map(Lent::part).collect())
        .collect();
    py.detach(|| {
        let start = std::time::Instant::now();
        for row in acts.chunks_exact(per_step.max(1)) {
            let [obs, step, fin] = &mut parts[..] else {
                unreachable!("three groups")
            };
            let out = StepOut {
                obs: E::Obs::from_parts(obs.iter_mut().map(SliceMut::reborrow))?,
                step: E::Step::from_parts(step.iter_mut().map(SliceMut::reborrow))?,
                final_obs: Some(E::Obs::from_parts(fin.iter_mut().map(SliceMut::reborrow))?),
            };
            env.step(row, mode, out)?;
        }
        Ok(start.elapsed().as_secs_f64())
    })
    .py()
}

/// Every buffer of `env` as `{name: (dtype name, shape)}` for `n` envs: the observation, the
/// step outputs and the final observations (the layout `make_buffers` allocates).
pub fn layout<'py, E: VecEnv>(py: Python<'py>, env: &E) -> PyResult<Bound<'py, PyDict>> {
    let (d, n) = (env.dims(), env.num_envs());
    let dict = PyDict::new(py);
    let obs = E::Obs::fields(&d);
    for (prefix, group, kind) in [
        ("", obs.clone(), "obs"),
        ("", E::Step::fields(&d), "step"),
        (FINAL, obs, "final"),
    ] {
        for f in group {
            let dtype = match f.dtype {
                Dtype::U8 => "uint8",
                Dtype::Bool => "bool",
                Dtype::I64 => "int64",
                Dtype::F32 => "float32",
            };
            dict.set_item(
                format!("{prefix}{}", f.name),
                (dtype, full_shape(n, &f), kind),
            )?;
        }
    }
    Ok(dict)
}
