//! `rad_envs._core.Encoder`: the binding of [`rad_core::encoder::Encoder`] (RAD encoder inference).

use numpy::{
    IntoPyArray, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyReadonlyArrayDyn, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;
use rad_core::dfa::batch::Shape;
use rad_core::encoder::train::{self, RoundWeights, Rounds};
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

type F32In<'py> = PyReadonlyArrayDyn<'py, f32>;

#[allow(clippy::too_many_arguments)]
fn rounds_of<'a>(
    n_nodes: usize,
    hidden: usize,
    heads: usize,
    src: &'a PyReadonlyArray1<'_, i64>,
    tgt: &'a PyReadonlyArray1<'_, i64>,
    plan: &PyReadonlyArray2<'_, i64>,
    rounds: &'a mut Vec<[i64; 3]>,
) -> PyResult<Rounds<'a>> {
    let contiguous = |name: &str| PyValueError::new_err(format!("{name}: must be C-contiguous"));
    if plan.shape()[1] != 3 {
        return Err(PyValueError::new_err("plan: expected shape [R, 3]"));
    }
    let flat = plan.as_slice().map_err(|_| contiguous("plan"))?;
    *rounds = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    Ok(Rounds {
        n_nodes,
        hidden,
        heads,
        src: src.as_slice().map_err(|_| contiguous("src"))?,
        tgt: tgt.as_slice().map_err(|_| contiguous("tgt"))?,
        plan: rounds,
    })
}

fn round_weights<'a>(
    att: &'a F32In<'_>,
    msg: &'a F32In<'_>,
    w_s: &'a F32In<'_>,
    w_tm: &'a F32In<'_>,
    a: &'a F32In<'_>,
) -> PyResult<RoundWeights<'a>> {
    Ok(RoundWeights {
        att: slice(att, "att")?,
        msg: slice(msg, "msg")?,
        w_s: slice(w_s, "w_s")?,
        w_tm: slice(w_tm, "w_tm")?,
        a: slice(a, "a")?,
    })
}

/// Forward of the encoder's message-passing rounds (training), from ``h0 [N, hidden]``: the
/// states ``[R+1, N, hidden]`` after each round and the saved projections (flat), for
/// :func:`rounds_backward`. See ``rad_core::encoder::train``.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
pub fn rounds_forward<'py>(
    py: Python<'py>,
    h0: F32In<'py>,
    att: F32In<'py>,
    msg: F32In<'py>,
    w_s: F32In<'py>,
    w_tm: F32In<'py>,
    a: F32In<'py>,
    src: PyReadonlyArray1<'py, i64>,
    tgt: PyReadonlyArray1<'py, i64>,
    plan: PyReadonlyArray2<'py, i64>,
    heads: usize,
) -> PyResult<Bound<'py, PyTuple>> {
    let hs = h0.shape();
    if hs.len() != 2 {
        return Err(PyValueError::new_err("h0: expected shape [N, hidden]"));
    }
    let (n, hid) = (hs[0], hs[1]);
    let mut rounds = Vec::new();
    let g = rounds_of(n, hid, heads, &src, &tgt, &plan, &mut rounds)?;
    let w = round_weights(&att, &msg, &w_s, &w_tm, &a)?;
    let h0s = slice(&h0, "h0")?;
    let saved = py.detach(|| train::rounds_forward(&g, h0s, &w)).py()?;
    let r = g.plan.len();
    let states = saved
        .states
        .into_pyarray(py)
        .reshape([r + 1, n, hid])?
        .into_any();
    let proj = saved.proj.into_pyarray(py).into_any();
    PyTuple::new(py, [states, proj])
}

/// Backward of :func:`rounds_forward`: gradients ``(h0, att, msg, w_s, w_tm, a)`` of
/// ``<d_out, final states>``.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
pub fn rounds_backward<'py>(
    py: Python<'py>,
    states: F32In<'py>,
    proj: F32In<'py>,
    att: F32In<'py>,
    msg: F32In<'py>,
    w_s: F32In<'py>,
    w_tm: F32In<'py>,
    a: F32In<'py>,
    src: PyReadonlyArray1<'py, i64>,
    tgt: PyReadonlyArray1<'py, i64>,
    plan: PyReadonlyArray2<'py, i64>,
    heads: usize,
    d_out: F32In<'py>,
) -> PyResult<Bound<'py, PyTuple>> {
    let ss = states.shape();
    if ss.len() != 3 {
        return Err(PyValueError::new_err(
            "states: expected shape [R + 1, N, hidden]",
        ));
    }
    let (n, hid) = (ss[1], ss[2]);
    let mut rounds = Vec::new();
    let g = rounds_of(n, hid, heads, &src, &tgt, &plan, &mut rounds)?;
    let w = round_weights(&att, &msg, &w_s, &w_tm, &a)?;
    let (st, pr) = (slice(&states, "states")?, slice(&proj, "proj")?);
    let d = slice(&d_out, "d_out")?;
    let grads = py
        .detach(|| train::rounds_backward(&g, (st, pr), &w, d))
        .py()?;
    let f = heads * hid;
    let e = g.src.len();
    let items: Vec<Bound<'py, PyAny>> = vec![
        grads.h0.into_pyarray(py).reshape([n, hid])?.into_any(),
        grads.att.into_pyarray(py).reshape([e, f])?.into_any(),
        grads.msg.into_pyarray(py).reshape([e, f])?.into_any(),
        grads.w_s.into_pyarray(py).reshape([hid, f])?.into_any(),
        grads
            .w_tm
            .into_pyarray(py)
            .reshape([hid, 2 * f])?
            .into_any(),
        grads.a.into_pyarray(py).into_any(),
    ];
    PyTuple::new(py, items)
}
