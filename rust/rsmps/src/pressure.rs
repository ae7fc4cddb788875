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

use crate::lanes::{dispatch, Rows};
use crate::linalg::csr::{pad_row, size_padded_rows};
use crate::linalg::symmetric::Stored;
use crate::linalg::upper::pad_upper_row;
use crate::linalg::SymmetricMatrix;
use crate::operators::Pairs;
use crate::parallel::DisjointSlice;
use crate::particles::Kind;
use crate::pressure_rows::{self, RowCoefficients, RowSlots, RowSums};
#[cfg(target_arch = "x86_64")]
use crate::pressure_rows_simd;
use crate::Vector;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, Ordering};

/// Rows per parallel piece of the enclosed-body sweeps.
const SWEEP_PIECE: usize = 4096;

/// The physical coefficients of the assembly.
#[derive(Debug, Clone, Copy)]
pub struct PpeCoefficients {
    /// Laplacian radius, m.
    pub re: f64,
    /// Radius of the entries kept in the preconditioner's rows, m (at most `re`); see
    /// [`SymmetricMatrix::rows`].
    pub re_kept: f64,
    /// `2D/(n0_lap λ)`, 1/m².
    pub laplacian: f64,
    /// Reference number density of the source term.
    pub n0: f64,
    pub density: f64,
    pub time_step: f64,
    pub gamma: f64,
    /// Compressibility `β`, 1/Pa, for enclosed bodies.
    pub compressibility: f64,
}

/// The assembled system and its workspaces.
#[derive(Debug, Clone, Default)]
pub struct PressureSystem<const D: usize> {
    /// particle → row, `u32::MAX` for particles that are not unknowns.
    pub row_of: Vec<u32>,
    /// row → particle.
    pub unknowns: Vec<u32>,
    pub matrix: SymmetricMatrix,
    pub rhs: Vec<f64>,
    /// Solution (and warm-start guess), Pa.
    pub x: Vec<f64>,
    /// Lattice coordinates of each row for the multigrid: per axis twice the signed offset, in
    /// cells of `l0`, of the particle's cell from the centre of the domain.
    pub coords: Vec<[i32; D]>,
    /// Rows of enclosed bodies in the last assembly.
    pub enclosed: usize,
    /// Entries of the last assembly without the padding (the matrix stores its rows padded).
    pub entries: usize,
    counts: Vec<u32>,
    /// Rows connected to a surface particle.
    grounded: Vec<bool>,
    /// Rows that have marked their upper triangle's rows (scratch of the sweeps).
    passed: Vec<bool>,
}

impl<const D: usize> PressureSystem<D> {
    pub fn n(&self) -> usize {
        self.unknowns.len()
    }

