//! One semi-implicit MPS time step (docs/method.md, "Time step"), as the list of its phases:
//! neighbours → explicit prediction → collision → number density and free surface → pressure
//! equation (assembly, preconditioner, PCG) → pressures and the pressure-gradient correction →
//! dynamic stabilisation → wall guard → checks and spills → probes. Each phase is a function of
//! the parts it reads and writes.

use crate::collision;
use crate::config::{GradientModel, Params};
use crate::error::{Error, Number};
use crate::free_surface::{self, SurfaceThresholds};
use crate::lattice::Constants;
use crate::linalg::PcgInfo;
use crate::motion::{self, Motion};
use crate::operator_sums::DensityRadii;
use crate::operators;
use crate::particles::{Kind, Particles};
use crate::pressure::PpeCoefficients;
use crate::probes::ProbeSet;
use crate::run_log::{PhaseTimes, RunLog, StepStats};
use crate::spill;
use crate::stabilization;
use crate::tank::Tank;
use crate::wall_guard;
use crate::workspace::Workspace;
use crate::Vector;
use rayon::prelude::*;
use std::time::Instant;

/// Steps between two re-sorts of the particles by cell.
pub const REORDER_INTERVAL: u64 = 50;

/// The parts of a simulation a step reads (the first four) and writes.
pub(crate) struct Parts<'a, const D: usize> {
    pub params: &'a Params<D>,
    pub constants: &'a Constants,
    pub tank: &'a Tank<D>,
    pub motion: &'a Motion,
    pub particles: &'a mut Particles<D>,
    pub work: &'a mut Workspace<D>,
    pub probes: &'a mut ProbeSet<D>,
    pub log: &'a mut RunLog,
    /// Steps taken, `t = n Δt`.
    pub step_count: &'a mut u64,
}

/// The particles and their neighbour lists as the pair loops see them (borrowing the two
/// fields alone, so that the store's other arrays can be written beside).
macro_rules! pairs {
    ($p:expr, $w:expr) => {
        operators::Pairs {
            positions: &$p.positions,
            kind: &$p.kind,
            neighbors: &$w.neighbors,
        }
    };
}

fn lap(t: &mut Instant) -> f64 {
    let now = Instant::now();
    let s = now.duration_since(*t).as_secs_f64();
    *t = now;
    s
}

/// Advances one time step `Δt`.
pub(crate) fn step<const D: usize>(s: Parts<'_, D>) -> Result<(), Error> {
    let Parts {
        params: prm,
        constants: c,
        tank,
        motion,
        particles: p,
        work: w,
        probes,
        log,
        step_count,
    } = s;
    let dt = prm.time_step;
    let at = |step: u64| {
        move |message: String| Error::Solver {
            time: step as f64 * dt,
            step,
            message,
        }
    };
    let fail = at(*step_count);
    let mut clock = Instant::now();
    let mut sec = PhaseTimes::default();

    find_neighbors(prm, *step_count, p, w).map_err(fail)?;
    sec.neighbors = lap(&mut clock);
    predict(prm, c, motion, *step_count as f64 * dt, p, w).map_err(fail)?;
    sec.explicit = lap(&mut clock);
    collide(prm, p, w);
    sec.collision = lap(&mut clock);
    update_surface(prm, c, p, w);
    sec.surface = lap(&mut clock);
    assemble(prm, c, tank, p, w);
    sec.assembly = lap(&mut clock);
    w.setup_preconditioner(prm);
    sec.precondition = lap(&mut clock);
    let info = w.solve(prm).map_err(|e| fail(e.to_string()))?;
    sec.solve = lap(&mut clock);
    set_pressures(prm, p, w);
    correct(prm, c, p, w);
    stabilize(prm, c, p, w);
    guard_walls(prm, tank, p, w);
    *step_count += 1;
    check_and_spill(prm, tank, p).map_err(at(*step_count))?;
    sec.correction = lap(&mut clock);
    let t = *step_count as f64 * dt;
    if probes.due(t, dt) {
        probes.record(t, &w.grid, &p.positions, &p.kind, &p.pressure);
    }
    sec.probes = lap(&mut clock);

    let last = summary(prm, info, sec, p, w);
    log.push(*step_count, last);
    Ok(())
}

