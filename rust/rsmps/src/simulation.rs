//! The simulation state: particles, workspaces, clock, probes and statistics.

use crate::config::{Params, PreconditionerKind};
use crate::error::Error;
use crate::grid::CellGrid;
use crate::lattice::LatticeConstants;
use crate::linalg::multigrid::{Multigrid, MultigridParams};
use crate::linalg::pcg::{Jacobi, Pcg};
use crate::motion::{Dof, Kinematics, Motion};
use crate::neighbors::NeighborList;
use crate::particles::Kind;
use crate::pressure::PressureSystem;
use crate::probes::{ElevationProbe, ForceProbe, PressureProbe, Probe, ProbeSet};
use crate::step::{PhaseTimes, StepRecord, StepStats};
use crate::Vector;

/// Reference constants of the full lattice, one per radius.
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

/// Totals over the run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunStats {
    pub steps: u64,
    pub pcg_iterations: u64,
    pub seconds: PhaseTimes,
}

/// An MPS simulation in `D` dimensions, in the tank frame.
pub struct Simulation<const D: usize> {
    pub(crate) params: Params<D>,
    pub(crate) positions: Vec<Vector<D>>,
    pub(crate) velocities: Vec<Vector<D>>,
    pub(crate) kind: Vec<Kind>,
    pub(crate) pressure: Vec<f64>,
    /// The pressure equation's last solution at each particle, Pa, unclamped (0 where the
    /// particle was not an unknown): the next solve's warm start (see `step`).
    pub(crate) solution: Vec<f64>,
    pub(crate) number_density: Vec<f64>,
    /// Velocity divergence of u* at fluid and wall particles, 1/s (the PPE's source), step
    /// scratch.
    pub(crate) divergence: Vec<f64>,
    /// Neighbours carrying a pressure within the Laplacian radius at `r*`: all, those after the
    /// particle and those within the preconditioner's kept radius (step scratch: the bounds on
    /// the row lengths of the pressure equation's two forms).
    pub(crate) pressure_neighbors: Vec<[u32; 3]>,
    pub(crate) surface: Vec<bool>,
    /// For each dummy particle the wall particle whose pressure it carries (`u32::MAX` for
    /// fluid and wall particles, and for a dummy with no wall particle near it).
    pub(crate) wall_of: Vec<u32>,
    /// Per grid cell: whether a wall or dummy particle lies in it or next to it (walls and
    /// dummies are at rest in the tank frame, so this is set once). Fluid particles in the
    /// other cells have no solid neighbour, which the wall guard skips.
    pub(crate) near_solid: Vec<bool>,
    /// Internal index → index in the caller's arrays: particles are kept sorted by cell (for
    /// cache locality) and every accessor returns the caller's order.
    pub(crate) order: Vec<u32>,
    /// Scratch of [`Simulation::reorder`].
    reorder_done: Vec<bool>,
    reorder_inverse: Vec<u32>,
    pub(crate) domain_min: Vector<D>,
    pub(crate) domain_max: Vector<D>,
    /// Fluid particles spilled over an open tank's walls so far (see [`Simulation::spill`]).
    pub(crate) spilled: usize,
    pub(crate) constants: Constants,
    pub(crate) grid: CellGrid<D>,
    pub(crate) neighbors: NeighborList,
    pub(crate) work_vec: Vec<Vector<D>>,
    pub(crate) system: PressureSystem<D>,
    pub(crate) pcg: Pcg,
    pub(crate) jacobi: Jacobi,
    pub(crate) multigrid: Multigrid<D>,
    pub(crate) probes: ProbeSet<D>,
    pub(crate) motion: Motion,
    pub(crate) step_count: u64,
    pub(crate) last: StepStats,
    /// One record per step not yet taken by the caller.
    pub(crate) step_log: Vec<StepRecord>,
    pub(crate) stats: RunStats,
}

/// `v[k] = old v[perm[k]]` for every `k`, in place by following the permutation's cycles
/// (`done` is scratch of `v.len()`).
fn permute<T: Copy>(v: &mut [T], perm: &[u32], done: &mut [bool]) {
    assert!(
        v.len() == perm.len() && done.len() == perm.len(),
        "permute: lengths"
    );
    done.iter_mut().for_each(|d| *d = false);
    for start in 0..v.len() {
        if done[start] {
            continue;
        }
        let first = v[start];
        let mut j = start;
        loop {
            done[j] = true;
            let k = perm[j] as usize;
            if k == start {
                v[j] = first;
                break;
            }
            v[j] = v[k];
            j = k;
        }
    }
}

