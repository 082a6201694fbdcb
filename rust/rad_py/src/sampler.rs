//! `rad_envs._core.Sampler`: the binding of [`rad_core::dfa::sampler::Sampler`].

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use rad_core::dfa::sampler::{Generator, Kind, SampleScratch, Sampler};
use rad_core::rng;

use crate::batch::batch_buffers;
use crate::dfa::PyDfa;
use crate::error::ToPyResult;

/// A seeded source of canonical task DFAs (use the classes of ``rad_envs.samplers``).
#[pyclass(name = "Sampler", module = "rad_envs._core", frozen)]
pub struct PySampler {
    pub(crate) inner: Sampler,
}

/// A `seed` argument as the core's unsigned 64-bit seed (`convert::seed`).
pub fn seed_of(seed: &Bound<'_, PyAny>) -> PyResult<u64> {
    crate::convert::seed(seed, "seed")
}

#[pymethods]
impl PySampler {
    #[new]
    #[pyo3(signature = (kind, n_tokens, min_size, max_size, p, prob_stutter, max_mutations))]
    fn new(
        kind: &str,
        n_tokens: usize,
        min_size: usize,
        max_size: usize,
        p: Option<f64>,
        prob_stutter: f64,
        max_mutations: usize,
    ) -> PyResult<Self> {
        let g = Generator {
            kind: Kind::from_name(kind).py()?,
            n_tokens,
            min_size,
            max_size,
            p,
            prob_stutter,
            max_mutations,
        };
        g.validate().py()?;
        Ok(Self {
            inner: Sampler::Generated(g),
        })
    }

    /// A sampler drawing uniformly from a list of DFAs.
    #[staticmethod]
    fn from_list(py: Python<'_>, dfas: Vec<Bound<'_, PyAny>>) -> PyResult<Self> {
        let mut list = Vec::with_capacity(dfas.len());
        for (i, d) in dfas.iter().enumerate() {
            let d = d
                .cast::<PyDfa>()
                .map_err(|_| PyTypeError::new_err(format!("dfas: item {i} is not a DFA")))?;
            list.push(d.get().canon_py(py)?.clone());
        }
        Ok(Self {
            inner: Sampler::list(&list).py()?,
        })
    }

    /// A mixture: each draw picks ``samplers[i]`` with probability ``weights[i] / sum(weights)``.
    #[staticmethod]
    fn mixture(samplers: Vec<Bound<'_, PyAny>>, weights: Vec<f64>) -> PyResult<Self> {
        let mut components = Vec::with_capacity(samplers.len());
        for (i, s) in samplers.iter().enumerate() {
            let s = s.cast::<PySampler>().map_err(|_| {
                PyTypeError::new_err(format!("samplers: item {i} is not a Sampler"))
            })?;
            components.push(s.get().inner.clone());
        }
        Ok(Self {
            inner: Sampler::mixture(components, &weights).py()?,
        })
    }

    /// The family name (``"list"`` for a list sampler, ``"mixture"`` for a mixture).
    #[getter]
    fn kind(&self) -> &'static str {
        match &self.inner {
            Sampler::Generated(g) => g.kind.name(),
            Sampler::List(_) => "list",
            Sampler::Mixture(_) => "mixture",
        }
    }

    /// Size of the alphabet.
    #[getter]
    fn n_tokens(&self) -> usize {
        self.inner.n_tokens()
    }

    /// The largest number of states a sample can have.
    #[getter]
    fn max_states(&self) -> usize {
        self.inner.max_states()
    }

    /// One DFA drawn from stream 0 of ``seed``.
    fn sample(&self, seed: &Bound<'_, PyAny>) -> PyResult<PyDfa> {
        let d = self.inner.sample(
            &mut rng::stream(seed_of(seed)?, 0),
            &mut SampleScratch::default(),
        );
        Ok(PyDfa::canonical(d))
    }

    /// Fills a padded batch in place: row ``b`` from stream ``offset + b`` of ``seed``.
    #[pyo3(signature = (seed, transitions, accepting, n_states, offset = 0))]
    fn sample_into(
        &self,
        py: Python<'_>,
        seed: &Bound<'_, PyAny>,
        transitions: &Bound<'_, PyAny>,
        accepting: &Bound<'_, PyAny>,
        n_states: &Bound<'_, PyAny>,
        offset: u64,
    ) -> PyResult<()> {
        let seed = seed_of(seed)?;
        let mut buffers = batch_buffers(transitions, accepting, n_states)?;
        let mut batch = buffers.view()?;
        py.detach(|| batch.sample(&self.inner, seed, offset)).py()
    }
}
