//! Conversions from Python values to core inputs, with the checks that give clear errors.
//!
//! # Caller buffers
//! Every numpy array that Rust reads or writes in place goes through [`c_slice`] or
//! [`c_slice_mut`], which enforce one rule: the array is C-contiguous, aligned, in native byte
//! order, of exactly the element type, of the expected shape, and writable where it is written.
//! Anything else is refused with a `TypeError` (wrong type or dtype) or `ValueError` (layout,
//! shape, read-only) naming the argument; nothing is silently copied or reinterpreted. (numpy's
//! own `as_slice` also accepts Fortran-ordered arrays, which a flat read would then scramble.)
//!
//! # Inputs read without the GIL
//! Python code in another thread may write a caller's array while a call runs with the GIL
//! released, and no borrow flag stops it. So every input such a call reads is copied before the
//! release ([`c_vec`], [`to_vec`]) and checked on the copy; the only caller arrays read without
//! the GIL are batches the call rewrites in place, and the core checks each value of those at
//! the read it uses (a racing write gives an error or a wrong row, never a panic).

use std::ops::{Deref, DerefMut};

use numpy::{
    BorrowError, Element, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn,
    PyReadwriteArrayDyn, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyMemoryError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict};

/// The axis lengths a caller buffer must have.
#[derive(Clone, Copy, Debug)]
pub enum Dims<'a> {
    /// Any number of axes of any lengths (the core checks the length of the flat slice).
    Any,
    /// Exactly `len()` axes; `Some(n)` must be `n` long, `None` may have any length.
    Exact(&'a [Option<usize>]),
}

impl<'a, const N: usize> From<&'a [Option<usize>; N]> for Dims<'a> {
    fn from(dims: &'a [Option<usize>; N]) -> Self {
        Dims::Exact(dims)
    }
}

impl<'a> From<&'a [Option<usize>]> for Dims<'a> {
    fn from(dims: &'a [Option<usize>]) -> Self {
        Dims::Exact(dims)
    }
}

/// A caller's array borrowed read-only as a flat row-major slice (see [`c_slice`]).
pub struct CSlice<'py, T: Element> {
    arr: PyReadonlyArrayDyn<'py, T>,
}

/// A caller's array borrowed for writing as a flat row-major slice (see [`c_slice_mut`]).
pub struct CSliceMut<'py, T: Element> {
    arr: PyReadwriteArrayDyn<'py, T>,
}

impl<T: Element> CSlice<'_, T> {
    /// The array's shape.
    pub fn shape(&self) -> &[usize] {
        self.arr.shape()
    }
}

impl<T: Element> CSliceMut<'_, T> {
    /// The array's shape.
    pub fn shape(&self) -> &[usize] {
        self.arr.shape()
    }
}

impl<T: Element> Deref for CSlice<'_, T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // `check_buffer` proved the array C-contiguous, so numpy's view cannot fail.
        self.arr.as_slice().expect("checked C-contiguous")
    }
}

impl<T: Element> Deref for CSliceMut<'_, T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        self.arr.as_slice().expect("checked C-contiguous")
    }
}

impl<T: Element> DerefMut for CSliceMut<'_, T> {
    fn deref_mut(&mut self) -> &mut [T] {
        self.arr.as_slice_mut().expect("checked C-contiguous")
    }
}

fn fmt_dims(dims: &[Option<usize>]) -> String {
    let parts: Vec<String> = dims
        .iter()
        .map(|d| d.map_or_else(|| "*".to_string(), |n| n.to_string()))
        .collect();
    format!("[{}]", parts.join(", "))
}

