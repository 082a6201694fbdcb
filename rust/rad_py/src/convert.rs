//! Conversions from Python values to core inputs, with the checks that give clear errors.

use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict};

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
    let arr = arr.call_method1("astype", ("int64",))?;
    let arr = arr.cast::<PyArrayDyn<i64>>()?;
    let shape = arr.shape().to_vec();
    let values = arr.readonly().as_array().iter().copied().collect();
    Ok((values, shape))
}

/// `obj` as a boolean mask: a bool array, or integers that are all 0 or 1.
pub fn bool_array(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<bool>, Vec<usize>)> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let arr = np.call_method1("asarray", (obj,))?;
    let kind: String = arr.getattr("dtype")?.getattr("kind")?.extract()?;
    if kind == "b" {
        let arr = arr.call_method1("astype", ("bool",))?;
        let arr = arr.cast::<PyArrayDyn<bool>>()?;
        let shape = arr.shape().to_vec();
        return Ok((arr.readonly().as_array().iter().copied().collect(), shape));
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
