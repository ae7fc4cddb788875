//! The benchmark's measurements: memory bandwidth (STREAM triad), compute rate, the vector
//! loops in use, and the rate of the pressure matrix's product.

use crate::errors::{shielded, to_py};
use crate::simulation::{on, thread_pool, with_sim, Inner, Simulation};
use pyo3::prelude::*;

/// `(bytes, seconds)` of the STREAM triad `a = b + s c` over three arrays of `elements` f64 on
/// the rayon pool of `threads` threads (all CPUs if None), best of `repeats`.
#[pyfunction]
#[pyo3(signature = (elements, repeats = 10, threads = None))]
pub(crate) fn stream_triad(
    py: Python<'_>,
    elements: usize,
    repeats: usize,
    threads: Option<i64>,
) -> PyResult<(f64, f64)> {
    shielded(|| {
        let mut pool = thread_pool(threads)?;
        let r = on(py, &mut pool, || rsmps::bench::triad(elements, repeats)).map_err(to_py)?;
        Ok((r.bytes, r.seconds))
    })
}

/// Best seconds of `repeats` runs of the compute-bound reference (`tasks` chains of `length`
/// dependent multiply-adds, no memory traffic) on a pool of `threads` threads.
#[pyfunction]
#[pyo3(signature = (tasks, length, repeats = 5, threads = None))]
pub(crate) fn compute_seconds(
    py: Python<'_>,
    tasks: usize,
    length: u64,
    repeats: usize,
    threads: Option<i64>,
) -> PyResult<f64> {
    shielded(|| {
        let mut pool = thread_pool(threads)?;
        Ok(on(py, &mut pool, || {
            rsmps::bench::compute(tasks, length, repeats)
        }))
    })
}

/// The vector loops this CPU runs for the row products and the neighbour search: `"avx2"`
/// (chosen at run time, bitwise the scalar loops; the environment variable `RSMPS_NO_AVX2` set
/// turns it off) or `"scalar"`.
#[pyfunction]
pub(crate) fn vector_loops() -> &'static str {
    if rsmps::cpu::has_avx2() {
        "avx2"
    } else {
        "scalar"
    }
}

/// `(bytes, seconds)` of one product `y = A x` with the last step's pressure matrix of `sim`
/// (the PCG's, by its upper triangle), best of `repeats` (the benchmark's roofline; GIL
/// released).
#[pyfunction]
#[pyo3(signature = (sim, repeats = 20))]
pub(crate) fn matvec_rate(
    py: Python<'_>,
    mut sim: PyRefMut<'_, Simulation>,
    repeats: usize,
) -> PyResult<(f64, f64)> {
    let sim = &mut *sim;
    shielded(|| {
        Ok(with_sim!(&sim.inner, s, _D => {
            let r = on(py, &mut sim.pool, || rsmps::bench::matvec_rate(s, repeats));
            (r.bytes, r.seconds)
        }))
    })
}
