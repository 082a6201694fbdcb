//! Batched DFA functions on caller-owned numpy buffers (see `rad_core::dfa::batch`).

use numpy::{IntoPyArray, PyArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use rad_core::dfa::batch::{self, BatchMut, Shape};
use rad_core::dfa::graph;
use rad_core::mem::{copied, len_of, zeroed};

use crate::convert::{c_slice, c_slice_mut, c_vec, CSlice, CSliceMut};
use crate::dfa::PyDfa;
use crate::error::ToPyResult;

/// The three buffers of a caller's batch, borrowed for writing (see `convert::c_slice_mut`).
pub struct BatchBuffers<'py> {
    shape: Shape,
    transitions: CSliceMut<'py, u8>,
    accepting: CSliceMut<'py, bool>,
    n_states: CSliceMut<'py, i64>,
}

impl BatchBuffers<'_> {
    /// The checked mutable view of the batch.
    pub fn view(&mut self) -> PyResult<BatchMut<'_>> {
        BatchMut::new(
            self.shape,
            &mut self.transitions,
            &mut self.accepting,
            &mut self.n_states,
        )
        .py()
    }
}

fn shape_of(t: &[usize]) -> PyResult<Shape> {
    let shape = Shape {
        batch: t[0],
        max_states: t[1],
        n_tokens: t[2],
    };
    shape.validate().py()?;
    Ok(shape)
}

/// Borrows `transitions uint8 [B, S, K]`, `accepting bool [B, S]` and `n_states int64 [B]`
/// for writing.
pub fn batch_buffers<'py>(
    transitions: &Bound<'py, PyAny>,
    accepting: &Bound<'py, PyAny>,
    n_states: &Bound<'py, PyAny>,
) -> PyResult<BatchBuffers<'py>> {
    let t = c_slice_mut::<u8>(transitions, "transitions", &[None, None, None])?;
    let shape = shape_of(t.shape())?;
    let (b, s) = (Some(shape.batch), Some(shape.max_states));
    Ok(BatchBuffers {
        shape,
        transitions: t,
        accepting: c_slice_mut::<bool>(accepting, "accepting", &[b, s])?,
        n_states: c_slice_mut::<i64>(n_states, "n_states", &[b])?,
    })
}

/// The three buffers of a caller's batch, borrowed read-only.
pub type BatchSlices<'py> = (Shape, CSlice<'py, u8>, CSlice<'py, bool>, CSlice<'py, i64>);

/// A batch's three buffers, copied.
pub type OwnedBatch = (Shape, Vec<u8>, Vec<bool>, Vec<i64>);

/// Private copies of a batch's buffers, for work done without the GIL: another thread may
/// write the caller's arrays meanwhile, and the core checks and reads only these copies.
///
/// # Errors
/// `MemoryError` when the copies cannot be allocated.
pub fn owned(b: BatchSlices<'_>) -> PyResult<OwnedBatch> {
    Ok((
        b.0,
        copied(&b.1, "transitions").py()?,
        copied(&b.2, "accepting").py()?,
        copied(&b.3, "n_states").py()?,
    ))
}

/// Borrows the three buffers of a batch read-only (the rule of [`batch_buffers`]).
pub fn batch_slices<'py>(
    transitions: &Bound<'py, PyAny>,
    accepting: &Bound<'py, PyAny>,
    n_states: &Bound<'py, PyAny>,
) -> PyResult<BatchSlices<'py>> {
    let t = c_slice::<u8>(transitions, "transitions", &[None, None, None])?;
    let shape = shape_of(t.shape())?;
    let (b, s) = (Some(shape.batch), Some(shape.max_states));
    let a = c_slice::<bool>(accepting, "accepting", &[b, s])?;
    let n = c_slice::<i64>(n_states, "n_states", &[b])?;
    Ok((shape, t, a, n))
}

/// Checks every row of a batch: sizes, targets, accepting sinks and padding; ``ValueError``
/// names the first bad row.
#[pyfunction]
pub fn batch_validate(
    transitions: &Bound<'_, PyAny>,
    accepting: &Bound<'_, PyAny>,
    n_states: &Bound<'_, PyAny>,
) -> PyResult<()> {
    let (shape, t, a, n) = batch_slices(transitions, accepting, n_states)?;
    batch::validate_layout(shape, &t, &a, &n).py()
}

/// Progresses every row by its token in place (negative tokens leave a row unchanged).
#[pyfunction]
pub fn batch_advance(
    py: Python<'_>,
    transitions: &Bound<'_, PyAny>,
    accepting: &Bound<'_, PyAny>,
    n_states: &Bound<'_, PyAny>,
    tokens: &Bound<'_, PyAny>,
) -> PyResult<()> {
    let mut buffers = batch_buffers(transitions, accepting, n_states)?;
    // Copied: another thread may rewrite the caller's tokens while the GIL is released.
    let (tokens, _) = c_vec::<i64>(tokens, "tokens", &[Some(buffers.shape.batch)])?;
    let tokens: &[i64] = &tokens;
    let mut b = buffers.view()?;
    b.validate_rows().py()?;
    py.detach(|| b.advance(tokens)).py()
}

/// Minimises every row into canonical form in place.
#[pyfunction]
pub fn batch_canonicalize(
    py: Python<'_>,
    transitions: &Bound<'_, PyAny>,
    accepting: &Bound<'_, PyAny>,
    n_states: &Bound<'_, PyAny>,
) -> PyResult<()> {
    let mut buffers = batch_buffers(transitions, accepting, n_states)?;
    let mut b = buffers.view()?;
    b.validate_rows().py()?;
    py.detach(|| b.canonicalize()).py()
}

