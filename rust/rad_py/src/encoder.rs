//! `rad_envs._core.Encoder`: the binding of [`rad_core::encoder::Encoder`] (RAD encoder inference).

use numpy::{IntoPyArray, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;
use rad_core::encoder::train::{self, RoundWeights, Rounds};
use rad_core::encoder::{AndWeights, Encoder, EncoderShape, Weights, NODE_FEATURES};

use crate::batch::{batch_slices, owned};
use crate::convert::{c_slice, c_vec, to_vec, Dims};
use crate::error::ToPyResult;

/// A copy of a float32 weight or activation of any shape (the core checks its length); a copy
/// because the training passes read it without the GIL (`convert` module docs).
fn weights(a: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f32>> {
    Ok(c_vec::<f32>(a, name, Dims::Any)?.0)
}

/// Inference of a trained RAD encoder on padded batches of canonical DFAs (GIL released).
///
/// ``Encoder(n_tokens, hidden, heads, dim, max_rounds, linear_h, linear_e, w_a, w_m, a,
/// g_embed)`` takes finite float32 weights in the JAX ``EncoderModule`` layout (flax kernels
/// ``[in, out]``), each of its exact shape (``F = heads * hidden``): ``linear_h [4, hidden]``,
/// ``linear_e [n_tokens + 8, hidden]``, ``w_a [5 * hidden, F]``, ``w_m [3 * hidden, F]``,
/// ``a [hidden, 1]``, ``g_embed [hidden, dim]``; ``rad_envs.torchrl.RadEncoder`` builds one
/// from its parameters. ``and_h0`` and ``and_edge`` (``[hidden]`` each, both or neither) are
/// the AND node's weights: with them every input is a conjunction read out at its AND node, a
/// single DFA being the conjunction of one.
///
/// It pickles (and deep-copies) by its constructor's arguments: the weights are kept as given,
/// since the core repacks them, so a copy rebuilds the same kernel from the same bytes.
#[pyclass(name = "Encoder", module = "rad_envs._core", frozen)]
pub struct PyEncoder {
    inner: Encoder,
    /// The six weights (eight with an AND node) as given: values (row-major) and shape.
    given: Vec<(Vec<f32>, Vec<usize>)>,
}

#[pymethods]
impl PyEncoder {
    #[new]
    #[pyo3(signature = (n_tokens, hidden, heads, dim, max_rounds, linear_h, linear_e, w_a, w_m, a, g_embed, and_h0=None, and_edge=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        n_tokens: usize,
        hidden: usize,
        heads: usize,
        dim: usize,
        max_rounds: Option<usize>,
        linear_h: &Bound<'_, PyAny>,
        linear_e: &Bound<'_, PyAny>,
        w_a: &Bound<'_, PyAny>,
        w_m: &Bound<'_, PyAny>,
        a: &Bound<'_, PyAny>,
        g_embed: &Bound<'_, PyAny>,
        and_h0: Option<&Bound<'_, PyAny>>,
        and_edge: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let shape = EncoderShape {
            n_tokens,
            hidden,
            heads,
            dim,
            max_rounds,
        };
        // Each weight's exact [in, out] shape: equal element counts do not make a transposed
        // or flattened weight right.
        let too_big =
            || PyValueError::new_err("hidden, heads: the weights would not fit in memory");
        let f = heads.checked_mul(hidden).ok_or_else(too_big)?;
        let (h5, h3) = (
            hidden.checked_mul(5).ok_or_else(too_big)?,
            hidden.checked_mul(3).ok_or_else(too_big)?,
        );
        let ef = n_tokens
            .checked_add(2 * NODE_FEATURES)
            .ok_or_else(too_big)?;
        let exact = |obj, name, r: usize, c: usize| c_slice::<f32>(obj, name, &[Some(r), Some(c)]);
        let linear_h = exact(linear_h, "linear_h", NODE_FEATURES, hidden)?;
        let linear_e = exact(linear_e, "linear_e", ef, hidden)?;
        let (w_a, w_m) = (exact(w_a, "w_a", h5, f)?, exact(w_m, "w_m", h3, f)?);
        let (a, g_embed) = (
            exact(a, "a", hidden, 1)?,
            exact(g_embed, "g_embed", hidden, dim)?,
        );
        let and_node = match (and_h0, and_edge) {
            (None, None) => None,
            (Some(h0), Some(edge)) => Some((
                c_slice::<f32>(h0, "and_h0", &[Some(hidden)])?,
                c_slice::<f32>(edge, "and_edge", &[Some(hidden)])?,
            )),
            _ => {
                return Err(PyValueError::new_err(
                    "and_h0, and_edge: give both AND-node weights or neither",
                ))
            }
        };
        let w = Weights {
            linear_h: &linear_h,
            linear_e: &linear_e,
            w_a: &w_a,
            w_m: &w_m,
            a: &a,
            g_embed: &g_embed,
            and_node: and_node.as_ref().map(|(h0, edge)| AndWeights { h0, edge }),
        };
        let inner = Encoder::new(shape, w).py()?;
        let mut given: Vec<_> = [&linear_h, &linear_e, &w_a, &w_m, &a, &g_embed]
            .iter()
            .map(|x| (x.to_vec(), x.shape().to_vec()))
            .collect();
        for x in and_node.iter().flat_map(|(h0, edge)| [h0, edge]) {
            given.push((x.to_vec(), x.shape().to_vec()));
        }
        Ok(Self { inner, given })
    }

    /// ``(Encoder, constructor arguments)``: pickling and ``copy.deepcopy`` rebuild the kernel
    /// from the exact weights it was built from.
    fn __reduce__<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let me = slf.get();
        let s = me.inner.shape();
        let mut args: Vec<Bound<'py, PyAny>> = vec![
            s.n_tokens.into_pyobject(py)?.into_any(),
            s.hidden.into_pyobject(py)?.into_any(),
            s.heads.into_pyobject(py)?.into_any(),
            s.dim.into_pyobject(py)?.into_any(),
            s.max_rounds.into_pyobject(py)?.into_any(),
        ];
        for (values, shape) in &me.given {
            let arr = values.clone().into_pyarray(py).reshape(shape.as_slice())?;
            args.push(arr.into_any());
        }
        Ok((py.get_type::<Self>().into_any(), PyTuple::new(py, args)?))
    }

    /// Embeddings ``float32 [B, dim]`` of canonical rows ``transitions uint8 [B, S, K]``,
    /// ``accepting bool [B, S]``, ``n_states int64 [B]`` (a fresh array).
    fn embed<'py>(
        &self,
        py: Python<'py>,
        transitions: &Bound<'py, PyAny>,
        accepting: &Bound<'py, PyAny>,
        n_states: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (shape, t, acc, n) = owned(batch_slices(transitions, accepting, n_states)?)?;
        let dim = self.inner.shape().dim;
        let out_len = rad_core::mem::len_of("transitions", &[shape.batch, dim]).py()?;
        let mut out = rad_core::mem::zeroed::<f32>(out_len, "transitions").py()?;
        py.detach(|| self.inner.embed(shape, &t, &acc, &n, &mut out))
            .py()?;
        Ok(out.into_pyarray(py).reshape([shape.batch, dim])?.into_any())
    }

    /// Embeddings ``float32 [G, dim]`` of the conjunctions of a ``CDFABatch`` layout:
    /// ``transitions uint8 [G, C, S, K]``, ``accepting bool [G, C, S]``, ``n_states int64
    /// [G, C]``, ``n_conjuncts int64 [G]`` (conjunction ``g``'s conjuncts are its first
    /// ``n_conjuncts[g]`` slots; no conjunct: the conjunction accepting everything). Without an
    /// AND node only conjunctions of at most one conjunct are accepted.
    fn embed_conjunctions<'py>(
        &self,
        py: Python<'py>,
        transitions: &Bound<'py, PyAny>,
        accepting: &Bound<'py, PyAny>,
        n_states: &Bound<'py, PyAny>,
        n_conjuncts: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let t = c_slice::<u8>(transitions, "transitions", &[None, None, None, None])?;
        let &[g, c, s, k] = t.shape() else {
            unreachable!("c_slice checked 4 dimensions")
        };
        let (gs, cs, ss) = (Some(g), Some(c), Some(s));
        let acc = c_slice::<bool>(accepting, "accepting", &[gs, cs, ss])?;
        let n = c_slice::<i64>(n_states, "n_states", &[gs, cs])?;
        let nc = c_slice::<i64>(n_conjuncts, "n_conjuncts", &[gs])?;
        let rows = rad_core::mem::len_of("transitions", &[g, c]).py()?;
        let shape = rad_core::dfa::batch::Shape {
            batch: rows,
            max_states: s,
            n_tokens: k,
        };
        let (t, acc) = (to_vec(&t, "transitions")?, to_vec(&acc, "accepting")?);
        let (n, nc) = (to_vec(&n, "n_states")?, to_vec(&nc, "n_conjuncts")?);
        let dim = self.inner.shape().dim;
        let out_len = rad_core::mem::len_of("transitions", &[g, dim]).py()?;
        let mut out = rad_core::mem::zeroed::<f32>(out_len, "transitions").py()?;
        py.detach(|| {
            self.inner
                .embed_conjunctions(shape, c, &t, &acc, &n, &nc, &mut out)
        })
        .py()?;
        Ok(out.into_pyarray(py).reshape([g, dim])?.into_any())
    }

    /// Whether the encoder has an AND node (it embeds conjunctions).
    #[getter]
    fn has_and_node(&self) -> bool {
        self.inner.has_and_node()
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

type F32In<'a, 'py> = &'a Bound<'py, PyAny>;

#[allow(clippy::too_many_arguments)]
fn rounds_of<'a>(
    n_nodes: usize,
    hidden: usize,
    heads: usize,
    src: &'a [i64],
    tgt: &'a [i64],
    plan: &Bound<'_, PyAny>,
    rounds: &'a mut Vec<[i64; 3]>,
) -> PyResult<Rounds<'a>> {
    let flat = c_slice::<i64>(plan, "plan", &[None, Some(3)])?;
    *rounds = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    Ok(Rounds {
        n_nodes,
        hidden,
        heads,
        src,
        tgt,
        plan: rounds,
    })
}

