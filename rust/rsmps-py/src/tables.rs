//! The core's tables, exported to Python: `PARAMS`, the parameter table
//! (`rsmps::config::table`), and `DOFS`, the motion's degrees of freedom, as tuples of dicts;
//! `LIMITS`, the core's bounds outside the parameter table, as a dict. The case file's schema,
//! its checks and the parameter docs are generated from them (python/rsmps/casedoc.py).

use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use rsmps::config::{table, Value};
use rsmps::motion::Dof;

/// One dict per parameter: key, section, type, unit, default, low, low_inclusive, high,
/// high_inclusive, choices, at_most, doc.
pub fn params(py: Python<'_>) -> PyResult<Bound<'_, PyTuple>> {
    let rows = table::<3>()
        .iter()
        .map(|row| -> PyResult<Bound<'_, PyDict>> {
            let d = PyDict::new(py);
            d.set_item("key", row.key)?;
            d.set_item("section", row.section)?;
            d.set_item("type", row.type_name())?;
            d.set_item("unit", row.unit)?;
            match row.default {
                Value::Float(v) => d.set_item("default", v)?,
                Value::Int(v) => d.set_item("default", v)?,
                Value::Bool(v) => d.set_item("default", v)?,
                Value::Choice(v) => d.set_item("default", v)?,
            }
            let b = row.bounds;
            d.set_item("low", b.low)?;
            d.set_item("low_inclusive", b.low_inclusive)?;
            d.set_item("high", b.high)?;
            d.set_item("high_inclusive", b.high_inclusive)?;
            d.set_item("choices", PyTuple::new(py, row.choices())?)?;
            d.set_item("at_most", row.at_most)?;
            d.set_item("doc", row.doc)?;
            Ok(d)
        })
        .collect::<PyResult<Vec<_>>>()?;
    PyTuple::new(py, rows)
}

/// One dict per degree of freedom: name, column (of a motion table), rotation, in_2d, doc.
pub fn dofs(py: Python<'_>) -> PyResult<Bound<'_, PyTuple>> {
    let rows = Dof::ALL
        .iter()
        .map(|&dof| -> PyResult<Bound<'_, PyDict>> {
            let d = PyDict::new(py);
            d.set_item("name", dof.to_string())?;
            d.set_item("column", dof.column())?;
            d.set_item("rotation", dof.is_rotation())?;
            d.set_item("in_2d", dof.in_plane())?;
            d.set_item("doc", dof.doc())?;
            Ok(d)
        })
        .collect::<PyResult<Vec<_>>>()?;
    PyTuple::new(py, rows)
}

/// The core's bounds outside the parameter table: `probe_radius_max`, the largest radius of a
/// pressure sensor or a wave gauge, in particle spacings (`rsmps::probes::RADIUS_MAX_SPACINGS`).
pub fn limits(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("probe_radius_max", rsmps::probes::RADIUS_MAX_SPACINGS)?;
    Ok(d)
}