/// The nearest wall particle of every dummy (ties to the lower index). Walls and dummies are at
/// rest in the tank frame, so this is computed once.
fn nearest_walls<const D: usize>(
    grid: &CellGrid<D>,
    positions: &[Vector<D>],
    kind: &[Kind],
    params: &Params<D>,
) -> Vec<u32> {
    use rayon::prelude::*;
    let l0 = params.spacing;
    let reach_m = (params.re_number_density * (D as f64).sqrt() + 1.0) * l0;
    let reach = (reach_m / grid.cell_size()).ceil() as usize + 1;
    (0..positions.len())
        .into_par_iter()
        .map(|i| {
            if kind[i] != Kind::Dummy {
                return u32::MAX;
            }
            let mut best = (f64::INFINITY, u32::MAX);
            grid.for_each_near(&positions[i], reach, |j| {
                if kind[j] == Kind::Wall {
                    let d = (positions[j] - positions[i]).norm_squared();
                    if d < best.0 || (d == best.0 && (j as u32) < best.1) {
                        best = (d, j as u32);
                    }
                }
            });
            best.1
        })
        .collect()
}

impl<const D: usize> Simulation<D> {
    /// A simulation of the given particles (all arrays of equal length) in the box
    /// `[domain_min, domain_max]` (m), which must contain every particle.
    pub fn new(
        params: Params<D>,
        positions: Vec<Vector<D>>,
        velocities: Vec<Vector<D>>,
        kind: Vec<Kind>,
        domain_min: Vector<D>,
        domain_max: Vector<D>,
    ) -> Result<Self, Error> {
        params.validate()?;
        let n = positions.len();
        if velocities.len() != n || kind.len() != n {
            return Err(Error::InvalidInput(format!(
                "positions ({n}), velocities ({}) and kind ({}) must have the same length",
                velocities.len(),
                kind.len()
            )));
        }
        if n >= u32::MAX as usize {
            return Err(Error::InvalidInput(format!("too many particles: {n}")));
        }
        if !kind.contains(&Kind::Fluid) {
            return Err(Error::InvalidInput("no fluid particle".into()));
        }
        if (0..D).any(|d| !(domain_max[d] > domain_min[d])) {
            return Err(Error::InvalidInput(format!(
                "domain_max {:?} must exceed domain_min {:?} on every axis",
                domain_max.as_slice(),
                domain_min.as_slice()
            )));
        }
        for (i, (x, u)) in positions.iter().zip(&velocities).enumerate() {
            if x.iter().chain(u.iter()).any(|v| !v.is_finite()) {
                return Err(Error::InvalidInput(format!(
                    "particle {i} has a non-finite value"
                )));
            }
            if (0..D).any(|d| x[d] < domain_min[d] || x[d] > domain_max[d]) {
                return Err(Error::InvalidInput(format!(
                    "particle {i} at {:?} lies outside the domain",
                    x.as_slice()
                )));
            }
        }
        let l0 = params.spacing;
        let nd = LatticeConstants::full::<D>(l0, params.re_number_density * l0);
        let gr = LatticeConstants::full::<D>(l0, params.re_gradient * l0);
        let lap = LatticeConstants::full::<D>(l0, params.re_laplacian * l0);
        let constants = Constants {
            n0: nd.n0,
            n0_gradient: gr.n0,
            n0_laplacian: lap.n0,
            lambda: lap.lambda,
        };
        let radius = params.max_radius();
        let mut grid = CellGrid::new(
            domain_min,
            crate::spill::grid_top(domain_max, radius),
            radius,
        );
        let mut neighbors = NeighborList::default();
        grid.build(&positions)
            .expect("particles were checked to lie inside the domain");
        neighbors.build(&grid, &positions, radius, |i| !kind[i].has_pressure());
        let wall_of = nearest_walls(&grid, &positions, &kind, &params);
        let mut near_solid = Vec::new();
        grid.mark_near(|j| kind[j] != Kind::Fluid, &mut near_solid);
        let multigrid = Multigrid::new(MultigridParams::default());
        let mut sim = Simulation {
            params,
            velocities,
            kind,
            pressure: vec![0.0; n],
            solution: vec![0.0; n],
            number_density: vec![0.0; n],
            divergence: vec![0.0; n],
            pressure_neighbors: vec![[0; 3]; n],
            surface: vec![false; n],
            wall_of,
            near_solid,
            order: (0..n as u32).collect(),
            reorder_done: Vec::new(),
            reorder_inverse: Vec::new(),
            domain_min,
            domain_max,
            spilled: 0,
            constants,
            grid,
            neighbors,
            work_vec: vec![Vector::<D>::zeros(); n],
            system: PressureSystem::default(),
            pcg: Pcg::default(),
            jacobi: Jacobi::default(),
            multigrid,
            probes: ProbeSet::default(),
            motion: Motion::default(),
            step_count: 0,
            last: StepStats::default(),
            step_log: Vec::new(),
            stats: RunStats::default(),
            positions,
        };
        sim.reorder();
        sim.update_surface();
        Ok(sim)
    }

