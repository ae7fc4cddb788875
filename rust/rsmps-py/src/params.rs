//! The `params` dict of `Simulation` (docs/core-api.md) as the core's `Params`, and the
//! D-vectors of the Python calls.

use crate::errors::{case_error, to_py};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rsmps::{GradientModel, Params, PreconditionerKind, Vector};

const PARAM_KEYS: &[&str] = &[
    "spacing",
    "time_step",
    "density",
    "viscosity",
    "gravity",
    "re_number_density",
    "re_gradient",
    "re_laplacian",
    "gradient_model",
    "surface_n_low",
    "surface_n_high",
    "surface_alpha",
    "source_gamma",
    "collision_distance",
    "collision_coefficient",
    "wall_clearance",
    "clamp_negative_pressure",
    "pcg_tolerance",
    "pcg_max_iterations",
    "preconditioner",
    "compressibility",
    "courant_max",
    "spill_height",
];

pub(crate) fn vector<const D: usize>(name: &str, v: &[f64]) -> PyResult<Vector<D>> {
    if v.len() != D {
        return Err(case_error(format!(
            "{name} must have {D} components, got {}",
            v.len()
        )));
    }
    Ok(Vector::<D>::from_column_slice(v))
}

pub(crate) fn params<const D: usize>(d: &Bound<'_, PyDict>) -> PyResult<Params<D>> {
    for key in d.keys() {
        let k: String = key.extract()?;
        if !PARAM_KEYS.contains(&k.as_str()) {
            return Err(case_error(format!(
                "unknown parameter {k:?}; known: {}",
                PARAM_KEYS.join(", ")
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
    macro_rules! opt {
        ($key:literal, $field:expr, $ty:ty) => {
            if let Some(v) = get($key)? {
                $field = v.extract::<$ty>().map_err(|_| {
                    case_error(format!(
                        "parameter {} must be of type {}",
                        $key,
                        stringify!($ty)
                    ))
                })?;
            }
        };
    }
    opt!("density", p.density, f64);
    opt!("viscosity", p.viscosity, f64);
    opt!("re_number_density", p.re_number_density, f64);
    opt!("re_gradient", p.re_gradient, f64);
    opt!("re_laplacian", p.re_laplacian, f64);
    opt!("surface_n_low", p.surface_n_low, f64);
    opt!("surface_n_high", p.surface_n_high, f64);
    opt!("surface_alpha", p.surface_alpha, f64);
    opt!("source_gamma", p.source_gamma, f64);
    opt!("collision_distance", p.collision_distance, f64);
    opt!("collision_coefficient", p.collision_coefficient, f64);
    opt!("wall_clearance", p.wall_clearance, f64);
    opt!("clamp_negative_pressure", p.clamp_negative_pressure, bool);
    opt!("pcg_tolerance", p.pcg.tolerance, f64);
    opt!("pcg_max_iterations", p.pcg.max_iterations, usize);
    opt!("compressibility", p.compressibility, f64);
    opt!("courant_max", p.courant_max, f64);
    opt!("spill_height", p.spill_height, f64);
    if let Some(v) = get("gradient_model")? {
        let name: String = v.extract()?;
        p.gradient_model = GradientModel::parse(&name).map_err(to_py)?;
    }
    if let Some(v) = get("preconditioner")? {
        let name: String = v.extract()?;
        p.preconditioner = PreconditionerKind::parse(&name).map_err(to_py)?;
    }
    Ok(p)
}
