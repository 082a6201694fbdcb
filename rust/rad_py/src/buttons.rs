//! `rad_envs._core.ButtonsEnv`: the binding of [`rad_core::env::buttons::Buttons`], plus the
//! layout helpers. Use the façades in ``rad_envs.envs.buttons_rooms``.

use numpy::{
    IntoPyArray, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadwriteArray1,
    PyReadwriteArray2, PyReadwriteArray3, PyReadwriteArray4, PyReadwriteArray5,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rad_core::env::buttons::{
    Buttons, Config, Dims, Finished, MapSpec, ObsBuffers, OwnedBuffers, StepBuffers, TaskSpec,
};
use rad_core::grid::layout::{named_text, Layout, NAMED};
use rad_core::grid::Geometry;
use rad_core::rng;

use crate::dfa::PyDfa;
use crate::error::ToPyResult;
use crate::sampler::{seed_of, PySampler};

/// A layout given by name or as bracket-cell text.
fn layout_of(layout: &str) -> PyResult<Layout> {
    if let Some(text) = named_text(layout) {
        Layout::parse(text).py()
    } else if layout.contains(['[', '\n']) || layout.trim().is_empty() {
        Layout::parse(layout).py()
    } else {
        Layout::named(layout).py()
    }
}

fn mut_slice<'a, T: numpy::Element>(
    r: Result<&'a mut [T], numpy::AsSliceError>,
    name: &str,
) -> PyResult<&'a mut [T]> {
    r.map_err(|_| PyValueError::new_err(format!("{name}: must be C-contiguous")))
}

fn check_shape(name: &str, got: &[usize], want: &[usize]) -> PyResult<()> {
    if got == want {
        Ok(())
    } else {
        Err(PyValueError::new_err(format!(
            "{name}: expected shape {want:?}, got {got:?}"
        )))
    }
}

/// `N` batched copies of a buttons-and-rooms world (the Rust engine of every adapter).
#[pyclass(name = "ButtonsEnv", module = "rad_envs._core")]
pub struct PyButtons {
    inner: Buttons,
}

impl PyButtons {
    fn shapes(&self) -> (usize, Dims) {
        (self.inner.num_envs(), self.inner.dims())
    }

    fn mask_of(&self, mask: Option<PyReadonlyArray1<'_, bool>>) -> PyResult<Option<Vec<bool>>> {
        mask.map(|m| {
            let n = self.inner.num_envs();
            check_shape("reset_mask", m.shape(), &[n])?;
            Ok(m.as_array().iter().copied().collect())
        })
        .transpose()
    }

    fn actions_of<'a>(&self, actions: &'a PyReadonlyArray2<'_, i64>) -> PyResult<&'a [i64]> {
        let (n, d) = self.shapes();
        check_shape("actions", actions.shape(), &[n, d.n_agents])?;
        actions
            .as_slice()
            .map_err(|_| PyValueError::new_err("actions: must be C-contiguous"))
    }
}

type Arrays<'py> = Vec<Bound<'py, PyAny>>;