/// The statistics of the step just taken.
fn summary<const D: usize>(
    prm: &Params<D>,
    info: PcgInfo,
    seconds: PhaseTimes,
    p: &Particles<D>,
    w: &Workspace<D>,
) -> StepStats {
    let courant = p
        .velocities
        .par_iter()
        .map(|u| u.norm())
        .reduce(|| 0.0, f64::max)
        * prm.time_step
        / prm.spacing;
    StepStats {
        pcg_iterations: info.iterations,
        pcg_residual: info.residual,
        unknowns: w.system.n(),
        matrix_entries: w.system.entries,
        neighbor_pairs: w.neighbors.total(),
        surface_particles: p.surface.par_iter().filter(|s| **s).count(),
        enclosed_particles: w.system.enclosed,
        courant,
        seconds,
    }
}

/// Neighbour lists at `r^n` (every [`REORDER_INTERVAL`] steps the particles are first re-sorted
/// by cell).
pub(crate) fn find_neighbors<const D: usize>(
    prm: &Params<D>,
    step_count: u64,
    p: &mut Particles<D>,
    w: &mut Workspace<D>,
) -> Result<(), String> {
    if step_count.is_multiple_of(REORDER_INTERVAL) {
        p.reorder(&mut w.grid);
    }
    if let Err(i) = w.grid.build(&p.positions) {
        return Err(format!(
            "particle {} ({:?}) at {:?} is outside the tank domain",
            p.order[i],
            p.kind[i],
            p.positions[i].as_slice()
        ));
    }
    let kind = &p.kind;
    w.neighbors
        .build(&w.grid, &p.positions, prm.max_radius(), |i| {
            !kind[i].has_pressure()
        });
    Ok(())
}

/// Explicit prediction at time `t`: `u* = u + Δt (ν ∇²u + f)`, `r* = r + Δt u*`, the body force
/// `f` gravity at rest and the frame forces of the moving tank (docs/method.md, "Tank motion").
fn predict<const D: usize>(
    prm: &Params<D>,
    c: &Constants,
    motion: &Motion,
    t: f64,
    p: &mut Particles<D>,
    w: &mut Workspace<D>,
) -> Result<(), String> {
    let (l0, dt) = (prm.spacing, prm.time_step);
    operators::laplacian_vector(
        pairs!(p, w),
        prm.re_laplacian * l0,
        c.n0_laplacian,
        c.lambda,
        &p.velocities,
        &mut w.vectors,
    );
    let (nu, g) = (prm.viscosity, prm.gravity);
    let frame = if motion.is_static() {
        None
    } else {
        let k = motion.state(t)?;
        Some((k, motion::embed(&g), motion.pivot))
    };
    p.velocities
        .par_iter_mut()
        .zip(p.positions.par_iter_mut())
        .zip(w.vectors.par_iter())
        .zip(p.kind.par_iter())
        .for_each(|(((u, x), lap_u), k)| {
            if *k == Kind::Fluid {
                let f = match &frame {
                    None => g,
                    Some((kin, g3, pivot)) => motion::project(&kin.frame_acceleration(
                        g3,
                        &(motion::embed(x) - pivot),
                        &motion::embed(u),
                    )),
                };
                *u += (lap_u * nu + f) * dt;
                *x += *u * dt;
            }
        });
    Ok(())
}

/// The collision correction (off when `collision_distance` is 0).
fn collide<const D: usize>(prm: &Params<D>, p: &mut Particles<D>, w: &mut Workspace<D>) {
    if !(prm.collision_distance > 0.0) {
        return;
    }
    let (l0, dt) = (prm.spacing, prm.time_step);
    collision::corrections(
        pairs!(p, w),
        &p.velocities,
        prm.collision_distance * l0,
        prm.collision_coefficient,
        &mut w.vectors,
    );
    kick(p, &w.vectors, dt);
}

