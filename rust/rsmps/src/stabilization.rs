//! Dynamic stabilisation (DS; Tsuruta, Khayyer & Gotoh 2013, Comput. Fluids 82:158): the
//! pairwise repulsion that keeps particles apart in place of the collision correction.
//!
//! After the pressure-gradient correction, a pair closer than `d = stabilization_distance · l0`
//! is pushed back towards the distance `d` along the direction it had before the correction,
//! `e_ij` (from `r*`), by the velocity change
//!
//! `Λ_i = −1/(2 n0 Δt) Σ_{j: r_ij < d} (√(d² − r_⊥²) − r_∥) e_ij`,
//!
//! `r_∥ = r_ij·e_ij` and `r_⊥` the rest of `r_ij` (the normalisation of openmps/openmps). Each
//! pair term is the same for both particles with opposite signs, so the fluid–fluid pairs
//! exchange no net momentum; walls and dummies are not moved (a dummy takes part, as in the
//! other operators: it is a wall's neighbour at rest). Unlike the collision correction it does
//! not test whether a pair approaches and takes no energy from pairs at `r ≥ d`.

use crate::operators::{all, Pairs};
use crate::particles::Kind;
use crate::Vector;
use rayon::prelude::*;

/// The velocity changes `Λ_i` of the fluid particles (0 elsewhere) at positions `p.positions`,
/// with `before` the positions before the pressure correction (of every particle), `distance`
/// `d` in m, `n0` the reference number density and `dt` the time step.
pub fn velocity_changes<const D: usize>(
    p: Pairs<D>,
    before: &[Vector<D>],
    distance: f64,
    n0: f64,
    dt: f64,
    out: &mut [Vector<D>],
) {
    let (d2, scale) = (distance * distance, -1.0 / (2.0 * n0 * dt));
    out.par_iter_mut().enumerate().for_each(|(i, du)| {
        *du = Vector::<D>::zeros();
        if p.kind[i] != Kind::Fluid {
            return;
        }
        p.for_each_within(i, distance, all, |j, r_ij, _| {
            let e = before[j] - before[i];
            let length = e.norm();
            if !(length > 0.0) {
                return;
            }
            let e = e / length;
            let along = r_ij.dot(&e);
            let across2 = (r_ij - e * along).norm_squared();
            *du += e * (((d2 - across2).max(0.0).sqrt() - along) * scale);
        });
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::operators::tests::lattice;
    use crate::operators::tests::neighbors_of;
    use crate::test_rng::uniform;

    /// On the full lattice at `d < l0` no pair is closer than `d`: nothing moves. In a jittered
    /// cloud of fluid particles the changes sum to zero (to rounding): every pair's push is
    /// equal and opposite. A lone close pair is pushed apart along its line by
    /// `(d − r)/(2 n0 Δt)` each.
    #[test]
    fn pushes_close_pairs_apart_and_conserves_momentum() {
        let l0 = 0.01;
        let (pos, nl) = lattice::<2>(5, l0, 2.1 * l0);
        let kind = vec![Kind::Fluid; pos.len()];
        let p = Pairs {
            positions: &pos,
            kind: &kind,
            neighbors: &nl,
        };
        let mut du = vec![Vector::<2>::repeat(1.0); pos.len()];
        velocity_changes(p, &pos, 0.9 * l0, 4.9, 1e-3, &mut du);
        assert!(du.iter().all(|v| *v == Vector::<2>::zeros()));

        let mut u = uniform(3);
        let mut jitter =
            |x: &Vector<2>, size: f64| x + Vector::<2>::from_fn(|_, _| size * (2.0 * u() - 1.0));
        let before: Vec<Vector<2>> = pos.iter().map(|x| jitter(x, 0.3 * l0)).collect();
        let moved: Vec<Vector<2>> = before.iter().map(|x| jitter(x, 0.02 * l0)).collect();
        let nl = neighbors_of(&moved, 2.1 * l0);
        let p = Pairs {
            positions: &moved,
            kind: &kind,
            neighbors: &nl,
        };
        velocity_changes(p, &before, 0.9 * l0, 4.9, 1e-3, &mut du);
        let total: Vector<2> = du.iter().sum();
        let largest = du.iter().map(|v| v.norm()).fold(0.0, f64::max);
        assert!(largest > 0.0);
        assert!(
            total.norm() <= 1e-12 * largest * du.len() as f64,
            "{total:?}"
        );

        let pair = [Vector::<2>::zeros(), Vector::<2>::new(0.6 * l0, 0.0)];
        let nl = neighbors_of(&pair, 2.1 * l0);
        let kind = [Kind::Fluid; 2];
        let p = Pairs {
            positions: &pair,
            kind: &kind,
            neighbors: &nl,
        };
        let mut du = [Vector::<2>::zeros(); 2];
        velocity_changes(p, &pair, 0.9 * l0, 4.9, 1e-3, &mut du);
        let want = 0.3 * l0 / (2.0 * 4.9 * 1e-3);
        assert!((du[0][0] + want).abs() < 1e-12 && (du[1][0] - want).abs() < 1e-12);
        assert!(du[0][1] == 0.0 && du[1][1] == 0.0);
    }
}