#[pymethods]
impl PyButtons {
    #[new]
    #[pyo3(signature = (
        num_envs, layout = None, *, n_agents = 3, grid_shape = (7, 7), n_tokens = 10,
        n_token_repeat = 2, fixed_map_seed = None, max_steps = 100, sampler = None, tasks = None,
        trivial_tasks = true, max_states = None, binary_reward = true, gamma = None,
        finished = "act", phantom_padding = false, wall_channels = None, seed = 0
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        num_envs: usize,
        layout: Option<&str>,
        n_agents: usize,
        grid_shape: (usize, usize),
        n_tokens: usize,
        n_token_repeat: usize,
        fixed_map_seed: Option<i64>,
        max_steps: i64,
        sampler: Option<PyRef<'_, PySampler>>,
        tasks: Option<Vec<Bound<'_, PyAny>>>,
        trivial_tasks: bool,
        max_states: Option<usize>,
        binary_reward: bool,
        gamma: Option<f32>,
        finished: &str,
        phantom_padding: bool,
        wall_channels: Option<bool>,
        seed: i64,
    ) -> PyResult<Self> {
        let geometry = Geometry {
            height: grid_shape.0,
            width: grid_shape.1,
        };
        let map = match (layout, fixed_map_seed) {
            (Some(l), _) => MapSpec::Layout(layout_of(l)?),
            (None, Some(s)) => MapSpec::Layout(
                Layout::random(
                    geometry,
                    n_agents,
                    n_tokens,
                    n_token_repeat,
                    &mut rng::stream(seed_of(s)?, 0),
                )
                .py()?,
            ),
            (None, None) => {
                rad_core::grid::layout::check_random_map(
                    geometry,
                    n_agents,
                    n_tokens,
                    n_token_repeat,
                )
                .py()?;
                MapSpec::Random {
                    geometry,
                    n_agents,
                    n_tokens,
                    n_token_repeat,
                }
            }
        };
        let max_steps = u32::try_from(max_steps)
            .ok()
            .filter(|&m| m > 0)
            .ok_or_else(|| {
                PyValueError::new_err(format!(
                    "max_steps: must be a positive int, got {max_steps}"
                ))
            })?;
        let mut cfg = match (&sampler, &tasks) {
            (None, None) => Config::new(map).py()?,
            (Some(s), None) => Config::with_tasks(
                map,
                TaskSpec::Sampler {
                    sampler: s.inner.clone(),
                    trivial: trivial_tasks,
                },
                s.inner.max_states(),
            ),
            (None, Some(list)) => {
                let mut dfas = Vec::with_capacity(list.len());
                for (i, d) in list.iter().enumerate() {
                    let d = d.cast::<PyDfa>().map_err(|_| {
                        PyTypeError::new_err(format!("tasks: item {i} is not a DFA"))
                    })?;
                    dfas.push(d.get().canon().clone());
                }
                let s = dfas.iter().map(|d| d.n_states()).max().unwrap_or(1);
                Config::with_tasks(map, TaskSpec::Fixed(dfas), s)
            }
            (Some(_), Some(_)) => {
                return Err(PyValueError::new_err(
                    "sampler / tasks: give a sampler or a list of tasks, not both",
                ))
            }
        };
        if sampler.is_none() && tasks.is_none() && !trivial_tasks {
            if let TaskSpec::Sampler { trivial, .. } = &mut cfg.tasks {
                *trivial = false;
            }
        }
        if let Some(s) = max_states {
            cfg.max_states = s;
        }
        cfg.max_steps = max_steps;
        cfg.binary_reward = binary_reward;
        cfg.gamma = gamma;
        cfg.finished = Finished::from_name(finished).py()?;
        cfg.phantom_padding = phantom_padding;
        cfg.wall_channels = wall_channels.unwrap_or(layout.is_some());
        let inner = Buttons::new(cfg, num_envs, seed_of(seed)?).py()?;
        Ok(Self { inner })
    }

    /// Number of copies.
    #[getter]
    fn num_envs(&self) -> usize {
        self.inner.num_envs()
    }

    /// Number of agents per copy.
    #[getter]
    fn n_agents(&self) -> usize {
        self.inner.dims().n_agents
    }

    /// Number of token ids (the task alphabet).
    #[getter]
    fn n_tokens(&self) -> usize {
        self.inner.dims().n_tokens
    }

    /// Number of buttons.
    #[getter]
    fn n_buttons(&self) -> usize {
        self.inner.n_buttons()
    }

    /// Number of grid planes per agent.
    #[getter]
    fn n_channels(&self) -> usize {
        self.inner.dims().channels
    }

    /// ``(H, W)``.
    #[getter]
    fn grid_shape(&self) -> (usize, usize) {
        let d = self.inner.dims();
        (d.height, d.width)
    }

    /// State capacity of the task observation.
    #[getter]
    fn max_states(&self) -> usize {
        self.inner.dims().max_states
    }

    /// Time limit.
    #[getter]
    fn max_steps(&self) -> u32 {
        self.inner.config().max_steps
    }

    /// Whether finished agents keep acting (``"act"``) or stand still (``"stop"``).
    #[getter]
    fn finished(&self) -> &'static str {
        match self.inner.config().finished {
            Finished::Act => "act",
            Finished::Stop => "stop",
        }
    }

    /// Whether maps are drawn afresh every episode.
    #[getter]
    fn random_map(&self) -> bool {
        matches!(self.inner.config().map, MapSpec::Random { .. })
    }

    /// Plane offsets: ``{"walls": int | None, "tokens", "others", "buttons", "total"}``.
    #[getter]
    fn channels<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.inner.channels();
        let d = PyDict::new(py);
        d.set_item("walls", c.walls)?;
        d.set_item("tokens", c.tokens)?;
        d.set_item("others", c.others)?;
        d.set_item("buttons", c.buttons)?;
        d.set_item("total", c.total)?;
        Ok(d)
    }

    /// Reseeds every copy: copy ``i`` draws from stream ``i`` of ``seed`` from now on.
    fn seed(&mut self, seed: i64) -> PyResult<()> {
        self.inner.seed(seed_of(seed)?);
        Ok(())
    }

    /// Resets the copies of ``mask`` (all if None), after reseeding if ``seed`` is given, and
    /// returns fresh ``(grid, transitions, accepting, n_states)``. Rows of copies that are not
    /// reset hold their current observation if ``write_all``, else zeros.
    #[pyo3(signature = (mask = None, seed = None, write_all = true))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        mask: Option<PyReadonlyArray1<'py, bool>>,
        seed: Option<i64>,
        write_all: bool,
    ) -> PyResult<Arrays<'py>> {
        let mask = self.mask_of(mask)?;
        let seed = seed.map(seed_of).transpose()?;
        let (n, d) = self.shapes();
        let mut b = OwnedBuffers::new(n, d);
        let inner = &mut self.inner;
        py.detach(|| {
            if let Some(s) = seed {
                inner.seed(s);
            }
            inner.reset(mask.as_deref(), b.obs(), write_all)
        })
        .py()?;
        obs_arrays(py, b, n, d)
    }

    /// Like ``reset`` but writes into caller-owned buffers; only the rows of reset copies are
    /// written (all rows if ``mask`` is None).
    #[pyo3(signature = (grid, transitions, accepting, n_states, mask = None, seed = None))]
    #[allow(clippy::too_many_arguments)]
    fn reset_into<'py>(
        &mut self,
        py: Python<'py>,
        mut grid: PyReadwriteArray5<'py, u8>,
        mut transitions: PyReadwriteArray5<'py, u8>,
        mut accepting: PyReadwriteArray4<'py, bool>,
        mut n_states: PyReadwriteArray3<'py, i64>,
        mask: Option<PyReadonlyArray1<'py, bool>>,
        seed: Option<i64>,
    ) -> PyResult<()> {
        let mask = self.mask_of(mask)?;
        let seed = seed.map(seed_of).transpose()?;
        let (n, d) = self.shapes();
        let (a, s, k) = (d.n_agents, d.max_states, d.n_tokens);
        check_shape("grid", grid.shape(), &[n, a, d.channels, d.height, d.width])?;
        check_shape("transitions", transitions.shape(), &[n, a, a, s, k])?;
        check_shape("accepting", accepting.shape(), &[n, a, a, s])?;
        check_shape("n_states", n_states.shape(), &[n, a, a])?;
        let obs = ObsBuffers {
            grid: mut_slice(grid.as_slice_mut(), "grid")?,
            transitions: mut_slice(transitions.as_slice_mut(), "transitions")?,
            accepting: mut_slice(accepting.as_slice_mut(), "accepting")?,
            n_states: mut_slice(n_states.as_slice_mut(), "n_states")?,
        };
        let inner = &mut self.inner;
        py.detach(|| {
            if let Some(s) = seed {
                inner.seed(s);
            }
            inner.reset(mask.as_deref(), obs, false)
        })
        .py()
    }

    /// Steps every copy once (no reset) with ``actions`` ``int64 [N, A]`` and returns fresh
    /// ``(grid, transitions, accepting, n_states, rewards, terminated, truncated,
    /// env_terminated, env_truncated, labels)``.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, i64>,
    ) -> PyResult<Arrays<'py>> {
        let actions = self.actions_of(&actions)?;
        let (n, d) = self.shapes();
        let mut b = OwnedBuffers::new(n, d);
        let inner = &mut self.inner;
        py.detach(|| inner.step(actions, b.step())).py()?;
        let a = d.n_agents;
        let rewards = std::mem::take(&mut b.rewards);
        let terminated = std::mem::take(&mut b.terminated);
        let truncated = std::mem::take(&mut b.truncated);
        let env_terminated = std::mem::take(&mut b.env_terminated);
        let env_truncated = std::mem::take(&mut b.env_truncated);
        let labels = std::mem::take(&mut b.labels);
        let mut out = obs_arrays(py, b, n, d)?;
        out.push(rewards.into_pyarray(py).reshape([n, a])?.into_any());
        out.push(terminated.into_pyarray(py).reshape([n, a])?.into_any());
        out.push(truncated.into_pyarray(py).reshape([n, a])?.into_any());
        out.push(env_terminated.into_pyarray(py).into_any());
        out.push(env_truncated.into_pyarray(py).into_any());
        out.push(labels.into_pyarray(py).reshape([n, a])?.into_any());
        Ok(out)
    }

    /// Like ``step`` but writes into caller-owned buffers of the same shapes.
    #[pyo3(signature = (
        actions, grid, transitions, accepting, n_states, rewards, terminated, truncated,
        env_terminated, env_truncated, labels
    ))]
    #[allow(clippy::too_many_arguments)]
    fn step_into<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, i64>,
        mut grid: PyReadwriteArray5<'py, u8>,
        mut transitions: PyReadwriteArray5<'py, u8>,
        mut accepting: PyReadwriteArray4<'py, bool>,
        mut n_states: PyReadwriteArray3<'py, i64>,
        mut rewards: PyReadwriteArray2<'py, f32>,
        mut terminated: PyReadwriteArray2<'py, bool>,
        mut truncated: PyReadwriteArray2<'py, bool>,
        mut env_terminated: PyReadwriteArray1<'py, bool>,
        mut env_truncated: PyReadwriteArray1<'py, bool>,
        mut labels: PyReadwriteArray2<'py, i64>,
    ) -> PyResult<()> {
        let actions = self.actions_of(&actions)?;
        let (n, d) = self.shapes();
        let (a, s, k) = (d.n_agents, d.max_states, d.n_tokens);
        check_shape("grid", grid.shape(), &[n, a, d.channels, d.height, d.width])?;
        check_shape("transitions", transitions.shape(), &[n, a, a, s, k])?;
        check_shape("accepting", accepting.shape(), &[n, a, a, s])?;
        check_shape("n_states", n_states.shape(), &[n, a, a])?;
        for (name, shape) in [
            ("rewards", rewards.shape()),
            ("terminated", terminated.shape()),
            ("truncated", truncated.shape()),
            ("labels", labels.shape()),
        ] {
            check_shape(name, shape, &[n, a])?;
        }
        check_shape("env_terminated", env_terminated.shape(), &[n])?;
        check_shape("env_truncated", env_truncated.shape(), &[n])?;
        let out = StepBuffers {
            obs: ObsBuffers {
                grid: mut_slice(grid.as_slice_mut(), "grid")?,
                transitions: mut_slice(transitions.as_slice_mut(), "transitions")?,
                accepting: mut_slice(accepting.as_slice_mut(), "accepting")?,
                n_states: mut_slice(n_states.as_slice_mut(), "n_states")?,
            },
            rewards: mut_slice(rewards.as_slice_mut(), "rewards")?,
            terminated: mut_slice(terminated.as_slice_mut(), "terminated")?,
            truncated: mut_slice(truncated.as_slice_mut(), "truncated")?,
            env_terminated: mut_slice(env_terminated.as_slice_mut(), "env_terminated")?,
            env_truncated: mut_slice(env_truncated.as_slice_mut(), "env_truncated")?,
            labels: mut_slice(labels.as_slice_mut(), "labels")?,
        };
        let inner = &mut self.inner;
        py.detach(|| inner.step(actions, out)).py()
    }

    /// ``bool [N]``: whether each copy's episode has ended (or it was never reset).
    fn ended<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        (0..self.inner.num_envs())
            .map(|i| self.inner.ended(i))
            .collect::<Vec<_>>()
            .into_pyarray(py)
            .into_any()
    }

    /// The state of copy ``i``: ``positions int64 [A, 2]``, ``pressed bool [B]``, ``finished
    /// bool [A]``, ``time``, ``blocking bool [H, W]`` (walls that block now), ``tokens``: a list
    /// per token id of ``int64 [n, 2]`` cells, ``ended``.
    fn state<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyDict>> {
        let n = self.inner.num_envs();
        if i >= n {
            return Err(PyValueError::new_err(format!("i: {i} is outside 0..{n}")));
        }
        let l = self.inner.layout();
        let g = l.geometry();
        let d = self.inner.dims();
        let coords = |cells: &[u16]| -> PyResult<Bound<'py, PyAny>> {
            let v: Vec<i64> = cells
                .iter()
                .flat_map(|&c| {
                    let (r, c) = g.coords(c);
                    [r as i64, c as i64]
                })
                .collect();
            Ok(v.into_pyarray(py).reshape([cells.len(), 2])?.into_any())
        };
        let out = PyDict::new(py);
        out.set_item("positions", coords(self.inner.positions(i))?)?;
        let pressed = self.inner.pressed(i);
        let finished = self.inner.finished(i);
        out.set_item(
            "pressed",
            (0..self.inner.n_buttons())
                .map(|b| pressed >> b & 1 == 1)
                .collect::<Vec<_>>()
                .into_pyarray(py),
        )?;
        out.set_item(
            "finished",
            (0..d.n_agents)
                .map(|j| finished >> j & 1 == 1)
                .collect::<Vec<_>>()
                .into_pyarray(py),
        )?;
        out.set_item("time", self.inner.time(i))?;
        out.set_item("ended", self.inner.ended(i))?;
        let blocking: Vec<bool> = (0..g.cells())
            .map(|c| self.inner.blocks(i, c as u16))
            .collect();
        out.set_item(
            "blocking",
            blocking.into_pyarray(py).reshape([g.height, g.width])?,
        )?;
        let tokens = PyList::empty(py);
        for k in 0..d.n_tokens {
            tokens.append(coords(self.inner.token_cells(i, k))?)?;
        }
        out.set_item("tokens", tokens)?;
        Ok(out)
    }

    /// Agent ``j``'s current task in copy ``i``.
    fn task(&self, i: usize, j: usize) -> PyResult<PyDfa> {
        let (n, d) = self.shapes();
        if i >= n || j >= d.n_agents {
            return Err(PyValueError::new_err(format!(
                "i, j: ({i}, {j}) is outside {n} copies x {} agents",
                d.n_agents
            )));
        }
        Ok(PyDfa::canonical(self.inner.task(i, j)))
    }

    /// The static map as a dict (see ``parse_layout``); random maps have no walls or tokens.
    fn layout<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        layout_dict(py, self.inner.layout())
    }

    /// Benchmark loop in Rust: ``steps`` batched steps of random actions with masked resets of
    /// ended copies, into internal buffers. Returns ``(seconds, episodes_ended)``.
    fn run_random(&mut self, py: Python<'_>, steps: usize, seed: i64) -> PyResult<(f64, u64)> {
        let seed = seed_of(seed)?;
        let (n, d) = self.shapes();
        let mut b = OwnedBuffers::new(n, d);
        let inner = &mut self.inner;
        py.detach(|| {
            let t = std::time::Instant::now();
            let e = inner.run_random(steps, seed, &mut b)?;
            Ok((t.elapsed().as_secs_f64(), e))
        })
        .py()
    }
}

