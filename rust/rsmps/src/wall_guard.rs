//! Wall guard: keeps fluid particles out of the walls.
//!
//! Pressure keeps the fluid off the walls where the wall particles carry pressure, and the
//! collision correction stops pairs approaching closer than `0.85 l0`. At the contact line of a
//! free surface neither holds: the wall particles there are surface particles at zero pressure,
//! and a steady body force along the wall normal (the centrifugal force in a spinning tank, an
//! impact pushing up a wall) squeezes fluid particles between the wall particles and out through
//! the dummies (seen in a tank spinning at 10 rad/s after 3.4 s). The guard is the last move of
//! the step: a fluid particle whose distance to the plane of its nearest wall particle (the
//! plane through it, normal to the wall's inward normal) is below `clearance` is put back at
//! `clearance`, and the part of its velocity into the wall is removed. The inward normal of a
//! wall particle points away from the solid (wall and dummy) particles around it. On a settled
//! flow the fluid stays about `l0` from the walls, so the guard does not act there.

use crate::kernel::weight;
use crate::operators::Pairs;
use crate::particles::Kind;
use crate::Vector;
use rayon::prelude::*;

/// Guards every fluid particle: `moved[i]` is the move that puts it at least `clearance` (m)
/// from its nearest wall particle's plane, and its velocity into the wall is removed.
/// `wall_of[j]` is the wall particle a dummy `j` belongs to (`u32::MAX` for other kinds); `re`
/// (m) is the radius over which a wall particle's solid neighbours define its normal; `l0` the
/// spacing of the wall lattice. `near(i)` is false only where particle `i`'s neighbour list
/// holds no wall or dummy particle (those particles are skipped without a look at their lists).
/// Returns how many particles were moved.
#[allow(clippy::too_many_arguments)]
pub fn apply<const D: usize>(
    p: Pairs<D>,
    near: impl Fn(usize) -> bool + Sync,
    wall_of: &[u32],
    l0: f64,
    re: f64,
    clearance: f64,
    velocities: &mut [Vector<D>],
    moved: &mut [Vector<D>],
) -> usize {
    // A particle within `clearance` of a wall plane is within this of a wall particle: the
    // nearest lattice node of the plane is at most `l0 √(D−1) / 2` aside.
    let reach = (clearance * clearance + 0.25 * (D - 1) as f64 * l0 * l0).sqrt() * 1.01;
    moved
        .par_iter_mut()
        .zip(velocities.par_iter_mut())
        .enumerate()
        .map(|(i, (dx, u))| {
            *dx = Vector::<D>::zeros();
            if p.kind[i] != Kind::Fluid || !near(i) {
                return 0;
            }
            let mut nearest = (f64::INFINITY, usize::MAX);
            p.for_each_within(
                i,
                reach,
                |k| k != Kind::Fluid,
                |j, _, r| {
                    if r < nearest.0 {
                        nearest = (r, j);
                    }
                },
            );
            if nearest.1 == usize::MAX {
                return 0;
            }
            let w = match p.kind[nearest.1] {
                Kind::Dummy => match wall_of[nearest.1] {
                    u32::MAX => return 0,
                    w => w as usize,
                },
                _ => nearest.1,
            };
            let Some(n) = inward_normal(&p, w, re) else {
                return 0;
            };
            let s = (p.positions[i] - p.positions[w]).dot(&n);
            if s >= clearance {
                return 0;
            }
            *dx = n * (clearance - s);
            let into = u.dot(&n);
            if into < 0.0 {
                *u -= n * into;
            }
            1
        })
        .sum()
}

/// Unit normal of wall particle `w` pointing away from its solid neighbours, if they define one.
fn inward_normal<const D: usize>(p: &Pairs<D>, w: usize, re: f64) -> Option<Vector<D>> {
    let mut sum = Vector::<D>::zeros();
    let mut total = 0.0;
    p.for_each_within(
        w,
        re,
        |k| k != Kind::Fluid,
        |_, d, r| {
            let wt = weight(r, re);
            sum += d * wt;
            total += wt * r;
        },
    );
    let norm = sum.norm();
    // A solid neighbourhood symmetric about `w` (a one-particle plate) defines no side.
    (total > 0.0 && norm > 0.05 * total).then(|| -sum / norm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::CellGrid;
    use crate::neighbors::NeighborList;

    /// A floor (wall at z = 0, dummies at z = −l0, −2 l0) and fluid particles above it.
    fn floor(fluid: &[[f64; 2]]) -> (Vec<Vector<2>>, Vec<Kind>, Vec<u32>) {
        let (mut x, mut kind, mut wall_of) = (Vec::new(), Vec::new(), Vec::new());
        for layer in 0..3 {
            for i in -5..=5 {
                x.push(Vector::<2>::new(i as f64, -(layer as f64)));
                kind.push(if layer == 0 { Kind::Wall } else { Kind::Dummy });
                wall_of.push(if layer == 0 { u32::MAX } else { (i + 5) as u32 });
            }
        }
        for f in fluid {
            x.push(Vector::<2>::from(*f));
            kind.push(Kind::Fluid);
            wall_of.push(u32::MAX);
        }
        (x, kind, wall_of)
    }

    fn guard(fluid: &[[f64; 2]], u: &mut [Vector<2>]) -> (usize, Vec<Vector<2>>) {
        let (x, kind, wall_of) = floor(fluid);
        let mut grid = CellGrid::new(
            Vector::<2>::new(-8.0, -4.0),
            Vector::<2>::new(8.0, 4.0),
            2.1,
        );
        grid.build(&x).unwrap();
        let mut nb = NeighborList::default();
        nb.build(&grid, &x, 2.1, |_| false);
        let p = Pairs {
            positions: &x,
            kind: &kind,
            neighbors: &nb,
        };
        let mut vel = vec![Vector::<2>::zeros(); x.len()];
        vel[x.len() - u.len()..].copy_from_slice(u);
        let mut moved = vec![Vector::<2>::zeros(); x.len()];
        let count = apply(p, |_| true, &wall_of, 1.0, 2.1, 0.5, &mut vel, &mut moved);
        u.copy_from_slice(&vel[x.len() - u.len()..]);
        (count, moved[x.len() - u.len()..].to_vec())
    }

    #[test]
    fn a_particle_inside_the_wall_is_put_back_and_stops_going_in() {
        // Between two wall particles, below the wall plane, moving down and sideways.
        let mut u = [Vector::<2>::new(0.3, -1.0)];
        let (count, moved) = guard(&[[0.5, -0.3]], &mut u);
        assert_eq!(count, 1);
        assert!(
            (moved[0] - Vector::<2>::new(0.0, 0.8)).norm() < 1e-12,
            "{moved:?}"
        );
        assert!((u[0] - Vector::<2>::new(0.3, 0.0)).norm() < 1e-12, "{u:?}");
    }

    #[test]
    fn particles_clear_of_the_wall_or_leaving_it_keep_their_velocity() {
        let mut u = [Vector::<2>::new(0.0, -1.0), Vector::<2>::new(0.0, 1.0)];
        let (count, moved) = guard(&[[0.0, 1.0], [2.0, 0.2]], &mut u);
        assert_eq!(count, 1, "only the second is too close");
        assert_eq!(moved[0], Vector::<2>::zeros());
        assert!((moved[1] - Vector::<2>::new(0.0, 0.3)).norm() < 1e-12);
        assert_eq!(u[0], Vector::<2>::new(0.0, -1.0));
        assert_eq!(u[1], Vector::<2>::new(0.0, 1.0));
    }
}
