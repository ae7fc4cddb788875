//! The checkpoint dict of `Simulation.checkpoint` / `restore` (docs/core-api.md) as the core's
//! `State`, and the per-step records as arrays.

use crate::simulation::array2;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rsmps::particles::{Column, Particles, Values};
use rsmps::run_log::{StepRecord, StepStats};
use rsmps::{State, Vector};

/// Version of the `Simulation.checkpoint()` dict layout. Format 2 added `solution` (the PCG's
/// warm start); `restore` still reads format 1, whose pressure then starts the first solve, as
/// it did before.
const CHECKPOINT_FORMAT: u32 = 2;

/// The keys of the `Simulation.checkpoint()` dict (docs/core-api.md) besides the carried
/// per-particle arrays (`Particles::carried`, by their names), all required by `restore` (but
/// `solution` in format 1).
const STATE_KEYS: &[&str] = &[
    "format",
    "dimension",
    "time_step",
    "step_count",
    "order",
    "probe_interval",
    "probe_next",
    "probe_times",
    "probe_values",
    "probe_validity",
    "log_step",
    "log_pcg_iterations",
    "log_pcg_residual",
    "last_pcg_iterations",
    "last_pcg_residual",
    "last_unknowns",
    "last_surface_particles",
    "last_enclosed_particles",
    "last_courant",
    "total_steps",
    "total_pcg_iterations",
];

pub(crate) fn state_to_dict<'py, const D: usize>(
    py: Python<'py>,
    s: State<D>,
    probes: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let k = s.probe_times.len();
    let samples = |v: Vec<f64>| {
        Array2::from_shape_vec((k, probes), v)
            .expect("samples × probes")
            .into_pyarray(py)
    };
    d.set_item("format", CHECKPOINT_FORMAT)?;
    d.set_item("dimension", D)?;
    d.set_item("time_step", s.time_step)?;
    d.set_item("step_count", s.step_count)?;
    d.set_item("order", s.order.into_pyarray(py))?;
    for (name, values) in s.particles {
        match values {
            Values::Vectors(v) => d.set_item(name, array2::<D>(py, &v))?,
            Values::Reals(v) => d.set_item(name, v.into_pyarray(py))?,
            Values::Flags(v) => d.set_item(name, v.into_pyarray(py))?,
        }
    }
    d.set_item("probe_interval", s.probe_interval)?;
    d.set_item("probe_next", s.probe_next)?;
    d.set_item("probe_times", s.probe_times.into_pyarray(py))?;
    d.set_item("probe_values", samples(s.probe_values))?;
    d.set_item("probe_validity", samples(s.probe_validity))?;
    let (steps, iterations, residuals) = log_arrays(&s.step_log);
    d.set_item("log_step", steps.into_pyarray(py))?;
    d.set_item("log_pcg_iterations", iterations.into_pyarray(py))?;
    d.set_item("log_pcg_residual", residuals.into_pyarray(py))?;
    let l = s.last;
    d.set_item("last_pcg_iterations", l.pcg_iterations)?;
    d.set_item("last_pcg_residual", l.pcg_residual)?;
    d.set_item("last_unknowns", l.unknowns)?;
    d.set_item("last_surface_particles", l.surface_particles)?;
    d.set_item("last_enclosed_particles", l.enclosed_particles)?;
    d.set_item("last_courant", l.courant)?;
    d.set_item("total_steps", s.total_steps)?;
    d.set_item("total_pcg_iterations", s.total_pcg_iterations)?;
    Ok(d)
}

pub(crate) fn log_arrays(log: &[StepRecord]) -> (Vec<i64>, Vec<i64>, Vec<f64>) {
    (
        log.iter().map(|r| r.step as i64).collect(),
        log.iter().map(|r| r.pcg_iterations as i64).collect(),
        log.iter().map(|r| r.pcg_residual).collect(),
    )
}