    /// Assembles the PPE at the current positions. `surface`, `bound`, `number_density`,
    /// `divergence` (the velocity divergence of u*, 1/s, and `bound` the neighbours carrying a
    /// pressure within the Laplacian radius, of them those after the particle and those within
    /// the kept radius, both from
    /// [`crate::operators::number_density_and_divergence`]), `previous` (pressure, Pa, `p^n` of
    /// the enclosed-body term) and `warm` (Pa, the PCG's initial guess) are per particle; the
    /// domain and `l0` define the lattice cells (particles of the initial lattice sit at cell
    /// centres).
    #[allow(clippy::too_many_arguments)]
    pub fn assemble(
        &mut self,
        p: Pairs<D>,
        surface: &[bool],
        bound: &[[u32; 3]],
        number_density: &[f64],
        divergence: &[f64],
        previous: &[f64],
        warm: &[f64],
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
            if p.kind[i].has_pressure() && !surface[i] {
                self.row_of[i] = self.unknowns.len() as u32;
                self.unknowns.push(i as u32);
            } else {
                self.row_of[i] = u32::MAX;
            }
        }
        let rows = self.unknowns.len();
        let (row_of, unknowns) = (&self.row_of, &self.unknowns);
        // Row lengths from the bounds: the neighbours after the particle in the upper triangle
        // (rows are numbered in particle order), the diagonal and every neighbour within the
        // kept radius in the preconditioner's rows, stored padded (see `csr::ROW_MULTIPLE`);
        // the neighbours on the free surface leave explicit zeros behind. An exact count of the
        // unknowns among the neighbours would take a pass of its own; the zeros (rows next to
        // the surface) are 1–2 % more entries.
        self.grounded.resize(rows, false);
        self.rhs.resize(rows, 0.0);
        let SymmetricMatrix { upper, rows: full } = &mut self.matrix;
        let bound_of = |r: usize| bound[unknowns[r] as usize];
        let (row_ptr, col, val) = (&mut full.row_ptr, &mut full.col, &mut full.val);
        size_padded_rows(
            rows,
            |r| 1 + bound_of(r)[2] as usize,
            &mut self.counts,
            row_ptr,
            col,
            val,
        );
        upper.reserve(rows, |r| bound_of(r)[1] as usize);
        self.x.resize(rows, 0.0);
        self.coords.resize(rows, [0; D]);
        let cols = DisjointSlice::new(&mut full.col);
        let vals = DisjointSlice::new(&mut full.val);
        let row_ptr = &full.row_ptr;
        let up = upper.rows_mut();
        let c = k.laplacian;
        let src_div = (1.0 - k.gamma) * k.density / k.time_step;
        let src_n = k.gamma * k.density / (k.time_step * k.time_step);
        let kept2 = k.re_kept * k.re_kept;
        // Entries (diagonal first, then the padding) in both forms, whether the row touches a
        // surface particle, right-hand side, warm start, lattice coordinates; the matrix's
        // entries and the largest `j − i` of the upper triangle.
        let (entries, band) = self
            .rhs
            .par_iter_mut()
            .zip(self.x.par_iter_mut())
            .zip(self.coords.par_iter_mut())
            .zip(self.grounded.par_iter_mut())
            .enumerate()
            .map(|(r, (((rhs, x), coord), grounded))| {
                let i = unknowns[r] as usize;
                // SAFETY: rows are disjoint ranges of row_ptr, and each is written once.
                let (oc, ov, (uc, uv, ud)) = unsafe {
                    (
                        cols.range(row_ptr[r]..row_ptr[r + 1]),
                        vals.range(row_ptr[r]..row_ptr[r + 1]),
                        up.row(r),
                    )
                };
                oc[0] = r as u32;
                let slots = RowSlots {
                    kept_cols: &mut oc[1..],
                    kept_vals: &mut ov[1..],
                    upper_cols: uc,
                    upper_vals: uv,
                };
                let rk = RowCoefficients { re: k.re, c, kept2 };
                let s = pressure_row(p.rows(), (i, r), rk, (p.kind, row_of), slots);
                ov[0] = (s.diag - s.lumped) as Stored;
                *ud = s.diag;
                pad_row(oc, ov, 1 + s.kept);
                let band = pad_upper_row(r, uc, uv, s.upper);
                let entries = 1 + s.entries;
                *grounded = s.grounded;
                let source = src_div * divergence[i] - src_n * (number_density[i] - k.n0) / k.n0;
                *rhs = -source;
                *x = warm[i];
                let xi = p.positions[i];
                for d in 0..D {
                    let n = cells[d].round().max(1.0);
                    let c = ((xi[d] - origin[d]) / l0).floor().clamp(0.0, n - 1.0);
                    coord[d] = (2.0 * c - (n - 1.0)) as i32;
                }
                (entries, band)
            })
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1.max(b.1)));
        self.entries = entries;
        upper.set_band(band);
        self.treat_enclosed(k, previous);
    }

    /// Marks every row connected to a surface particle; the rest get the compressible term.
    ///
    /// The connected closure of the rows that touch a surface particle over the matrix's
    /// couplings (its upper triangle, read both ways: the preconditioner's rows leave the far
    /// ones out), found by sweeps over the rows alternately forwards and backwards, each in
    /// parallel pieces: a row not yet marked is marked when one of its upper triangle's rows is,
    /// and a marked row marks, once, the rows of its upper triangle, until a sweep marks
    /// nothing. Marks only ever go from false to true and a row is marked only next to a marked
    /// row, so whatever order the pieces run in, the sweeps stop at the same set: the closure,
    /// the same for any thread count. A sweep reads only the rows still unmarked or not yet
    /// passed on and stops an unmarked row at its first marked entry, so it costs about one pass
    /// over the upper triangle in all (a search queue would visit the rows in search order, a
    /// cache miss per row, on one thread), and a path that runs monotonically through the row
    /// order is covered in one sweep.
    fn treat_enclosed(&mut self, k: PpeCoefficients, previous: &[f64]) {
        let rows = self.n();
        self.passed.clear();
        self.passed.resize(rows, false);
        // SAFETY: `AtomicBool` has the size, alignment and bit validity of `bool`, and the
        // slices are borrowed exclusively for the sweeps.
        let as_atomic = |v: &mut Vec<bool>| -> &[AtomicBool] {
            unsafe { &*(v.as_mut_slice() as *mut [bool] as *const [AtomicBool]) }
        };
        let (g, passed) = (as_atomic(&mut self.grounded), as_atomic(&mut self.passed));
        let a = &self.matrix.upper;
        let visit = |r: usize| -> bool {
            if passed[r].load(Ordering::Relaxed) {
                return false;
            }
            let (cols, _) = a.row(r);
            let mut marked = false;
            if !g[r].load(Ordering::Relaxed) {
                if !cols.iter().any(|&j| g[j as usize].load(Ordering::Relaxed)) {
                    return false;
                }
                g[r].store(true, Ordering::Relaxed);
                marked = true;
            }
            for &j in cols {
                // A load and a store, not a read-modify-write: two rows that mark the same one
                // both store `true`.
                if !g[j as usize].load(Ordering::Relaxed) {
                    g[j as usize].store(true, Ordering::Relaxed);
                    marked = true;
                }
            }
            passed[r].store(true, Ordering::Relaxed);
            marked
        };
        let mut forward = true;
        loop {
            let marked = (0..rows.div_ceil(SWEEP_PIECE))
                .into_par_iter()
                .map(|c| {
                    let piece = c * SWEEP_PIECE..((c + 1) * SWEEP_PIECE).min(rows);
                    let mut any = false;
                    if forward {
                        piece.for_each(|r| any |= visit(r));
                    } else {
                        piece.rev().for_each(|r| any |= visit(r));
                    }
                    any
                })
                .reduce(|| false, |x, y| x || y);
            if !marked {
                break;
            }
            forward = !forward;
        }
        self.enclosed = self.grounded.par_iter().filter(|g| !**g).count();
        if self.enclosed == 0 {
            return;
        }
        let kappa = k.density * k.compressibility / (k.time_step * k.time_step);
        let SymmetricMatrix { upper, rows: full } = &mut self.matrix;
        let diag = upper.diagonal_mut();
        for r in 0..rows {
            if !self.grounded[r] {
                diag[r] += kappa;
                let d = &mut full.val[full.row_ptr[r]];
                *d = (f64::from(*d) + kappa) as Stored;
                self.rhs[r] += kappa * previous[self.unknowns[r] as usize];
            }
        }
    }
}

