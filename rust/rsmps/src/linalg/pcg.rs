//! Preconditioned conjugate gradients (after faer's `conjugate_gradient`: a parameters struct
//! with `Default`, a workspace, and `Result<Info, Error>`).

use super::symmetric::SymmetricMatrix;
use crate::parallel::{dot, dot2, CHUNK};
use rayon::prelude::*;
use std::fmt;

/// Stopping rule of the solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PcgParams {
    /// Relative residual `‖b − A x‖ / ‖b‖` at which the solve stops.
    pub tolerance: f64,
    pub max_iterations: usize,
}

impl Default for PcgParams {
    fn default() -> Self {
        PcgParams {
            tolerance: 1e-8,
            max_iterations: 2000,
        }
    }
}

/// What a successful solve did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PcgInfo {
    pub iterations: usize,
    /// Final relative residual.
    pub residual: f64,
}

/// Why a solve stopped without an answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PcgError {
    /// The iteration cap was reached; `residual` is the relative residual then.
    NotConverged { iterations: usize, residual: f64 },
    /// `pᵀ A p ≤ 0` or a NaN: the matrix (or preconditioner) is not positive definite.
    Breakdown { iteration: usize, value: f64 },
}

impl fmt::Display for PcgError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PcgError::NotConverged {
                iterations,
                residual,
            } => write!(
                f,
                "pressure solve did not converge: relative residual {residual:.3e} after \
                 {iterations} iterations"
            ),
            PcgError::Breakdown { iteration, value } => write!(
                f,
                "pressure solve broke down at iteration {iteration} (pAp = {value:.3e}): \
                 the matrix is not positive definite"
            ),
        }
    }
}

impl std::error::Error for PcgError {}

/// `z ≈ A⁻¹ r`: a symmetric positive definite `M⁻¹`, or (the K-cycle) an approximate solve that
/// is not a fixed linear operator, which the flexible form of [`Pcg::solve`] allows.
pub trait Preconditioner {
    /// `a` is the system's matrix (the multigrid smooths with it).
    fn apply(&mut self, a: &SymmetricMatrix, r: &[f64], z: &mut [f64]);
}

/// Diagonal (Jacobi) preconditioner.
#[derive(Debug, Clone, Default)]
pub struct Jacobi {
    inv_diag: Vec<f64>,
}

impl Jacobi {
    pub fn setup(&mut self, a: &SymmetricMatrix) {
        self.inv_diag.resize(a.n(), 0.0);
        self.inv_diag
            .par_iter_mut()
            .zip(a.upper.diagonal())
            .for_each(|(v, &d)| *v = if d != 0.0 { 1.0 / d } else { 1.0 });
    }
}

impl Preconditioner for Jacobi {
    fn apply(&mut self, _a: &SymmetricMatrix, r: &[f64], z: &mut [f64]) {
        z.par_iter_mut()
            .zip(r)
            .zip(&self.inv_diag)
            .for_each(|((z, r), d)| *z = r * d);
    }
}

/// Workspace of the solver, reused between solves.
#[derive(Debug, Clone, Default)]
pub struct Pcg {
    r: Vec<f64>,
    z: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
    partials: Vec<f64>,
    pairs: Vec<(f64, f64)>,
}

