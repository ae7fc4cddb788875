//! One semi-implicit MPS time step:
//! neighbours → explicit prediction → collision → number density and free surface →
//! PPE assembly and PCG solve → pressure-gradient correction → checks → probes.

use crate::collision;
use crate::error::Error;
use crate::free_surface::{self, SurfaceThresholds};
use crate::motion;
use crate::operator_sums::DensityRadii;
use crate::operators::{self, Particles};
use crate::particles::Kind;
use crate::pressure::PpeCoefficients;
use crate::simulation::Simulation;
use crate::wall_guard;
use crate::PreconditionerKind;
use crate::Vector;
use rayon::prelude::*;
use std::time::Instant;

/// Steps between two re-sorts of the particles by cell.
pub const REORDER_INTERVAL: u64 = 50;

/// Wall-clock seconds spent in each phase.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PhaseTimes {
    pub neighbors: f64,
    pub explicit: f64,
    pub collision: f64,
    pub surface: f64,
    pub assembly: f64,
    /// Preconditioner set-up (multigrid hierarchy or Jacobi diagonal).
    pub precondition: f64,
    pub solve: f64,
    pub correction: f64,
    pub probes: f64,
}

impl PhaseTimes {
    pub fn add(&mut self, o: &PhaseTimes) {
        self.neighbors += o.neighbors;
        self.explicit += o.explicit;
        self.collision += o.collision;
        self.surface += o.surface;
        self.assembly += o.assembly;
        self.precondition += o.precondition;
        self.solve += o.solve;
        self.correction += o.correction;
        self.probes += o.probes;
    }

    pub fn total(&self) -> f64 {
        self.neighbors
            + self.explicit
            + self.collision
            + self.surface
            + self.assembly
            + self.precondition
            + self.solve
            + self.correction
            + self.probes
    }

    /// `(name, seconds)` pairs in step order.
    pub fn named(&self) -> [(&'static str, f64); 9] {
        [
            ("neighbors", self.neighbors),
            ("explicit", self.explicit),
            ("collision", self.collision),
            ("surface", self.surface),
            ("assembly", self.assembly),
            ("precondition", self.precondition),
            ("solve", self.solve),
            ("correction", self.correction),
            ("probes", self.probes),
        ]
    }
}

/// What the last step did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepStats {
    pub pcg_iterations: usize,
    pub pcg_residual: f64,
    /// Unknowns of the pressure equation.
    pub unknowns: usize,
    /// Entries of the pressure matrix, without the padding of its rows (see `csr::ROW_MULTIPLE`).
    pub matrix_entries: usize,
    /// Entries of the neighbour lists (pairs counted from both sides; dummies have none).
    pub neighbor_pairs: usize,
    pub surface_particles: usize,
    /// Unknowns in bodies without a free surface (given the compressible term).
    pub enclosed_particles: usize,
    /// `max |u| Δt / l0` after the step.
    pub courant: f64,
    pub seconds: PhaseTimes,
}

/// The pressure solve of one step, kept for the caller (the PCG iterations per step are one of
/// the figures a run reports).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepRecord {
    /// The step's number: 1 for the step from t = 0 to Δt.
    pub step: u64,
    pub pcg_iterations: u32,
    /// Final relative residual `‖b − A x‖ / ‖b‖`.
    pub pcg_residual: f64,
}

fn lap(t: &mut Instant) -> f64 {
    let now = Instant::now();
    let s = now.duration_since(*t).as_secs_f64();
    *t = now;
    s
}

