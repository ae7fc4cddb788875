//! The `params` dict of `Simulation` (docs/core-api.md) as the core's `Params`.

use crate::arrays::vector;
use crate::errors::{case_error, to_py};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rsmps::config::{table, Value};
use rsmps::Params;

/// The parameters every simulation is given, before those of the core's table.
const GIVEN: [&str; 3] = ["spacing", "time_step", "gravity"];

/// The core's `Params` of the dict: the three given keys, and any key of the core's parameter
/// table (`rsmps::config::table`), each of its row's type; every other key is an error.
pub(crate) fn params<const D: usize>(d: &Bound<'_, PyDict>) -> PyResult<Params<D>> {
    let rows = table::<D>();
    for key in d.keys() {
        let k: String = key
            .extract()
            .map_err(|_| case_error(format!("parameter keys are strings, got {key}")))?;
        if !GIVEN.contains(&k.as_str()) && !rows.iter().any(|r| r.key == k) {
            let known: Vec<&str> = GIVEN
                .iter()
                .copied()
                .chain(rows.iter().map(|r| r.key))
                .collect();
            return Err(case_error(format!(
                "unknown parameter {k:?}; known: {}",
                known.join(", ")
            )));
        }
    }
    let get = |k: &str| d.get_item(k);
    let required = |k: &str| -> PyResult<f64> {
        get(k)?
            .ok_or_else(|| case_error(format!("parameter {k} is required")))?
            .extract::<f64>()
            .map_err(|_| case_error(format!("parameter {k} must be a number")))
    };
    let gravity: Vec<f64> = get("gravity")?
        .ok_or_else(|| case_error("parameter gravity is required"))?
        .extract()
        .map_err(|_| case_error("parameter gravity must be a list of numbers"))?;
    let mut p = Params::<D>::new(
        required("spacing")?,
        required("time_step")?,
        vector::<D>("gravity", &gravity)?,
    );
    for row in &rows {
        let Some(v) = get(row.key)? else { continue };
        let wrong = || {
            case_error(format!(
                "parameter {} = {v} must be of type {}",
                row.key,
                row.type_name()
            ))
        };
        let value = match row.default {
            Value::Float(_) => Value::Float(v.extract().map_err(|_| wrong())?),
            Value::Int(_) => Value::Int(v.extract().map_err(|_| wrong())?),
            Value::Bool(_) => Value::Bool(v.extract().map_err(|_| wrong())?),
            Value::Choice(_) => {
                let name: String = v.extract().map_err(|_| wrong())?;
                let choices = row.choices();
                let known = choices.iter().find(|c| **c == name).ok_or_else(|| {
                    case_error(format!(
                        "parameter {} = {name:?}: expected one of {choices:?}",
                        row.key
                    ))
                })?;
                Value::Choice(known)
            }
        };
        row.set(&mut p, value).map_err(to_py)?;
    }
    Ok(p)
}