/// The one check of the caller-buffer rule (module docs): returns the array typed as `T`.
fn check_buffer<'py, T: Element>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    dims: Dims<'_>,
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    let py = obj.py();
    let want = numpy::dtype::<T>(py);
    let arr = obj.cast::<PyUntypedArray>().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a numpy array of dtype {want}, got {}",
            type_name(obj)
        ))
    })?;
    let got = arr.dtype();
    if got.is_native_byteorder() == Some(false) {
        return Err(PyValueError::new_err(format!(
            "{name}: must be in native byte order, got dtype {}",
            got.str()?
        )));
    }
    if !got.is_equiv_to(&want) {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected dtype {want}, got {got}"
        )));
    }
    if let Dims::Exact(dims) = dims {
        let shape = arr.shape();
        let fits = shape.len() == dims.len()
            && shape
                .iter()
                .zip(dims)
                .all(|(&n, d)| d.is_none_or(|d| d == n));
        if !fits {
            return Err(PyValueError::new_err(format!(
                "{name}: expected shape {}, got {shape:?}",
                fmt_dims(dims)
            )));
        }
    }
    if !arr.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "{name}: must be C-contiguous (np.ascontiguousarray makes a C-ordered copy)"
        )));
    }
    if !arr.is_aligned() {
        return Err(PyValueError::new_err(format!(
            "{name}: must be aligned for dtype {want}"
        )));
    }
    Ok(arr.cast::<PyArrayDyn<T>>()?.clone())
}

fn in_use(name: &str) -> PyErr {
    PyRuntimeError::new_err(format!(
        "{name}: the array is being written by another call (shared between threads?)"
    ))
}

/// Borrows `obj` read-only as the flat row-major slice of a caller buffer.
///
/// `obj` must be a numpy array that is C-contiguous, aligned, in native byte order, of dtype
/// `T` exactly and of shape `dims` (module docs); `name` is the argument named in errors.
///
/// # Errors
/// `TypeError` for a non-array or another dtype; `ValueError` for another shape, a
/// non-C-contiguous, misaligned or byte-swapped array; `RuntimeError` while another call of
/// this binding holds it for writing.
pub fn c_slice<'py, 'd, T: Element>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    dims: impl Into<Dims<'d>>,
) -> PyResult<CSlice<'py, T>> {
    let arr = check_buffer::<T>(obj, name, dims.into())?;
    let arr = arr.try_readonly().map_err(|_| in_use(name))?;
    Ok(CSlice { arr })
}

/// Borrows `obj` for writing as the flat row-major slice of a caller buffer.
///
/// The same rule as [`c_slice`], and the array must be writable.
///
/// # Errors
/// As [`c_slice`]; also `ValueError` for a read-only array, and `RuntimeError` while another
/// call of this binding holds it.
pub fn c_slice_mut<'py, 'd, T: Element>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    dims: impl Into<Dims<'d>>,
) -> PyResult<CSliceMut<'py, T>> {
    let arr = check_buffer::<T>(obj, name, dims.into())?;
    let arr = arr.try_readwrite().map_err(|e| match e {
        BorrowError::NotWriteable => PyValueError::new_err(format!(
            "{name}: the array is read-only and this call writes it in place"
        )),
        _ => in_use(name),
    })?;
    Ok(CSliceMut { arr })
}

/// A private copy of the caller buffer `obj` (the rule of [`c_slice`]) and its shape, for a
/// call that reads it without the GIL (module docs).
///
/// # Errors
/// As [`c_slice`]; `MemoryError` when the copy cannot be allocated.
pub fn c_vec<'d, T: Element + Clone>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    dims: impl Into<Dims<'d>>,
) -> PyResult<(Vec<T>, Vec<usize>)> {
    let arr = c_slice::<T>(obj, name, dims)?;
    Ok((to_vec(&arr, name)?, arr.shape().to_vec()))
}

/// A copy of `src`, allocated fallibly: `MemoryError` naming `name` instead of an abort.
pub fn to_vec<T: Clone>(src: &[T], name: &str) -> PyResult<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(src.len()).map_err(|_| {
        PyMemoryError::new_err(format!(
            "{name}: cannot allocate {} bytes",
            src.len() as u128 * std::mem::size_of::<T>() as u128
        ))
    })?;
    v.extend_from_slice(src);
    Ok(v)
}

