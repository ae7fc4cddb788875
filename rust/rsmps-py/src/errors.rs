//! The core's errors as the exceptions of `rsmps.errors` (python/rsmps/errors.py, where they are
//! defined): `CaseError` (a `ValueError`) for bad parameters, arrays and dicts, `SolverError` (a
//! `RuntimeError`) for numerical trouble during a run.

use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;
use rsmps::Error;

/// `rsmps.errors.CaseError` and `SolverError`, imported on the first error.
struct Classes {
    case: Py<PyType>,
    solver: Py<PyType>,
}

static CLASSES: PyOnceLock<Classes> = PyOnceLock::new();

/// An exception of the class `pick` chooses, with `message`.
fn raise(pick: fn(&Classes) -> &Py<PyType>, message: String) -> PyErr {
    Python::attach(|py| {
        let classes = CLASSES.get_or_try_init(py, || -> PyResult<Classes> {
            let errors = py.import("rsmps.errors")?;
            Ok(Classes {
                case: errors.getattr("CaseError")?.cast_into::<PyType>()?.unbind(),
                solver: errors
                    .getattr("SolverError")?
                    .cast_into::<PyType>()?
                    .unbind(),
            })
        });
        match classes {
            Ok(c) => PyErr::from_type(pick(c).bind(py).clone(), message),
            Err(e) => e,
        }
    })
}

/// `rsmps.errors.CaseError(message)`: a parameter, array or dict the simulation cannot take.
pub(crate) fn case_error(message: impl Into<String>) -> PyErr {
    raise(|c| &c.case, message.into())
}

/// `rsmps.errors.SolverError(message)`: the run cannot continue.
fn solver_error(message: impl Into<String>) -> PyErr {
    raise(|c| &c.solver, message.into())
}

/// `Error::Solver` as `SolverError`, bad parameters and input as `CaseError`.
pub(crate) fn to_py(e: Error) -> PyErr {
    match e {
        Error::Solver { .. } => solver_error(e.to_string()),
        Error::InvalidParameter { .. } | Error::InvalidInput(_) => case_error(e.to_string()),
    }
}
