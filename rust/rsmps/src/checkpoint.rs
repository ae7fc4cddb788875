//! Checkpoint and restart: the state a simulation carries from one step to the next,
//! exported as a plain [`State`] and imported into a simulation built from the same particles,
//! parameters, probes and motion, so that continuing gives bitwise the results of running
//! straight through, for any thread count.
//!
//! What a step reads from the steps before it, and so what a `State` holds:
//! - the particle store's carried arrays ([`Particles::carried`]): positions and velocities; the
//!   pressure (`p^n` of the enclosed-body term) and the pressure equation's last solution,
//!   unclamped (the warm start of the PCG); number density and free-surface flags;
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
//! [`Particles::carried`]: crate::particles::Particles::carried

use crate::error::Error;
use crate::particles::{Kind, Particles, Values};
use crate::probes::ProbeSet;
use crate::run_log::{RunLog, RunStats, StepRecord, StepStats};
use crate::tank::Tank;

/// The evolving state of a [`Simulation`](crate::Simulation), in storage order: row `i` is the
/// particle `order[i]` of the caller's arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct State<const D: usize> {
    /// Δt, s, of the simulation it came from (checked on restore).
    pub time_step: f64,
    pub step_count: u64,
    /// Storage index → index in the caller's arrays.
    pub order: Vec<u32>,
    /// The carried per-particle arrays by name ([`Particles::carried`]'s names, in its order).
    pub particles: Vec<(&'static str, Values<D>)>,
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

/// The parts of a simulation a state is taken from.
pub(crate) struct View<'a, const D: usize> {
    pub time_step: f64,
    pub particles: &'a Particles<D>,
    pub probes: &'a ProbeSet<D>,
    pub log: &'a RunLog,
    pub step_count: u64,
}

/// The parts of a simulation a state is restored into.
pub(crate) struct Parts<'a, const D: usize> {
    pub time_step: f64,
    pub tank: &'a Tank<D>,
    pub particles: &'a mut Particles<D>,
    pub probes: &'a mut ProbeSet<D>,
    pub log: &'a mut RunLog,
    pub step_count: &'a mut u64,
}

impl<const D: usize> State<D> {
    /// The carried array `name`.
    pub fn column(&self, name: &str) -> Option<&Values<D>> {
        self.particles.iter().find(|c| c.0 == name).map(|c| &c.1)
    }

    pub fn column_mut(&mut self, name: &str) -> Option<&mut Values<D>> {
        self.particles
            .iter_mut()
            .find(|c| c.0 == name)
            .map(|c| &mut c.1)
    }

    /// A copy of the evolving state of `s` (see the module docs).
    pub(crate) fn of(s: &View<'_, D>) -> Self {
        let (p, probes, log) = (s.particles, s.probes, s.log);
        State {
            time_step: s.time_step,
            step_count: s.step_count,
            order: p.order.clone(),
            particles: p
                .carried()
                .into_iter()
                .map(|(name, c)| (name, c.to_values()))
                .collect(),
            probe_interval: probes.interval,
            probe_next: probes.next_due(),
            probe_times: probes.times.clone(),
            probe_values: probes.values.clone(),
            probe_validity: probes.validity.clone(),
            step_log: log.records.clone(),
            last: log.last,
            total_steps: log.stats.steps,
            total_pcg_iterations: log.stats.pcg_iterations,
        }
    }

