//! The one place where `rad_core` errors become Python exceptions.

use pyo3::exceptions::{PyKeyboardInterrupt, PyMemoryError, PyValueError};
use pyo3::PyErr;
use rad_core::Error;

/// Converts a core result into a `PyResult`: a failed allocation is a `MemoryError`, an
/// interruption a `KeyboardInterrupt`, every other core error a `ValueError`; each message
/// names the argument at fault.
pub trait ToPyResult<T> {
    /// The conversion.
    fn py(self) -> pyo3::PyResult<T>;
}

impl<T> ToPyResult<T> for rad_core::Result<T> {
    fn py(self) -> pyo3::PyResult<T> {
        self.map_err(|e| match e {
            Error::OutOfMemory { .. } => PyMemoryError::new_err(e.to_string()),
            Error::Interrupted => PyKeyboardInterrupt::new_err(e.to_string()),
            _ => PyErr::new::<PyValueError, _>(e.to_string()),
        })
    }
}
