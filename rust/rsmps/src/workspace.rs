//! What a step computes and throws away: the cell grid and neighbour lists, the pressure system,
//! the preconditioners and the PCG's vectors, and per-particle scratch. Everything here is
//! rebuilt from the particles in every step; it is kept between steps so that a warm step does
//! not allocate.

use crate::config::{Params, PreconditionerKind};
use crate::grid::CellGrid;
use crate::linalg::multigrid::{Multigrid, MultigridParams};
use crate::linalg::pcg::{Jacobi, Pcg};
use crate::linalg::{PcgError, PcgInfo, Preconditioner};
use crate::neighbors::NeighborList;
use crate::pressure::PressureSystem;
use crate::Vector;

pub struct Workspace<const D: usize> {
    pub grid: CellGrid<D>,
    pub neighbors: NeighborList,
    /// One vector per particle: the viscous term, the collision's velocity change, the pressure
    /// gradient, the dynamic stabilisation's velocity change and the wall guard's move, each in
    /// its phase.
    pub vectors: Vec<Vector<D>>,
    /// One more vector per particle: the positions before the pressure correction, for the
    /// dynamic stabilisation.
    pub before: Vec<Vector<D>>,
    /// One number per particle: the pressure's excess over its local minimum, for the CMPS
    /// gradient.
    pub scalars: Vec<f64>,
    /// Velocity divergence of u* at fluid and wall particles, 1/s (the pressure equation's
    /// source).
    pub divergence: Vec<f64>,
    /// Neighbours carrying a pressure within the Laplacian radius at `r*`: all, those after the
    /// particle and those within the preconditioner's kept radius (the bounds on the row
    /// lengths of the pressure equation's two forms).
    pub pressure_neighbors: Vec<[u32; 3]>,
    pub system: PressureSystem<D>,
    pub pcg: Pcg,
    pub jacobi: Jacobi,
    pub multigrid: Multigrid<D>,
}

impl<const D: usize> Workspace<D> {
    /// A workspace over `grid`, for `n` particles.
    pub fn new(grid: CellGrid<D>, n: usize) -> Self {
        Workspace {
            grid,
            neighbors: NeighborList::default(),
            vectors: vec![Vector::<D>::zeros(); n],
            before: Vec::new(),
            scalars: Vec::new(),
            divergence: vec![0.0; n],
            pressure_neighbors: vec![[0; 3]; n],
            system: PressureSystem::default(),
            pcg: Pcg::default(),
            jacobi: Jacobi::default(),
            multigrid: Multigrid::new(MultigridParams::default()),
        }
    }

    /// Radius of the pressure matrix's entries kept in the preconditioner's rows, m.
    pub fn kept_radius(&self, params: &Params<D>) -> f64 {
        let re = params.re_laplacian;
        params.spacing
            * match params.preconditioner {
                PreconditionerKind::Multigrid => self.multigrid.params().kept_radius.min(re),
                PreconditionerKind::Jacobi => re,
            }
    }

    /// Sets the chosen preconditioner up for the assembled matrix.
    pub fn setup_preconditioner(&mut self, params: &Params<D>) {
        let sys = &self.system;
        match params.preconditioner {
            PreconditionerKind::Jacobi => self.jacobi.setup(&sys.matrix),
            PreconditionerKind::Multigrid => {
                self.multigrid
                    .setup(&sys.matrix, &sys.coords, params.re_laplacian)
            }
        }
    }

    /// Solves the assembled system from its warm start, preconditioned.
    pub fn solve(&mut self, params: &Params<D>) -> Result<PcgInfo, PcgError> {
        let sys = &mut self.system;
        let m = chosen(params.preconditioner, &mut self.jacobi, &mut self.multigrid);
        self.pcg
            .solve(&sys.matrix, &sys.rhs, &mut sys.x, m, params.pcg)
    }

    /// The system and the preconditioner `kind` names, borrowed apart.
    pub fn system_and_preconditioner(
        &mut self,
        kind: PreconditionerKind,
    ) -> (&PressureSystem<D>, &mut dyn Preconditioner) {
        let m = chosen(kind, &mut self.jacobi, &mut self.multigrid);
        (&self.system, m)
    }
}

/// The preconditioner `kind` names, of the two the workspace keeps (borrowed apart from the
/// rest of it, so that the system can be borrowed beside).
fn chosen<'a, const D: usize>(
    kind: PreconditionerKind,
    jacobi: &'a mut Jacobi,
    multigrid: &'a mut Multigrid<D>,
) -> &'a mut dyn Preconditioner {
    match kind {
        PreconditionerKind::Jacobi => jacobi,
        PreconditionerKind::Multigrid => multigrid,
    }
}
