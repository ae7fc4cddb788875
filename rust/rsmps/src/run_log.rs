//! The run's record: the last step's statistics, the per-step records not yet taken by the
//! caller and the totals over the run, with the wall-clock time of each phase of the step.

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

/// The pressure solve of one step, kept for the caller (the run reports the PCG iterations of
/// every step).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepRecord {
    /// The step's number: 1 for the step from t = 0 to Δt.
    pub step: u64,
    pub pcg_iterations: u32,
    /// Final relative residual `‖b − A x‖ / ‖b‖`.
    pub pcg_residual: f64,
}

/// Totals over the run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunStats {
    pub steps: u64,
    pub pcg_iterations: u64,
    pub seconds: PhaseTimes,
}

/// What the steps so far did.
#[derive(Debug, Clone, Default)]
pub struct RunLog {
    pub last: StepStats,
    /// One record per step not yet taken by the caller.
    pub records: Vec<StepRecord>,
    pub stats: RunStats,
}

impl RunLog {
    /// Records a finished step: its statistics become the last step's and count in the totals.
    pub fn push(&mut self, step: u64, last: StepStats) {
        self.records.push(StepRecord {
            step,
            pcg_iterations: last.pcg_iterations as u32,
            pcg_residual: last.pcg_residual,
        });
        self.stats.steps += 1;
        self.stats.pcg_iterations += last.pcg_iterations as u64;
        self.stats.seconds.add(&last.seconds);
        self.last = last;
    }
}
