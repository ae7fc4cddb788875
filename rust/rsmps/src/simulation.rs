//! The simulation: its owned parts and its API. The parts are the parameters and their lattice
//! constants, the tank, the motion, the particle store, the step's workspace, the probes and the
//! run log; the step ([`crate::step`]) and the checkpoint ([`crate::checkpoint`]) borrow the
//! parts they need.

use crate::checkpoint::{self, State};
use crate::config::{Params, PreconditionerKind};
use crate::error::Error;
use crate::grid::CellGrid;
use crate::lattice::Constants;
use crate::motion::{Dof, Kinematics, Motion};
use crate::particles::{Kind, Particles};
use crate::probes::{check_radius, ElevationProbe, ForceProbe, PressureProbe, Probe, ProbeSet};
use crate::run_log::{RunLog, RunStats, StepRecord, StepStats};
use crate::step;
use crate::tank::Tank;
use crate::workspace::Workspace;
use crate::Vector;
use rayon::prelude::*;

/// The cell grid may have at most this many cells per particle, plus [`MAX_CELLS_EXTRA`]: a
/// tank full of liquid has a particle or more per cell (cells of the kernel radius, > l0), so
/// a grid past it is a domain far larger than the particles, or a spacing far too small, whose
/// grid would not fit in memory (a cell costs 8 bytes and more). Checked before it is built.
pub const MAX_CELLS_PER_PARTICLE: usize = 64;
/// See [`MAX_CELLS_PER_PARTICLE`]: 2^24 cells (the grid of a small case in a large tank).
pub const MAX_CELLS_EXTRA: usize = 1 << 24;

/// An MPS simulation in `D` dimensions, in the tank frame.
pub struct Simulation<const D: usize> {
    params: Params<D>,
    constants: Constants,
    tank: Tank<D>,
    motion: Motion,
    particles: Particles<D>,
    work: Workspace<D>,
    probes: ProbeSet<D>,
    log: RunLog,
    /// Steps taken: the time is `step_count · Δt`.
    step_count: u64,
}