    /// Replaces the evolving state of `s` by this one, a state of a simulation built from the
    /// same particles, parameters, probes and motion. The simulation's own probes, motion and
    /// wall particles stay; its probe clock and buffers are replaced. The phase timers of the
    /// run totals count from here.
    pub(crate) fn restore(self, s: Parts<'_, D>) -> Result<(), Error> {
        let inverse = self.check(&s)?;
        let p = s.particles;
        // Walls and dummies do not move: the state must hold this simulation's exactly.
        let kind = p.in_caller_order(&p.kind);
        let fixed = p.in_caller_order(&p.positions);
        let Some(Values::Vectors(positions)) = self.column("positions") else {
            unreachable!("checked: positions are vectors");
        };
        for (i, &c) in self.order.iter().enumerate() {
            let c = c as usize;
            if matches!(kind[c], Kind::Wall | Kind::Dummy) && fixed[c] != positions[i] {
                return bad(format!(
                    "{:?} particle {c} is at {:?}, in this simulation at {:?}: not the same tank",
                    kind[c],
                    positions[i].as_slice(),
                    fixed[c].as_slice()
                ));
            }
        }
        // Each dummy's wall partner, in caller indices, then in the state's storage order.
        let mut wall_of = vec![u32::MAX; p.len()];
        for (i, &w) in p.wall_of.iter().enumerate() {
            if w != u32::MAX {
                wall_of[p.order[i] as usize] = p.order[w as usize];
            }
        }
        p.wall_of = self
            .order
            .iter()
            .map(|&c| match wall_of[c as usize] {
                u32::MAX => u32::MAX,
                w => inverse[w as usize],
            })
            .collect();
        // The fluid particles of the state outside the domain are those it had spilled.
        p.kind = self
            .order
            .iter()
            .zip(positions)
            .map(|(&c, x)| match kind[c as usize] {
                Kind::Fluid | Kind::Spilled if s.tank.outside(x) => Kind::Spilled,
                Kind::Spilled => Kind::Fluid,
                k => k,
            })
            .collect();
        p.spilled = p.kind.iter().filter(|&&k| k == Kind::Spilled).count();
        p.order = self.order;
        let mut columns = self.particles;
        for (name, column) in p.carried_mut() {
            let k = columns.iter().position(|c| c.0 == name).expect("checked");
            column
                .set(columns.swap_remove(k).1)
                .expect("checked: the same type");
        }
        *s.step_count = self.step_count;
        s.probes.set_clock(self.probe_interval, self.probe_next);
        s.probes.times = self.probe_times;
        s.probes.values = self.probe_values;
        s.probes.validity = self.probe_validity;
        s.log.records = self.step_log;
        s.log.last = StepStats {
            seconds: Default::default(),
            ..self.last
        };
        s.log.stats = RunStats {
            steps: self.total_steps,
            pcg_iterations: self.total_pcg_iterations,
            seconds: Default::default(),
        };
        Ok(())
    }

    /// Checks that the state fits the simulation `s`: its time step, the length and finiteness
    /// of every array, its order a permutation, its probe samples. Returns the order's inverse
    /// (caller index → storage index).
    fn check(&self, s: &Parts<'_, D>) -> Result<Vec<u32>, Error> {
        let n = s.particles.len();
        if self.time_step.to_bits() != s.time_step.to_bits() {
            return bad(format!(
                "time step {} s differs from this simulation's {} s",
                self.time_step, s.time_step
            ));
        }
        if self.order.len() != n {
            return bad(format!(
                "order has {} particles, this simulation {n}",
                self.order.len()
            ));
        }
        for (name, column) in s.particles.carried() {
            let Some(c) = self.column(name) else {
                return bad(format!("{name} is missing"));
            };
            if !column.holds(c) {
                return bad(format!("{name} holds values of another type"));
            }
            if c.len() != n {
                return bad(format!(
                    "{name} has {} particles, this simulation {n}",
                    c.len()
                ));
            }
        }
        if self.particles.len() != s.particles.carried().len() {
            let names: Vec<_> = self.particles.iter().map(|c| c.0).collect();
            return bad(format!("the arrays {names:?} are not this simulation's"));
        }
        let mut inverse = vec![u32::MAX; n];
        for (i, &c) in self.order.iter().enumerate() {
            if c as usize >= n || inverse[c as usize] != u32::MAX {
                return bad(format!("order is not a permutation (entry {i} = {c})"));
            }
            inverse[c as usize] = i as u32;
        }
        let m = s.probes.probes.len();
        let k = self.probe_times.len();
        if self.probe_values.len() != k * m || self.probe_validity.len() != k * m {
            return bad(format!(
                "{k} pending probe samples need {} values for {m} probes, got {} and {}",
                k * m,
                self.probe_values.len(),
                self.probe_validity.len()
            ));
        }
        let clock_ok = self.probe_interval.is_finite()
            && self.probe_interval >= 0.0
            && self.probe_next.is_finite();
        if !clock_ok {
            return bad(format!(
                "probe interval {} and next sample time {} must be finite, the interval ≥ 0",
                self.probe_interval, self.probe_next
            ));
        }
        if let Some(i) = (0..n).find(|&i| self.particles.iter().any(|c| !c.1.is_finite(i))) {
            return bad(format!("particle {} has a non-finite value", self.order[i]));
        }
        Ok(inverse)
    }
}

fn bad<T>(m: String) -> Result<T, Error> {
    Err(Error::InvalidInput(format!("checkpoint: {m}")))
}
