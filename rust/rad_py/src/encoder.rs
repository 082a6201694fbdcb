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

/// Forward of the encoder's message passing for training, from the initial states
/// ``h0 [N, hidden]`` and edge embeddings ``e [E, hidden]``: returns ``(states [R+1, N, hidden],
/// proj, att, msg)``, all needed by :func:`train_backward`. ``w_c [hidden, 5F]`` holds the
/// blocks of the state-independent terms (see ``rad_core::encoder::train``).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
pub fn train_forward<'py>(
    py: Python<'py>,
    h0: F32In<'py>,
    e: F32In<'py>,
    w_s: F32In<'py>,
    w_tm: F32In<'py>,
    w_c: F32In<'py>,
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
    let (h0s, es) = (slice(&h0, "h0")?, slice(&e, "e")?);
    let (ws, wtm, wc, aa) = (
        slice(&w_s, "w_s")?,
        slice(&w_tm, "w_tm")?,
        slice(&w_c, "w_c")?,
        slice(&a, "a")?,
    );
    let (att, msg, saved) = py
        .detach(|| -> rad_core::Result<_> {
            let (att, msg) = train::constants_forward(&g, h0s, es, wc)?;
            let w = RoundWeights {
                att: &att,
                msg: &msg,
                w_s: ws,
                w_tm: wtm,
                a: aa,
            };
            let saved = train::rounds_forward(&g, h0s, &w)?;
            Ok((att, msg, saved))
        })
        .py()?;
    let r = g.plan.len();
    let f = heads * hid;
    let ne = g.src.len();
    let items: Vec<Bound<'py, PyAny>> = vec![
        saved
            .states
            .into_pyarray(py)
            .reshape([r + 1, n, hid])?
            .into_any(),
        saved.proj.into_pyarray(py).into_any(),
        att.into_pyarray(py).reshape([ne, f])?.into_any(),
        msg.into_pyarray(py).reshape([ne, f])?.into_any(),
    ];
    PyTuple::new(py, items)
}

/// Backward of :func:`train_forward`: the gradients ``(h0, e, w_s, w_tm, w_c, a)`` of
/// ``<d_out, final states>``.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
pub fn train_backward<'py>(
    py: Python<'py>,
    states: F32In<'py>,
    proj: F32In<'py>,
    att: F32In<'py>,
    msg: F32In<'py>,
    h0: F32In<'py>,
    e: F32In<'py>,
    w_s: F32In<'py>,
    w_tm: F32In<'py>,
    w_c: F32In<'py>,
    a: F32In<'py>,
    src: PyReadonlyArray1<'py, i64>,
    tgt: PyReadonlyArray1<'py, i64>,
    plan: PyReadonlyArray2<'py, i64>,
    heads: usize,
    d_out: F32In<'py>,
) -> PyResult<Bound<'py, PyTuple>> {
    let hs = h0.shape();
    if hs.len() != 2 {
        return Err(PyValueError::new_err("h0: expected shape [N, hidden]"));
    }
    let (n, hid) = (hs[0], hs[1]);
    let mut rounds = Vec::new();
    let g = rounds_of(n, hid, heads, &src, &tgt, &plan, &mut rounds)?;
    let w = RoundWeights {
        att: slice(&att, "att")?,
        msg: slice(&msg, "msg")?,
        w_s: slice(&w_s, "w_s")?,
        w_tm: slice(&w_tm, "w_tm")?,
        a: slice(&a, "a")?,
    };
    let (st, pr, d) = (
        slice(&states, "states")?,
        slice(&proj, "proj")?,
        slice(&d_out, "d_out")?,
    );
    let (h0s, es, wc) = (slice(&h0, "h0")?, slice(&e, "e")?, slice(&w_c, "w_c")?);
    let (grads, (dh0c, de, dwc)) = py
        .detach(|| -> rad_core::Result<_> {
            let grads = train::rounds_backward(&g, (st, pr), &w, d)?;
            let c = train::constants_backward(&g, h0s, es, wc, &grads.att, &grads.msg)?;
            Ok((grads, c))
        })
        .py()?;
    let f = heads * hid;
    let ne = g.src.len();
    let dh0: Vec<f32> = grads.h0.iter().zip(&dh0c).map(|(x, y)| x + y).collect();
    let items: Vec<Bound<'py, PyAny>> = vec![
        dh0.into_pyarray(py).reshape([n, hid])?.into_any(),
        de.into_pyarray(py).reshape([ne, hid])?.into_any(),
        grads.w_s.into_pyarray(py).reshape([hid, f])?.into_any(),
        grads
            .w_tm
            .into_pyarray(py)
            .reshape([hid, 2 * f])?
            .into_any(),
        dwc.into_pyarray(py).reshape([hid, 5 * f])?.into_any(),
        grads.a.into_pyarray(py).into_any(),
    ];
    PyTuple::new(py, items)
}
