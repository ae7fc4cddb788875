//! The core's errors as the exceptions of `rsmps.errors` (python/rsmps/errors.py, where they are
//! defined): `CaseError` (a `ValueError`) for bad parameters, arrays and dicts, `SolverError` (a
//! `RuntimeError`) for numerical trouble during a run, and for a panic (a broken contract
//! inside the extension: a bug), which [`shielded`] catches at the entry points.

use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;
use rsmps::Error;
use std::any::Any;
use std::panic::{self, AssertUnwindSafe, PanicHookInfo};
use std::sync::{Mutex, Once};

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

/// The message and place of the last panic, as the panic hook saw it (the place is not in the
/// payload that reaches [`caught`]).
static LAST_PANIC: Mutex<Option<(String, String)>> = Mutex::new(None);

/// Installs the extension's panic hook (once; the hook is this library's own, other Rust
/// extensions keep theirs): a panic's message and place are kept for [`shielded`]'s exception,
/// not printed to stderr, so that the CLI prints its one line. With `RUST_BACKTRACE` set the
/// default hook prints them and the backtrace as well.
pub(crate) fn quiet_panics() {
    static INSTALL: Once = Once::new();
    INSTALL.call_once(|| {
        let default = panic::take_hook();
        panic::set_hook(Box::new(move |info: &PanicHookInfo<'_>| {
            let place = info
                .location()
                .map(|l| format!("{}:{}", l.file(), l.line()))
                .unwrap_or_default();
            let last = (payload_text(info.payload()), place);
            *LAST_PANIC.lock().unwrap_or_else(|e| e.into_inner()) = Some(last);
            if std::env::var_os("RUST_BACKTRACE").is_some() {
                default(info);
            }
        }));
    });
}

/// A panic's message: its `&str` or `String` payload, on one line.
fn payload_text(payload: &(dyn Any + Send)) -> String {
    let text = if let Some(s) = payload.downcast_ref::<&str>() {
        s
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.as_str()
    } else {
        "a panic without a message"
    };
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// `f()`, or the one line that describes its panic: the message, and the place when the hook
/// recorded it.
pub(crate) fn caught<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    panic::catch_unwind(AssertUnwindSafe(f)).map_err(|payload| {
        let message = payload_text(payload.as_ref());
        let last = LAST_PANIC.lock().unwrap_or_else(|e| e.into_inner()).take();
        let place = match last {
            Some((m, place)) if m == message && !place.is_empty() => format!(" at {place}"),
            _ => String::new(),
        };
        format!("internal error (a bug in rsmps, please report it): {message}{place}")
    })
}

/// `f()` with a panic inside it (also on the solver's threads) raised as `SolverError`: the
/// shield of every entry point that runs the core's code, so that nothing but the exceptions
/// of `rsmps.errors` reaches Python (PyO3's own `PanicException` is not an `Exception`).
pub(crate) fn shielded<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    caught(f).unwrap_or_else(|line| Err(solver_error(line)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_here_or_on_a_pool_thread_is_one_line_with_its_message_and_place() {
        quiet_panics();
        assert_eq!(caught(|| 7), Ok(7));
        let line = caught(|| -> () { panic!("lengths {} and\n{}", 3, 4) }).unwrap_err();
        assert!(line.starts_with("internal error (a bug in rsmps"), "{line}");
        assert!(line.contains(": lengths 3 and 4 at "), "{line}");
        assert!(line.contains("errors.rs:"), "{line}");
        assert!(!line.contains('\n'));
        // On a thread of the solver's pool: caught on the caller's, the pool still works.
        let mut pool = rsmps::parallel::BusyPool::new(Some(2)).unwrap();
        let line = caught(|| pool.run(|| -> () { panic!("inside the pool") })).unwrap_err();
        assert!(line.contains(": inside the pool at "), "{line}");
        assert_eq!(pool.run(|| 1 + 1), 2, "the pool runs work afterwards");
    }
}