impl<const D: usize> Simulation<D> {
    /// Number density, velocity divergence (of the PPE's source) and free-surface flags at the
    /// current positions and velocities.
    pub(crate) fn update_surface(&mut self) {
        let l0 = self.params.spacing;
        let re = self.params.re_number_density * l0;
        let p = Particles {
            positions: &self.positions,
            kind: &self.kind,
            neighbors: &self.neighbors,
        };
        let n = self.positions.len();
        self.divergence.resize(n, 0.0);
        self.pressure_neighbors.resize(n, [0; 3]);
        operators::number_density_and_divergence(
            p,
            DensityRadii {
                re,
                re_div: self.params.re_gradient * l0,
                re_count: self.params.re_laplacian * l0,
                re_kept: self.kept_radius(),
            },
            self.constants.n0_gradient,
            &self.velocities,
            &mut self.number_density,
            &mut self.divergence,
            &mut self.pressure_neighbors,
        );
        let t = SurfaceThresholds {
            n_low: self.params.surface_n_low,
            n_high: self.params.surface_n_high,
            alpha: self.params.surface_alpha,
        };
        free_surface::detect(
            p,
            re,
            self.constants.n0,
            &self.number_density,
            t,
            &mut self.surface,
        );
    }

    /// Radius of the pressure matrix's entries kept in the preconditioner's rows, m.
    fn kept_radius(&self) -> f64 {
        let re = self.params.re_laplacian;
        self.params.spacing
            * match self.params.preconditioner {
                PreconditionerKind::Multigrid => self.multigrid.params().kept_radius.min(re),
                PreconditionerKind::Jacobi => re,
            }
    }

    fn solver_error(&self, message: String) -> Error {
        Error::Solver {
            time: self.time(),
            step: self.step_count,
            message,
        }
    }

    /// Advances one time step `Δt`.
    pub fn step(&mut self) -> Result<&StepStats, Error> {
        // Run on a pool thread, so that the many short parallel loops of a step fork from inside
        // the pool instead of each being injected from outside (which costs a thread hand-off).
        rayon::scope(|_| self.step_in_pool())?;
        Ok(&self.last)
    }

