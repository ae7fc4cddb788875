//! The checkpoint dict of `Simulation.checkpoint` / `restore` (docs/core-api.md) as the core's
//! `State`: the keys of [`keys`], which both directions and the unknown-key check walk, and the
//! carried per-particle arrays (`Particles::carried`, by their names).

use crate::arrays::array2;
use crate::errors::case_error;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rsmps::particles::{Column, Particles, Values};
use rsmps::run_log::{StepRecord, StepStats};
use rsmps::{State, Vector};
use std::mem::take;

/// The checkpoint format: of the dict (its `format` key) and of the checkpoint file that holds
/// it (python/rsmps/checkpoint.py, as `rsmps._rsmps.CHECKPOINT_FORMAT`). `restore` reads it and
/// format 1, which has no `solution`: its `pressure` starts the first pressure solve.
pub(crate) const CHECKPOINT_FORMAT: u32 = 2;

/// What a key of the dict holds, and where it goes in `State` (by the field's accessor).
enum Key<const D: usize> {
    /// `CHECKPOINT_FORMAT`; read: 1 or `CHECKPOINT_FORMAT`.
    Format,
    /// `D`; read: must be this simulation's.
    Dimension,
    /// An int.
    Int(fn(&mut State<D>) -> &mut u64),
    /// An int, a count.
    Count(fn(&mut State<D>) -> &mut usize),
    /// A float.
    Real(fn(&mut State<D>) -> &mut f64),
    /// A 1-d uint32 array.
    Indices(fn(&mut State<D>) -> &mut Vec<u32>),
    /// A 1-d float64 array.
    Reals(fn(&mut State<D>) -> &mut Vec<f64>),
    /// A (samples, probes) float64 array, row-major in `State`.
    Samples(fn(&mut State<D>) -> &mut Vec<f64>),
    /// A column of the per-step records (`State::step_log`), a 1-d array.
    Log(LogColumn),
}

/// The columns of the per-step records, as in [`log_arrays`].
#[derive(Clone, Copy)]
enum LogColumn {
    /// int64
    Step,
    /// int64
    PcgIterations,
    /// float64
    PcgResidual,
}

