//! Collision correction: keeps particles from clustering (Lee et al. 2011, as used by
//! MLParticle-SJTU). Pairs closer than `collision_distance · l0` that approach each other
//! exchange the normal part of their relative velocity with restitution `e`.

use crate::operators::Pairs;
use crate::particles::Kind;
use crate::Vector;
use rayon::prelude::*;

/// Velocity corrections of fluid particles (gathered from their close neighbours; walls and
/// dummies are immovable and take the full impulse on the fluid side). `distance` in m.
pub fn corrections<const D: usize>(
    p: Pairs<D>,
    velocity: &[Vector<D>],
    distance: f64,
    restitution: f64,
    out: &mut [Vector<D>],
) {
    out.par_iter_mut().enumerate().for_each(|(i, dv)| {
        *dv = Vector::<D>::zeros();
        if p.kind[i] != Kind::Fluid {
            return;
        }
        let ui = velocity[i];
        p.for_each_within(
            i,
            distance,
            |_| true,
            |j, d, r| {
                if r <= 0.0 {
                    return;
                }
                let e = d / r;
                let approach = (ui - velocity[j]).dot(&e);
                if approach > 0.0 {
                    let share = if p.kind[j] == Kind::Fluid { 0.5 } else { 1.0 };
                    *dv -= e * ((1.0 + restitution) * share * approach);
                }
            },
        );
    });
}
