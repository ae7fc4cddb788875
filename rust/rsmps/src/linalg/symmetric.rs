//! The pressure matrix in the two forms the solver reads, and [`Stored`], the precision of the
//! form the preconditioner reads.

use super::csr::CsrMatrix;
use super::upper::UpperCsr;

/// Storage of the preconditioner's matrices: its own coarse levels and the system's full rows
/// ([`SymmetricMatrix::rows`]). `f32` halves the bytes of a value against the `f64` of the PCG's
/// operator (the system's upper triangle), and two of the three passes over the fine matrix in
/// one PCG iteration are the V-cycle's. The rounding (6e-8 relative) perturbs the preconditioner
/// only: the V-cycle stays symmetric positive definite (a rounded symmetric matrix is
/// symmetric), the PCG's operator, residual and stopping test stay in `f64`, so the solve still
/// converges to the same tolerance of the `f64` system.
pub type Stored = f32;

/// A symmetric positive definite matrix by its upper triangle in `f64`, the PCG's operator (a
/// product reads half the bytes of full rows), and in full rows rounded to the preconditioner's
/// [`Stored`] precision, which the multigrid's Galerkin product and its finest smoother read
/// (there full rows are faster: the coarse matrices are built row by row, and a product of rows
/// that sit in the cache is bound by its instructions, which the upper triangle's scatter adds
/// to). The pressure equation's full rows are the preconditioner's own matrix: only the
/// entries of the near neighbours, the others lumped onto the diagonal
/// ([`super::multigrid::MultigridParams::kept_radius`]); [`SymmetricMatrix::from_full`] keeps
/// every entry.
#[derive(Debug, Clone, Default)]
pub struct SymmetricMatrix {
    pub upper: UpperCsr,
    pub rows: CsrMatrix<Stored>,
}

impl SymmetricMatrix {
    /// Number of rows.
    pub fn n(&self) -> usize {
        self.upper.n()
    }

    /// Both forms of the full matrix `a` (square and symmetric).
    pub fn from_full(a: &CsrMatrix) -> Self {
        SymmetricMatrix {
            upper: UpperCsr::from_full(a.view()),
            rows: CsrMatrix {
                row_ptr: a.row_ptr.clone(),
                col: a.col.clone(),
                val: a.val.iter().map(|&v| v as Stored).collect(),
            },
        }
    }
}
