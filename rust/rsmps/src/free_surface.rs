//! Free-surface detection, seed eq. (6) with the number-density thresholds.

use crate::kernel::weight;
use crate::operators::Pairs;
use crate::Vector;
use rayon::prelude::*;

/// Thresholds of the detection (fractions of `n0`, and `α`).
#[derive(Debug, Clone, Copy)]
pub struct SurfaceThresholds {
    pub n_low: f64,
    pub n_high: f64,
    pub alpha: f64,
}

/// The surface vector `F_i = (D/n0) Σ (r_i − r_j)/r_ij W(r_ij)` over all neighbours, seed eq. (6).
#[inline]
pub fn surface_vector<const D: usize>(p: Pairs<D>, i: usize, re: f64, n0: f64) -> Vector<D> {
    let mut f = Vector::<D>::zeros();
    p.for_each_within(
        i,
        re,
        |_| true,
        |_, d, r| {
            if r > 0.0 {
                f -= d * (weight(r, re) / r);
            }
        },
    );
    f * (D as f64 / n0)
}

/// Flags surface particles among fluid and wall particles: `n ≤ n_low·n0` is surface,
/// `n ≥ n_high·n0` interior, and in between surface when `|F| > α`. Dummies are never surface.
pub fn detect<const D: usize>(
    p: Pairs<D>,
    re: f64,
    n0: f64,
    n: &[f64],
    t: SurfaceThresholds,
    out: &mut [bool],
) {
    out.par_iter_mut().enumerate().for_each(|(i, s)| {
        *s = if !p.kind[i].has_pressure() {
            false
        } else if n[i] <= t.n_low * n0 {
            true
        } else if n[i] >= t.n_high * n0 {
            false
        } else {
            surface_vector(p, i, re, n0).norm() > t.alpha
        };
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lattice::LatticeConstants;
    use crate::operators::number_density;
    use crate::operators::tests::lattice;
    use crate::particles::Kind;

    /// A particle on a flat surface (half lattice z ≤ 0) at re = 2.1 l0: the figures
    /// n/n0 = 0.722, |F| = 0.632 in 3D and 0.672, 0.565 in 2D.
    fn flat<const D: usize>(want_ratio: f64, want_f: f64) {
        let l0 = 1.0;
        let re = 2.1;
        let (all_pos, _) = lattice::<D>(5, l0, re);
        let pos: Vec<Vector<D>> = all_pos.into_iter().filter(|x| x[D - 1] <= 0.0).collect();
        let ext = 7.0;
        let mut grid =
            crate::grid::CellGrid::new(Vector::<D>::repeat(-ext), Vector::<D>::repeat(ext), re);
        grid.build(&pos).unwrap();
        let mut nl = crate::neighbors::NeighborList::default();
        nl.build(&grid, &pos, re, |_| false);
        let kind = vec![Kind::Fluid; pos.len()];
        let p = Pairs {
            positions: &pos,
            kind: &kind,
            neighbors: &nl,
        };
        let centre = pos.iter().position(|x| x.norm() == 0.0).unwrap();
        let mut n = vec![0.0; pos.len()];
        number_density(p, re, &mut n);
        let n0 = LatticeConstants::full::<D>(l0, re).n0;
        let f = surface_vector(p, centre, re, n0);
        let ratio = n[centre] / n0;
        assert!((ratio - want_ratio).abs() < 5e-4, "D = {D}: n/n0 = {ratio}");
        assert!(
            (f.norm() - want_f).abs() < 5e-4,
            "D = {D}: |F| = {}",
            f.norm()
        );
        assert!(f[D - 1] > 0.0, "F points out of the liquid");
        let mut flags = vec![false; pos.len()];
        let t = SurfaceThresholds {
            n_low: 0.8,
            n_high: 0.97,
            alpha: 0.5,
        };
        detect(p, re, n0, &n, t, &mut flags);
        assert!(flags[centre]);
        let deep = pos
            .iter()
            .position(|x| x[D - 1] == -3.0 && x.iter().take(D - 1).all(|c| *c == 0.0))
            .unwrap();
        assert!(!flags[deep], "a particle three layers deep is interior");
    }

    #[test]
    fn flat_surface_2d() {
        flat::<2>(0.672, 0.565);
    }

    #[test]
    fn flat_surface_3d() {
        flat::<3>(0.722, 0.632);
    }
}