    pub fn params(&self) -> &Params<D> {
        &self.params
    }

    pub fn constants(&self) -> Constants {
        self.constants
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.step_count as f64 * self.params.time_step
    }

    pub fn step_count(&self) -> u64 {
        self.step_count
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Positions, m, in the order the particles were given.
    pub fn positions(&self) -> Vec<Vector<D>> {
        self.in_caller_order(&self.positions)
    }

    pub fn velocities(&self) -> Vec<Vector<D>> {
        self.in_caller_order(&self.velocities)
    }

    pub fn kind(&self) -> Vec<Kind> {
        self.in_caller_order(&self.kind)
    }

    /// Pressure, Pa (0 for surface particles; a dummy carries its wall particle's).
    pub fn pressure(&self) -> Vec<f64> {
        self.in_caller_order(&self.pressure)
    }

    pub fn number_density(&self) -> Vec<f64> {
        self.in_caller_order(&self.number_density)
    }

    pub fn free_surface(&self) -> Vec<bool> {
        self.in_caller_order(&self.surface)
    }

    pub(crate) fn in_caller_order<T: Copy>(&self, internal: &[T]) -> Vec<T> {
        let mut out = internal.to_vec();
        for (i, &o) in self.order.iter().enumerate() {
            out[o as usize] = internal[i];
        }
        out
    }

    /// Sorts the particles by cell of the grid (for locality of every neighbour loop). Leaves
    /// the order alone if a particle is outside the grid (the next step reports it). Permutes
    /// in place, cycle by cycle, with scratch kept between calls: no allocation once warm.
    pub(crate) fn reorder(&mut self) {
        if self.grid.build(&self.positions).is_err() {
            return;
        }
        let perm = self.grid.cell_order();
        let n = perm.len();
        let (done, inverse) = (&mut self.reorder_done, &mut self.reorder_inverse);
        inverse.resize(n, 0);
        for (new, &old) in perm.iter().enumerate() {
            inverse[old as usize] = new as u32;
        }
        done.resize(n, false);
        permute(&mut self.positions, perm, done);
        permute(&mut self.velocities, perm, done);
        permute(&mut self.kind, perm, done);
        permute(&mut self.pressure, perm, done);
        permute(&mut self.solution, perm, done);
        permute(&mut self.number_density, perm, done);
        permute(&mut self.surface, perm, done);
        permute(&mut self.order, perm, done);
        permute(&mut self.wall_of, perm, done);
        for w in &mut self.wall_of {
            if *w != u32::MAX {
                *w = inverse[*w as usize];
            }
        }
    }

    pub fn last_step(&self) -> &StepStats {
        &self.last
    }

    pub fn stats(&self) -> &RunStats {
        &self.stats
    }

    pub fn preconditioner(&self) -> PreconditionerKind {
        self.params.preconditioner
    }

    /// Adds a wall pressure sensor; returns its index. `radius` in m.
    pub fn add_pressure_probe(
        &mut self,
        position: Vector<D>,
        normal: Vector<D>,
        radius: f64,
    ) -> Result<usize, Error> {
        if (0..D).any(|d| position[d] < self.domain_min[d] || position[d] > self.domain_max[d]) {
            return Err(Error::InvalidInput(format!(
                "probe position {:?} lies outside the domain",
                position.as_slice()
            )));
        }
        let probe =
            PressureProbe::new(position, normal, radius, self.params.spacing).ok_or_else(|| {
                Error::InvalidInput(format!(
                    "probe needs a non-zero normal and a radius > 0 (normal {:?}, radius {radius})",
                    normal.as_slice()
                ))
            })?;
        self.push_probe(Probe::Pressure(probe))
    }

    fn push_probe(&mut self, probe: Probe<D>) -> Result<usize, Error> {
        if !self.probes.times.is_empty() {
            return Err(Error::InvalidInput(
                "probes must be added before sampling starts".into(),
            ));
        }
        self.probes.probes.push(probe);
        Ok(self.probes.probes.len() - 1)
    }

    /// Adds a wave gauge on the vertical line through `line` (x in 2D, (x, y) in 3D, m) with
    /// weight length `radius` (m); it scans from the tank floor below the line (the lowest wall
    /// particle within half a spacing of the line) to the top of the domain.
    pub fn add_elevation_probe(&mut self, line: &[f64], radius: f64) -> Result<usize, Error> {
        let l0 = self.params.spacing;
        if line.len() != D - 1 || line.iter().any(|v| !v.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "a wave gauge needs {} horizontal coordinates, got {line:?}",
                D - 1
            )));
        }
        if !(radius.is_finite() && radius > 0.0) {
            return Err(Error::InvalidInput(format!(
                "wave gauge radius {radius} must be > 0"
            )));
        }
        let near = |x: &Vector<D>| (0..D - 1).all(|d| (x[d] - line[d]).abs() <= 0.5 * l0);
        let floor = self
            .positions
            .iter()
            .zip(&self.kind)
            .filter(|(x, k)| **k == Kind::Wall && near(x))
            .map(|(x, _)| x[D - 1])
            .fold(f64::INFINITY, f64::min);
        if !floor.is_finite() {
            return Err(Error::InvalidInput(format!(
                "no floor (wall particle) below the wave gauge at {line:?}"
            )));
        }
        let mut base = Vector::<D>::zeros();
        for d in 0..D - 1 {
            base[d] = line[d];
        }
        base[D - 1] = floor + l0;
        let top = self.domain_max[D - 1];
        self.push_probe(Probe::Elevation(ElevationProbe::new(base, radius, top, l0)))
    }

    /// Adds a force probe on the outermost wall plane along `axis` at its low (`side < 0`) or
    /// high (`side > 0`) end.
    pub fn add_force_probe(&mut self, axis: usize, side: i32) -> Result<usize, Error> {
        if axis >= D || side == 0 {
            return Err(Error::InvalidInput(format!(
                "force probe: axis {axis} must be < {D} and side ±1, got {side}"
            )));
        }
        let walls = self
            .positions
            .iter()
            .zip(&self.kind)
            .filter(|(_, k)| **k == Kind::Wall);
        let coords = walls.map(|(x, _)| x[axis]);
        let plane = if side < 0 {
            coords.fold(f64::INFINITY, f64::min)
        } else {
            coords.fold(f64::NEG_INFINITY, f64::max)
        };
        if !plane.is_finite() {
            return Err(Error::InvalidInput(
                "force probe: there are no wall particles".into(),
            ));
        }
        let l0 = self.params.spacing;
        self.push_probe(Probe::Force(ForceProbe { axis, plane, l0 }))
    }

    /// Sets the tank motion (replacing any before). In 2D only sway, heave and pitch are allowed.
    pub fn set_motion(&mut self, motion: Motion) -> Result<(), Error> {
        let dofs = motion
            .harmonics
            .iter()
            .map(|h| h.dof)
            .chain(motion.table.iter().map(|t| t.0));
        for dof in dofs {
            if D == 2 && !dof.in_plane() {
                return Err(Error::InvalidInput(format!(
                    "motion: {dof} is not possible in 2D (x, z): use sway, heave or pitch"
                )));
            }
        }
        for h in &motion.harmonics {
            let v = [h.amplitude, h.omega, h.phase, h.ramp];
            if v.iter().any(|x| !x.is_finite()) || h.ramp < 0.0 || h.omega < 0.0 {
                return Err(Error::InvalidInput(format!(
                    "motion: {} needs finite amplitude, omega ≥ 0, phase and ramp ≥ 0, got {h:?}",
                    h.dof
                )));
            }
        }
        if D == 2 && motion.pivot[1] != 0.0 {
            return Err(Error::InvalidInput("motion: a 2D pivot has no y".into()));
        }
        self.motion = motion;
        Ok(())
    }

    /// The tank's kinematics at `t` (s).
    pub fn motion_state(&self, t: f64) -> Result<Kinematics, Error> {
        self.motion.state(t).map_err(|m| Error::Solver {
            time: t,
            step: self.step_count,
            message: m,
        })
    }

    /// Whether the tank moves.
    pub fn moving(&self) -> bool {
        !self.motion.is_static()
    }

    /// The DoFs the motion drives.
    pub fn motion_dofs(&self) -> Vec<Dof> {
        let mut v: Vec<Dof> = self.motion.harmonics.iter().map(|h| h.dof).collect();
        v.extend(self.motion.table.iter().map(|t| t.0));
        v
    }

    /// Seconds between probe samples (0: every step). The first sample is taken now.
    pub fn set_probe_interval(&mut self, interval: f64) -> Result<(), Error> {
        if !(interval.is_finite() && interval >= 0.0) {
            return Err(Error::InvalidInput(format!(
                "probe interval {interval} must be ≥ 0"
            )));
        }
        self.probes.set_interval(interval, self.time());
        Ok(())
    }

    pub fn probe_count(&self) -> usize {
        self.probes.probes.len()
    }

    /// Takes the buffered samples: `(times, values, validity)`, the latter two row-major
    /// `(samples, probes)`.
    pub fn take_probe_samples(&mut self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        (
            std::mem::take(&mut self.probes.times),
            std::mem::take(&mut self.probes.values),
            std::mem::take(&mut self.probes.validity),
        )
    }

    /// Takes the per-step records of the steps done since the last call (oldest first).
    pub fn take_step_log(&mut self) -> Vec<StepRecord> {
        self.step_log.drain(..).collect()
    }

    /// Steps until the simulated time reaches `t` (to within half a step), calling
    /// `interrupted` between steps; stops early (Ok) when it returns true.
    pub fn advance_to(
        &mut self,
        t: f64,
        mut interrupted: impl FnMut() -> bool + Send,
    ) -> Result<(), Error> {
        rayon::scope(|_| {
            while self.time() < t - 0.5 * self.params.time_step {
                self.step_in_pool()?;
                if interrupted() {
                    break;
                }
            }
            Ok(())
        })
    }

    /// Rows of each multigrid level and stored entries of each matrix (level 0: the pressure
    /// matrix) at the last step.
    pub fn multigrid_levels(&self) -> (Vec<usize>, Vec<usize>) {
        let mut nnz = vec![self.system.matrix.rows.nnz()];
        nnz.extend(self.multigrid.coarse_nnz());
        (self.multigrid.level_sizes(), nnz)
    }

    /// Rate of the PCG's product `y = A x` with the pressure matrix of the last step, by its
    /// upper triangle (best of `repeats`; an empty rate before the first step), for the
    /// benchmark's roofline.
    pub fn matvec_rate(&self, repeats: usize) -> crate::bandwidth::Rate {
        crate::bandwidth::matvec(&self.system.matrix.upper, repeats)
    }

    /// Seconds of one application of the preconditioner to the last step's right-hand side
    /// (best of `repeats`; 0 before the first step), for the benchmark's breakdown of a PCG
    /// iteration.
    pub fn preconditioner_seconds(&mut self, repeats: usize) -> f64 {
        let sys = &self.system;
        if sys.n() == 0 {
            return 0.0;
        }
        let m = chosen(
            self.params.preconditioner,
            &mut self.jacobi,
            &mut self.multigrid,
        );
        let mut z = vec![0.0; sys.n()];
        crate::bandwidth::best(repeats, || m.apply(&sys.matrix, &sys.rhs, &mut z))
    }

    pub(crate) fn setup_preconditioner(&mut self) {
        let sys = &self.system;
        match self.params.preconditioner {
            PreconditionerKind::Jacobi => self.jacobi.setup(&sys.matrix),
            PreconditionerKind::Multigrid => {
                self.multigrid
                    .setup(&sys.matrix, &sys.coords, self.params.re_laplacian)
            }
        }
    }

    pub(crate) fn preconditioned_solve(
        &mut self,
    ) -> Result<crate::linalg::PcgInfo, crate::linalg::PcgError> {
        let sys = &mut self.system;
        let m = chosen(
            self.params.preconditioner,
            &mut self.jacobi,
            &mut self.multigrid,
        );
        self.pcg
            .solve(&sys.matrix, &sys.rhs, &mut sys.x, m, self.params.pcg)
    }
}

/// The preconditioner `kind` names, of the two the simulation keeps (borrowed apart from the
/// rest of it, so that the system can be borrowed beside).
fn chosen<'a, const D: usize>(
    kind: PreconditionerKind,
    jacobi: &'a mut Jacobi,
    multigrid: &'a mut Multigrid<D>,
) -> &'a mut dyn crate::linalg::Preconditioner {
    match kind {
        PreconditionerKind::Jacobi => jacobi,
        PreconditionerKind::Multigrid => multigrid,
    }
}