/// [`pressure_rows::pressure_row_scalar`], or its AVX2 twin where the CPU has it.
fn pressure_row<const D: usize>(
    p: Rows<D>,
    (i, r): (usize, usize),
    k: RowCoefficients,
    (kind, row_of): (&[Kind], &[u32]),
    out: RowSlots,
) -> RowSums {
    dispatch!(
        pressure_rows_simd::pressure_row,
        pressure_rows::pressure_row_scalar,
        p,
        (i, r),
        k,
        (kind, row_of),
        out
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Params, Simulation};

    /// Rows of random points in a box joined within `radius` (a random geometric graph: chains,
    /// islands and loops in every direction of the row order), as the matrix structure, and
    /// `seeds` random rows marked as touching the surface.
    fn random_system(n: usize, radius: f64, seeds: usize, seed: u64) -> PressureSystem<3> {
        let mut rnd = crate::test_rng::uniform(seed);
        let pts: Vec<[f64; 3]> = (0..n).map(|_| [rnd(), rnd(), rnd()]).collect();
        let mut sys = PressureSystem::<3>::default();
        let mut a = crate::linalg::CsrMatrix::<f64> {
            row_ptr: vec![0],
            ..Default::default()
        };
        for (i, p) in pts.iter().enumerate() {
            a.col.push(i as u32);
            a.val.push(1.0);
            for (j, q) in pts.iter().enumerate() {
                let d2: f64 = (0..3).map(|d| (p[d] - q[d]).powi(2)).sum();
                if j != i && d2 < radius * radius {
                    a.col.push(j as u32);
                    a.val.push(-0.1);
                }
            }
            a.row_ptr.push(a.col.len());
        }
        sys.matrix = SymmetricMatrix::from_full(&a);
        sys.unknowns = (0..n as u32).collect();
        sys.rhs = vec![0.0; n];
        sys.grounded = vec![false; n];
        for _ in 0..seeds {
            sys.grounded[(rnd() * n as f64) as usize] = true;
        }
        sys
    }

    /// The rows reachable from the seeds, by a plain breadth-first search.
    fn reachable(sys: &PressureSystem<3>) -> Vec<bool> {
        let mut seen = sys.grounded.clone();
        let mut queue: Vec<usize> = (0..seen.len()).filter(|&r| seen[r]).collect();
        while let Some(r) = queue.pop() {
            for &j in &sys.matrix.rows.row(r).0[1..] {
                if !seen[j as usize] {
                    seen[j as usize] = true;
                    queue.push(j as usize);
                }
            }
        }
        seen
    }

    fn coefficients() -> PpeCoefficients {
        PpeCoefficients {
            re: 1.0,
            re_kept: 1.0,
            laplacian: 1.0,
            n0: 1.0,
            density: 1000.0,
            time_step: 0.01,
            gamma: 0.0,
            compressibility: 1e-7,
        }
    }

    /// The sweeps find exactly the rows a breadth-first search reaches, on one thread and on
    /// four, and only the others get the compressible term on their diagonal and right-hand side.
    #[test]
    fn enclosed_rows_are_those_no_search_from_the_surface_reaches() {
        // Near the percolation radius: many islands, some long winding ones.
        for (seed, radius, seeds) in [(1, 0.045, 3), (2, 0.05, 1), (3, 0.042, 20), (4, 0.1, 0)] {
            let sys = random_system(9000, radius, seeds, seed);
            let want = reachable(&sys);
            let enclosed = want.iter().filter(|g| !**g).count();
            assert!(
                seeds == 0 || (enclosed > 0 && enclosed < want.len()),
                "{enclosed}"
            );
            let previous = vec![100.0; want.len()];
            for threads in [1, 4] {
                let mut s = sys.clone();
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap()
                    .install(|| s.treat_enclosed(coefficients(), &previous));
                assert_eq!(s.grounded, want, "seed {seed}, {threads} threads");
                assert_eq!(s.enclosed, enclosed);
                let kappa = 1000.0 * 1e-7 / 1e-4;
                for r in 0..want.len() {
                    let (diag, rhs) = (s.matrix.upper.diagonal()[r], s.rhs[r]);
                    let stored = s.matrix.rows.val[s.matrix.rows.row_ptr[r]];
                    let want_diag = if want[r] { 1.0 } else { 1.0 + kappa };
                    assert_eq!(stored, want_diag as Stored);
                    if want[r] {
                        assert_eq!((diag, rhs), (1.0, 0.0));
                    } else {
                        assert_eq!((diag, rhs), (1.0 + kappa, kappa * 100.0));
                    }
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
        let m = &sim.workspace().system.matrix;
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
        let c = 4.0 / (sim.constants().n0_laplacian * sim.constants().lambda);
        let re = sim.params().re_laplacian * l0;
        let radius = sim.workspace().multigrid.params().kept_radius * l0;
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
