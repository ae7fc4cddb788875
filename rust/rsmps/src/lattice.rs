//! Full-lattice constants: the reference number density `n0` and the Laplacian's `λ`, and a
//! simulation's set of them.
//!
//! Also the one dimension-generic helper for walking integer offsets in `D` dimensions.

use crate::kernel::weight;

/// Calls `f` with every integer offset in `[-m, m]^D`, in lexicographic order (last axis fastest).
pub fn for_each_offset<const D: usize>(m: i64, mut f: impl FnMut([i64; D])) {
    let mut k = [-m; D];
    loop {
        f(k);
        let mut axis = D;
        loop {
            if axis == 0 {
                return;
            }
            axis -= 1;
            if k[axis] < m {
                k[axis] += 1;
                break;
            }
            k[axis] = -m;
        }
    }
}

/// The reference constants of a simulation's full lattice, one per radius of its parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Constants {
    /// `n0` at the number-density radius (source term and free surface).
    pub n0: f64,
    /// `n0` at the gradient radius.
    pub n0_gradient: f64,
    /// `n0` and `λ` (m²) at the Laplacian radius.
    pub n0_laplacian: f64,
    pub lambda: f64,
}

impl Constants {
    pub fn of<const D: usize>(params: &crate::Params<D>) -> Self {
        let l0 = params.spacing;
        let nd = LatticeConstants::full::<D>(l0, params.re_number_density * l0);
        let gr = LatticeConstants::full::<D>(l0, params.re_gradient * l0);
        let lap = LatticeConstants::full::<D>(l0, params.re_laplacian * l0);
        Constants {
            n0: nd.n0,
            n0_gradient: gr.n0,
            n0_laplacian: lap.n0,
            lambda: lap.lambda,
        }
    }
}

/// Constants of a full cubic lattice of spacing `l0` for an effective radius `re` (both in m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatticeConstants {
    /// `n0 = Σ_{j≠i} W(r_ij)` on the full lattice.
    pub n0: f64,
    /// `λ = Σ W r² / Σ W`, seed eq. (5), in m².
    pub lambda: f64,
}

impl LatticeConstants {
    /// Sums over the full lattice around a particle, excluding the particle itself.
    pub fn full<const D: usize>(l0: f64, re: f64) -> Self {
        let m = (re / l0).ceil() as i64 + 1;
        let (mut sw, mut swr2) = (0.0, 0.0);
        for_each_offset::<D>(m, |k| {
            let r2: f64 = k.iter().map(|&c| (c as f64 * l0).powi(2)).sum();
            if r2 > 0.0 {
                let w = weight(r2.sqrt(), re);
                sw += w;
                swr2 += w * r2;
            }
        });
        LatticeConstants {
            n0: sw,
            lambda: swr2 / sw,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_cover_the_cube_once() {
        let mut count = 0;
        let mut seen = std::collections::BTreeSet::new();
        for_each_offset::<3>(1, |k| {
            count += 1;
            seen.insert(k);
        });
        assert_eq!(count, 27);
        assert_eq!(seen.len(), 27);
    }

    /// n0 and λ at re = 2.1 l0 summed by hand from the neighbour shells.
    #[test]
    fn n0_and_lambda_by_hand() {
        let w = |r: f64| 2.1 / (0.85 * r + 0.15 * 2.1) - 1.0;
        // 2D shells within 2.1: 4 at 1, 4 at √2, 4 at 2.
        let n0_2 = 4.0 * w(1.0) + 4.0 * w(2f64.sqrt()) + 4.0 * w(2.0);
        let l_2 = (4.0 * w(1.0) + 8.0 * w(2f64.sqrt()) + 16.0 * w(2.0)) / n0_2;
        let c2 = LatticeConstants::full::<2>(1.0, 2.1);
        assert!((c2.n0 - n0_2).abs() < 1e-12, "{} vs {}", c2.n0, n0_2);
        assert!((c2.lambda - l_2).abs() < 1e-12);
        // 3D shells: 6 at 1, 12 at √2, 8 at √3, 6 at 2.
        let n0_3 = 6.0 * w(1.0) + 12.0 * w(2f64.sqrt()) + 8.0 * w(3f64.sqrt()) + 6.0 * w(2.0);
        let l_3 =
            (6.0 * w(1.0) + 24.0 * w(2f64.sqrt()) + 24.0 * w(3f64.sqrt()) + 24.0 * w(2.0)) / n0_3;
        let c3 = LatticeConstants::full::<3>(1.0, 2.1);
        assert!((c3.n0 - n0_3).abs() < 1e-12);
        assert!((c3.lambda - l_3).abs() < 1e-12);
        // λ scales with l0².
        let c3s = LatticeConstants::full::<3>(0.01, 0.021);
        assert!((c3s.n0 - n0_3).abs() < 1e-9);
        assert!((c3s.lambda - l_3 * 1e-4).abs() < 1e-15);
    }
}
