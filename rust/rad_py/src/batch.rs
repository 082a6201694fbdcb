//! Batched DFA functions on caller-owned numpy buffers (see `rad_core::dfa::batch`).

use numpy::{
    IntoPyArray, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyReadwriteArray1, PyReadwriteArray2, PyReadwriteArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use rad_core::dfa::batch::{self, BatchMut, Shape};
use rad_core::dfa::graph;

use crate::dfa::PyDfa;
use crate::error::ToPyResult;

fn shape_of(t: &[usize], a: &[usize], n: &[usize]) -> PyResult<Shape> {
    let shape = Shape {
        batch: t[0],
        max_states: t[1],
        n_tokens: t[2],
    };
    if a != [t[0], t[1]] || n != [t[0]] {
        return Err(PyValueError::new_err(format!(
            "accepting / n_states: shapes {a:?} / {n:?} do not match transitions {t:?} \
             (expected [B, S] and [B])"
        )));
    }
    shape.validate().py()?;
    Ok(shape)
}

fn contiguous<'a, T>(
    r: Result<&'a mut [T], numpy::AsSliceError>,
    name: &str,
) -> PyResult<&'a mut [T]> {
    r.map_err(|_| PyValueError::new_err(format!("{name}: must be C-contiguous")))
}

/// A checked mutable view of three numpy buffers.
pub fn batch_view<'a>(
    t: &'a mut PyReadwriteArray3<'_, u8>,
    a: &'a mut PyReadwriteArray2<'_, bool>,
    n: &'a mut PyReadwriteArray1<'_, i64>,
) -> PyResult<BatchMut<'a>> {
    let shape = shape_of(t.shape(), a.shape(), n.shape())?;
    let t = contiguous(t.as_slice_mut(), "transitions")?;
    let a = contiguous(a.as_slice_mut(), "accepting")?;
    let n = contiguous(n.as_slice_mut(), "n_states")?;
    BatchMut::new(shape, t, a, n).py()
}

/// Checks every row of a batch; ``ValueError`` names the first bad row.
#[pyfunction]
pub fn batch_validate(
    mut transitions: PyReadwriteArray3<'_, u8>,
    mut accepting: PyReadwriteArray2<'_, bool>,
    mut n_states: PyReadwriteArray1<'_, i64>,
) -> PyResult<()> {
    batch_view(&mut transitions, &mut accepting, &mut n_states)?
        .validate_rows()
        .py()
}

/// Progresses every row by its token in place (negative tokens leave a row unchanged).
#[pyfunction]
pub fn batch_advance(
    py: Python<'_>,
    mut transitions: PyReadwriteArray3<'_, u8>,
    mut accepting: PyReadwriteArray2<'_, bool>,
    mut n_states: PyReadwriteArray1<'_, i64>,
    tokens: PyReadonlyArray1<'_, i64>,
) -> PyResult<()> {
    let tokens = tokens
        .as_slice()
        .map_err(|_| PyValueError::new_err("tokens: must be C-contiguous"))?;
    let mut b = batch_view(&mut transitions, &mut accepting, &mut n_states)?;
    b.validate_rows().py()?;
    py.detach(|| b.advance(tokens)).py()
}

/// Minimises every row into canonical form in place.
#[pyfunction]
pub fn batch_canonicalize(
    py: Python<'_>,
    mut transitions: PyReadwriteArray3<'_, u8>,
    mut accepting: PyReadwriteArray2<'_, bool>,
    mut n_states: PyReadwriteArray1<'_, i64>,
) -> PyResult<()> {
    let mut b = batch_view(&mut transitions, &mut accepting, &mut n_states)?;
    b.validate_rows().py()?;
    py.detach(|| b.canonicalize());
    Ok(())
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
    let mut t = vec![0u8; dfas.len() * s * k];
    let mut a = vec![false; dfas.len() * s];
    let mut n = vec![0i64; dfas.len()];
    {
        let mut view = BatchMut::new(shape, &mut t, &mut a, &mut n).py()?;
        for (i, d) in dfas.iter().enumerate() {
            let d = d
                .cast::<PyDfa>()
                .map_err(|_| PyTypeError::new_err(format!("dfas: item {i} is not a DFA")))?;
            view.set(i, d.get().canon())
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
    transitions: PyReadonlyArray3<'_, u8>,
    accepting: PyReadonlyArray2<'_, bool>,
    n_states: PyReadonlyArray1<'_, i64>,
    b: usize,
) -> PyResult<PyDfa> {
    let shape = shape_of(transitions.shape(), accepting.shape(), n_states.shape())?;
    if b >= shape.batch {
        return Err(PyValueError::new_err(format!(
            "b: {b} is outside 0..{}",
            shape.batch
        )));
    }
    let t = transitions
        .as_slice()
        .map_err(|_| PyValueError::new_err("transitions: must be C-contiguous"))?;
    let a = accepting
        .as_slice()
        .map_err(|_| PyValueError::new_err("accepting: must be C-contiguous"))?;
    let n = n_states
        .as_slice()
        .map_err(|_| PyValueError::new_err("n_states: must be C-contiguous"))?;
    Ok(PyDfa::raw(batch::get(shape, t, a, n, b).py()?))
}

type Features<'py> = (Bound<'py, PyAny>, Bound<'py, PyAny>, Bound<'py, PyAny>);

/// Graph features of canonical rows: ``node_features [B,S,4]``, ``edge_tokens [B,S,S,K]``
/// (float32) and ``edge_mask [B,S,S]`` (bool), in fresh arrays.
#[pyfunction]
pub fn batch_featurize<'py>(
    py: Python<'py>,
    mut transitions: PyReadwriteArray3<'py, u8>,
    mut accepting: PyReadwriteArray2<'py, bool>,
    mut n_states: PyReadwriteArray1<'py, i64>,
) -> PyResult<Features<'py>> {
    let view = batch_view(&mut transitions, &mut accepting, &mut n_states)?;
    view.validate_rows().py()?;
    let Shape {
        batch: b,
        max_states: s,
        n_tokens: k,
    } = view.shape;
    let mut nf = vec![0f32; b * s * graph::NODE_FEATURES];
    let mut et = vec![0f32; b * s * s * k];
    let mut em = vec![false; b * s * s];
    py.detach(|| {
        graph::featurize(
            view.shape,
            view.transitions,
            view.accepting,
            view.n_states,
            &mut nf,
            &mut et,
            &mut em,
        )
    })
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
    mut transitions: PyReadwriteArray3<'py, u8>,
    mut accepting: PyReadwriteArray2<'py, bool>,
    mut n_states: PyReadwriteArray1<'py, i64>,
    group: PyReadonlyArray1<'py, i64>,
    n_groups: usize,
    max_nodes: usize,
) -> PyResult<(
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
    Bound<'py, PyAny>,
)> {
    let view = batch_view(&mut transitions, &mut accepting, &mut n_states)?;
    view.validate_rows().py()?;
    let group = group
        .as_slice()
        .map_err(|_| PyValueError::new_err("group: must be C-contiguous"))?;
    let (g, nn, k) = (n_groups, max_nodes, view.shape.n_tokens);
    let mut nf = vec![0f32; g * nn * graph::CONJ_NODE_FEATURES];
    let mut et = vec![0f32; g * nn * nn * k];
    let mut em = vec![false; g * nn * nn];
    let mut counts = vec![0i64; g];
    graph::featurize_conjunctions(
        view.shape,
        view.transitions,
        view.accepting,
        view.n_states,
        group,
        g,
        nn,
        &mut nf,
        &mut et,
        &mut em,
        &mut counts,
    )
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