    pub(crate) fn step_in_pool(&mut self) -> Result<(), Error> {
        let mut clock = Instant::now();
        let mut sec = PhaseTimes::default();
        let prm = self.params.clone();
        let (l0, dt) = (prm.spacing, prm.time_step);
        let c = self.constants;

        // 1. Neighbour lists at r^n (every REORDER_INTERVAL steps the particles are first
        //    re-sorted by cell).
        if self.step_count.is_multiple_of(REORDER_INTERVAL) {
            self.reorder();
        }
        let radius = prm.max_radius();
        if let Err(i) = self.grid.build(&self.positions) {
            return Err(self.solver_error(format!(
                "particle {} ({:?}) at {:?} is outside the tank domain",
                self.order[i],
                self.kind[i],
                self.positions[i].as_slice()
            )));
        }
        let kind = &self.kind;
        self.neighbors
            .build(&self.grid, &self.positions, radius, |i| {
                !kind[i].has_pressure()
            });
        sec.neighbors = lap(&mut clock);

        // 2. Explicit prediction: u* = u + Δt (ν ∇²u + g), r* = r + Δt u*.
        let re_lap = prm.re_laplacian * l0;
        operators::laplacian_vector(
            Particles {
                positions: &self.positions,
                kind: &self.kind,
                neighbors: &self.neighbors,
            },
            re_lap,
            c.n0_laplacian,
            c.lambda,
            &self.velocities,
            &mut self.work_vec,
        );
        let (nu, g) = (prm.viscosity, prm.gravity);
        // Body force: gravity at rest, the forces of the tank-fixed frame when the tank moves
        // (`motion`).
        let frame = if self.motion.is_static() {
            None
        } else {
            let k = self
                .motion
                .state(self.time())
                .map_err(|m| self.solver_error(m))?;
            Some((k, motion::embed(&g), self.motion.pivot))
        };
        self.velocities
            .par_iter_mut()
            .zip(self.positions.par_iter_mut())
            .zip(self.work_vec.par_iter())
            .zip(self.kind.par_iter())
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
        sec.explicit = lap(&mut clock);

        // 3. Collision correction.
        if prm.collision_distance > 0.0 {
            collision::corrections(
                Particles {
                    positions: &self.positions,
                    kind: &self.kind,
                    neighbors: &self.neighbors,
                },
                &self.velocities,
                prm.collision_distance * l0,
                prm.collision_coefficient,
                &mut self.work_vec,
            );
            self.velocities
                .par_iter_mut()
                .zip(self.positions.par_iter_mut())
                .zip(self.work_vec.par_iter())
                .for_each(|((u, x), du)| {
                    *u += du;
                    *x += du * dt;
                });
        }
        sec.collision = lap(&mut clock);

        // 4. Number density n* and the free surface.
        self.update_surface();
        sec.surface = lap(&mut clock);

        // 5. Pressure Poisson equation.
        let k = PpeCoefficients {
            re: re_lap,
            re_kept: self.kept_radius(),
            laplacian: 2.0 * D as f64 / (c.n0_laplacian * c.lambda),
            n0: c.n0,
            density: prm.density,
            time_step: dt,
            gamma: prm.source_gamma,
            compressibility: prm.compressibility,
        };
        let view = Particles {
            positions: &self.positions,
            kind: &self.kind,
            neighbors: &self.neighbors,
        };
        self.system.assemble(
            view,
            &self.surface,
            &self.pressure_neighbors,
            &self.number_density,
            &self.divergence,
            &self.pressure,
            &self.solution,
            k,
            (self.domain_min, self.domain_max),
            l0,
        );
        sec.assembly = lap(&mut clock);
        self.setup_preconditioner();
        sec.precondition = lap(&mut clock);
        let info = self
            .preconditioned_solve()
            .map_err(|e| self.solver_error(e.to_string()))?;
        sec.solve = lap(&mut clock);

        // 6. Pressure of every particle (clamped; a dummy carries its wall particle's), then
        //    the correction u = u* − (Δt/ρ)∇p, r = r* + Δt (u − u*).
        // The solution at every particle (0 off the unknowns), kept as the next solve's warm
        // start: the solution itself, which takes fewer PCG iterations than the pressure
        // clamped from it (the clamp cuts the negative pressures near the surface off: in the
        // seed's sway case at l0 = 20 mm over 3 s, 11.67 iterations per step against 13.02) or
        // a linear extrapolation of the last two solutions (12.01: best at rest, it extrapolates
        // the pressure's step-to-step noise in a developed flow).
        let (row_of, x) = (&self.system.row_of, &self.system.x);
        self.solution
            .par_iter_mut()
            .zip(row_of.par_iter())
            .for_each(|(s, &r)| *s = if r == u32::MAX { 0.0 } else { x[r as usize] });
        let clamp = prm.clamp_negative_pressure;
        let (solution, wall_of) = (&self.solution, &self.wall_of);
        self.pressure.par_iter_mut().enumerate().for_each(|(i, p)| {
            let s = match wall_of[i] {
                u32::MAX => solution[i],
                w => solution[w as usize],
            };
            *p = if clamp { s.max(0.0) } else { s };
        });
        operators::gradient(
            Particles {
                positions: &self.positions,
                kind: &self.kind,
                neighbors: &self.neighbors,
            },
            prm.re_gradient * l0,
            c.n0_gradient,
            prm.gradient_model,
            &self.pressure,
            &mut self.work_vec,
        );
        let f = dt / prm.density;
        self.velocities
            .par_iter_mut()
            .zip(self.positions.par_iter_mut())
            .zip(self.work_vec.par_iter())
            .zip(self.kind.par_iter())
            .for_each(|(((u, x), grad), k)| {
                if *k == Kind::Fluid {
                    let du = grad * (-f);
                    *u += du;
                    *x += du * dt;
                }
            });
        if prm.wall_clearance > 0.0 {
            let (cell_of, near) = (self.grid.cell_of(), &self.near_solid);
            let guarded = wall_guard::apply(
                Particles {
                    positions: &self.positions,
                    kind: &self.kind,
                    neighbors: &self.neighbors,
                },
                |i| near[cell_of[i] as usize],
                &self.wall_of,
                l0,
                prm.re_number_density * l0,
                prm.wall_clearance * l0,
                &mut self.velocities,
                &mut self.work_vec,
            );
            if guarded > 0 {
                self.positions
                    .par_iter_mut()
                    .zip(self.work_vec.par_iter())
                    .for_each(|(x, dx)| *x += dx);
            }
        }
        self.step_count += 1;
        // A spill is looked for only when the check finds a particle out of bounds (a pass
        // over the particles of its own every step would find nothing almost always).
        let mut checked = self.check();
        if checked.is_err() && self.spill() > 0 {
            checked = self.check();
        }
        checked?;
        sec.correction = lap(&mut clock);

        // 7. Probes.
        if self.probes.due(self.time(), dt) {
            let t = self.time();
            self.probes
                .record(t, &self.grid, &self.positions, &self.kind, &self.pressure);
        }
        sec.probes = lap(&mut clock);

        let courant = self
            .velocities
            .par_iter()
            .map(|u| u.norm())
            .reduce(|| 0.0, f64::max)
            * dt
            / l0;
        self.last = StepStats {
            pcg_iterations: info.iterations,
            pcg_residual: info.residual,
            unknowns: self.system.n(),
            matrix_entries: self.system.entries,
            neighbor_pairs: self.neighbors.total(),
            surface_particles: self.surface.par_iter().filter(|s| **s).count(),
            enclosed_particles: self.system.enclosed,
            courant,
            seconds: sec,
        };
        self.step_log.push(StepRecord {
            step: self.step_count,
            pcg_iterations: info.iterations as u32,
            pcg_residual: info.residual,
        });
        self.stats.steps += 1;
        self.stats.pcg_iterations += info.iterations as u64;
        self.stats.seconds.add(&sec);
        Ok(())
    }

