//! The one place where `rad_core` errors become Python exceptions.

use pyo3::exceptions::PyValueError;
use pyo3::PyErr;

/// Converts a core result into a `PyResult`: every core error is a `ValueError` whose message
/// names the argument at fault.
pub trait ToPyResult<T> {
    /// The conversion.
    fn py(self) -> pyo3::PyResult<T>;
}

impl<T> ToPyResult<T> for rad_core::Result<T> {
    fn py(self) -> pyo3::PyResult<T> {
        self.map_err(|e| PyErr::new::<PyValueError, _>(e.to_string()))
    }
}
