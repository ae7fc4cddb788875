//! Thin PyO3 layer over the rsmps core: the `Simulation` class, numpy conversion and the
//! mapping of core errors to Python exceptions. No physics here.
//!
//! `simulation`: the class; `arrays`: numpy conversion; `params`, `motion`, `state`: the dicts it
//! takes and gives (parameters, tank motion, checkpoint); `errors`: the exceptions; `tables`:
//! the core's parameter and degree-of-freedom tables; `bench`: the benchmark's measurements.

mod arrays;
mod bench;
mod errors;
mod motion;
mod params;
mod simulation;
mod state;
mod tables;

use pyo3::prelude::*;

#[pymodule]
fn _rsmps(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::quiet_panics();
    m.add_class::<simulation::Simulation>()?;
    m.add_function(wrap_pyfunction!(bench::stream_triad, m)?)?;
    m.add_function(wrap_pyfunction!(bench::compute_seconds, m)?)?;
    m.add_function(wrap_pyfunction!(bench::vector_loops, m)?)?;
    m.add_function(wrap_pyfunction!(bench::matvec_rate, m)?)?;
    m.add("CHECKPOINT_FORMAT", state::CHECKPOINT_FORMAT)?;
    m.add("PARAMS", tables::params(m.py())?)?;
    m.add("DOFS", tables::dofs(m.py())?)?;
    m.add("LIMITS", tables::limits(m.py())?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
