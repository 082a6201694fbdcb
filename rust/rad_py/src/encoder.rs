//! `rad_envs._core.Encoder`: the binding of [`rad_core::encoder::Encoder`] (RAD encoder inference).

use numpy::{
    IntoPyArray, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyReadonlyArrayDyn, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use rad_core::dfa::batch::Shape;
use rad_core::encoder::{Encoder, EncoderShape, Weights};

use crate::error::ToPyResult;

fn slice<'a>(a: &'a PyReadonlyArrayDyn<'_, f32>, name: &str) -> PyResult<&'a [f32]> {
    a.as_slice()
        .map_err(|_| PyValueError::new_err(format!("{name}: must be C-contiguous")))
}

/// Inference of a trained RAD encoder on padded batches of canonical DFAs (GIL released).
///
/// ``Encoder(n_tokens, hidden, heads, dim, max_rounds, linear_h, linear_e, w_a, w_m, a,
/// g_embed)`` takes float32 weights in the JAX ``EncoderModule`` layout (flax kernels
/// ``[in, out]``); ``rad_envs.torchrl.RadEncoder`` builds one from its parameters.
#[pyclass(name = "Encoder", module = "rad_envs._core", frozen)]
pub struct PyEncoder {
    inner: Encoder,
}

#[pymethods]
impl PyEncoder {
    #[new]
    #[pyo3(signature = (n_tokens, hidden, heads, dim, max_rounds, linear_h, linear_e, w_a, w_m, a, g_embed))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        n_tokens: usize,
        hidden: usize,
        heads: usize,
        dim: usize,
        max_rounds: Option<usize>,
        linear_h: PyReadonlyArrayDyn<'_, f32>,
        linear_e: PyReadonlyArrayDyn<'_, f32>,
        w_a: PyReadonlyArrayDyn<'_, f32>,
        w_m: PyReadonlyArrayDyn<'_, f32>,
        a: PyReadonlyArrayDyn<'_, f32>,
        g_embed: PyReadonlyArrayDyn<'_, f32>,
    ) -> PyResult<Self> {
        let shape = EncoderShape {
            n_tokens,
            hidden,
            heads,
            dim,
            max_rounds,
        };
        let w = Weights {
            linear_h: slice(&linear_h, "linear_h")?,
            linear_e: slice(&linear_e, "linear_e")?,
            w_a: slice(&w_a, "w_a")?,
            w_m: slice(&w_m, "w_m")?,
            a: slice(&a, "a")?,
            g_embed: slice(&g_embed, "g_embed")?,
        };
        Ok(Self {
            inner: Encoder::new(shape, w).py()?,
        })
    }

    /// Embeddings ``float32 [B, dim]`` of canonical rows ``transitions uint8 [B, S, K]``,
    /// ``accepting bool [B, S]``, ``n_states int64 [B]`` (a fresh array).
    fn embed<'py>(
        &self,
        py: Python<'py>,
        transitions: PyReadonlyArray3<'py, u8>,
        accepting: PyReadonlyArray2<'py, bool>,
        n_states: PyReadonlyArray1<'py, i64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let ts = transitions.shape();
        let shape = Shape {
            batch: ts[0],
            max_states: ts[1],
            n_tokens: ts[2],
        };
        if accepting.shape() != [ts[0], ts[1]] || n_states.shape() != [ts[0]] {
            return Err(PyValueError::new_err(format!(
                "accepting / n_states: shapes {:?} / {:?} do not match transitions {ts:?} \
                 (expected [B, S] and [B])",
                accepting.shape(),
                n_states.shape()
            )));
        }
        let contiguous =
            |name: &str| PyValueError::new_err(format!("{name}: must be C-contiguous"));
        let t = transitions
            .as_slice()
            .map_err(|_| contiguous("transitions"))?;
        let acc = accepting.as_slice().map_err(|_| contiguous("accepting"))?;
        let n = n_states.as_slice().map_err(|_| contiguous("n_states"))?;
        let dim = self.inner.shape().dim;
        let mut out = vec![0f32; shape.batch * dim];
        py.detach(|| self.inner.embed(shape, t, acc, n, &mut out))
            .py()?;
        Ok(out.into_pyarray(py).reshape([shape.batch, dim])?.into_any())
    }

    /// Alphabet size.
    #[getter]
    fn n_tokens(&self) -> usize {
        self.inner.shape().n_tokens
    }

    /// Embedding size.
    #[getter]
    fn dim(&self) -> usize {
        self.inner.shape().dim
    }
}
