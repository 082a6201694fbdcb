//! The one place where `rad_core` errors become Python exceptions.

use pyo3::exceptions::{PyKeyboardInterrupt, PyMemoryError, PyRuntimeError, PyValueError};
use pyo3::{create_exception, PyErr};
use rad_core::Error;

create_exception!(
    rad_envs._core,
    ResetNeeded,
    PyRuntimeError,
    "An env was stepped before its first reset, or after its episode ended without a reset."
);

/// Converts a core result into a `PyResult`: [`Error::ResetNeeded`] is `ResetNeeded`, a failed
/// allocation a `MemoryError`, an interruption a `KeyboardInterrupt`, every other core error a
/// `ValueError`; each message names the argument at fault.
pub trait ToPyResult<T> {
    /// The conversion.
    fn py(self) -> pyo3::PyResult<T>;
}

impl<T> ToPyResult<T> for rad_core::Result<T> {
    fn py(self) -> pyo3::PyResult<T> {
        self.map_err(|e| match e {
            Error::ResetNeeded { .. } => ResetNeeded::new_err(e.to_string()),
            Error::OutOfMemory { .. } => PyMemoryError::new_err(e.to_string()),
            Error::Interrupted => PyKeyboardInterrupt::new_err(e.to_string()),
            _ => PyErr::new::<PyValueError, _>(e.to_string()),
        })
    }
}
