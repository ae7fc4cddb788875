//! Sparse linear algebra for the pressure Poisson equation.

pub mod chunk_sums;
pub mod csr;
pub mod dense;
pub mod multigrid;
pub mod pcg;
pub mod symmetric;
pub mod upper;

pub use csr::{Csr, CsrMatrix, Entry};
pub use pcg::{Pcg, PcgError, PcgInfo, PcgParams, Preconditioner};
pub use symmetric::SymmetricMatrix;
