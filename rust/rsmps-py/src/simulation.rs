//! The `Simulation` class: the core's simulation of either dimension on its own thread pool,
//! with numpy arrays in and out.

use crate::arrays::{array2, vector};
use crate::errors::{case_error, shielded, to_py};
use crate::motion::{kinematics_dict, motion_from};
use crate::params::params;
use crate::state::{log_arrays, state_from_dict, state_to_dict};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rsmps::motion::Kinematics;
use rsmps::parallel::BusyPool;
use rsmps::{Kind, Vector};
use std::time::{Duration, Instant};

/// The core's simulation, of the dimension of the particles it was built from.
pub(crate) enum Inner {
    D2(rsmps::Simulation<2>),
    D3(rsmps::Simulation<3>),
}

/// Runs `$body` with `$s` bound to the simulation of either dimension (`$inner` is a `&Inner`
/// or a `&mut Inner`), `$D` its dimension.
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
pub(crate) use with_sim;

/// The core's simulation of the `Simulation(...)` arguments, built on `pool`.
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
            return Err(case_error(format!("{name} must have shape (N, {D})")));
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
                case_error(format!(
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

/// The most threads a simulation runs on: far more than any machine it runs on has cores, few
/// enough that a mistyped count fails at once instead of starting a thread per unit.
const MAX_THREADS: i64 = 1024;

/// `threads` as a thread count, or a `CaseError` naming it when it is not in [1, MAX_THREADS].
fn thread_count(threads: i64) -> PyResult<usize> {
    if !(1..=MAX_THREADS).contains(&threads) {
        let bound = if threads < 1 {
            "must be >= 1".to_string()
        } else {
            format!("must be <= {MAX_THREADS}")
        };
        return Err(case_error(format!("threads = {threads}: {bound}")));
    }
    Ok(threads as usize)
}

/// A pool of `threads` threads (`None`: rayon's default, `RAYON_NUM_THREADS` or every CPU).
pub(crate) fn thread_pool(threads: Option<i64>) -> PyResult<BusyPool> {
    let threads = threads.map(thread_count).transpose()?;
    BusyPool::new(threads)
        .map_err(|e| PyRuntimeError::new_err(format!("cannot start the solver threads: {e}")))
}

/// Runs `f` on `pool`'s threads with the GIL released (the caller's thread waits).
pub(crate) fn on<R: Send>(py: Python<'_>, pool: &mut BusyPool, f: impl FnOnce() -> R + Send) -> R {
    py.detach(|| pool.run(f))
}

/// An MPS simulation in the tank frame (2D or 3D, from `positions.shape[1]`).
#[pyclass(module = "rsmps._rsmps")]
pub(crate) struct Simulation {
    pub(crate) inner: Inner,
    /// The threads of every parallel loop of this simulation (see `set_threads`), its own: a
    /// busy pool is for one caller at a time.
    pub(crate) pool: BusyPool,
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
        threads: Option<i64>,
    ) -> PyResult<Self> {
        shielded(|| {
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
                    return Err(case_error(format!(
                        "positions must have shape (N, 2) or (N, 3), got {d} columns"
                    )))
                }
            };
            Ok(Simulation {
                inner,
                pool,
                spare: None,
            })
        })
    }

    /// Threads of this simulation's parallel loops.
    #[getter]
    fn threads(&self) -> usize {
        self.pool.threads()
    }

    /// Runs the following steps on `threads` threads (results do not depend on the count).
    fn set_threads(&mut self, threads: i64) -> PyResult<()> {
        shielded(|| {
            let threads = thread_count(threads)?;
            if threads == self.pool.threads() {
                return Ok(());
            }
            let next = match self.spare.take() {
                Some(p) if p.threads() == threads => p,
                _ => thread_pool(Some(threads as i64))?,
            };
            self.spare = Some(std::mem::replace(&mut self.pool, next));
            Ok(())
        })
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

    /// Adds a wall pressure sensor at `position` with inward `normal`: a face of `diameter`
    /// whose validity counts the fluid within `radius` (m).
    fn add_pressure_probe(
        &mut self,
        position: Vec<f64>,
        normal: Vec<f64>,
        radius: f64,
        diameter: f64,
    ) -> PyResult<usize> {
        shielded(|| {
            with_sim!(&mut self.inner, s, D => {
                let x = vector::<D>("position", &position)?;
                let n = vector::<D>("normal", &normal)?;
                s.add_pressure_probe(x, n, radius, diameter).map_err(to_py)
            })
        })
    }

    /// Wave gauge on the vertical line through `position` (x in 2D, (x, y) in 3D), m.
    fn add_elevation_probe(&mut self, position: Vec<f64>, radius: f64) -> PyResult<usize> {
        shielded(
            || with_sim!(&mut self.inner, s, _D => s.add_elevation_probe(&position, radius).map_err(to_py)),
        )
    }

    /// Pressure force on the wall plane at the low (side = -1) or high (+1) end of `axis`.
    fn add_force_probe(&mut self, axis: usize, side: i32) -> PyResult<usize> {
        shielded(
            || with_sim!(&mut self.inner, s, _D => s.add_force_probe(axis, side).map_err(to_py)),
        )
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
        shielded(|| {
            let motion = motion_from(&harmonics, table.as_ref(), &pivot, self.dimension())?;
            with_sim!(&mut self.inner, s, _D => s.set_motion(motion).map_err(to_py))
        })
    }

    /// The tank kinematics at `t` (s): position, velocity, acceleration of the pivot (inertial),
    /// angles (roll, pitch, yaw), omega and alpha (tank axes), rotation (tank → inertial).
    fn motion_state<'py>(&self, py: Python<'py>, t: f64) -> PyResult<Bound<'py, PyDict>> {
        shielded(|| {
            let k: Kinematics = with_sim!(&self.inner, s, _D => s.motion_state(t).map_err(to_py)?);
            kinematics_dict(py, &k)
        })
    }

    /// Seconds between probe samples; 0 samples every step.
    fn set_probe_interval(&mut self, interval: f64) -> PyResult<()> {
        shielded(
            || with_sim!(&mut self.inner, s, _D => s.set_probe_interval(interval).map_err(to_py)),
        )
    }

    /// Steps until the simulated time reaches `t` (s). Releases the GIL; Ctrl-C raises
    /// KeyboardInterrupt between steps.
    fn advance_to(&mut self, py: Python<'_>, t: f64) -> PyResult<()> {
        shielded(|| loop {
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
        })
    }

    /// One time step.
    fn step(&mut self, py: Python<'_>) -> PyResult<()> {
        shielded(
            || with_sim!(&mut self.inner, s, _D => on(py, &mut self.pool, || s.step().map(|_| ())).map_err(to_py)),
        )
    }

    /// `(time (K,), value (K, M) in Pa, validity (K, M))`; empties the buffer.
    #[allow(clippy::type_complexity)]
    fn take_probe_samples<'py>(
        &mut self,
        py: Python<'py>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
    )> {
        shielded(|| {
            Ok(with_sim!(&mut self.inner, s, _D => {
                let m = s.probe_count();
                let (t, v, q) = s.take_probe_samples();
                let shape = (t.len(), m);
                (
                    t.into_pyarray(py),
                    Array2::from_shape_vec(shape, v).expect("samples × probes").into_pyarray(py),
                    Array2::from_shape_vec(shape, q).expect("samples × probes").into_pyarray(py),
                )
            }))
        })
    }

    /// `(step (K,), pcg_iterations (K,), pcg_residual (K,))` of the steps done since the last
    /// call, oldest first; empties the buffer.
    #[allow(clippy::type_complexity)]
    fn take_step_log<'py>(
        &mut self,
        py: Python<'py>,
    ) -> PyResult<(
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray1<f64>>,
    )> {
        shielded(|| {
            Ok(with_sim!(&mut self.inner, s, _D => {
                let (a, b, c) = log_arrays(&s.take_step_log());
                (a.into_pyarray(py), b.into_pyarray(py), c.into_pyarray(py))
            }))
        })
    }

    /// The evolving state as a dict of numpy arrays and numbers (docs/core-api.md), for
    /// `restore` on a simulation built from the same particles, parameters, probes and motion.
    fn checkpoint<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        shielded(
            || with_sim!(&self.inner, s, D => state_to_dict::<D>(py, s.checkpoint(), s.probe_count())),
        )
    }

    /// Replaces the evolving state by a `checkpoint()` dict; continuing gives bitwise the run
    /// the checkpoint was taken from. `CaseError` when the state does not fit this simulation.
    fn restore(&mut self, py: Python<'_>, state: &Bound<'_, PyDict>) -> PyResult<()> {
        shielded(|| {
            with_sim!(&mut self.inner, s, D => {
                let st = state_from_dict::<D>(state)?;
                on(py, &mut self.pool, || s.restore(st)).map_err(to_py)
            })
        })
    }

    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        shielded(|| Ok(with_sim!(&self.inner, s, D => array2::<D>(py, &s.positions()))))
    }

    #[getter]
    fn velocities<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        shielded(|| Ok(with_sim!(&self.inner, s, D => array2::<D>(py, &s.velocities()))))
    }

    #[getter]
    fn pressures<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        shielded(|| Ok(with_sim!(&self.inner, s, _D => s.pressure().into_pyarray(py))))
    }

    #[getter]
    fn kind<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<u8>>> {
        shielded(|| {
            Ok({
                with_sim!(&self.inner, s, _D => s.kind().iter().map(|k| *k as u8).collect::<Vec<_>>().into_pyarray(py))
            })
        })
    }

    /// Fluid particles spilled over an open tank's walls so far (kind 3 from then on).
    #[getter]
    fn spilled(&self) -> usize {
        with_sim!(&self.inner, s, _D => s.spilled())
    }

    #[getter]
    fn free_surface<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        shielded(|| Ok(with_sim!(&self.inner, s, _D => s.free_surface().into_pyarray(py))))
    }

    #[getter]
    fn number_density<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        shielded(|| Ok(with_sim!(&self.inner, s, _D => s.number_density().into_pyarray(py))))
    }

    /// What the last step did: PCG iterations and residual, unknowns, matrix entries,
    /// neighbour-list entries, surface and enclosed particles, Courant number, seconds per phase.
    fn last_step_stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        shielded(|| {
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
        })
    }

    /// Totals over the run: steps, PCG iterations, seconds per phase.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        shielded(|| {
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
        })
    }
}