/// Writes DFAs (canonicalised) into fresh padded arrays ``(transitions, accepting, n_states)``.
#[pyfunction]
pub fn batch_from_dfas<'py>(
    py: Python<'py>,
    dfas: Vec<Bound<'py, PyAny>>,
    max_states: usize,
    n_tokens: usize,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>)> {
    let shape = Shape {
        batch: dfas.len(),
        max_states,
        n_tokens,
    };
    shape.validate().py()?;
    let (s, k) = (max_states, n_tokens);
    let mut t = zeroed::<u8>(len_of("dfas", &[dfas.len(), s, k]).py()?, "dfas").py()?;
    let mut a = zeroed::<bool>(dfas.len() * s, "dfas").py()?;
    let mut n = zeroed::<i64>(dfas.len(), "dfas").py()?;
    {
        let mut view = BatchMut::new(shape, &mut t, &mut a, &mut n).py()?;
        for (i, d) in dfas.iter().enumerate() {
            let d = d
                .cast::<PyDfa>()
                .map_err(|_| PyTypeError::new_err(format!("dfas: item {i} is not a DFA")))?;
            view.set(i, d.get().canon_py(py)?)
                .map_err(|e| PyValueError::new_err(format!("dfas: item {i}: {e}")))?;
        }
    }
    let b = dfas.len();
    Ok((
        t.into_pyarray(py).reshape([b, s, k])?.into_any(),
        a.into_pyarray(py).reshape([b, s])?.into_any(),
        n.into_pyarray(py).into_any(),
    ))
}

/// Row ``b`` of a batch as a DFA.
#[pyfunction]
pub fn batch_get(
    transitions: &Bound<'_, PyAny>,
    accepting: &Bound<'_, PyAny>,
    n_states: &Bound<'_, PyAny>,
    b: usize,
) -> PyResult<PyDfa> {
    let (shape, t, a, n) = batch_slices(transitions, accepting, n_states)?;
    if b >= shape.batch {
        return Err(PyValueError::new_err(format!(
            "b: {b} is outside 0..{}",
            shape.batch
        )));
    }
    Ok(PyDfa::raw(batch::get(shape, &t, &a, &n, b).py()?))
}

type Features<'py> = (Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>);

/// Graph features of canonical rows: ``node_features [B,S,4]``, ``edge_tokens [B,S,S,K]``
/// (float32) and ``edge_mask [B,S,S]`` (bool), in fresh arrays.
#[pyfunction]
pub fn batch_featurize<'py>(
    py: Python<'py>,
    transitions: &Bound<'py, PyAny>,
    accepting: &Bound<'py, PyAny>,
    n_states: &Bound<'py, PyAny>,
) -> PyResult<Features<'py>> {
    let (shape, t, a, n) = owned(batch_slices(transitions, accepting, n_states)?)?;
    let Shape {
        batch: b,
        max_states: s,
        n_tokens: k,
    } = shape;
    let [nf_len, et_len, em_len] = graph::feature_sizes(shape).py()?;
    let mut nf = zeroed::<f32>(nf_len, "node_features").py()?;
    let mut et = zeroed::<f32>(et_len, "edge_tokens").py()?;
    let mut em = zeroed::<bool>(em_len, "edge_mask").py()?;
    py.detach(|| graph::featurize(shape, &t, &a, &n, &mut nf, &mut et, &mut em))
        .py()?;
    Ok((
        nf.into_pyarray(py)
            .reshape([b, s, graph::NODE_FEATURES])?
            .into_any(),
        et.into_pyarray(py).reshape([b, s, s, k])?.into_any(),
        em.into_pyarray(py).reshape([b, s, s])?.into_any(),
    ))
}

/// Conjunction graphs (an AND node joined to each DFA's initial state): DFA ``r`` of the batch
/// belongs to conjunction ``group[r]``. Returns ``node_features [G,N,5]``,
/// ``edge_tokens [G,N,N,K]``, ``edge_mask [G,N,N]`` and ``n_nodes [G]``.
#[pyfunction]
#[allow(clippy::type_complexity)]
pub fn batch_featurize_conjunctions<'py>(
    py: Python<'py>,
    transitions: &Bound<'py, PyAny>,
    accepting: &Bound<'py, PyAny>,
    n_states: &Bound<'py, PyAny>,
    group: &Bound<'py, PyAny>,
    n_groups: usize,
    max_nodes: usize,
) -> PyResult<(
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
)> {
    let (shape, t, a, n) = owned(batch_slices(transitions, accepting, n_states)?)?;
    let (group, _) = c_vec::<i64>(group, "group", &[Some(shape.batch)])?;
    let (g, nn, k) = (n_groups, max_nodes, shape.n_tokens);
    let [nf_len, et_len, em_len, _] = graph::conjunction_sizes(shape, g, nn).py()?;
    let mut nf = zeroed::<f32>(nf_len, "node_features").py()?;
    let mut et = zeroed::<f32>(et_len, "edge_tokens").py()?;
    let mut em = zeroed::<bool>(em_len, "edge_mask").py()?;
    let mut counts = zeroed::<i64>(g, "n_groups").py()?;
    py.detach(|| {
        graph::featurize_conjunctions(
            shape,
            &t,
            &a,
            &n,
            &group,
            g,
            nn,
            &mut nf,
            &mut et,
            &mut em,
            &mut counts,
        )
    })
    .py()?;
    Ok((
        nf.into_pyarray(py)
            .reshape([g, nn, graph::CONJ_NODE_FEATURES])?
            .into_any(),
        et.into_pyarray(py).reshape([g, nn, nn, k])?.into_any(),
        em.into_pyarray(py).reshape([g, nn, nn])?.into_any(),
        counts.into_pyarray(py).into_any(),
    ))
}