/// The keys of the dict besides the carried arrays, all required, in the order `restore` reads
/// them (`format` first: it decides which key the `solution` is read from).
fn keys<const D: usize>() -> [(&'static str, Key<D>); 21] {
    [
        ("format", Key::Format),
        ("dimension", Key::Dimension),
        ("time_step", Key::Real(|s| &mut s.time_step)),
        ("step_count", Key::Int(|s| &mut s.step_count)),
        ("order", Key::Indices(|s| &mut s.order)),
        ("probe_interval", Key::Real(|s| &mut s.probe_interval)),
        ("probe_next", Key::Real(|s| &mut s.probe_next)),
        ("probe_times", Key::Reals(|s| &mut s.probe_times)),
        ("probe_values", Key::Samples(|s| &mut s.probe_values)),
        ("probe_validity", Key::Samples(|s| &mut s.probe_validity)),
        ("log_step", Key::Log(LogColumn::Step)),
        ("log_pcg_iterations", Key::Log(LogColumn::PcgIterations)),
        ("log_pcg_residual", Key::Log(LogColumn::PcgResidual)),
        (
            "last_pcg_iterations",
            Key::Count(|s| &mut s.last.pcg_iterations),
        ),
        ("last_pcg_residual", Key::Real(|s| &mut s.last.pcg_residual)),
        ("last_unknowns", Key::Count(|s| &mut s.last.unknowns)),
        (
            "last_surface_particles",
            Key::Count(|s| &mut s.last.surface_particles),
        ),
        (
            "last_enclosed_particles",
            Key::Count(|s| &mut s.last.enclosed_particles),
        ),
        ("last_courant", Key::Real(|s| &mut s.last.courant)),
        ("total_steps", Key::Int(|s| &mut s.total_steps)),
        (
            "total_pcg_iterations",
            Key::Int(|s| &mut s.total_pcg_iterations),
        ),
    ]
}

/// `s` as the dict of `Simulation.checkpoint()`; `probes`: the columns of the sample arrays.
pub(crate) fn state_to_dict<'py, const D: usize>(
    py: Python<'py>,
    mut s: State<D>,
    probes: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let samples = s.probe_times.len();
    let (mut steps, mut iterations, mut residuals) = log_arrays(&s.step_log);
    for (key, k) in keys::<D>() {
        match k {
            Key::Format => d.set_item(key, CHECKPOINT_FORMAT)?,
            Key::Dimension => d.set_item(key, D)?,
            Key::Int(f) => d.set_item(key, *f(&mut s))?,
            Key::Count(f) => d.set_item(key, *f(&mut s))?,
            Key::Real(f) => d.set_item(key, *f(&mut s))?,
            Key::Indices(f) => d.set_item(key, take(f(&mut s)).into_pyarray(py))?,
            Key::Reals(f) => d.set_item(key, take(f(&mut s)).into_pyarray(py))?,
            Key::Samples(f) => {
                let v = take(f(&mut s));
                let a = Array2::from_shape_vec((samples, probes), v).expect("samples × probes");
                d.set_item(key, a.into_pyarray(py))?
            }
            Key::Log(LogColumn::Step) => d.set_item(key, take(&mut steps).into_pyarray(py))?,
            Key::Log(LogColumn::PcgIterations) => {
                d.set_item(key, take(&mut iterations).into_pyarray(py))?
            }
            Key::Log(LogColumn::PcgResidual) => {
                d.set_item(key, take(&mut residuals).into_pyarray(py))?
            }
        }
    }
    for (name, values) in s.particles {
        match values {
            Values::Vectors(v) => d.set_item(name, array2::<D>(py, &v))?,
            Values::Reals(v) => d.set_item(name, v.into_pyarray(py))?,
            Values::Flags(v) => d.set_item(name, v.into_pyarray(py))?,
        }
    }
    Ok(d)
}

/// The per-step records as the arrays `(step, pcg_iterations, pcg_residual)` of
/// `Simulation.take_step_log` and of the dict's `log_*` keys.
pub(crate) fn log_arrays(log: &[StepRecord]) -> (Vec<i64>, Vec<i64>, Vec<f64>) {
    (
        log.iter().map(|r| r.step as i64).collect(),
        log.iter().map(|r| r.pcg_iterations as i64).collect(),
        log.iter().map(|r| r.pcg_residual).collect(),
    )
}

/// Puts one log column's `values` into the records `log` by `set`: the first column read sizes
/// them (its length kept in `len`), the others must match.
fn fill_log<T>(
    log: &mut Vec<StepRecord>,
    len: &mut Option<usize>,
    values: Vec<T>,
    set: impl Fn(&mut StepRecord, T) -> Result<(), &'static str>,
) -> Result<(), &'static str> {
    if *len.get_or_insert(values.len()) != values.len() {
        return Err("the log_* arrays must have the same length");
    }
    log.resize(values.len(), StepRecord::default());
    log.iter_mut().zip(values).try_for_each(|(r, x)| set(r, x))
}

/// A state with no particles, samples or records, for `state_from_dict` to fill. The fields no
/// key holds (the last step's matrix and neighbour-list sizes and phase times) stay zero: the
/// next step sets them.
fn empty_state<const D: usize>() -> State<D> {
    State {
        time_step: 0.0,
        step_count: 0,
        order: Vec::new(),
        particles: Vec::new(),
        probe_interval: 0.0,
        probe_next: 0.0,
        probe_times: Vec::new(),
        probe_values: Vec::new(),
        probe_validity: Vec::new(),
        step_log: Vec::new(),
        last: StepStats::default(),
        total_steps: 0,
        total_pcg_iterations: 0,
    }
}