fn obs_arrays<'py>(py: Python<'py>, b: OwnedBuffers, n: usize, d: Dims) -> PyResult<Arrays<'py>> {
    let (a, s, k) = (d.n_agents, d.max_states, d.n_tokens);
    Ok(vec![
        b.grid
            .into_pyarray(py)
            .reshape([n, a, d.channels, d.height, d.width])?
            .into_any(),
        b.transitions
            .into_pyarray(py)
            .reshape([n, a, a, s, k])?
            .into_any(),
        b.accepting
            .into_pyarray(py)
            .reshape([n, a, a, s])?
            .into_any(),
        b.n_states.into_pyarray(py).reshape([n, a, a])?.into_any(),
    ])
}

fn layout_dict<'py>(py: Python<'py>, l: &Layout) -> PyResult<Bound<'py, PyDict>> {
    let g = l.geometry();
    let coords = |cells: &[u16]| -> PyResult<Bound<'py, PyAny>> {
        let v: Vec<i64> = cells
            .iter()
            .flat_map(|&c| {
                let (r, c) = g.coords(c);
                [r as i64, c as i64]
            })
            .collect();
        Ok(v.into_pyarray(py).reshape([cells.len(), 2])?.into_any())
    };
    let d = PyDict::new(py);
    d.set_item("height", g.height)?;
    d.set_item("width", g.width)?;
    d.set_item("n_agents", l.n_agents())?;
    d.set_item("agents", coords(l.agents())?)?;
    d.set_item("n_tokens", l.n_tokens())?;
    d.set_item("token_repeat", l.token_repeat())?;
    let tokens = PyList::empty(py);
    for k in 0..l.n_tokens() {
        tokens.append(coords(l.token_cells(k))?)?;
    }
    d.set_item("tokens", tokens)?;
    d.set_item("n_buttons", l.n_buttons())?;
    d.set_item("button_repeat", l.button_repeat())?;
    let buttons = PyList::empty(py);
    let doors = PyList::empty(py);
    for b in 0..l.n_buttons() {
        buttons.append(coords(l.button_cells(b))?)?;
        let door: Vec<u16> = l
            .button_cells(b)
            .iter()
            .copied()
            .filter(|&c| l.is_door(c))
            .collect();
        doors.append(coords(&door)?)?;
    }
    d.set_item("buttons", buttons)?;
    d.set_item("doors", doors)?;
    d.set_item(
        "walls",
        l.walls()
            .to_vec()
            .into_pyarray(py)
            .reshape([g.height, g.width])?,
    )?;
    d.set_item("n_walls", l.wall_cells().len())?;
    Ok(d)
}

/// Parses a layout (bracket-cell text, or a name of ``layout_names()``) into a dict:
/// ``height, width, n_agents, agents [A, 2], n_tokens, token_repeat, tokens`` (per id ``[n, 2]``),
/// ``n_buttons, button_repeat, buttons, doors`` (per id ``[n, 2]``), ``walls bool [H, W]``,
/// ``n_walls``. ``ValueError`` names the row and column of a malformed layout.
#[pyfunction]
pub fn parse_layout<'py>(py: Python<'py>, layout: &str) -> PyResult<Bound<'py, PyDict>> {
    layout_dict(py, &layout_of(layout)?)
}

/// The names of the built-in layouts.
#[pyfunction]
pub fn layout_names() -> Vec<&'static str> {
    NAMED.iter().map(|(n, _)| *n).collect()
}

/// The verbatim text of a built-in layout.
#[pyfunction]
pub fn layout_text(name: &str) -> PyResult<&'static str> {
    named_text(name).ok_or_else(|| {
        PyValueError::new_err(format!(
            "name: unknown layout {name:?}; expected one of {}",
            layout_names().join(", ")
        ))
    })
}
