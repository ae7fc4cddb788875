//! The pressure Poisson equation (PPE): assembly into CSR with the mixed source term, and the
//! treatment of fluid bodies that touch no free surface.
//!
//! `⟨∇²p⟩_i = (1−γ)(ρ/Δt)⟨∇·u*⟩_i − γ(ρ/Δt²)(n*_i − n0)/n0` (Tanaka & Masunaga 2010) at every
//! fluid and wall particle that is not on the free surface; `p = 0` on surface particles
//! (Dirichlet). With the Laplacian of seed eq. (4) the rows read, after a sign flip,
//! `c Σ_j W_ij p_i − c Σ_{j unknown} W_ij p_j = −source_i`, `c = 2D/(n0 λ)`: a symmetric
//! M-matrix, positive definite on every connected body that touches a surface particle.
//!
//! A body that touches none (a pocket sealed by walls, or a completely filled tank) makes the
//! matrix singular. Such rows are found by a search from the rows next to a surface particle,
//! and get the compressible term of Ikeda et al. (2001), `−(ρβ/Δt²)(p^{n+1} − p^n)`, with the
//! compressibility `β` of the parameters. Their number is reported in the step statistics.

use crate::kernel::weight;
use crate::linalg::{CsrMatrix, Value};
use crate::operators::{all, with_pressure, Particles};
use crate::parallel::{prefix_sum, DisjointSlice};
use crate::particles::Kind;
use crate::Vector;
use rayon::prelude::*;

/// The physical coefficients of the assembly.
#[derive(Debug, Clone, Copy)]
pub struct PpeCoefficients {
    /// Laplacian radius, m.
    pub re: f64,
    /// `2D/(n0_lap λ)`, 1/m².
    pub laplacian: f64,
    /// Reference number density of the source term.
    pub n0: f64,
    pub density: f64,
    pub time_step: f64,
    pub gamma: f64,
    /// Compressibility `β`, 1/Pa, for enclosed bodies.
    pub compressibility: f64,
    /// Divergence radius, m, and `D/n0` at that radius (the divergence model of
    /// [`crate::operators::divergence`]).
    pub re_divergence: f64,
    pub divergence: f64,
}

/// The assembled system and its workspaces.
#[derive(Debug, Clone, Default)]
pub struct PressureSystem<const D: usize> {
    /// particle → row, `u32::MAX` for particles that are not unknowns.
    pub row_of: Vec<u32>,
    /// row → particle.
    pub unknowns: Vec<u32>,
    pub matrix: CsrMatrix,
    pub rhs: Vec<f64>,
    /// Solution (and warm-start guess), Pa.
    pub x: Vec<f64>,
    /// Lattice coordinates of each row for the multigrid: per axis twice the signed offset, in
    /// cells of `l0`, of the particle's cell from the centre of the domain.
    pub coords: Vec<[i32; D]>,
    /// Rows of enclosed bodies in the last assembly.
    pub enclosed: usize,
    counts: Vec<u32>,
    grounded: Vec<bool>,
    queue: Vec<u32>,
}

impl<const D: usize> PressureSystem<D> {
    pub fn n(&self) -> usize {
        self.unknowns.len()
    }