pub(crate) fn state_from_dict<const D: usize>(d: &Bound<'_, PyDict>) -> PyResult<State<D>> {
    let err = |m: String| PyValueError::new_err(format!("checkpoint: {m}"));
    for key in d.keys() {
        let k: String = key.extract()?;
        let carried = Particles::<D>::default().carried().iter().any(|c| c.0 == k);
        if !carried && !STATE_KEYS.contains(&k.as_str()) {
            return Err(err(format!("unknown key {k:?}")));
        }
    }
    let item = |k: &str| -> PyResult<Bound<'_, PyAny>> {
        d.get_item(k)?
            .ok_or_else(|| err(format!("missing key {k:?}")))
    };
    macro_rules! scalar {
        ($k:literal, $ty:ty) => {
            item($k)?
                .extract::<$ty>()
                .map_err(|_| err(format!("{} must be {}", $k, stringify!($ty))))?
        };
    }
    macro_rules! array1 {
        ($k:expr, $ty:ty) => {
            item($k)?
                .extract::<PyReadonlyArray1<'_, $ty>>()
                .map_err(|_| err(format!("{} must be a 1-d {} array", $k, stringify!($ty))))?
                .as_array()
                .to_vec()
        };
    }
    macro_rules! array2 {
        ($k:expr, $cols:expr) => {{
            let a = item($k)?
                .extract::<PyReadonlyArray2<'_, f64>>()
                .map_err(|_| err(format!("{} must be a 2-d float64 array", $k)))?;
            let a = a.as_array();
            if a.ncols() != $cols {
                return Err(err(format!("{} must have {} columns", $k, $cols)));
            }
            a.rows()
                .into_iter()
                .map(|r| r.to_vec())
                .collect::<Vec<Vec<f64>>>()
        }};
    }
    let format = scalar!("format", u32);
    if format != CHECKPOINT_FORMAT && format != 1 {
        return Err(err(format!(
            "format {format} is not {CHECKPOINT_FORMAT} or 1, those this rsmps reads"
        )));
    }
    let dimension = scalar!("dimension", usize);
    if dimension != D {
        return Err(err(format!(
            "a {dimension}D state cannot go into a {D}D simulation"
        )));
    }
    let points = |rows: Vec<Vec<f64>>| -> Vec<Vector<D>> {
        rows.iter()
            .map(|r| Vector::<D>::from_column_slice(r))
            .collect()
    };
    let log_step = array1!("log_step", i64);
    let log_it = array1!("log_pcg_iterations", i64);
    let log_res = array1!("log_pcg_residual", f64);
    if log_it.len() != log_step.len() || log_res.len() != log_step.len() {
        return Err(err("the log_* arrays must have the same length".into()));
    }
    let step_log = (0..log_step.len())
        .map(|i| -> PyResult<StepRecord> {
            Ok(StepRecord {
                step: u64::try_from(log_step[i]).map_err(|_| err("log_step < 0".into()))?,
                pcg_iterations: u32::try_from(log_it[i])
                    .map_err(|_| err("log_pcg_iterations out of range".into()))?,
                pcg_residual: log_res[i],
            })
        })
        .collect::<PyResult<Vec<_>>>()?;
    let flat = |rows: Vec<Vec<f64>>| rows.into_iter().flatten().collect::<Vec<f64>>();
    let probe_values = item("probe_values")?
        .extract::<PyReadonlyArray2<'_, f64>>()
        .map_err(|_| err("probe_values must be a 2-d float64 array".into()))?
        .as_array()
        .rows()
        .into_iter()
        .map(|r| r.to_vec())
        .collect::<Vec<_>>();
    let probe_validity = item("probe_validity")?
        .extract::<PyReadonlyArray2<'_, f64>>()
        .map_err(|_| err("probe_validity must be a 2-d float64 array".into()))?
        .as_array()
        .rows()
        .into_iter()
        .map(|r| r.to_vec())
        .collect::<Vec<_>>();
    let mut particles = Vec::new();
    for (name, column) in Particles::<D>::default().carried() {
        // Format 1 has no solution: the pressure starts the first solve.
        let key = if format == 1 && name == "solution" {
            "pressure"
        } else {
            name
        };
        let values = match column {
            Column::Vectors(_) => Values::Vectors(points(array2!(key, D))),
            Column::Reals(_) => Values::Reals(array1!(key, f64)),
            Column::Flags(_) => Values::Flags(array1!(key, bool)),
        };
        particles.push((name, values));
    }
    Ok(State {
        time_step: scalar!("time_step", f64),
        step_count: scalar!("step_count", u64),
        order: array1!("order", u32),
        particles,
        probe_interval: scalar!("probe_interval", f64),
        probe_next: scalar!("probe_next", f64),
        probe_times: array1!("probe_times", f64),
        probe_values: flat(probe_values),
        probe_validity: flat(probe_validity),
        step_log,
        last: StepStats {
            pcg_iterations: scalar!("last_pcg_iterations", usize),
            pcg_residual: scalar!("last_pcg_residual", f64),
            unknowns: scalar!("last_unknowns", usize),
            // Sizes of the step's lists and matrix, not kept in checkpoints: the next step
            // sets them.
            matrix_entries: 0,
            neighbor_pairs: 0,
            surface_particles: scalar!("last_surface_particles", usize),
            enclosed_particles: scalar!("last_enclosed_particles", usize),
            courant: scalar!("last_courant", f64),
            seconds: Default::default(),
        },
        total_steps: scalar!("total_steps", u64),
        total_pcg_iterations: scalar!("total_pcg_iterations", u64),
    })
}
