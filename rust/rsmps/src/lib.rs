//! rsmps: the Moving Particle Semi-implicit (MPS) method for liquid sloshing.
//!
//! The crate is the solver only (no Python): a particle store, a uniform cell grid and
//! neighbour lists, the MPS operators of Zhang & Wan's improved MPS (seed paper eqs. 2–6),
//! the pressure Poisson equation assembled into CSR and solved by preconditioned conjugate
//! gradients, and the semi-implicit time step. 2D and 3D share one code path through
//! `const D: usize`. See `ARCHITECTURE.md` at the repository root for the map.

// `!(x > 0.0)` is how this crate says "not a positive number, NaN included": keep it.
#![allow(clippy::neg_cmp_op_on_partial_ord)]
// Loops over the `D` axes index several arrays at once; indices read clearer than zips.
#![allow(clippy::needless_range_loop)]

pub mod bench;
pub mod checkpoint;
pub mod collision;
pub mod config;
pub mod cpu;
pub mod error;
pub mod free_surface;
pub mod grid;
pub mod kernel;
pub mod lanes;
#[cfg(target_arch = "x86_64")]
mod lanes_simd;
pub mod lattice;
pub mod linalg;
pub mod motion;
pub mod neighbors;
pub mod operator_sums;
#[cfg(target_arch = "x86_64")]
mod operator_sums_simd;
pub mod operators;
pub mod parallel;
pub mod particles;
pub mod pressure;
pub mod pressure_rows;
#[cfg(target_arch = "x86_64")]
mod pressure_rows_simd;
pub mod probes;
pub mod run_log;
pub mod simulation;
pub mod spill;
pub mod stabilization;
pub mod step;
pub mod tank;
#[cfg(test)]
mod test_block;
#[cfg(test)]
mod test_rng;
pub mod wall_guard;
pub mod workspace;

pub use checkpoint::State;
pub use config::{GradientModel, Params, PreconditionerKind};
pub use error::Error;
pub use particles::Kind;
pub use simulation::Simulation;

/// A point or vector in `D` dimensions, in metres (or m/s, m/s²).
pub type Vector<const D: usize> = nalgebra::SVector<f64, D>;
