//! `rad_envs._core`: the thin pyo3 binding of `rad_core`. It converts, validates, releases the
//! GIL and maps errors; the logic lives in the core crate.

mod args;
mod batch;
mod bisim;
mod buttons;
mod cdfa;
mod convert;
mod dfa;
mod encoder;
mod error;
mod letter;
mod sampler;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("ResetNeeded", m.py().get_type::<error::ResetNeeded>())?;
    m.add(
        "DEFAULT_MAX_PRODUCT_STATES",
        rad_core::dfa::ops::DEFAULT_MAX_PRODUCT_STATES,
    )?;
    m.add_class::<dfa::PyDfa>()?;
    m.add_class::<sampler::PySampler>()?;
    m.add_class::<cdfa::PyCdfa>()?;
    m.add_class::<cdfa::PyCdfaBatch>()?;
    m.add_class::<cdfa::PyCdfaSampler>()?;
    m.add_class::<letter::PyLetterVec>()?;
    m.add_class::<bisim::PyBisimVec>()?;
    m.add_class::<buttons::PyButtonsVec>()?;
    m.add_function(wrap_pyfunction!(buttons::parse_layout, m)?)?;
    m.add_function(wrap_pyfunction!(buttons::layout_names, m)?)?;
    m.add_function(wrap_pyfunction!(buttons::layout_text, m)?)?;
    m.add_class::<encoder::PyEncoder>()?;
    m.add_function(wrap_pyfunction!(encoder::train_forward, m)?)?;
    m.add_function(wrap_pyfunction!(encoder::train_backward, m)?)?;
    m.add_function(wrap_pyfunction!(batch::batch_validate, m)?)?;
    m.add_function(wrap_pyfunction!(batch::batch_advance, m)?)?;
    m.add_function(wrap_pyfunction!(batch::batch_canonicalize, m)?)?;
    m.add_function(wrap_pyfunction!(batch::batch_from_dfas, m)?)?;
    m.add_function(wrap_pyfunction!(batch::batch_get, m)?)?;
    m.add_function(wrap_pyfunction!(batch::batch_featurize, m)?)?;
    m.add_function(wrap_pyfunction!(batch::batch_featurize_conjunctions, m)?)?;
    Ok(())
}
