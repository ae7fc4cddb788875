//! Checkpoint and restart (SPEC §8): the state a simulation carries from one step to the next,
//! exported as a plain [`State`] and imported into a simulation built from the same particles,
//! parameters, probes and motion, so that continuing gives bitwise the results of running
//! straight through, for any thread count.
//!
//! What a step reads from the steps before it, and so what a `State` holds:
//! - positions and velocities;
//! - the pressure (`p^n` of the enclosed-body term) and the pressure equation's last solution,
//!   unclamped (the warm start of the PCG);
//! - the storage order (particles are re-sorted by cell every [`REORDER_INTERVAL`] steps, and
//!   every neighbour loop and reduction runs in storage order);
//! - the step counter, which gives the time (`t = n Δt`), the motion (a pure function of `t`)
//!   and the re-sort schedule;
//! - the probes' sampling clock and the samples not yet taken by the caller;
//! - the per-step records not yet taken, the last step's statistics and the run totals.
//!
//! Number density and free-surface flags are recomputed in every step before they are used; they
//! are carried so that the accessors read the same after a restore. Everything else (cell grid,
//! neighbour lists, the pressure system, the multigrid hierarchy, the PCG vectors) is rebuilt
//! from these in every step. Walls and dummies are at rest in the tank frame: their positions
//! and the dummies' wall partners come from the simulation the state is restored into (and the
//! wall positions are checked against the state's).
//!
//! [`REORDER_INTERVAL`]: crate::step::REORDER_INTERVAL

use crate::error::Error;
use crate::particles::Kind;
use crate::simulation::Simulation;
use crate::step::{StepRecord, StepStats};
use crate::Vector;

/// The evolving state of a [`Simulation`], in storage order: row `i` is the particle
/// `order[i]` of the caller's arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct State<const D: usize> {
    /// Δt, s, of the simulation it came from (checked on restore).
    pub time_step: f64,
    pub step_count: u64,
    /// Storage index → index in the caller's arrays.
    pub order: Vec<u32>,
    /// m, tank frame.
    pub positions: Vec<Vector<D>>,
    /// m/s, tank frame.
    pub velocities: Vec<Vector<D>>,
    /// Pa.
    pub pressure: Vec<f64>,
    /// Pa, the pressure equation's last solution, unclamped (0 where the particle was not an
    /// unknown): the warm start.
    pub solution: Vec<f64>,
    pub number_density: Vec<f64>,
    pub surface: Vec<bool>,
    /// s between probe samples (0: every step).
    pub probe_interval: f64,
    /// s, when the next probe sample is due.
    pub probe_next: f64,
    /// Samples not yet taken: times (s), and values and validity row-major (samples, probes).
    pub probe_times: Vec<f64>,
    pub probe_values: Vec<f64>,
    pub probe_validity: Vec<f64>,
    /// Per-step records not yet taken.
    pub step_log: Vec<StepRecord>,
    /// The last step's statistics (its phase times are wall-clock and not restored).
    pub last: StepStats,
    /// Run totals: steps and PCG iterations.
    pub total_steps: u64,
    pub total_pcg_iterations: u64,
}

impl<const D: usize> Simulation<D> {
    /// A copy of the evolving state (see the module docs).
    pub fn checkpoint(&self) -> State<D> {
        State {
            time_step: self.params.time_step,
            step_count: self.step_count,
            order: self.order.clone(),
            positions: self.positions.clone(),
            velocities: self.velocities.clone(),
            pressure: self.pressure.clone(),
            solution: self.solution.clone(),
            number_density: self.number_density.clone(),
            surface: self.surface.clone(),
            probe_interval: self.probes.interval,
            probe_next: self.probes.next_due(),
            probe_times: self.probes.times.clone(),
            probe_values: self.probes.values.clone(),
            probe_validity: self.probes.validity.clone(),
            step_log: self.step_log.clone(),
            last: self.last,
            total_steps: self.stats.steps,
            total_pcg_iterations: self.stats.pcg_iterations,
        }
    }