/// The `State` of a `Simulation.checkpoint()` dict; `CaseError` naming the key when a key is
/// unknown or missing or holds a value of another type.
pub(crate) fn state_from_dict<const D: usize>(d: &Bound<'_, PyDict>) -> PyResult<State<D>> {
    let err = |m: String| case_error(format!("checkpoint: {m}"));
    let keys = keys::<D>();
    let particles = Particles::<D>::default();
    let carried = particles.carried();
    for key in d.keys() {
        let k: String = key.extract()?;
        let known = keys.iter().map(|(name, _)| name);
        if !known
            .chain(carried.iter().map(|(name, _)| name))
            .any(|name| *name == k)
        {
            return Err(err(format!("unknown key {k:?}")));
        }
    }
    let item = |k: &str| -> PyResult<Bound<'_, PyAny>> {
        d.get_item(k)?
            .ok_or_else(|| err(format!("missing key {k:?}")))
    };
    macro_rules! scalar {
        ($k:expr, $ty:ty) => {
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
        ($k:expr) => {
            item($k)?
                .extract::<PyReadonlyArray2<'_, f64>>()
                .map_err(|_| err(format!("{} must be a 2-d float64 array", $k)))?
        };
        ($k:expr, $cols:expr) => {{
            let a = array2!($k);
            if a.as_array().ncols() != $cols {
                return Err(err(format!("{} must have {} columns", $k, $cols)));
            }
            a
        }};
    }
    let mut s = empty_state::<D>();
    let mut format = CHECKPOINT_FORMAT;
    let mut log_len = None;
    for (key, k) in keys {
        match k {
            Key::Format => {
                format = scalar!(key, u32);
                if format != CHECKPOINT_FORMAT && format != 1 {
                    return Err(err(format!(
                        "format {format} is not {CHECKPOINT_FORMAT} or 1, those this rsmps reads"
                    )));
                }
            }
            Key::Dimension => {
                let dimension = scalar!(key, usize);
                if dimension != D {
                    return Err(err(format!(
                        "a {dimension}D state cannot go into a {D}D simulation"
                    )));
                }
            }
            Key::Int(f) => *f(&mut s) = scalar!(key, u64),
            Key::Count(f) => *f(&mut s) = scalar!(key, usize),
            Key::Real(f) => *f(&mut s) = scalar!(key, f64),
            Key::Indices(f) => *f(&mut s) = array1!(key, u32),
            Key::Reals(f) => *f(&mut s) = array1!(key, f64),
            Key::Samples(f) => *f(&mut s) = array2!(key).as_array().iter().copied().collect(),
            Key::Log(column) => {
                let (log, len) = (&mut s.step_log, &mut log_len);
                match column {
                    LogColumn::Step => fill_log(log, len, array1!(key, i64), |r, x| {
                        r.step = u64::try_from(x).map_err(|_| "log_step < 0")?;
                        Ok(())
                    }),
                    LogColumn::PcgIterations => fill_log(log, len, array1!(key, i64), |r, x| {
                        r.pcg_iterations =
                            u32::try_from(x).map_err(|_| "log_pcg_iterations out of range")?;
                        Ok(())
                    }),
                    LogColumn::PcgResidual => fill_log(log, len, array1!(key, f64), |r, x| {
                        r.pcg_residual = x;
                        Ok(())
                    }),
                }
                .map_err(|m| err(m.into()))?
            }
        }
    }
    for (name, column) in carried {
        // Format 1 has no solution: the pressure starts the first solve.
        let key = if format == 1 && name == "solution" {
            "pressure"
        } else {
            name
        };
        let values = match column {
            Column::Vectors(_) => Values::Vectors(
                array2!(key, D)
                    .as_array()
                    .rows()
                    .into_iter()
                    .map(|r| Vector::<D>::from_fn(|i, _| r[i]))
                    .collect(),
            ),
            Column::Reals(_) => Values::Reals(array1!(key, f64)),
            Column::Flags(_) => Values::Flags(array1!(key, bool)),
        };
        s.particles.push((name, values));
    }
    Ok(s)
}