    /// Assembles the PPE at the current positions. `surface`, `number_density`, `velocity` (u*,
    /// m/s) and `previous` (pressure, Pa) are per particle; the domain and `l0` define the
    /// lattice cells (particles of the initial lattice sit at cell centres). The velocity
    /// divergence of the source term is summed in the first pass over each row's neighbours
    /// (the same sum as [`crate::operators::divergence`], needed at the unknowns only).
    #[allow(clippy::too_many_arguments)]
    pub fn assemble(
        &mut self,
        p: Particles<D>,
        surface: &[bool],
        number_density: &[f64],
        velocity: &[Vector<D>],
        previous: &[f64],
        k: PpeCoefficients,
        domain: (Vector<D>, Vector<D>),
        l0: f64,
    ) {
        let (origin, cells) = (domain.0, (domain.1 - domain.0) / l0);
        let n = p.len();
        // Unknowns: fluid and wall particles off the surface, in particle order.
        self.row_of.resize(n, u32::MAX);
        self.unknowns.clear();
        for i in 0..n {
            if p.kind[i] != Kind::Dummy && !surface[i] {
                self.row_of[i] = self.unknowns.len() as u32;
                self.unknowns.push(i as u32);
            } else {
                self.row_of[i] = u32::MAX;
            }
        }
        let rows = self.unknowns.len();
        let (row_of, unknowns) = (&self.row_of, &self.unknowns);
        // Pass 1: entries per row, whether the row touches a surface particle, and the velocity
        // divergence (kept in `rhs` until pass 2 turns it into the source).
        self.counts.resize(rows, 0);
        self.grounded.resize(rows, false);
        self.rhs.resize(rows, 0.0);
        let reach = k.re.max(k.re_divergence);
        let (re2, rd) = (k.re * k.re, k.re_divergence);
        let rd2 = rd * rd;
        self.counts
            .par_iter_mut()
            .zip(self.grounded.par_iter_mut())
            .zip(self.rhs.par_iter_mut())
            .enumerate()
            .for_each(|(r, ((count, grounded), div))| {
                let i = unknowns[r] as usize;
                let (mut c, mut g, mut s) = (1u32, false, 0.0);
                let ui = velocity[i];
                p.for_each_within(i, reach, all, |j, d, dist| {
                    let r2 = d.norm_squared();
                    if r2 < rd2 {
                        s += (velocity[j] - ui).dot(&d) / (dist * dist) * weight(dist, rd);
                    }
                    if p.kind[j].has_pressure() && r2 < re2 {
                        if row_of[j] == u32::MAX {
                            g = true;
                        } else {
                            c += 1;
                        }
                    }
                });
                *count = c;
                *grounded = g;
                *div = s * k.divergence;
            });
        prefix_sum(&self.counts, &mut self.matrix.row_ptr);
        let nnz = self.matrix.row_ptr[rows];
        self.matrix.col.resize(nnz, 0);
        self.matrix.val.resize(nnz, 0.0);
        self.x.resize(rows, 0.0);
        self.coords.resize(rows, [0; D]);
        let cols = DisjointSlice::new(&mut self.matrix.col);
        let vals = DisjointSlice::new(&mut self.matrix.val);
        let row_ptr = &self.matrix.row_ptr;
        let c = k.laplacian;
        let src_div = (1.0 - k.gamma) * k.density / k.time_step;
        let src_n = k.gamma * k.density / (k.time_step * k.time_step);
        // Pass 2: entries (diagonal first), right-hand side, warm start, lattice coordinates.
        self.rhs
            .par_iter_mut()
            .zip(self.x.par_iter_mut())
            .zip(self.coords.par_iter_mut())
            .enumerate()
            .for_each(|(r, ((rhs, x), coord))| {
                let i = unknowns[r] as usize;
                // SAFETY: rows are disjoint ranges of row_ptr.
                let (oc, ov) = unsafe {
                    (
                        cols.range(row_ptr[r]..row_ptr[r + 1]),
                        vals.range(row_ptr[r]..row_ptr[r + 1]),
                    )
                };
                oc[0] = r as u32;
                let mut diag = 0.0;
                let mut e = 1;
                p.for_each_within(i, k.re, with_pressure, |j, _, dist| {
                    let w = c * weight(dist, k.re);
                    diag += w;
                    if row_of[j] != u32::MAX {
                        oc[e] = row_of[j];
                        ov[e] = -w as Value;
                        e += 1;
                    }
                });
                ov[0] = diag as Value;
                let source = src_div * *rhs - src_n * (number_density[i] - k.n0) / k.n0;
                *rhs = -source;
                *x = previous[i];
                let xi = p.positions[i];
                for d in 0..D {
                    let n = cells[d].round().max(1.0);
                    let c = ((xi[d] - origin[d]) / l0).floor().clamp(0.0, n - 1.0);
                    coord[d] = (2.0 * c - (n - 1.0)) as i32;
                }
            });
        self.treat_enclosed(k, previous);
    }

    /// Marks every row connected to a surface particle; the rest get the compressible term.
    fn treat_enclosed(&mut self, k: PpeCoefficients, previous: &[f64]) {
        let rows = self.n();
        self.queue.clear();
        for (r, g) in self.grounded.iter().enumerate() {
            if *g {
                self.queue.push(r as u32);
            }
        }
        let mut head = 0;
        while head < self.queue.len() {
            let r = self.queue[head] as usize;
            head += 1;
            let (cols, _) = self.matrix.row(r);
            for &j in &cols[1..] {
                let j = j as usize;
                if !self.grounded[j] {
                    self.grounded[j] = true;
                    self.queue.push(j as u32);
                }
            }
        }
        self.enclosed = rows - self.queue.len();
        if self.enclosed == 0 {
            return;
        }
        let kappa = k.density * k.compressibility / (k.time_step * k.time_step);
        for r in 0..rows {
            if !self.grounded[r] {
                let d = self.matrix.row_ptr[r];
                self.matrix.val[d] = (f64::from(self.matrix.val[d]) + kappa) as Value;
                self.rhs[r] += kappa * previous[self.unknowns[r] as usize];
            }
        }
    }
}