/// A copy of `h0 [N, hidden]` with its two lengths.
fn states0(h0: &Bound<'_, PyAny>) -> PyResult<(Vec<f32>, usize, usize)> {
    let (h0, shape) = c_vec::<f32>(h0, "h0", &[None, None])?;
    Ok((h0, shape[0], shape[1]))
}

/// Forward of the encoder's message passing for training, from the initial states
/// ``h0 [N, hidden]`` and edge embeddings ``e [E, hidden]``: returns ``(states [R+1, N, hidden],
/// proj, att, msg)``, all needed by :func:`train_backward`. ``w_c [hidden, 5F]`` holds the
/// blocks of the state-independent terms (see ``rad_core::encoder::train``).
#[pyfunction]
#[allow(clippy::too_many_arguments)]
pub fn train_forward<'py>(
    py: Python<'py>,
    h0: F32In<'_, 'py>,
    e: F32In<'_, 'py>,
    w_s: F32In<'_, 'py>,
    w_tm: F32In<'_, 'py>,
    w_c: F32In<'_, 'py>,
    a: F32In<'_, 'py>,
    src: &Bound<'py, PyAny>,
    tgt: &Bound<'py, PyAny>,
    plan: &Bound<'py, PyAny>,
    heads: usize,
) -> PyResult<Bound<'py, PyTuple>> {
    let (h0, n, hid) = states0(h0)?;
    let (src, _) = c_vec::<i64>(src, "src", &[None])?;
    let (tgt, _) = c_vec::<i64>(tgt, "tgt", &[None])?;
    let mut rounds = Vec::new();
    let g = rounds_of(n, hid, heads, &src, &tgt, plan, &mut rounds)?;
    let (e, w_s) = (weights(e, "e")?, weights(w_s, "w_s")?);
    let (w_tm, w_c, a) = (
        weights(w_tm, "w_tm")?,
        weights(w_c, "w_c")?,
        weights(a, "a")?,
    );
    let (h0s, es): (&[f32], &[f32]) = (&h0, &e);
    let (ws, wtm, wc, aa): (&[f32], &[f32], &[f32], &[f32]) = (&w_s, &w_tm, &w_c, &a);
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
    states: F32In<'_, 'py>,
    proj: F32In<'_, 'py>,
    att: F32In<'_, 'py>,
    msg: F32In<'_, 'py>,
    h0: F32In<'_, 'py>,
    e: F32In<'_, 'py>,
    w_s: F32In<'_, 'py>,
    w_tm: F32In<'_, 'py>,
    w_c: F32In<'_, 'py>,
    a: F32In<'_, 'py>,
    src: &Bound<'py, PyAny>,
    tgt: &Bound<'py, PyAny>,
    plan: &Bound<'py, PyAny>,
    heads: usize,
    d_out: F32In<'_, 'py>,
) -> PyResult<Bound<'py, PyTuple>> {
    let (h0, n, hid) = states0(h0)?;
    let (src, _) = c_vec::<i64>(src, "src", &[None])?;
    let (tgt, _) = c_vec::<i64>(tgt, "tgt", &[None])?;
    let mut rounds = Vec::new();
    let g = rounds_of(n, hid, heads, &src, &tgt, plan, &mut rounds)?;
    let (att, msg) = (weights(att, "att")?, weights(msg, "msg")?);
    let (w_s, w_tm, a) = (
        weights(w_s, "w_s")?,
        weights(w_tm, "w_tm")?,
        weights(a, "a")?,
    );
    let w = RoundWeights {
        att: &att,
        msg: &msg,
        w_s: &w_s,
        w_tm: &w_tm,
        a: &a,
    };
    let (states, proj) = (weights(states, "states")?, weights(proj, "proj")?);
    let d_out = weights(d_out, "d_out")?;
    let (st, pr, d): (&[f32], &[f32], &[f32]) = (&states, &proj, &d_out);
    let (e, w_c) = (weights(e, "e")?, weights(w_c, "w_c")?);
    let (h0s, es, wc): (&[f32], &[f32], &[f32]) = (&h0, &e, &w_c);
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
