//! `rad_envs._core.ButtonsVec`: the binding of [`rad_core::env::buttons::ButtonsVec`], plus the
//! layout helpers. Use ``rad_envs.engines.ButtonsRoomsEngine``.
//!
//! `reset`/`step` return dicts of fresh numpy arrays named by the core's buffer declarations;
//! `reset_into`/`step_into` write into caller-owned arrays (see [`crate::args`]).

use numpy::{IntoPyArray, PyArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use pyo3::IntoPyObjectExt;
use rad_core::env::buttons::{ButtonsVec, Config, Finished, MapSpec, TaskSpec};
use rad_core::env::VecEnv;
use rad_core::grid::layout::{named_text, Layout, NAMED};
use rad_core::grid::Geometry;
use rad_core::rng;

use crate::args;
use crate::cdfa::PyCdfa;
use crate::dfa::PyDfa;
use crate::error::ToPyResult;
use crate::letter::task_source;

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

/// `N` batched copies of a buttons-and-rooms world (the Rust engine of every adapter).
#[pyclass(name = "ButtonsVec", module = "rad_envs._core")]
pub struct PyButtonsVec {
    inner: ButtonsVec,
    actions: Vec<i64>,
}

#[pymethods]
impl PyButtonsVec {
    #[new]
    #[pyo3(signature = (
        num_envs, layout = None, *, n_agents = 3, grid_shape = (7, 7), n_tokens = 10,
        n_token_repeat = 2, fixed_map_seed = None, max_episode_steps = Some(100), sampler = None,
        tasks = None, trivial_tasks = true, max_states = None, binary_reward = true, gamma = None,
        finished = "act", phantom_padding = false, wall_channels = None, max_conjuncts = None,
        first_index = 0
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        num_envs: usize,
        layout: Option<&str>,
        n_agents: usize,
        grid_shape: (usize, usize),
        n_tokens: usize,
        n_token_repeat: usize,
        fixed_map_seed: Option<Bound<'_, PyAny>>,
        max_episode_steps: Option<i64>,
        sampler: Option<Bound<'_, PyAny>>,
        tasks: Option<Vec<Bound<'_, PyAny>>>,
        trivial_tasks: bool,
        max_states: Option<usize>,
        binary_reward: bool,
        gamma: Option<f32>,
        finished: &str,
        phantom_padding: bool,
        wall_channels: Option<bool>,
        max_conjuncts: Option<i64>,
        first_index: i64,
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
                    &mut rng::stream(crate::convert::seed(&s, "fixed_map_seed")?, 0),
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
        if sampler.is_none() && max_conjuncts.is_some() {
            return Err(PyValueError::new_err(
                "max_conjuncts: only conjunction tasks have conjuncts; pass a compositional \
                 sampler or leave max_conjuncts out",
            ));
        }
        let mut cfg = match (&sampler, &tasks) {
            (None, None) => Config::new(map).py()?,
            (Some(s), None) => {
                let (sampler, conjunctions) = task_source(s, max_conjuncts)?;
                let s = sampler.max_states();
                let mut cfg = Config::with_tasks(
                    map,
                    TaskSpec::Sampler {
                        sampler,
                        trivial: trivial_tasks,
                    },
                    s,
                );
                cfg.conjunctions = conjunctions;
                cfg
            }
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
        cfg.max_episode_steps = args::time_limit(max_episode_steps)?;
        cfg.binary_reward = binary_reward;
        cfg.gamma = gamma;
        cfg.finished = Finished::from_name(finished).py()?;
        cfg.phantom_padding = phantom_padding;
        cfg.wall_channels = wall_channels.unwrap_or(layout.is_some());
        let first = u64::try_from(first_index).map_err(|_| {
            PyValueError::new_err(format!("first_index: must be >= 0, got {first_index}"))
        })?;
        let inner = ButtonsVec::new(cfg, num_envs, first).py()?;
        Ok(Self {
            inner,
            actions: Vec::new(),
        })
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

    /// Conjunct capacity of conjunction tasks (None: single-DFA tasks).
    #[getter]
    fn max_conjuncts(&self) -> Option<usize> {
        self.inner.dims().max_conjuncts
    }

    /// Episodes are truncated on this step (None: never).
    #[getter]
    fn max_episode_steps(&self) -> Option<u32> {
        args::time_limit_value(self.inner.config().max_episode_steps)
    }

    /// The stream index of copy 0.
    #[getter]
    fn first_index(&self) -> u64 {
        self.inner.first_index()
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

    /// Resets the copies of ``reset_mask`` (all if None), reseeding them if ``seed`` is given
    /// (an int, or one int or None per copy); returns every copy's observation as a dict of
    /// fresh arrays (copies not reset report their current one).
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

    /// Steps every copy with ``actions`` (integers ``[N, A]`` in 0..5); returns a dict of fresh
    /// arrays (see ``buffers()``).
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

    /// Benchmark helper: steps once per row of ``actions`` (``int64 (T, N, A)``) in Rust.
    #[pyo3(signature = (actions, autoreset_mode = "next_step"))]
    fn bench(
        &mut self,
        py: Python<'_>,
        actions: &Bound<'_, PyAny>,
        autoreset_mode: &str,
    ) -> PyResult<f64> {
        args::bench(py, &mut self.inner, actions, autoreset_mode)
    }

    /// ``bool [N]``: whether each copy's last step ended its episode (not reset since).
    fn ended<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        (0..self.inner.num_envs())
            .map(|i| self.inner.is_ended(i))
            .collect::<Vec<_>>()
            .into_pyarray(py)
            .into_any()
    }

    /// The state of copy ``i``: ``positions int64 [A, 2]``, ``pressed bool [B]``, ``finished
    /// bool [A]``, ``time``, ``blocking bool [H, W]`` (walls that block now), ``tokens``: a list
    /// per token id of ``int64 [n, 2]`` cells, ``ended``.
    fn state<'py>(&self, py: Python<'py>, i: i64) -> PyResult<Bound<'py, PyDict>> {
        let (i, n) = (args::count("i", i)?, self.inner.num_envs());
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
        out.set_item("time", self.inner.elapsed(i))?;
        out.set_item("ended", self.inner.is_ended(i))?;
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

    /// Agent ``j``'s current task in copy ``i``: a DFA, or a CDFA for conjunction tasks.
    fn task<'py>(&self, py: Python<'py>, i: i64, j: i64) -> PyResult<Bound<'py, PyAny>> {
        let (i, j) = (args::count("i", i)?, args::count("j", j)?);
        if self.inner.has_conjunctions() {
            PyCdfa {
                cdfa: self.inner.conjunction(i, j).py()?,
            }
            .into_bound_py_any(py)
        } else {
            PyDfa::canonical(self.inner.task(i, j).py()?).into_bound_py_any(py)
        }
    }

    /// The static map as a dict (see ``parse_layout``); random maps have no walls or tokens.
    fn layout<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        layout_dict(py, self.inner.layout())
    }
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