    /// Replaces the evolving state by `state`, a [`checkpoint`](Self::checkpoint) of a
    /// simulation built from the same particles, parameters, probes and motion. The
    /// simulation's own probes, motion and wall particles stay; its probe clock and buffers are
    /// replaced. The phase timers of [`stats`](Self::stats) count from here.
    pub fn restore(&mut self, state: State<D>) -> Result<(), Error> {
        let n = self.len();
        let bad = |m: String| Err(Error::InvalidInput(format!("checkpoint: {m}")));
        if state.time_step.to_bits() != self.params.time_step.to_bits() {
            return bad(format!(
                "time step {} s differs from this simulation's {} s",
                state.time_step, self.params.time_step
            ));
        }
        let lens = [
            ("order", state.order.len()),
            ("positions", state.positions.len()),
            ("velocities", state.velocities.len()),
            ("pressure", state.pressure.len()),
            ("solution", state.solution.len()),
            ("number_density", state.number_density.len()),
            ("free_surface", state.surface.len()),
        ];
        for (name, len) in lens {
            if len != n {
                return bad(format!("{name} has {len} particles, this simulation {n}"));
            }
        }
        let mut inverse = vec![u32::MAX; n];
        for (i, &c) in state.order.iter().enumerate() {
            if c as usize >= n || inverse[c as usize] != u32::MAX {
                return bad(format!("order is not a permutation (entry {i} = {c})"));
            }
            inverse[c as usize] = i as u32;
        }
        let m = self.probes.probes.len();
        let k = state.probe_times.len();
        if state.probe_values.len() != k * m || state.probe_validity.len() != k * m {
            return bad(format!(
                "{k} pending probe samples need {} values for {m} probes, got {} and {}",
                k * m,
                state.probe_values.len(),
                state.probe_validity.len()
            ));
        }
        let clock_ok = state.probe_interval.is_finite()
            && state.probe_interval >= 0.0
            && state.probe_next.is_finite();
        if !clock_ok {
            return bad(format!(
                "probe interval {} and next sample time {} must be finite, the interval ≥ 0",
                state.probe_interval, state.probe_next
            ));
        }
        if let Some(i) = (0..n).find(|&i| {
            let (x, u) = (&state.positions[i], &state.velocities[i]);
            x.iter()
                .chain(u.iter())
                .chain(
                    [
                        state.pressure[i],
                        state.solution[i],
                        state.number_density[i],
                    ]
                    .iter(),
                )
                .any(|v| !v.is_finite())
        }) {
            return bad(format!(
                "particle {} has a non-finite value",
                state.order[i]
            ));
        }
        // Walls and dummies do not move: the state must hold this simulation's exactly.
        let kind = self.kind();
        let fixed = self.in_caller_order(&self.positions);
        for (i, &c) in state.order.iter().enumerate() {
            let c = c as usize;
            if matches!(kind[c], Kind::Wall | Kind::Dummy) && fixed[c] != state.positions[i] {
                return bad(format!(
                    "{:?} particle {c} is at {:?}, in this simulation at {:?}: not the same tank",
                    kind[c],
                    state.positions[i].as_slice(),
                    fixed[c].as_slice()
                ));
            }
        }
        // Each dummy's wall partner, in caller indices, then in the state's storage order.
        let mut wall_of = vec![u32::MAX; n];
        for (i, &w) in self.wall_of.iter().enumerate() {
            if w != u32::MAX {
                wall_of[self.order[i] as usize] = self.order[w as usize];
            }
        }
        self.wall_of = state
            .order
            .iter()
            .map(|&c| match wall_of[c as usize] {
                u32::MAX => u32::MAX,
                w => inverse[w as usize],
            })
            .collect();
        // The fluid particles of the state outside the domain are those it had spilled.
        let (lo, hi) = (self.domain_min, self.domain_max);
        let outside = |x: &crate::Vector<D>| (0..D).any(|d| x[d] < lo[d] || x[d] > hi[d]);
        self.kind = state
            .order
            .iter()
            .zip(&state.positions)
            .map(|(&c, x)| match kind[c as usize] {
                Kind::Fluid | Kind::Spilled if outside(x) => Kind::Spilled,
                Kind::Spilled => Kind::Fluid,
                k => k,
            })
            .collect();
        self.spilled = self.kind.iter().filter(|&&k| k == Kind::Spilled).count();
        self.order = state.order;
        self.positions = state.positions;
        self.velocities = state.velocities;
        self.pressure = state.pressure;
        self.solution = state.solution;
        self.number_density = state.number_density;
        self.surface = state.surface;
        self.step_count = state.step_count;
        self.probes
            .set_clock(state.probe_interval, state.probe_next);
        self.probes.times = state.probe_times;
        self.probes.values = state.probe_values;
        self.probes.validity = state.probe_validity;
        self.step_log = state.step_log;
        self.last = StepStats {
            seconds: Default::default(),
            ..state.last
        };
        self.stats = crate::simulation::RunStats {
            steps: state.total_steps,
            pcg_iterations: state.total_pcg_iterations,
            seconds: Default::default(),
        };
        Ok(())
    }
}