/// Velocity changes `Δu` applied with the move they make within the
/// step: `u += Δu`, `r += Δt Δu`.
fn kick<const D: usize>(p: &mut Particles<D>, changes: &[Vector<D>], dt: f64) {
    p.velocities
        .par_iter_mut()
        .zip(p.positions.par_iter_mut())
        .zip(changes.par_iter())
        .for_each(|((u, x), du)| {
            *u += du;
            *x += du * dt;
        });
}

/// Number density, velocity divergence (of the pressure equation's source) and free-surface
/// flags at the current positions and velocities.
pub(crate) fn update_surface<const D: usize>(
    prm: &Params<D>,
    c: &Constants,
    p: &mut Particles<D>,
    w: &mut Workspace<D>,
) {
    let l0 = prm.spacing;
    let re = prm.re_number_density * l0;
    let n = p.len();
    w.divergence.resize(n, 0.0);
    w.pressure_neighbors.resize(n, [0; 3]);
    let radii = DensityRadii {
        re,
        re_div: prm.re_gradient * l0,
        re_count: prm.re_laplacian * l0,
        re_kept: w.kept_radius(prm),
    };
    operators::number_density_and_divergence(
        pairs!(p, w),
        radii,
        c.n0_gradient,
        &p.velocities,
        &mut p.number_density,
        &mut w.divergence,
        &mut w.pressure_neighbors,
    );
    operators::density_rate_divergence(
        pairs!(p, w),
        re,
        c.n0,
        prm.source_model,
        &p.velocities,
        &p.number_density,
        &mut w.divergence,
    );
    let t = SurfaceThresholds {
        n_low: prm.surface_n_low,
        n_high: prm.surface_n_high,
        alpha: prm.surface_alpha,
    };
    free_surface::detect(pairs!(p, w), re, c.n0, &p.number_density, t, &mut p.surface);
}

/// The pressure Poisson equation, assembled into the workspace's system.
fn assemble<const D: usize>(
    prm: &Params<D>,
    c: &Constants,
    tank: &Tank<D>,
    p: &Particles<D>,
    w: &mut Workspace<D>,
) {
    let l0 = prm.spacing;
    let k = PpeCoefficients {
        re: prm.re_laplacian * l0,
        re_kept: w.kept_radius(prm),
        laplacian: 2.0 * D as f64 / (c.n0_laplacian * c.lambda),
        n0: c.n0,
        density: prm.density,
        time_step: prm.time_step,
        gamma: prm.source_gamma,
        compressibility: prm.compressibility,
    };
    w.system.assemble(
        pairs!(p, w),
        &p.surface,
        &w.pressure_neighbors,
        &p.number_density,
        &w.divergence,
        &p.pressure,
        &p.solution,
        k,
        (tank.min, tank.max),
        l0,
    );
}

/// The solution at every particle (0 off the unknowns), kept as the next solve's warm start:
/// the solution itself, not the pressure clamped from it, which cuts off the negative pressures
/// near the surface and so starts the next solve further from its answer. Then the pressure of
/// every particle: the solution, clamped at 0 (`clamp_negative_pressure`); a dummy carries its
/// wall particle's.
fn set_pressures<const D: usize>(prm: &Params<D>, p: &mut Particles<D>, w: &Workspace<D>) {
    let (row_of, x) = (&w.system.row_of, &w.system.x);
    p.solution
        .par_iter_mut()
        .zip(row_of.par_iter())
        .for_each(|(s, &r)| *s = if r == u32::MAX { 0.0 } else { x[r as usize] });
    let clamp = prm.clamp_negative_pressure;
    let (solution, wall_of) = (&p.solution, &p.wall_of);
    p.pressure.par_iter_mut().enumerate().for_each(|(i, q)| {
        let s = match wall_of[i] {
            u32::MAX => solution[i],
            w => solution[w as usize],
        };
        *q = if clamp { s.max(0.0) } else { s };
    });
}

