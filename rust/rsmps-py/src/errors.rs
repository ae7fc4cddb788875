//! The core's errors as Python exceptions.

use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use rsmps::Error;

create_exception!(
    _rsmps,
    SolverError,
    PyRuntimeError,
    "Numerical trouble during a run (NaN, an escaped particle, a Courant number too large, a \
     pressure solve that failed). The message names the time, step, particle and value."
);

/// `Error::Solver` as `SolverError`, bad parameters and input as `ValueError`.
pub(crate) fn to_py(e: Error) -> PyErr {
    match e {
        Error::Solver { .. } => SolverError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}
