//! Thin PyO3 layer over the rsmps core: the `Simulation` class, numpy conversion and the
//! mapping of core errors to Python exceptions. No physics here.

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rsmps::motion::{Dof, Harmonic, Kinematics, Motion, Spline};
use rsmps::parallel::BusyPool;
use rsmps::particles::{Column, Particles, Values};
use rsmps::run_log::{StepRecord, StepStats};
use rsmps::{Error, GradientModel, Kind, Params, PreconditionerKind, State, Vector};
use std::time::{Duration, Instant};

mod tables;

create_exception!(
    _rsmps,
    SolverError,
    PyRuntimeError,
    "Numerical trouble during a run (NaN, an escaped particle, a Courant number too large, a \
     pressure solve that failed). The message names the time, step, particle and value."
);

fn to_py(e: Error) -> PyErr {
    match e {
        Error::Solver { .. } => SolverError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

enum Inner {
    D2(rsmps::Simulation<2>),
    D3(rsmps::Simulation<3>),
}

/// Runs `$body` with `$s` bound to the simulation of either dimension (`$inner` is `&self.inner`
/// or `&mut self.inner`), `$D` its dimension.
macro_rules! with_sim {
    ($inner:expr, $s:ident, $D:ident => $body:expr) => {
        match $inner {
            Inner::D2($s) => {
                const $D: usize = 2;
                $body
            }
            Inner::D3($s) => {
                const $D: usize = 3;
                $body
            }
        }
    };
}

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

fn vector<const D: usize>(name: &str, v: &[f64]) -> PyResult<Vector<D>> {
    if v.len() != D {
        return Err(PyValueError::new_err(format!(
            "{name} must have {D} components, got {}",
            v.len()
        )));
    }
    Ok(Vector::<D>::from_column_slice(v))
}

fn params<const D: usize>(d: &Bound<'_, PyDict>) -> PyResult<Params<D>> {
    for key in d.keys() {
        let k: String = key.extract()?;
        if !PARAM_KEYS.contains(&k.as_str()) {
            return Err(PyValueError::new_err(format!(
                "unknown parameter {k:?}; known: {}",
                PARAM_KEYS.join(", ")
            )));
        }
    }
    let get = |k: &str| d.get_item(k);
    let required = |k: &str| -> PyResult<f64> {
        get(k)?
            .ok_or_else(|| PyValueError::new_err(format!("parameter {k} is required")))?
            .extract::<f64>()
            .map_err(|_| PyValueError::new_err(format!("parameter {k} must be a number")))
    };
    let gravity: Vec<f64> = get("gravity")?
        .ok_or_else(|| PyValueError::new_err("parameter gravity is required"))?
        .extract()
        .map_err(|_| PyValueError::new_err("parameter gravity must be a list of numbers"))?;
    let mut p = Params::<D>::new(
        required("spacing")?,
        required("time_step")?,
        vector::<D>("gravity", &gravity)?,
    );
    macro_rules! opt {
        ($key:literal, $field:expr, $ty:ty) => {
            if let Some(v) = get($key)? {
                $field = v.extract::<$ty>().map_err(|_| {
                    PyValueError::new_err(format!(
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

fn motion_from(
    harmonics: &[Bound<'_, PyDict>],
    table: Option<&Bound<'_, PyDict>>,
    pivot: &[f64],
    dimension: usize,
) -> PyResult<Motion> {
    let num = |d: &Bound<'_, PyDict>, key: &str, default: Option<f64>| -> PyResult<f64> {
        match d.get_item(key)? {
            Some(v) => v.extract::<f64>().map_err(|_| {
                PyValueError::new_err(format!("motion: harmonic {key} must be a number"))
            }),
            None => default
                .ok_or_else(|| PyValueError::new_err(format!("motion: harmonic needs {key}"))),
        }
    };
    let dof_of = |name: &str| {
        Dof::parse(name).ok_or_else(|| {
            PyValueError::new_err(format!(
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
                return Err(PyValueError::new_err(format!(
                    "motion: unknown harmonic key {k:?}"
                )));
            }
        }
        let name: String = h
            .get_item("dof")?
            .ok_or_else(|| PyValueError::new_err("motion: harmonic needs dof"))?
            .extract()?;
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
            .ok_or_else(|| PyValueError::new_err("motion table: needs a \"time\" column"))?
            .extract()?;
        for (key, col) in t.iter() {
            let name: String = key.extract()?;
            if name == "time" {
                continue;
            }
            let values: Vec<f64> = col.extract()?;
            let spline = Spline::new(time.clone(), values)
                .map_err(|e| PyValueError::new_err(format!("motion table, column {name}: {e}")))?;
            m.table.push((dof_of(&name)?, spline));
        }
    }
    if pivot.len() != dimension {
        return Err(PyValueError::new_err(format!(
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

fn build<const D: usize>(
    pool: &mut BusyPool,
    positions: &PyReadonlyArray2<'_, f64>,
    velocities: &PyReadonlyArray2<'_, f64>,
    kind: &PyReadonlyArray1<'_, u8>,
    params_dict: &Bound<'_, PyDict>,
    domain_min: &[f64],
    domain_max: &[f64],
) -> PyResult<rsmps::Simulation<D>> {
    let rows = |a: &PyReadonlyArray2<'_, f64>, name: &str| -> PyResult<Vec<Vector<D>>> {
        let a = a.as_array();
        if a.ncols() != D {
            return Err(PyValueError::new_err(format!(
                "{name} must have shape (N, {D})"
            )));
        }
        Ok(a.rows()
            .into_iter()
            .map(|r| Vector::<D>::from_fn(|d, _| r[d]))
            .collect())
    };
    let pos = rows(positions, "positions")?;
    let vel = rows(velocities, "velocities")?;
    let kinds = kind
        .as_array()
        .iter()
        .enumerate()
        .map(|(i, &c)| {
            Kind::from_code(c).ok_or_else(|| {
                PyValueError::new_err(format!(
                    "kind[{i}] = {c}: expected 0 (fluid), 1 (wall) or 2 (dummy)"
                ))
            })
        })
        .collect::<PyResult<Vec<_>>>()?;
    let params = params::<D>(params_dict)?;
    let (lo, hi) = (
        vector::<D>("domain_min", domain_min)?,
        vector::<D>("domain_max", domain_max)?,
    );
    let py = params_dict.py();
    on(py, pool, || {
        rsmps::Simulation::new(params, pos, vel, kinds, lo, hi)
    })
    .map_err(to_py)
}

/// A pool of `threads` threads (`None`: rayon's default, `RAYON_NUM_THREADS` or every CPU).
fn thread_pool(threads: Option<usize>) -> PyResult<BusyPool> {
    if threads == Some(0) {
        return Err(PyValueError::new_err("threads = 0: must be >= 1"));
    }
    BusyPool::new(threads)
        .map_err(|e| PyRuntimeError::new_err(format!("cannot start the solver threads: {e}")))
}

/// Runs `f` on `pool`'s threads with the GIL released (the caller's thread waits).
fn on<R: Send>(py: Python<'_>, pool: &mut BusyPool, f: impl FnOnce() -> R + Send) -> R {
    py.detach(|| pool.run(f))
}

fn array2<'py, const D: usize>(py: Python<'py>, v: &[Vector<D>]) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = v.iter().flat_map(|x| x.iter().copied()).collect();
    Array2::from_shape_vec((v.len(), D), flat)
        .expect("shape matches")
        .into_pyarray(py)
}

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

fn state_to_dict<'py, const D: usize>(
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

fn log_arrays(log: &[StepRecord]) -> (Vec<i64>, Vec<i64>, Vec<f64>) {
    (
        log.iter().map(|r| r.step as i64).collect(),
        log.iter().map(|r| r.pcg_iterations as i64).collect(),
        log.iter().map(|r| r.pcg_residual).collect(),
    )
}

fn state_from_dict<const D: usize>(d: &Bound<'_, PyDict>) -> PyResult<State<D>> {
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

/// An MPS simulation in the tank frame (2D or 3D, from `positions.shape[1]`).
#[pyclass(module = "rsmps._rsmps")]
struct Simulation {
    inner: Inner,
    /// The threads of every parallel loop of this simulation (see `set_threads`), its own: a
    /// busy pool is for one caller at a time.
    pool: BusyPool,
    /// The pool before the last `set_threads`, kept for a switch back (the benchmark's
    /// alternating steps would otherwise start new threads every step).
    spare: Option<BusyPool>,
}

#[pymethods]
impl Simulation {
    #[new]
    #[pyo3(signature = (positions, velocities, kind, params, domain_min, domain_max, threads = None))]
    fn new(
        positions: PyReadonlyArray2<'_, f64>,
        velocities: PyReadonlyArray2<'_, f64>,
        kind: PyReadonlyArray1<'_, u8>,
        params: &Bound<'_, PyDict>,
        domain_min: Vec<f64>,
        domain_max: Vec<f64>,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let mut pool = thread_pool(threads)?;
        let d = positions.as_array().ncols();
        let inner = match d {
            2 => Inner::D2(build::<2>(
                &mut pool,
                &positions,
                &velocities,
                &kind,
                params,
                &domain_min,
                &domain_max,
            )?),
            3 => Inner::D3(build::<3>(
                &mut pool,
                &positions,
                &velocities,
                &kind,
                params,
                &domain_min,
                &domain_max,
            )?),
            _ => {
                return Err(PyValueError::new_err(format!(
                    "positions must have shape (N, 2) or (N, 3), got {d} columns"
                )))
            }
        };
        Ok(Simulation {
            inner,
            pool,
            spare: None,
        })
    }

    /// Threads of this simulation's parallel loops.
    #[getter]
    fn threads(&self) -> usize {
        self.pool.threads()
    }

    /// Runs the following steps on `threads` threads (results do not depend on the count).
    fn set_threads(&mut self, threads: usize) -> PyResult<()> {
        if threads == self.pool.threads() {
            return Ok(());
        }
        let next = match self.spare.take() {
            Some(p) if p.threads() == threads => p,
            _ => thread_pool(Some(threads))?,
        };
        self.spare = Some(std::mem::replace(&mut self.pool, next));
        Ok(())
    }

    #[getter]
    fn dimension(&self) -> usize {
        with_sim!(&self.inner, _s, D => D)
    }

    #[getter]
    fn n_particles(&self) -> usize {
        with_sim!(&self.inner, s, _D => s.len())
    }

    #[getter]
    fn time(&self) -> f64 {
        with_sim!(&self.inner, s, _D => s.time())
    }

    #[getter]
    fn step_count(&self) -> u64 {
        with_sim!(&self.inner, s, _D => s.step_count())
    }

    #[getter]
    fn n0(&self) -> f64 {
        with_sim!(&self.inner, s, _D => s.constants().n0)
    }

    #[getter]
    fn n0_laplacian(&self) -> f64 {
        with_sim!(&self.inner, s, _D => s.constants().n0_laplacian)
    }

    #[getter]
    fn lambda_laplacian(&self) -> f64 {
        with_sim!(&self.inner, s, _D => s.constants().lambda)
    }

    /// Adds a wall pressure sensor at `position` with inward `normal` and sensing `radius` (m).
    fn add_pressure_probe(
        &mut self,
        position: Vec<f64>,
        normal: Vec<f64>,
        radius: f64,
    ) -> PyResult<usize> {
        with_sim!(&mut self.inner, s, D => {
            let x = vector::<D>("position", &position)?;
            let n = vector::<D>("normal", &normal)?;
            s.add_pressure_probe(x, n, radius).map_err(to_py)
        })
    }

    /// Wave gauge on the vertical line through `position` (x in 2D, (x, y) in 3D), m.
    fn add_elevation_probe(&mut self, position: Vec<f64>, radius: f64) -> PyResult<usize> {
        with_sim!(&mut self.inner, s, _D => s.add_elevation_probe(&position, radius).map_err(to_py))
    }

    /// Pressure force on the wall plane at the low (side = -1) or high (+1) end of `axis`.
    fn add_force_probe(&mut self, axis: usize, side: i32) -> PyResult<usize> {
        with_sim!(&mut self.inner, s, _D => s.add_force_probe(axis, side).map_err(to_py))
    }

    /// Sets the tank motion: harmonics (list of dicts: dof, amplitude, omega, phase, ramp; SI and
    /// rad), a table (dict of equal-length sequences: "time" and any of x, y, z, roll, pitch,
    /// yaw) or None, and the pivot (D floats, m).
    fn set_motion(
        &mut self,
        harmonics: Vec<Bound<'_, PyDict>>,
        table: Option<Bound<'_, PyDict>>,
        pivot: Vec<f64>,
    ) -> PyResult<()> {
        let motion = motion_from(&harmonics, table.as_ref(), &pivot, self.dimension())?;
        with_sim!(&mut self.inner, s, _D => s.set_motion(motion).map_err(to_py))
    }

    /// The tank kinematics at `t` (s): position, velocity, acceleration of the pivot (inertial),
    /// angles (roll, pitch, yaw), omega and alpha (tank axes), rotation (tank → inertial).
    fn motion_state<'py>(&self, py: Python<'py>, t: f64) -> PyResult<Bound<'py, PyDict>> {
        let k: Kinematics = with_sim!(&self.inner, s, _D => s.motion_state(t).map_err(to_py)?);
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

    /// Seconds between probe samples; 0 samples every step.
    fn set_probe_interval(&mut self, interval: f64) -> PyResult<()> {
        with_sim!(&mut self.inner, s, _D => s.set_probe_interval(interval).map_err(to_py))
    }

    /// Steps until the simulated time reaches `t` (s). Releases the GIL; Ctrl-C raises
    /// KeyboardInterrupt between steps.
    fn advance_to(&mut self, py: Python<'_>, t: f64) -> PyResult<()> {
        loop {
            let done = with_sim!(&mut self.inner, s, _D => {
                let dt = s.params().time_step;
                if s.time() >= t - 0.5 * dt {
                    true
                } else {
                    let start = Instant::now();
                    on(py, &mut self.pool, || {
                        s.advance_to(t, || start.elapsed() > Duration::from_millis(200))
                    })
                    .map_err(to_py)?;
                    false
                }
            });
            if done {
                return Ok(());
            }
            py.check_signals()?;
        }
    }

    /// One time step.
    fn step(&mut self, py: Python<'_>) -> PyResult<()> {
        with_sim!(&mut self.inner, s, _D => on(py, &mut self.pool, || s.step().map(|_| ())).map_err(to_py))
    }

    /// `(time (K,), value (K, M) in Pa, validity (K, M))`; empties the buffer.
    #[allow(clippy::type_complexity)]
    fn take_probe_samples<'py>(
        &mut self,
        py: Python<'py>,
    ) -> (
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
    ) {
        with_sim!(&mut self.inner, s, _D => {
            let m = s.probe_count();
            let (t, v, q) = s.take_probe_samples();
            let k = t.len();
            let shape = (k, m);
            (
                t.into_pyarray(py),
                Array2::from_shape_vec(shape, v).expect("samples × probes").into_pyarray(py),
                Array2::from_shape_vec(shape, q).expect("samples × probes").into_pyarray(py),
            )
        })
    }

    /// `(step (K,), pcg_iterations (K,), pcg_residual (K,))` of the steps done since the last
    /// call, oldest first; empties the buffer.
    #[allow(clippy::type_complexity)]
    fn take_step_log<'py>(
        &mut self,
        py: Python<'py>,
    ) -> (
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray1<f64>>,
    ) {
        with_sim!(&mut self.inner, s, _D => {
            let (a, b, c) = log_arrays(&s.take_step_log());
            (a.into_pyarray(py), b.into_pyarray(py), c.into_pyarray(py))
        })
    }

    /// The evolving state as a dict of numpy arrays and numbers (docs/core-api.md), for
    /// `restore` on a simulation built from the same particles, parameters, probes and motion.
    fn checkpoint<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        with_sim!(&self.inner, s, D => state_to_dict::<D>(py, s.checkpoint(), s.probe_count()))
    }

    /// Replaces the evolving state by a `checkpoint()` dict; continuing gives bitwise the run
    /// the checkpoint was taken from. ValueError when the state does not fit this simulation.
    fn restore(&mut self, py: Python<'_>, state: &Bound<'_, PyDict>) -> PyResult<()> {
        with_sim!(&mut self.inner, s, D => {
            let st = state_from_dict::<D>(state)?;
            on(py, &mut self.pool, || s.restore(st)).map_err(to_py)
        })
    }

    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        with_sim!(&self.inner, s, D => array2::<D>(py, &s.positions()))
    }

    #[getter]
    fn velocities<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        with_sim!(&self.inner, s, D => array2::<D>(py, &s.velocities()))
    }

    #[getter]
    fn pressures<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        with_sim!(&self.inner, s, _D => s.pressure().into_pyarray(py))
    }

    #[getter]
    fn kind<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u8>> {
        with_sim!(&self.inner, s, _D => s.kind().iter().map(|k| *k as u8).collect::<Vec<_>>().into_pyarray(py))
    }

    /// Fluid particles spilled over an open tank's walls so far (kind 3 from then on).
    #[getter]
    fn spilled(&self) -> usize {
        with_sim!(&self.inner, s, _D => s.spilled())
    }

    #[getter]
    fn free_surface<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        with_sim!(&self.inner, s, _D => s.free_surface().into_pyarray(py))
    }

    #[getter]
    fn number_density<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        with_sim!(&self.inner, s, _D => s.number_density().into_pyarray(py))
    }

    /// What the last step did: PCG iterations and residual, unknowns, matrix entries,
    /// neighbour-list entries, surface and enclosed particles, Courant number, seconds per phase.
    fn last_step_stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        with_sim!(&self.inner, s, _D => {
            let l = s.last_step();
            let d = PyDict::new(py);
            d.set_item("pcg_iterations", l.pcg_iterations)?;
            d.set_item("pcg_residual", l.pcg_residual)?;
            d.set_item("unknowns", l.unknowns)?;
            d.set_item("matrix_entries", l.matrix_entries)?;
            d.set_item("neighbor_pairs", l.neighbor_pairs)?;
            d.set_item("surface_particles", l.surface_particles)?;
            d.set_item("enclosed_particles", l.enclosed_particles)?;
            d.set_item("courant", l.courant)?;
            let sec = PyDict::new(py);
            for (k, v) in l.seconds.named() {
                sec.set_item(k, v)?;
            }
            d.set_item("seconds", sec)?;
            Ok(d)
        })
    }

    /// `(bytes, seconds)` of one product `y = A x` with the last step's pressure matrix (the
    /// PCG's, by its upper triangle), best of `repeats` (the benchmark's roofline; GIL released).
    #[pyo3(signature = (repeats = 20))]
    fn matvec_rate(&mut self, py: Python<'_>, repeats: usize) -> (f64, f64) {
        with_sim!(&self.inner, s, _D => {
            let r = on(py, &mut self.pool, || rsmps::bench::matvec_rate(s, repeats));
            (r.bytes, r.seconds)
        })
    }

    /// Totals over the run: steps, PCG iterations, seconds per phase.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        with_sim!(&self.inner, s, _D => {
            let st = s.stats();
            let d = PyDict::new(py);
            d.set_item("steps", st.steps)?;
            d.set_item("pcg_iterations", st.pcg_iterations)?;
            let sec = PyDict::new(py);
            for (k, v) in st.seconds.named() {
                sec.set_item(k, v)?;
            }
            d.set_item("seconds", sec)?;
            d.set_item("threads", self.pool.threads())?;
            Ok(d)
        })
    }
}

/// `(bytes, seconds)` of the STREAM triad `a = b + s c` over three arrays of `elements` f64 on
/// the rayon pool of `threads` threads (all CPUs if None), best of `repeats`.
#[pyfunction]
#[pyo3(signature = (elements, repeats = 10, threads = None))]
fn stream_triad(
    py: Python<'_>,
    elements: usize,
    repeats: usize,
    threads: Option<usize>,
) -> PyResult<(f64, f64)> {
    let mut pool = thread_pool(threads)?;
    let r = on(py, &mut pool, || rsmps::bench::triad(elements, repeats));
    Ok((r.bytes, r.seconds))
}

/// Best seconds of `repeats` runs of the compute-bound reference (`tasks` chains of `length`
/// dependent multiply-adds, no memory traffic) on a pool of `threads` threads.
#[pyfunction]
#[pyo3(signature = (tasks, length, repeats = 5, threads = None))]
fn compute_seconds(
    py: Python<'_>,
    tasks: usize,
    length: u64,
    repeats: usize,
    threads: Option<usize>,
) -> PyResult<f64> {
    let mut pool = thread_pool(threads)?;
    Ok(on(py, &mut pool, || {
        rsmps::bench::compute(tasks, length, repeats)
    }))
}

/// The vector loops this CPU runs for the row products and the neighbour search: `"avx2"`
/// (chosen at run time, bitwise the scalar loops; the environment variable `RSMPS_NO_AVX2` set
/// turns it off) or `"scalar"`.
#[pyfunction]
fn vector_loops() -> &'static str {
    if rsmps::cpu::has_avx2() {
        "avx2"
    } else {
        "scalar"
    }
}

#[pymodule]
fn _rsmps(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Simulation>()?;
    m.add_function(wrap_pyfunction!(stream_triad, m)?)?;
    m.add_function(wrap_pyfunction!(compute_seconds, m)?)?;
    m.add_function(wrap_pyfunction!(vector_loops, m)?)?;
    m.add("SolverError", m.py().get_type::<SolverError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("PARAMS", tables::params(m.py())?)?;
    m.add("DOFS", tables::dofs(m.py())?)?;
    Ok(())
}