    /// Stops the run on a non-finite value, an escaped particle or a Courant number beyond the
    /// limit, naming the first offending particle by its index in the caller's arrays. Spilled
    /// particles (parked outside the domain) pass.
    fn check(&self) -> Result<(), Error> {
        let (lo, hi) = (self.domain_min, self.domain_max);
        let umax = self.params.courant_max * self.params.spacing / self.params.time_step;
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
        let first = self
            .positions
            .par_chunks(chunk)
            .zip(self.velocities.par_chunks(chunk))
            .zip(self.kind.par_chunks(chunk))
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
        let (x, u) = (self.positions[i], self.velocities[i]);
        let what = if x.iter().chain(u.iter()).any(|v| !v.is_finite()) {
            "has a non-finite position or velocity".to_string()
        } else if (0..D).any(|d| x[d] < lo[d] || x[d] > hi[d]) {
            "left the tank domain".to_string()
        } else {
            format!(
                "moves at {:.4} m/s, Courant number {:.4} > courant_max {}",
                u.norm(),
                u.norm() * self.params.time_step / self.params.spacing,
                self.params.courant_max
            )
        };
        Err(self.solver_error(format!(
            "particle {} ({:?}) at {:?} with velocity {:?} {what}",
            self.order[i],
            self.kind[i],
            x.as_slice(),
            u.as_slice()
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Params;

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
        let make = || {
            Simulation::new(
                params.clone(),
                pos.clone(),
                vec![Vector::<2>::zeros(); n],
                vec![Kind::Fluid; n],
                lo,
                hi,
            )
            .unwrap()
        };
        let sim = make();
        assert!(sim.check().is_ok());
        let message = |change: &dyn Fn(&mut Simulation<2>)| {
            let mut s = make();
            change(&mut s);
            s.check().err().map(|e| e.to_string())
        };
        let i = sim.order.iter().position(|&o| o == 7).unwrap();
        type Change<'a> = &'a dyn Fn(&mut Simulation<2>);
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

    /// The assembly writes the pressure matrix twice: by its upper triangle (`f64`), the PCG's
    /// operator, and in full rows (`f32`) for the preconditioner, which keep the entries of the
    /// neighbours within the kept radius (those larger than the kernel's value there: it falls
    /// with the distance) and lump the rest onto the diagonal, every row sum unchanged. On a
    /// disordered 2D block of fluid (its edge the free surface).
    #[test]
    fn the_preconditioners_rows_are_the_matrix_with_the_far_entries_lumped() {
        let l0 = 0.01;
        let mut rnd = crate::test_rng::uniform(5);
        let pos: Vec<Vector<2>> = (0..400)
            .map(|k| {
                let jitter = Vector::<2>::new(rnd() - 0.5, rnd() - 0.5) * 0.3 * l0;
                Vector::<2>::new((k % 20) as f64 * l0, (k / 20) as f64 * l0) + jitter
            })
            .collect();
        let n = pos.len();
        let params = Params::new(l0, 1e-4, Vector::<2>::new(0.0, -9.81));
        let (lo, hi) = (Vector::<2>::repeat(-0.1), Vector::<2>::repeat(0.3));
        let kind = vec![Kind::Fluid; n];
        let mut sim =
            Simulation::new(params, pos, vec![Vector::<2>::zeros(); n], kind, lo, hi).unwrap();
        sim.step().unwrap();
        let m = &sim.system.matrix;
        let n = m.n();
        assert!(n > 100, "unknowns {n}");
        // The full matrix from its upper triangle.
        let mut full = vec![std::collections::BTreeMap::<u32, f64>::new(); n];
        for (r, row) in full.iter_mut().enumerate() {
            row.insert(r as u32, m.upper.diagonal()[r]);
        }
        for r in 0..n {
            let (uc, uv) = m.upper.row(r);
            for (&j, &v) in uc.iter().zip(uv).filter(|(_, &v)| v != 0.0) {
                assert!(j as usize > r);
                full[r].insert(j, v);
                full[j as usize].insert(r as u32, v);
            }
        }
        // The Laplacian's `2D / (n0 λ)` in 2D.
        let c = 4.0 / (sim.constants.n0_laplacian * sim.constants.lambda);
        let re = sim.params.re_laplacian * l0;
        let radius = sim.multigrid.params().kept_radius * l0;
        assert!(radius < re);
        let least_kept = c * crate::kernel::weight(radius, re);
        let (mut kept, mut lumped) = (0, 0);
        for (r, want) in full.iter().enumerate() {
            let (cols, vals) = m.rows.row(r);
            assert_eq!(cols[0] as usize, r);
            let got: std::collections::BTreeMap<u32, f32> = cols[1..]
                .iter()
                .zip(&vals[1..])
                .filter(|(_, &v)| v != 0.0)
                .map(|(&j, &v)| (j, v))
                .collect();
            let (mut lumped_sum, mut kept_here) = (0.0, 0);
            for (&j, &v) in want.iter().filter(|(&j, _)| j as usize != r) {
                if -v > least_kept {
                    assert_eq!(got.get(&j), Some(&(v as f32)), "row {r}, column {j}");
                    kept_here += 1;
                } else {
                    assert_eq!(got.get(&j), None, "row {r}, column {j}: {v}");
                    lumped_sum += v;
                    lumped += 1;
                }
            }
            assert_eq!(got.len(), kept_here, "row {r}");
            kept += kept_here;
            let diag = f64::from(vals[0]);
            let want_diag = m.upper.diagonal()[r] + lumped_sum;
            assert!(
                (diag - want_diag).abs() <= 1e-6 * want_diag.abs(),
                "row {r}: {diag} against {want_diag}"
            );
        }
        assert!(
            kept > 2 * n && lumped > n / 2,
            "{kept} kept, {lumped} lumped"
        );
    }
}
