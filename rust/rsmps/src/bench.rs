//! Benchmark instrumentation (docs/method.md, "Benchmarks"), apart from the simulation's API:
//! the STREAM triad `a = b + s c` and the pressure matrix's product, measured in the same
//! process so that the product's rate can be read as a fraction of what the machine's memory
//! delivers; a compute-bound reference for the thread scaling; the time of one preconditioner
//! application and the sizes of the multigrid hierarchy of a simulation's last step.
//!
//! Bytes are counted as STREAM counts them: the triad moves `3 × 8` bytes per element (two
//! reads, one write; the write-allocate read is not counted). The product `y = A x` by the
//! upper triangle moves its entries' column indices and values (`4 + 8` bytes each), the row
//! pointers and the diagonal, `x` once (the gathers hit the cache) and `y` twice (written as
//! zeros, then summed): [`crate::linalg::upper::UpperCsr::product_bytes`].

use crate::error::Error;
use crate::linalg::upper::UpperCsr;
use crate::Simulation;
use rayon::prelude::*;
use std::time::Instant;

/// One rate: bytes moved per repetition, and the best seconds over the repetitions.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Rate {
    pub bytes: f64,
    pub seconds: f64,
}

impl Rate {
    /// Bytes per second, 1e9 B/s units.
    pub fn gigabytes_per_second(&self) -> f64 {
        self.bytes / self.seconds / 1e9
    }
}

/// Best of `repeats` timings of `f`.
pub fn best(repeats: usize, mut f: impl FnMut()) -> f64 {
    (0..repeats.max(1))
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// STREAM triad over three arrays of `len` f64, parallel over the current rayon pool; `Err`
/// (instead of an abort) when the arrays cannot be allocated.
pub fn triad(len: usize, repeats: usize) -> Result<Rate, Error> {
    let len = len.max(1);
    let array = |fill: f64| -> Result<Vec<f64>, Error> {
        let mut v = Vec::new();
        v.try_reserve_exact(len).map_err(|e| {
            Error::InvalidInput(format!(
                "the triad's three arrays of {len} f64 ({:.3e} bytes) cannot be allocated: {e}",
                24.0 * len as f64
            ))
        })?;
        v.resize(len, 0.0);
        v.par_chunks_mut(1 << 14)
            .enumerate()
            .for_each(|(k, chunk)| {
                for (i, x) in chunk.iter_mut().enumerate() {
                    *x = fill * ((k << 14) + i) as f64;
                }
            });
        Ok(v)
    };
    let mut a = array(0.0)?;
    let b = array(1.0)?;
    let c = array(0.5)?;
    let s = 3.0;
    let seconds = best(repeats, || {
        a.par_chunks_mut(1 << 14)
            .zip(b.par_chunks(1 << 14))
            .zip(c.par_chunks(1 << 14))
            .for_each(|((a, b), c)| {
                for ((a, b), c) in a.iter_mut().zip(b).zip(c) {
                    *a = b + s * c;
                }
            });
    });
    std::hint::black_box(&a);
    Ok(Rate {
        bytes: 24.0 * len as f64,
        seconds,
    })
}

/// Best seconds of `repeats` runs of a compute-bound reference: `tasks` independent chains of
/// `length` dependent integer multiply-adds each, parallel over the current rayon pool, with no
/// memory traffic. How its time falls from one thread to several is what the cores alone give
/// (frequency, other tenants of the host), against which the solver's speed-up is read.
pub fn compute(tasks: usize, length: u64, repeats: usize) -> f64 {
    best(repeats, || {
        let x = (0..tasks as u64)
            .into_par_iter()
            .map(|t| {
                (0..length).fold(t, |x, i| {
                    std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(i))
                })
            })
            .reduce(|| 0, |a, b| a ^ b);
        std::hint::black_box(x);
    })
}

/// The product `y = A x` of the solver, best of `repeats`.
pub fn matvec(a: &UpperCsr, repeats: usize) -> Rate {
    let n = a.n();
    let x: Vec<f64> = (0..n).map(|i| 1.0 + (i % 7) as f64).collect();
    let mut y = vec![0.0; n];
    let seconds = best(repeats, || a.mul(&x, &mut y));
    std::hint::black_box(&y);
    Rate {
        bytes: a.product_bytes(),
        seconds,
    }
}

/// Rate of the PCG's product `y = A x` with the pressure matrix of `sim`'s last step, by its
/// upper triangle (best of `repeats`; an empty rate before the first step).
pub fn matvec_rate<const D: usize>(sim: &Simulation<D>, repeats: usize) -> Rate {
    matvec(&sim.workspace().system.matrix.upper, repeats)
}

/// Seconds of one application of `sim`'s preconditioner to its last step's right-hand side
/// (best of `repeats`; 0 before the first step).
pub fn preconditioner_seconds<const D: usize>(sim: &mut Simulation<D>, repeats: usize) -> f64 {
    let kind = sim.preconditioner();
    let (sys, m) = sim.workspace_mut().system_and_preconditioner(kind);
    if sys.n() == 0 {
        return 0.0;
    }
    let mut z = vec![0.0; sys.n()];
    best(repeats, || m.apply(&sys.matrix, &sys.rhs, &mut z))
}

/// Rows of each multigrid level and stored entries of each matrix (level 0: the pressure
/// matrix) at `sim`'s last step.
pub fn multigrid_levels<const D: usize>(sim: &Simulation<D>) -> (Vec<usize>, Vec<usize>) {
    let w = sim.workspace();
    let mut nnz = vec![w.system.matrix.rows.nnz()];
    nnz.extend(w.multigrid.coarse_nnz());
    (w.multigrid.level_sizes(), nnz)
}