/// `obj` as an integer array: its values and shape. Floats, bools and objects are a `TypeError`.
pub fn int_array(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<i64>, Vec<usize>)> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj,))
        .map_err(|e| PyTypeError::new_err(format!("{name}: cannot be read as an array ({e})")))?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    let size: usize = arr.getattr("size")?.extract()?;
    if !(kind == "i" || kind == "u" || (size == 0 && kind == "f")) {
        let dtype = arr.getattr("dtype")?.str()?;
        return Err(PyTypeError::new_err(format!(
            "{name}: expected integers, got an array of dtype {dtype}"
        )));
    }
    if kind == "u" {
        // uint64 values above i64::MAX would wrap: bound them first.
        let max: u64 = if size == 0 {
            0
        } else {
            arr.call_method0("max")?.extract()?
        };
        if max > i64::MAX as u64 {
            return Err(PyValueError::new_err(format!(
                "{name}: value {max} is too large"
            )));
        }
    }
    let arr = np.call_method1("ascontiguousarray", (arr, "int64"))?;
    let arr = c_slice::<i64>(&arr, name, Dims::Any)?;
    Ok((to_vec(&arr, name)?, arr.shape().to_vec()))
}

/// `obj` as a boolean mask: a bool array, or integers that are all 0 or 1.
pub fn bool_array(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<bool>, Vec<usize>)> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = np.call_method1("asarray", (obj,))?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    if kind == "b" {
        let arr = np.call_method1("ascontiguousarray", (arr, "bool"))?;
        let arr = c_slice::<bool>(&arr, name, Dims::Any)?;
        return Ok((to_vec(&arr, name)?, arr.shape().to_vec()));
    }
    let (values, shape) = int_array(&arr, name).map_err(|_| {
        PyTypeError::new_err(format!("{name}: expected booleans (or 0/1 integers)"))
    })?;
    if let Some(v) = values.iter().find(|&&v| v != 0 && v != 1) {
        return Err(PyValueError::new_err(format!(
            "{name}: expected booleans (or 0/1 integers), found {v}"
        )));
    }
    Ok((values.into_iter().map(|v| v == 1).collect(), shape))
}

/// A Python `int` (not a bool) as `i64`.
pub fn int(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<i64> {
    if obj.is_instance_of::<PyBool>() {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected an int, got a bool"
        )));
    }
    let idx = obj.call_method0("__index__").map_err(|_| {
        PyTypeError::new_err(format!("{name}: expected an int, got {}", type_name(obj)))
    })?;
    idx.extract::<i64>()
        .map_err(|_| PyValueError::new_err(format!("{name}: {idx} does not fit in 64 bits")))
}

/// Whether `obj` is an integer (`__index__`, not a bool) of any size.
pub fn is_int(obj: &Bound<'_, PyAny>) -> bool {
    !obj.is_instance_of::<PyBool>() && obj.call_method0("__index__").is_ok()
}

/// A seed: a Python `int` (not a bool) in `0..=2**64-1`, the core's unsigned 64-bit seeds.
pub fn seed(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<u64> {
    if !is_int(obj) {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected an int in 0..=2**64-1, got {}",
            type_name(obj)
        )));
    }
    let idx = obj.call_method0("__index__")?;
    if let Ok(v) = idx.extract::<u64>() {
        return Ok(v);
    }
    let what = if idx.lt(0)? {
        "must be >= 0"
    } else {
        "must be at most 2**64-1"
    };
    Err(PyValueError::new_err(format!("{name}: {what}, got {idx}")))
}

/// A token or a sequence of tokens, as a word.
pub fn word(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<i64>> {
    if let Ok(t) = int(obj, name) {
        return Ok(vec![t]);
    }
    let (values, shape) = int_array(obj, name)?;
    if shape.len() != 1 {
        return Err(PyValueError::new_err(format!(
            "{name}: expected a token or a 1-D sequence of tokens, got shape {shape:?}"
        )));
    }
    Ok(values)
}

/// The type name of `obj`, for messages.
pub fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map_or_else(|_| "?".into(), |n| n.to_string())
}

/// Marks a numpy array read-only.
pub fn readonly<'py>(arr: Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let kwargs = PyDict::new(arr.py());
    kwargs.set_item("write", false)?;
    arr.call_method("setflags", (), Some(&kwargs))?;
    Ok(arr)
}
