//! Open tanks: fluid that splashes over the walls leaves the flow.
//!
//! A fluid particle found outside the domain above the walls' height (`Params::spill_height`)
//! at the end of a step (looked for when the end-of-step check finds a particle out of
//! bounds) has gone over them. It becomes [`Kind::Spilled`] and waits at rest,
//! without a pressure, at a point above the domain that no particle of the flow comes near,
//! inside the cell grid (which reaches two cells above the domain for it, `Tank::grid_top`): it has no neighbour
//! list and is in none, so every operator, probe and snapshot leaves it out. Every other exit
//! (through a wall or the floor, or from a closed tank) stays an error of the end-of-step check.

use crate::config::Params;
use crate::particles::{Kind, Particles};
use crate::tank::Tank;
use crate::Vector;
use rayon::prelude::*;

/// Takes out of the flow every fluid particle that has left the domain above the walls' height
/// (`Params::spill_height`): an open tank's splash that went over them. It becomes
/// [`Kind::Spilled`], at rest at [`Tank::park`], without a pressure; every operator leaves it
/// out (it has no neighbour list and no particle of the flow comes near it). Particles are
/// taken in index order, so the result is the same for any thread count. Returns how many it
/// took.
pub(crate) fn take<const D: usize>(prm: &Params<D>, tank: &Tank<D>, p: &mut Particles<D>) -> usize {
    let h = tank.spill_height;
    if h == f64::INFINITY {
        return 0;
    }
    let (kind, positions) = (&p.kind, &p.positions);
    let gone: Vec<usize> = (0..positions.len())
        .into_par_iter()
        .with_min_len(crate::parallel::CHUNK)
        .filter(|&i| {
            let x = &positions[i];
            kind[i] == Kind::Fluid
                && x[D - 1] > h
                && x.iter().all(|v| v.is_finite())
                && tank.outside(x)
        })
        .collect();
    let park = tank.park(prm.max_radius());
    for &i in &gone {
        p.kind[i] = Kind::Spilled;
        p.positions[i] = park;
        p.velocities[i] = Vector::<D>::zeros();
        p.pressure[i] = 0.0;
    }
    p.spilled += gone.len();
    gone.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Params;
    use crate::Simulation;

    /// An open tank's splash: a fluid particle that leaves the domain above the walls' height
    /// is taken out of the flow (spilled: parked, at rest, without a pressure), and the rest of
    /// the flow runs on bitwise as without it; one that leaves below that height, or any with a
    /// closed tank, stops the run.
    #[test]
    fn a_particle_leaving_above_the_walls_spills_and_the_flow_runs_on() {
        let l0 = 0.01;
        let block: Vec<Vector<2>> = (0..100)
            .map(|k| Vector::<2>::new((k % 10) as f64 * l0, (k / 10) as f64 * l0))
            .collect();
        let (lo, hi) = (Vector::<2>::repeat(-0.1), Vector::<2>::repeat(0.3));
        let run = |extra: Option<(Vector<2>, Vector<2>)>, spill_height: f64, steps: usize| {
            let mut params = Params::new(l0, 1e-4, Vector::<2>::new(0.0, -9.81));
            params.spill_height = spill_height;
            let mut pos = block.clone();
            let mut vel = vec![Vector::<2>::zeros(); pos.len()];
            if let Some((x, u)) = extra {
                pos.push(x);
                vel.push(u);
            }
            let kind = vec![Kind::Fluid; pos.len()];
            let mut sim = Simulation::new(params, pos, vel, kind, lo, hi).unwrap();
            let result = (0..steps).try_for_each(|_| sim.step().map(|_| ()));
            (sim, result)
        };
        // Leaves through the right side of the domain within the first step, 1 m/s outwards.
        let over = (Vector::<2>::new(0.29995, 0.28), Vector::<2>::new(1.0, 0.0));
        let (alone, ok) = run(None, 0.25, 3);
        ok.unwrap();
        let (sim, ok) = run(Some(over), 0.25, 3);
        ok.unwrap();
        assert_eq!(sim.spilled(), 1);
        let (p, radius) = (sim.particles(), sim.params().max_radius());
        let park = sim.tank().park(radius);
        let i = p.order.iter().position(|&c| c == 100).unwrap();
        assert_eq!(p.kind[i], Kind::Spilled);
        assert_eq!(
            (p.positions[i], p.velocities[i], p.pressure[i]),
            (park, Vector::<2>::zeros(), 0.0)
        );
        assert!((park[1] - hi[1]).abs() > radius);
        let flow = |s: &Simulation<2>| -> Vec<[u64; 3]> {
            let s = s.particles();
            let mut v: Vec<(u32, [u64; 3])> = (0..s.len())
                .filter(|&k| s.kind[k] == Kind::Fluid)
                .map(|k| {
                    let (x, p) = (s.positions[k], s.pressure[k]);
                    (s.order[k], [x[0].to_bits(), x[1].to_bits(), p.to_bits()])
                })
                .collect();
            v.sort_by_key(|e| e.0);
            v.into_iter().map(|e| e.1).collect()
        };
        assert_eq!(flow(&sim), flow(&alone));
        // Restored from a checkpoint into a fresh simulation, the parked particle is spilled
        // again, and the run goes on as straight through.
        let (mut straight, ok) = run(Some(over), 0.25, 3);
        ok.unwrap();
        let (mut restored, ok) = run(Some(over), 0.25, 0);
        ok.unwrap();
        restored.restore(straight.checkpoint()).unwrap();
        assert_eq!(restored.spilled(), 1);
        for s in [&mut straight, &mut restored] {
            s.step().unwrap();
        }
        assert_eq!(flow(&restored), flow(&straight));
        let parked = |s: &Simulation<2>| {
            s.particles()
                .kind
                .iter()
                .filter(|&&k| k == Kind::Spilled)
                .count()
        };
        assert_eq!((parked(&restored), restored.spilled()), (1, 1));
        // Below the walls' height, or in a closed tank: the run stops.
        let through = (Vector::<2>::new(0.29995, 0.2), Vector::<2>::new(1.0, 0.0));
        for (extra, h) in [(through, 0.25), (over, f64::INFINITY)] {
            let (sim, result) = run(Some(extra), h, 1);
            let m = result.unwrap_err().to_string();
            assert!(
                m.contains("left the tank domain") && m.contains("particle 100 "),
                "{m}"
            );
            assert_eq!(sim.spilled(), 0);
        }
    }
}