impl Pcg {
    /// Solves `A x = b` starting from the guess in `x` (warm start), by flexible preconditioned
    /// conjugate gradients (FCG(1), Notay 2000).
    pub fn solve(
        &mut self,
        a: &SymmetricMatrix,
        b: &[f64],
        x: &mut [f64],
        m: &mut dyn Preconditioner,
        params: PcgParams,
    ) -> Result<PcgInfo, PcgError> {
        let n = a.n();
        assert!(b.len() == n && x.len() == n, "pcg: length mismatch");
        for v in [&mut self.r, &mut self.z, &mut self.p, &mut self.q] {
            v.resize(n, 0.0);
        }
        let bnorm = dot(b, b, &mut self.partials).sqrt();
        if bnorm == 0.0 {
            x.iter_mut().for_each(|v| *v = 0.0);
            return Ok(PcgInfo::default());
        }
        a.upper.mul(x, &mut self.q);
        self.r
            .par_iter_mut()
            .zip(b)
            .zip(&self.q)
            .for_each(|((r, b), q)| *r = b - q);
        let mut rel = dot(&self.r, &self.r, &mut self.partials).sqrt() / bnorm;
        if !rel.is_finite() {
            return Err(PcgError::Breakdown {
                iteration: 0,
                value: rel,
            });
        }
        if rel <= params.tolerance {
            return Ok(PcgInfo {
                iterations: 0,
                residual: rel,
            });
        }
        m.apply(a, &self.r, &mut self.z);
        self.p.copy_from_slice(&self.z);
        let mut rz = dot(&self.r, &self.z, &mut self.partials);
        for it in 1..=params.max_iterations {
            // q = A p and pᵀq.
            let pq = a.upper.mul_dot(&self.p, &mut self.q, &mut self.partials);
            if !(pq > 0.0) || !pq.is_finite() {
                return Err(PcgError::Breakdown {
                    iteration: it,
                    value: pq,
                });
            }
            let alpha = rz / pq;
            let (p, q) = (&self.p, &self.q);
            // x += αp, r −= αq, fused with ‖r‖² in fixed chunks combined in order.
            x.par_chunks_mut(CHUNK)
                .zip(self.r.par_chunks_mut(CHUNK))
                .enumerate()
                .map(|(c, (xc, rc))| {
                    let o = c * CHUNK;
                    let mut s = 0.0;
                    for k in 0..xc.len() {
                        xc[k] += alpha * p[o + k];
                        rc[k] -= alpha * q[o + k];
                        s += rc[k] * rc[k];
                    }
                    s
                })
                .collect_into_vec(&mut self.partials);
            let rr: f64 = self.partials.iter().sum();
            rel = rr.sqrt() / bnorm;
            if !rel.is_finite() {
                return Err(PcgError::Breakdown {
                    iteration: it,
                    value: rel,
                });
            }
            if rel <= params.tolerance {
                return Ok(PcgInfo {
                    iterations: it,
                    residual: rel,
                });
            }
            m.apply(a, &self.r, &mut self.z);
            // Flexible CG (Notay 2000): β makes the new direction A-orthogonal to the last one,
            // `β = −zᵀq / pᵀq`, which for a fixed preconditioner equals the usual `rᵀz / rᵀz_old`
            // and stays right for one that varies from application to application (the
            // K-cycle's inner Krylov steps). Both dots in one pass.
            let (rz_new, zq) = dot2(&self.z, &self.r, &self.q, &mut self.pairs);
            let beta = -zq / pq;
            rz = rz_new;
            self.p
                .par_chunks_mut(CHUNK)
                .zip(self.z.par_chunks(CHUNK))
                .for_each(|(p, z)| {
                    for (p, z) in p.iter_mut().zip(z) {
                        *p = z + beta * *p;
                    }
                });
        }
        Err(PcgError::NotConverged {
            iterations: params.max_iterations,
            residual: rel,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::csr::tests::{max_difference, random_spd};
    use crate::linalg::dense::Cholesky;
    use crate::linalg::CsrMatrix;

    #[test]
    fn pcg_matches_direct_solve() {
        let n = 200;
        let a = random_spd(n, 11);
        let m = SymmetricMatrix::from_full(&CsrMatrix::from_dense(&a));
        let b: Vec<f64> = (0..n).map(|i| ((i * 7) % 13) as f64 - 6.0).collect();
        let mut direct = b.clone();
        let mut ch = Cholesky::default();
        ch.factor(&a.iter().flatten().copied().collect::<Vec<_>>(), n)
            .unwrap();
        ch.solve(&mut direct);
        let mut x = vec![0.0; n];
        let mut jac = Jacobi::default();
        jac.setup(&m);
        let info = Pcg::default()
            .solve(
                &m,
                &b,
                &mut x,
                &mut jac,
                PcgParams {
                    tolerance: 1e-12,
                    max_iterations: 500,
                },
            )
            .unwrap();
        assert!(info.iterations > 0 && info.residual <= 1e-12);
        let (err, scale) = max_difference(&direct, &x);
        assert!(err < 1e-9 * scale, "max error {err}");
    }

    #[test]
    fn pcg_that_cannot_converge_says_so() {
        let n = 200;
        let a = random_spd(n, 5);
        let m = SymmetricMatrix::from_full(&CsrMatrix::from_dense(&a));
        let b = vec![1.0; n];
        let mut x = vec![0.0; n];
        let mut jac = Jacobi::default();
        jac.setup(&m);
        let e = Pcg::default()
            .solve(
                &m,
                &b,
                &mut x,
                &mut jac,
                PcgParams {
                    tolerance: 1e-14,
                    max_iterations: 3,
                },
            )
            .unwrap_err();
        assert!(
            matches!(e, PcgError::NotConverged { iterations: 3, .. }),
            "{e:?}"
        );
        // An indefinite matrix breaks down instead of returning a wrong answer.
        let bad =
            SymmetricMatrix::from_full(&CsrMatrix::from_dense(&[vec![1.0, 2.0], vec![2.0, 1.0]]));
        let mut x = vec![0.0; 2];
        let mut jac = Jacobi::default();
        jac.setup(&bad);
        let e = Pcg::default()
            .solve(&bad, &[1.0, -1.0], &mut x, &mut jac, PcgParams::default())
            .unwrap_err();
        assert!(matches!(e, PcgError::Breakdown { .. }), "{e:?}");
    }
}
