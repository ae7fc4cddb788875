//! The tank motion of `Simulation.set_motion` (harmonics, a table, the pivot) as the core's
//! `Motion`, and the kinematics dict of `Simulation.motion_state`.

use crate::errors::case_error;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rsmps::motion::{Dof, Harmonic, Kinematics, Motion, Spline};

pub(crate) fn motion_from(
    harmonics: &[Bound<'_, PyDict>],
    table: Option<&Bound<'_, PyDict>>,
    pivot: &[f64],
    dimension: usize,
) -> PyResult<Motion> {
    let num = |d: &Bound<'_, PyDict>, key: &str, default: Option<f64>| -> PyResult<f64> {
        match d.get_item(key)? {
            Some(v) => v
                .extract::<f64>()
                .map_err(|_| case_error(format!("motion: harmonic {key} must be a number"))),
            None => default.ok_or_else(|| case_error(format!("motion: harmonic needs {key}"))),
        }
    };
    let dof_of = |name: &str| {
        Dof::parse(name).ok_or_else(|| {
            case_error(format!(
                "motion: unknown degree of freedom {name:?}; known: sway, surge, heave, roll, \
                 pitch, yaw (table columns x, y, z, roll, pitch, yaw)"
            ))
        })
    };
    let mut m = Motion::default();
    for h in harmonics {
        for key in h.keys() {
            let k: String = key.extract()?;
            if !["dof", "amplitude", "omega", "phase", "ramp"].contains(&k.as_str()) {
                return Err(case_error(format!("motion: unknown harmonic key {k:?}")));
            }
        }
        let name: String = h
            .get_item("dof")?
            .ok_or_else(|| case_error("motion: harmonic needs dof"))?
            .extract()
            .map_err(|_| case_error("motion: harmonic dof must be a string"))?;
        m.harmonics.push(Harmonic {
            dof: dof_of(&name)?,
            amplitude: num(h, "amplitude", None)?,
            omega: num(h, "omega", None)?,
            phase: num(h, "phase", Some(0.0))?,
            ramp: num(h, "ramp", Some(0.0))?,
        });
    }
    if let Some(t) = table {
        let time: Vec<f64> = t
            .get_item("time")?
            .ok_or_else(|| case_error("motion table: needs a \"time\" column"))?
            .extract()
            .map_err(|_| case_error("motion table, column time: must be a sequence of numbers"))?;
        for (key, col) in t.iter() {
            let name: String = key.extract()?;
            if name == "time" {
                continue;
            }
            let values: Vec<f64> = col.extract().map_err(|_| {
                case_error(format!(
                    "motion table, column {name}: must be a sequence of numbers"
                ))
            })?;
            let spline = Spline::new(time.clone(), values)
                .map_err(|e| case_error(format!("motion table, column {name}: {e}")))?;
            m.table.push((dof_of(&name)?, spline));
        }
    }
    if pivot.len() != dimension {
        return Err(case_error(format!(
            "motion: pivot needs {dimension} coordinates, got {}",
            pivot.len()
        )));
    }
    m.pivot = if dimension == 2 {
        nalgebra::Vector3::new(pivot[0], 0.0, pivot[1])
    } else {
        nalgebra::Vector3::new(pivot[0], pivot[1], pivot[2])
    };
    Ok(m)
}

/// `kinematics` as the dict of `Simulation.motion_state`: position, velocity, acceleration of
/// the pivot (inertial), angles (roll, pitch, yaw), omega and alpha (tank axes), rotation
/// (tank → inertial, 3 × 3 rows).
pub(crate) fn kinematics_dict<'py>(
    py: Python<'py>,
    k: &Kinematics,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let v = |x: nalgebra::Vector3<f64>| x.iter().copied().collect::<Vec<f64>>();
    d.set_item("position", v(k.position))?;
    d.set_item("velocity", v(k.velocity))?;
    d.set_item("acceleration", v(k.acceleration))?;
    d.set_item("angles", v(k.angles))?;
    d.set_item("omega", v(k.omega))?;
    d.set_item("alpha", v(k.alpha))?;
    let rows: Vec<Vec<f64>> = (0..3)
        .map(|i| (0..3).map(|j| k.rotation[(i, j)]).collect())
        .collect();
    d.set_item("rotation", rows)?;
    Ok(d)
}