/// The nearest wall particle of every dummy (ties to the lower index). Walls and dummies are at
/// rest in the tank frame, so this is computed once.
fn nearest_walls<const D: usize>(
    grid: &CellGrid<D>,
    particles: &Particles<D>,
    params: &Params<D>,
) -> Vec<u32> {
    let (positions, kind) = (&particles.positions, &particles.kind);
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
        let mut tank = Tank::new(domain_min, domain_max, params.spill_height);
        for (i, (x, u)) in positions.iter().zip(&velocities).enumerate() {
            if x.iter().chain(u.iter()).any(|v| !v.is_finite()) {
                return Err(Error::InvalidInput(format!(
                    "particle {i} has a non-finite value"
                )));
            }
            if tank.outside(x) {
                return Err(Error::InvalidInput(format!(
                    "particle {i} at {:?} lies outside the domain",
                    x.as_slice()
                )));
            }
        }
        let radius = params.max_radius();
        let top = tank.grid_top(radius);
        let cells = CellGrid::cells(domain_min, top, radius);
        let most = (MAX_CELLS_PER_PARTICLE * n + MAX_CELLS_EXTRA) as f64;
        if !(cells <= most) {
            return Err(Error::InvalidInput(format!(
                "the cell grid of the domain {:?} to {:?} at the largest kernel radius \
                 {radius:e} m would have {cells:.3e} cells, more than \
                 {MAX_CELLS_PER_PARTICLE} per particle + {MAX_CELLS_EXTRA}: the domain is far \
                 larger than the particles' spacing",
                domain_min.as_slice(),
                top.as_slice()
            )));
        }
        let mut grid = CellGrid::new(domain_min, top, radius);
        let mut particles = Particles::new(positions, velocities, kind);
        grid.build(&particles.positions)
            .expect("particles were checked to lie inside the domain");
        particles.wall_of = nearest_walls(&grid, &particles, &params);
        tank.mark_solid(&grid, &particles.kind);
        let mut work = Workspace::new(grid, n);
        step::find_neighbors(&params, 0, &mut particles, &mut work)
            .expect("particles were checked to lie inside the domain");
        let constants = Constants::of(&params);
        step::update_surface(&params, &constants, &mut particles, &mut work);
        Ok(Simulation {
            params,
            constants,
            tank,
            motion: Motion::default(),
            particles,
            work,
            probes: ProbeSet::default(),
            log: RunLog::default(),
            step_count: 0,
        })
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
        self.particles.len()
    }

    pub fn is_empty(&self) -> bool {
        self.particles.is_empty()
    }

    /// Positions, m, in the order the particles were given.
    pub fn positions(&self) -> Vec<Vector<D>> {
        self.particles.in_caller_order(&self.particles.positions)
    }

    pub fn velocities(&self) -> Vec<Vector<D>> {
        self.particles.in_caller_order(&self.particles.velocities)
    }

    pub fn kind(&self) -> Vec<Kind> {
        self.particles.in_caller_order(&self.particles.kind)
    }

    /// Pressure, Pa (0 for surface particles; a dummy carries its wall particle's).
    pub fn pressure(&self) -> Vec<f64> {
        self.particles.in_caller_order(&self.particles.pressure)
    }

    pub fn number_density(&self) -> Vec<f64> {
        self.particles
            .in_caller_order(&self.particles.number_density)
    }

    pub fn free_surface(&self) -> Vec<bool> {
        self.particles.in_caller_order(&self.particles.surface)
    }

    /// Fluid particles spilled over an open tank's walls so far (see [`crate::spill`]).
    pub fn spilled(&self) -> usize {
        self.particles.spilled
    }

    /// The particle store, in storage order.
    pub fn particles(&self) -> &Particles<D> {
        &self.particles
    }

    pub fn tank(&self) -> &Tank<D> {
        &self.tank
    }

    /// The last step's workspace: its neighbour lists, pressure system and preconditioners.
    pub(crate) fn workspace(&self) -> &Workspace<D> {
        &self.work
    }

    /// The workspace, to run its preconditioner on the last step's system (for `bench`).
    pub(crate) fn workspace_mut(&mut self) -> &mut Workspace<D> {
        &mut self.work
    }

    pub fn last_step(&self) -> &StepStats {
        &self.log.last
    }

    pub fn stats(&self) -> &RunStats {
        &self.log.stats
    }

    pub fn preconditioner(&self) -> PreconditionerKind {
        self.params.preconditioner
    }

    /// Adds a wall pressure sensor, a face of `diameter` with the validity radius `radius` (both
    /// in m; the radius at most [`crate::probes::RADIUS_MAX_SPACINGS`] spacings; see
    /// [`PressureProbe`]); returns its index.
    pub fn add_pressure_probe(
        &mut self,
        position: Vector<D>,
        normal: Vector<D>,
        radius: f64,
        diameter: f64,
    ) -> Result<usize, Error> {
        if position.iter().any(|x| !x.is_finite()) || self.tank.outside(&position) {
            return Err(Error::InvalidInput(format!(
                "probe position {:?} lies outside the domain",
                position.as_slice()
            )));
        }
        check_radius("probe", radius, self.params.spacing).map_err(Error::InvalidInput)?;
        let probe = PressureProbe::new(position, normal, radius, diameter, self.params.spacing)
            .ok_or_else(|| {
                Error::InvalidInput(format!(
                    "probe needs a finite, non-zero normal and a finite diameter > 0 (normal \
                         {:?}, radius {radius}, diameter {diameter})",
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
    /// weight length `radius` (m, at most [`crate::probes::RADIUS_MAX_SPACINGS`] spacings); it
    /// scans from the tank floor below the line (the lowest wall particle within half a spacing
    /// of the line) to the top of the domain.
    pub fn add_elevation_probe(&mut self, line: &[f64], radius: f64) -> Result<usize, Error> {
        let l0 = self.params.spacing;
        if line.len() != D - 1 || line.iter().any(|v| !v.is_finite()) {
            return Err(Error::InvalidInput(format!(
                "a wave gauge needs {} horizontal coordinates, got {line:?}",
                D - 1
            )));
        }
        check_radius("wave gauge", radius, l0).map_err(Error::InvalidInput)?;
        // Within half a spacing, with room for rounding: a line half-way between two columns
        // has both below it.
        let half = 0.5 * l0 * (1.0 + 1e-9);
        let near = |x: &Vector<D>| (0..D - 1).all(|d| (x[d] - line[d]).abs() <= half);
        let floor = self
            .particles
            .positions
            .iter()
            .zip(&self.particles.kind)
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
        let top = self.tank.max[D - 1];
        self.push_probe(Probe::Elevation(ElevationProbe::new(base, radius, top, l0)))
    }

    /// Adds a force probe on the outermost wall plane along `axis` at its low (`side = −1`) or
    /// high (`side = 1`) end.
    pub fn add_force_probe(&mut self, axis: usize, side: i32) -> Result<usize, Error> {
        if axis >= D || !(side == 1 || side == -1) {
            return Err(Error::InvalidInput(format!(
                "force probe: axis {axis} must be < {D} and side ±1, got {side}"
            )));
        }
        let walls = self
            .particles
            .positions
            .iter()
            .zip(&self.particles.kind)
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
        self.log.records.drain(..).collect()
    }

    /// Steps until the simulated time reaches `t` (to within half a step), calling
    /// `interrupted` between steps; stops early (Ok) when it returns true.
    pub fn advance_to(
        &mut self,
        t: f64,
        mut interrupted: impl FnMut() -> bool + Send,
    ) -> Result<(), Error> {
        if !t.is_finite() {
            return Err(Error::InvalidInput(format!(
                "advance_to: the end time {t} must be finite"
            )));
        }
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

    /// Advances one time step `Δt`.
    pub fn step(&mut self) -> Result<&StepStats, Error> {
        // Run on a pool thread, so that the many short parallel loops of a step fork from inside
        // the pool instead of each being injected from outside (which costs a thread hand-off).
        rayon::scope(|_| self.step_in_pool())?;
        Ok(&self.log.last)
    }

    fn step_in_pool(&mut self) -> Result<(), Error> {
        step::step(step::Parts {
            params: &self.params,
            constants: &self.constants,
            tank: &self.tank,
            motion: &self.motion,
            particles: &mut self.particles,
            work: &mut self.work,
            probes: &mut self.probes,
            log: &mut self.log,
            step_count: &mut self.step_count,
        })
    }

    fn checkpoint_parts(&mut self) -> checkpoint::Parts<'_, D> {
        checkpoint::Parts {
            time_step: self.params.time_step,
            tank: &self.tank,
            particles: &mut self.particles,
            probes: &mut self.probes,
            log: &mut self.log,
            step_count: &mut self.step_count,
        }
    }

    /// A copy of the evolving state (see [`crate::checkpoint`]).
    pub fn checkpoint(&self) -> State<D> {
        State::of(&checkpoint::View {
            time_step: self.params.time_step,
            particles: &self.particles,
            probes: &self.probes,
            log: &self.log,
            step_count: self.step_count,
        })
    }

    /// Replaces the evolving state by `state`, a [`checkpoint`](Self::checkpoint) of a
    /// simulation built from the same particles, parameters, probes and motion. The
    /// simulation's own probes, motion and wall particles stay; its probe clock and buffers are
    /// replaced. The phase timers of [`stats`](Self::stats) count from here. On an error the
    /// simulation is unchanged.
    pub fn restore(&mut self, state: State<D>) -> Result<(), Error> {
        state.restore(self.checkpoint_parts())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Before the first step the number density and the free-surface flags are those of the
    /// particles as given, whatever the order they were given in (the neighbour lists they come
    /// from are built after the particles' re-sort by cell): `n0` inside a block of fluid on the
    /// lattice, its edge the free surface.
    #[test]
    fn number_density_before_the_first_step_is_the_lattices() {
        let (l0, m) = (0.01, 20usize);
        // The block's nodes in a scrambled order (7 is prime to m²).
        let node = |k: usize| {
            let j = (7 * k) % (m * m);
            Vector::<2>::new((j % m) as f64 * l0, (j / m) as f64 * l0)
        };
        let pos: Vec<Vector<2>> = (0..m * m).map(node).collect();
        let n = pos.len();
        let params = Params::new(l0, 1e-4, Vector::<2>::new(0.0, -9.81));
        let (lo, hi) = (Vector::<2>::repeat(-0.1), Vector::<2>::repeat(0.3));
        let vel = vec![Vector::<2>::zeros(); n];
        let sim = Simulation::new(params, pos.clone(), vel, vec![Kind::Fluid; n], lo, hi).unwrap();
        let (nd, surface, n0) = (sim.number_density(), sim.free_surface(), sim.constants().n0);
        let inset = |x: &Vector<2>| x.iter().map(|v| (v / l0).round() as usize).min().unwrap();
        let outset = |x: &Vector<2>| {
            x.iter()
                .map(|v| m - 1 - (v / l0).round() as usize)
                .min()
                .unwrap()
        };
        for (k, x) in pos.iter().enumerate() {
            let edge = inset(x).min(outset(x));
            if edge >= 3 {
                assert!(
                    (nd[k] - n0).abs() <= 1e-12 * n0,
                    "particle {k}: {} against {n0}",
                    nd[k]
                );
                assert!(!surface[k], "particle {k} inside");
            }
            if edge == 0 {
                assert!(surface[k], "particle {k} on the edge");
            }
        }
    }
}