/// The pressure-gradient correction: `u = u* − (Δt/ρ)∇p`, `r = r* + Δt (u − u*)`.
fn correct<const D: usize>(
    prm: &Params<D>,
    c: &Constants,
    p: &mut Particles<D>,
    w: &mut Workspace<D>,
) {
    let (l0, dt) = (prm.spacing, prm.time_step);
    let re = prm.re_gradient * l0;
    let field = if prm.gradient_model == GradientModel::Cmps {
        w.scalars.resize(p.len(), 0.0);
        operators::excess_over_minimum(pairs!(p, w), re, &p.pressure, &p.wall_of, &mut w.scalars);
        &w.scalars
    } else {
        &p.pressure
    };
    operators::gradient(
        pairs!(p, w),
        re,
        c.n0_gradient,
        prm.gradient_model,
        field,
        &mut w.vectors,
    );
    let f = dt / prm.density;
    p.velocities
        .par_iter_mut()
        .zip(p.positions.par_iter_mut())
        .zip(w.vectors.par_iter())
        .zip(p.kind.par_iter())
        .for_each(|(((u, x), grad), k)| {
            if *k == Kind::Fluid {
                let du = grad * (-f);
                *u += du;
                *x += du * dt;
            }
        });
}

/// The dynamic stabilisation (off when `stabilization_distance` is 0), after the correction:
/// the positions before it are `r* = r + (Δt²/ρ) ∇p`, with the gradient the correction left in
/// the workspace's vectors.
fn stabilize<const D: usize>(
    prm: &Params<D>,
    c: &Constants,
    p: &mut Particles<D>,
    w: &mut Workspace<D>,
) {
    if !(prm.stabilization_distance > 0.0) {
        return;
    }
    let (l0, dt) = (prm.spacing, prm.time_step);
    let f = dt * dt / prm.density;
    w.before.resize(p.len(), Vector::<D>::zeros());
    w.before
        .par_iter_mut()
        .zip(p.positions.par_iter())
        .zip(w.vectors.par_iter())
        .for_each(|((b, x), grad)| *b = x + grad * f);
    stabilization::velocity_changes(
        pairs!(p, w),
        &w.before,
        prm.stabilization_distance * l0,
        c.n0,
        dt,
        &mut w.vectors,
    );
    kick(p, &w.vectors, dt);
}

/// The wall guard, the step's last move (off when `wall_clearance` is 0).
fn guard_walls<const D: usize>(
    prm: &Params<D>,
    tank: &Tank<D>,
    p: &mut Particles<D>,
    w: &mut Workspace<D>,
) {
    if !(prm.wall_clearance > 0.0) {
        return;
    }
    let l0 = prm.spacing;
    let (cell_of, near) = (w.grid.cell_of(), &tank.near_solid);
    let guarded = wall_guard::apply(
        pairs!(p, w),
        |i| near[cell_of[i] as usize],
        &p.wall_of,
        l0,
        prm.re_number_density * l0,
        prm.wall_clearance * l0,
        &mut p.velocities,
        &mut w.vectors,
    );
    if guarded > 0 {
        p.positions
            .par_iter_mut()
            .zip(w.vectors.par_iter())
            .for_each(|(x, dx)| *x += dx);
    }
}

/// The end-of-step check; a spill is looked for only when it finds a particle out of bounds (a
/// pass over the particles of its own every step would find nothing almost always).
fn check_and_spill<const D: usize>(
    prm: &Params<D>,
    tank: &Tank<D>,
    p: &mut Particles<D>,
) -> Result<(), String> {
    let checked = check(prm, tank, p);
    if checked.is_err() && spill::take(prm, tank, p) > 0 {
        return check(prm, tank, p);
    }
    checked
}

/// Stops the run on a non-finite value, an escaped particle or a Courant number beyond the
/// limit, naming the first offending particle by its index in the caller's arrays. Spilled
/// particles (parked outside the domain) pass.
fn check<const D: usize>(prm: &Params<D>, tank: &Tank<D>, p: &Particles<D>) -> Result<(), String> {
    let (lo, hi) = (tank.min, tank.max);
    let umax = prm.courant_max * prm.spacing / prm.time_step;
    // Without short circuits (a comparison with NaN is false, so a non-finite position
    // fails the domain test and a non-finite velocity the speed test): the test of a
    // particle is a few vector instructions instead of a branch per component.
    let umax2 = umax * umax;
    let bad = |x: &Vector<D>, u: &Vector<D>, k: &Kind| {
        let mut ok = u.norm_squared() <= umax2;
        for d in 0..D {
            ok &= (x[d] >= lo[d]) & (x[d] <= hi[d]);
        }
        !ok && *k != Kind::Spilled
    };
    // In chunks: an item-by-item parallel search costs more than the test itself.
    let chunk = crate::parallel::CHUNK;
    let first = p
        .positions
        .par_chunks(chunk)
        .zip(p.velocities.par_chunks(chunk))
        .zip(p.kind.par_chunks(chunk))
        .enumerate()
        .filter_map(|(c, ((xs, us), ks))| {
            let k = xs
                .iter()
                .zip(us)
                .zip(ks)
                .position(|((x, u), k)| bad(x, u, k))?;
            Some(c * chunk + k)
        })
        .min();
    let Some(i) = first else { return Ok(()) };
    let (x, u) = (p.positions[i], p.velocities[i]);
    let what = if x.iter().chain(u.iter()).any(|v| !v.is_finite()) {
        "has a non-finite position or velocity".to_string()
    } else if tank.outside(&x) {
        "left the tank domain".to_string()
    } else {
        format!(
            "moves at {:.4} m/s, Courant number {:.4} > courant_max {}",
            u.norm(),
            u.norm() * prm.time_step / prm.spacing,
            Number(prm.courant_max)
        )
    };
    Err(format!(
        "particle {} ({:?}) at {:?} with velocity {:?} {what}",
        p.order[i],
        p.kind[i],
        x.as_slice(),
        u.as_slice()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The end-of-step check names the particle and what is wrong with it: a non-finite
    /// position or velocity, a position outside the domain, or a speed beyond `courant_max`
    /// (and lets a particle at the edge of each limit pass).
    #[test]
    fn check_names_the_offending_particle() {
        let l0 = 0.01;
        let pos: Vec<Vector<2>> = (0..25)
            .map(|k| Vector::<2>::new((k % 5) as f64 * l0, (k / 5) as f64 * l0))
            .collect();
        let n = pos.len();
        let (lo, hi) = (Vector::<2>::repeat(-0.1), Vector::<2>::repeat(0.1));
        let params = Params::new(l0, 1e-3, Vector::<2>::new(0.0, -9.81));
        let umax = params.courant_max * l0 / params.time_step;
        let tank = Tank::new(lo, hi, f64::INFINITY);
        let make = || {
            Particles::new(
                pos.clone(),
                vec![Vector::<2>::zeros(); n],
                vec![Kind::Fluid; n],
            )
        };
        assert!(check(&params, &tank, &make()).is_ok());
        let message = |change: &dyn Fn(&mut Particles<2>)| {
            let mut p = make();
            change(&mut p);
            check(&params, &tank, &p).err()
        };
        let i = 7;
        type Change<'a> = &'a dyn Fn(&mut Particles<2>);
        let cases: [(Change, Option<&str>); 7] = [
            (&|s| s.velocities[i][1] = f64::NAN, Some("non-finite")),
            (&|s| s.positions[i][0] = f64::INFINITY, Some("non-finite")),
            (
                &|s| s.positions[i][1] = -0.1000001,
                Some("left the tank domain"),
            ),
            (&|s| s.positions[i][0] = 0.1, None),
            (
                &|s| s.velocities[i][0] = 1.001 * umax,
                Some("Courant number"),
            ),
            (&|s| s.velocities[i][0] = -0.999 * umax, None),
            (
                &|s| s.velocities[i] = Vector::<2>::repeat(0.75 * umax),
                Some("Courant number"),
            ),
        ];
        for (change, want) in cases {
            let got = message(change);
            match want {
                None => assert_eq!(got, None),
                Some(w) => {
                    let m = got.expect("an error");
                    assert!(m.contains(w) && m.contains("particle 7 "), "{m}");
                }
            }
        }
    }
}
