//! Aggregation multigrid on the particle lattice, used as the PCG preconditioner.
//!
//! Every unknown sits at a particle; its level-0 coordinate is its lattice cell, written per axis
//! as twice the signed offset `T` from the centre of the domain (even on a lattice with a node at
//! the centre, odd on one without). Level `k+1` aggregates the nodes of level `k` in pairs
//! counted outward from the centre, the centre node (if any) alone. The
//! hierarchy is therefore mirror-symmetric about every centre plane, as the tank is, so a
//! y-mirrored flow sees a mirrored preconditioner (aggregating from one side would seed mirror
//! differences at the PCG tolerance, which the flow amplifies). About `2^D` particles per
//! aggregate on an undisturbed lattice. Interpolation is piecewise constant, so the Galerkin
//! coarse matrix `Pᵀ A P` is the sum of the fine entries between two aggregates and stays
//! symmetric positive definite. One application is a cycle with damped-Jacobi smoothing, an
//! over-corrected coarse correction and a dense Cholesky solve on the coarsest level: a V-cycle
//! down to level 1, a K-cycle below (each level solved by two flexible-CG steps preconditioned by
//! its own cycle, [`MultigridParams::krylov_from`]). The hierarchy is built for the pressure
//! matrix's near couplings only ([`MultigridParams::kept_radius`]). Every loop is a gather and
//! every dot product a chunked reduction, so the result does not depend on the thread count.

use super::chunk_sums::prefetch;
use super::csr::{pad_row, padded_len, Csr, CsrMatrix, Entry};
use super::dense::Cholesky;
use super::pcg::Preconditioner;
use super::symmetric::{Stored, SymmetricMatrix};
use crate::parallel::dot;
use rayon::prelude::*;

/// Sizes below which a level is solved directly.
const COARSEST: usize = 256;
const MAX_LEVELS: usize = 24;

/// Smoothing parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MultigridParams {
    /// Damped-Jacobi sweeps before and after the coarse correction.
    pub sweeps: usize,
    /// Jacobi damping `ω`.
    pub omega: f64,
    /// Over-correction `α` of the coarse-grid correction `x += α P x_c`. Piecewise-constant
    /// interpolation underestimates smooth errors (an aggregate's correction is flat where the
    /// error is curved), which a factor between 1 and 2 makes up for (Blaheta 1986; Notay &
    /// Vassilevski 2008). Any `0 < α < 2` keeps the V-cycle symmetric positive definite (the
    /// coarse correction's eigenvalues lie in `[1 − α, 1)`). On the B2 tank 1.5 saves about a
    /// quarter of the PCG iterations against 1.
    pub coarse_scale: f64,
    /// First level solved by the K-cycle ([`Cycle::krylov`]) instead of the V-cycle's single
    /// recursion: every level from this one down to the coarsest (exclusive). The preconditioner
    /// is then no longer a fixed linear operator, which the flexible PCG allows for. From level 1
    /// it costs most (a second visit of the largest coarse level); from level 2 it saves about a
    /// fifth of the PCG iterations of the V-cycle on the B2 tank with a disordered fluid, for a
    /// sixth more time in the coarse part of an application; from level 3 it saves nothing.
    /// `usize::MAX`: the plain V-cycle.
    pub krylov_from: usize,
    /// Radius, in particle spacings `l0`, of the pressure matrix's entries that the
    /// preconditioner keeps ([`SymmetricMatrix::rows`], capped at the Laplacian radius): the
    /// couplings of farther neighbours, the kernel's smallest, are lumped onto the diagonal, so
    /// that every row sum, and with them the smooth errors the coarse levels must see, stays.
    /// The multigrid is then built for a sparser matrix than the PCG solves, which changes how
    /// fast the PCG converges, not to what. At 1.5 (the nearest and the diagonal neighbours of
    /// the lattice, 18 of 32 in 3D at the default radius 2.1) the iterations stay those of the
    /// full matrix while the finest smoother and the Galerkin product read about half the
    /// entries; at 1.3 they double.
    pub kept_radius: f64,
}

impl Default for MultigridParams {
    fn default() -> Self {
        MultigridParams {
            sweeps: 1,
            omega: 0.9,
            coarse_scale: 1.5,
            krylov_from: 2,
            kept_radius: 1.5,
        }
    }
}

#[derive(Debug, Clone, Default)]
struct Level<const D: usize> {
    /// This level's matrix (level 0 uses the system's full rows).
    a: CsrMatrix<Stored>,
    inv_diag: Vec<f64>,
    /// Doubled signed offsets from the centre (see the module docs).
    coords: Vec<[i32; D]>,
    /// node → aggregate on the next level.
    agg: Vec<u32>,
    /// Next level's aggregates: `members[start[I]..start[I+1]]` are the nodes of `I`.
    start: Vec<usize>,
    members: Vec<u32>,
    /// Scratch of the counting sort that fills `members`.
    fill: Vec<usize>,
    /// Window key of each node's aggregate (scratch of the Galerkin product).
    key: Vec<i32>,
    /// Per-block buffers of the Galerkin product that builds this level's matrix.
    blocks: Vec<RowBlock>,
    b: Vec<f64>,
    x: Vec<f64>,
    r: Vec<f64>,
    /// The K-cycle's vectors (coarse levels): first correction, its product, second residual.
    c1: Vec<f64>,
    v1: Vec<f64>,
    r2: Vec<f64>,
    partials: Vec<f64>,
}

/// The hierarchy and its workspaces, rebuilt by [`Multigrid::setup`] each step.
#[derive(Debug, Clone, Default)]
pub struct Multigrid<const D: usize> {
    params: MultigridParams,
    levels: Vec<Level<D>>,
    n_levels: usize,
    cell_map: Vec<u32>,
    dense: Vec<f64>,
    coarse: Cholesky,
    coarse_ok: bool,
}

impl<const D: usize> Multigrid<D> {
    pub fn params(&self) -> &MultigridParams {
        &self.params
    }

    pub fn new(params: MultigridParams) -> Self {
        Multigrid {
            params,
            ..Default::default()
        }
    }

    /// Number of levels of the last setup, and the size of each.
    pub fn level_sizes(&self) -> Vec<usize> {
        (0..self.n_levels).map(|k| self.levels[k].x.len()).collect()
    }

    /// Stored entries of each coarse level's matrix (level 0 is the caller's, not counted).
    pub fn coarse_nnz(&self) -> Vec<usize> {
        (1..self.n_levels).map(|k| self.levels[k].a.nnz()).collect()
    }

    /// Builds the hierarchy for the system's matrix `sys` (from its full rows, which may leave
    /// far couplings lumped onto the diagonal, see [`MultigridParams::kept_radius`]; the
    /// smoother's diagonal is theirs) whose unknown `i` has lattice
    /// coordinates `coords[i]` (doubled signed offsets from the centre, see the module docs).
    /// `reach` bounds the coupling distance in lattice units (the Laplacian radius / l0).
    pub fn setup(&mut self, sys: &SymmetricMatrix, coords: &[[i32; D]], reach: f64) {
        let a = &sys.rows;
        assert_eq!(coords.len(), a.n(), "multigrid: one coordinate per unknown");
        if self.levels.is_empty() {
            self.levels.push(Level::default());
        }
        {
            let l0 = &mut self.levels[0];
            l0.coords.clear();
            l0.coords.extend_from_slice(coords);
            a.diagonal(&mut l0.inv_diag);
            invert(&mut l0.inv_diag);
            for v in [&mut l0.x, &mut l0.r] {
                v.resize(a.n(), 0.0);
            }
        }
        let mut k = 0;
        // Largest coordinate offset (in this level's node spacing) between coupled nodes: the
        // reach plus one for particles displaced from their lattice node, then at most
        // `⌊r/2⌋ + 1` on the next level.
        let mut r = reach.floor() as i64 + 1;
        while k + 1 < MAX_LEVELS {
            let n = self.levels[k].coords.len();
            if n <= COARSEST {
                break;
            }
            r = r / 2 + 1;
            if self.levels.len() < k + 2 {
                self.levels.push(Level::default());
            }
            let (fine, coarse) = self.levels.split_at_mut(k + 1);
            let fine = &mut fine[k];
            let coarse = &mut coarse[0];
            aggregate(fine, coarse, &mut self.cell_map);
            window_keys(fine, &coarse.coords, r);
            let mut blocks = std::mem::take(&mut coarse.blocks);
            let m = if k == 0 { a.view() } else { fine.a.view() };
            galerkin(m, fine, coarse, &mut blocks, r);
            coarse.blocks = blocks;
            let nc = coarse.coords.len();
            coarse.a.diagonal(&mut coarse.inv_diag);
            invert(&mut coarse.inv_diag);
            for v in [
                &mut coarse.b,
                &mut coarse.x,
                &mut coarse.r,
                &mut coarse.c1,
                &mut coarse.v1,
                &mut coarse.r2,
            ] {
                v.resize(nc, 0.0);
            }
            k += 1;
            if nc * 10 > n * 9 {
                break; // no longer coarsening
            }
        }
        self.n_levels = k + 1;
        // Dense factor of the coarsest level.
        let n = self.levels[k].x.len();
        self.coarse_ok = false;
        if n <= 4 * COARSEST {
            self.dense.clear();
            self.dense.resize(n * n, 0.0);
            let m = if k == 0 {
                a.view()
            } else {
                self.levels[k].a.view()
            };
            for i in 0..n {
                let (c, v) = m.row(i);
                for (&j, &x) in c.iter().zip(v) {
                    self.dense[i * n + j as usize] += f64::from(x);
                }
            }
            self.coarse_ok = self.coarse.factor(&self.dense, n).is_some();
        }
    }
}

/// Vector loops of a level run in pieces of at least this many rows (a level smaller than two
/// pieces runs on one thread: its loops are too short to pay for a fork), as its row products
/// do ([`super::csr::ROW_PIECE`]).
const PIECE: usize = super::csr::ROW_PIECE;

/// Damped-Jacobi smoothing of `A x = b` from `x = 0`: `x = ω D⁻¹ b`, then `sweeps − 1` more
/// sweeps (`r` is scratch; the vectors are swapped, not copied).
fn smooth_from_zero(
    a: Csr<Stored>,
    inv_diag: &[f64],
    b: &[f64],
    x: &mut Vec<f64>,
    r: &mut Vec<f64>,
    sweeps: usize,
    omega: f64,
) {
    x.par_iter_mut()
        .zip(b)
        .zip(inv_diag)
        .with_min_len(PIECE)
        .for_each(|((x, b), d)| *x = omega * d * b);
    for _ in 1..sweeps {
        a.jacobi_sweep(inv_diag, omega, b, x, r);
        std::mem::swap(x, r);
    }
}

fn invert(d: &mut [f64]) {
    d.par_iter_mut()
        .for_each(|v| *v = if *v > 0.0 { 1.0 / *v } else { 0.0 });
}

/// Aggregate of a node at doubled offset `t` from the centre, again as a doubled offset of the
/// same parity: pairs counted outward from the centre, the centre node (even `t`) alone.
fn coarse_coordinate(t: i32) -> i32 {
    t.signum() * (2 * ((t.abs() + 3) / 4) - t.abs() % 2)
}

/// Groups the nodes of `fine` into the nodes of `coarse` (numbered in cell order), filling
/// `fine.agg`, `fine.start`, `fine.members` and `coarse.coords`.
fn aggregate<const D: usize>(fine: &mut Level<D>, coarse: &mut Level<D>, cell_map: &mut Vec<u32>) {
    // The aggregates' bounds from the nodes': along an axis all nodes have the same parity
    // (module docs), on which `coarse_coordinate` is non-decreasing, so two calls per axis
    // give them, not one per node.
    let (lo_t, hi_t) = fine
        .coords
        .par_iter()
        .fold(
            || ([i32::MAX; D], [i32::MIN; D]),
            |(mut lo, mut hi), c| {
                for d in 0..D {
                    lo[d] = lo[d].min(c[d]);
                    hi[d] = hi[d].max(c[d]);
                }
                (lo, hi)
            },
        )
        .reduce(
            || ([i32::MAX; D], [i32::MIN; D]),
            |(a, b), (c, e)| {
                (
                    std::array::from_fn(|d| a[d].min(c[d])),
                    std::array::from_fn(|d| b[d].max(e[d])),
                )
            },
        );
    let lo: [i32; D] = std::array::from_fn(|d| coarse_coordinate(lo_t[d]));
    let hi: [i32; D] = std::array::from_fn(|d| coarse_coordinate(hi_t[d]));
    let mut dims = [1usize; D];
    for d in 0..D {
        dims[d] = ((hi[d] - lo[d]) / 2 + 1) as usize;
    }
    let cells: usize = dims.iter().product();
    assert!(
        cells <= u32::MAX as usize,
        "multigrid: too many coarse cells"
    );
    // Each node's coarse cell, computed once (in `agg`, then replaced by the aggregate's number).
    fine.agg.resize(fine.coords.len(), 0);
    fine.agg
        .par_iter_mut()
        .zip(&fine.coords)
        .for_each(|(g, c)| {
            let mut idx = 0usize;
            for d in 0..D {
                debug_assert_eq!(
                    (c[d] - lo_t[d]) % 2,
                    0,
                    "multigrid: mixed parities on an axis"
                );
                idx = idx * dims[d] + ((coarse_coordinate(c[d]) - lo[d]) / 2) as usize;
            }
            *g = idx as u32;
        });
    cell_map.clear();
    cell_map.resize(cells, u32::MAX);
    for &idx in &fine.agg {
        cell_map[idx as usize] = 0;
    }
    coarse.coords.clear();
    let mut next = 0u32;
    for (idx, slot) in cell_map.iter_mut().enumerate() {
        if *slot == 0 {
            *slot = next;
            next += 1;
            let mut c = [0i32; D];
            let mut rest = idx;
            for d in (0..D).rev() {
                c[d] = lo[d] + 2 * (rest % dims[d]) as i32;
                rest /= dims[d];
            }
            coarse.coords.push(c);
        }
    }
    let nc = next as usize;
    let map = &*cell_map;
    fine.agg.par_iter_mut().for_each(|g| *g = map[*g as usize]);
    // Counting sort of nodes by aggregate.
    fine.start.clear();
    fine.start.resize(nc + 1, 0);
    for &g in &fine.agg {
        fine.start[g as usize + 1] += 1;
    }
    for i in 0..nc {
        fine.start[i + 1] += fine.start[i];
    }
    fine.members.resize(fine.agg.len(), 0);
    fine.fill.clear();
    fine.fill.extend_from_slice(&fine.start);
    for (i, &g) in fine.agg.iter().enumerate() {
        fine.members[fine.fill[g as usize]] = i as u32;
        fine.fill[g as usize] += 1;
    }
}

/// Scratch of one worker while summing an aggregate's row: a dense window of `(2r+1)^D` slots,
/// each with its sum and a fine node of the aggregate it stands for (`u32::MAX`: untouched).
#[derive(Default)]
struct Window {
    val: Vec<f64>,
    node: Vec<u32>,
}

thread_local! {
    static WINDOW: std::cell::RefCell<Window> = std::cell::RefCell::new(Window::default());
}

/// Coarse rows per block of the Galerkin product: each block is summed by one task into its
/// own buffers, in one pass, then copied into the CSR arrays.
const GALERKIN_BLOCK: usize = 256;

/// Coarse rows ahead of the one being summed whose members' fine rows the Galerkin product
/// prefetches: the members of an aggregate are rows far apart in the fine order, more streams
/// than the hardware prefetchers follow. The prefetch changes the speed only, not the sums.
const GALERKIN_AHEAD: usize = 4;

/// One block's rows of the coarse matrix.
#[derive(Debug, Clone, Default)]
struct RowBlock {
    /// Entries per row.
    len: Vec<u32>,
    col: Vec<u32>,
    val: Vec<Stored>,
}

/// `K(t) = Σ_d ⌊t_d/2⌋ wᵈ` of doubled offsets `t` for a window of width `w` (see [`galerkin`]).
#[inline(always)]
fn window_key<const D: usize>(t: &[i32; D], width: usize) -> i64 {
    t.iter()
        .fold(0i64, |k, &c| k * width as i64 + (c >> 1) as i64)
}

/// The window key of every fine node's aggregate into `fine.key`, for [`galerkin`] with
/// reach `r`.
fn window_keys<const D: usize>(fine: &mut Level<D>, coarse: &[[i32; D]], r: i64) {
    let width = (2 * r + 1) as usize;
    fine.key.resize(fine.agg.len(), 0);
    fine.key
        .par_iter_mut()
        .zip(&fine.agg)
        .for_each(|(k, &g)| *k = window_key(&coarse[g as usize], width) as i32);
}

/// Coarse matrix `Pᵀ A P`: row `I` sums the fine rows of its members, columns merged by
/// aggregate through a window indexed by the coordinate offset (in `[-r, r]^D` node spacings).
/// Rows are stored padded (see [`super::csr::ROW_MULTIPLE`]).
/// One pass over blocks of coarse rows into per-block buffers (kept between calls), then the
/// blocks are copied into the CSR arrays: no allocation once warm, and the same entries in the
/// same order for any thread count.
fn galerkin<V: Entry, const D: usize>(
    a: Csr<V>,
    fine: &Level<D>,
    coarse: &mut Level<D>,
    blocks: &mut Vec<RowBlock>,
    r: i64,
) {
    let nc = coarse.coords.len();
    let width = (2 * r + 1) as usize;
    let size = width.pow(D as u32);
    let coords = &coarse.coords;
    // The window slot of aggregate `J` in the row of aggregate `I` is
    // `Σ_d ((t_J − t_I)/2 + r) wᵈ` (t the doubled offsets, of equal parity along each axis, so
    // `(t_J − t_I)/2 = ⌊t_J/2⌋ − ⌊t_I/2⌋`): with the key `K(t) = Σ_d ⌊t_d/2⌋ wᵈ` of every
    // node's aggregate precomputed, a slot is `K_J − K_I + K_centre`, one load and two adds per
    // entry (`fine.key`, from `window_keys`). The couplings stay within the window by the bound
    // `r` of `setup` (checked per axis in debug builds).
    let centre = (0..D).fold(0i64, |k, _| k * width as i64 + r);
    let sum_row = |w: &mut Window, ci: usize| {
        // The member rows of the aggregate GALERKIN_AHEAD rows on (see `GALERKIN_AHEAD`).
        let ahead = ci + GALERKIN_AHEAD;
        if ahead < nc {
            for &m in &fine.members[fine.start[ahead]..fine.start[ahead + 1]] {
                let m = m as usize;
                prefetch(a.col, a.val, a.row_ptr[m]..a.row_ptr[m + 1]);
            }
        }
        let me = coords[ci];
        let base = centre - window_key(&me, width);
        for &i in &fine.members[fine.start[ci]..fine.start[ci + 1]] {
            let (cols, vals) = a.row(i as usize);
            for (&j, &v) in cols.iter().zip(vals) {
                let slot = (base + fine.key[j as usize] as i64) as usize;
                #[cfg(debug_assertions)]
                {
                    let other = coords[fine.agg[j as usize] as usize];
                    for d in 0..D {
                        let off = ((other[d] - me[d]) / 2) as i64 + r;
                        assert!(
                            (0..width as i64).contains(&off),
                            "multigrid: coupling beyond the aggregation window"
                        );
                    }
                }
                w.node[slot] = j;
                w.val[slot] += Into::<f64>::into(v);
            }
        }
    };
    // The row out of the window, in slot order (the aggregates' coordinate order), without a
    // branch per slot: every slot is written at `e`, which only a touched one advances (no
    // sorted list of the touched slots, no test per entry for the first touch).
    let emit = |w: &mut Window, blk: &mut RowBlock| {
        let first = blk.col.len();
        blk.col.resize(first + size, 0);
        blk.val.resize(first + size, 0.0);
        let (oc, ov) = (&mut blk.col[first..], &mut blk.val[first..]);
        let mut e = 0;
        for (v, node) in w.val[..size].iter_mut().zip(&mut w.node[..size]) {
            let hit = *node != u32::MAX;
            oc[e] = fine.agg[if hit { *node as usize } else { 0 }];
            ov[e] = Stored::from_f64(*v);
            e += hit as usize;
            *v = 0.0;
            *node = u32::MAX;
        }
        let stored = padded_len(e);
        blk.len.push(stored as u32);
        blk.col.resize(first + stored, 0);
        blk.val.resize(first + stored, 0.0);
        pad_row(&mut blk.col[first..], &mut blk.val[first..], e);
    };
    let nb = nc.div_ceil(GALERKIN_BLOCK);
    if blocks.len() < nb {
        blocks.resize_with(nb, RowBlock::default);
    }
    blocks[..nb]
        .par_iter_mut()
        .enumerate()
        .for_each(|(b, blk)| {
            WINDOW.with(|w| {
                let w = &mut *w.borrow_mut();
                if w.val.len() < size {
                    w.val.resize(size, 0.0);
                    w.node.resize(size, u32::MAX);
                }
                blk.len.clear();
                blk.col.clear();
                blk.val.clear();
                for ci in b * GALERKIN_BLOCK..((b + 1) * GALERKIN_BLOCK).min(nc) {
                    sum_row(w, ci);
                    emit(w, blk);
                }
            });
        });
    let m = &mut coarse.a;
    m.row_ptr.clear();
    m.row_ptr.push(0);
    let mut acc = 0usize;
    for blk in &blocks[..nb] {
        for &l in &blk.len {
            acc += l as usize;
            m.row_ptr.push(acc);
        }
    }
    m.col.resize(acc, 0);
    m.val.resize(acc, 0.0);
    let cols = crate::parallel::DisjointSlice::new(&mut m.col);
    let vals = crate::parallel::DisjointSlice::new(&mut m.val);
    let row_ptr = &m.row_ptr;
    blocks[..nb].par_iter().enumerate().for_each(|(b, blk)| {
        let first = row_ptr[b * GALERKIN_BLOCK];
        let range = first..first + blk.col.len();
        // SAFETY: blocks cover disjoint row ranges of row_ptr.
        let (oc, ov) = unsafe { (cols.range(range.clone()), vals.range(range)) };
        oc.copy_from_slice(&blk.col);
        ov.copy_from_slice(&blk.val);
    });
}

impl<const D: usize> Preconditioner for Multigrid<D> {
    fn apply(&mut self, a: &SymmetricMatrix, r: &[f64], z: &mut [f64]) {
        let cycle = Cycle {
            params: self.params,
            fine: a.rows.view(),
            coarse: &self.coarse,
            coarse_ok: self.coarse_ok,
        };
        cycle.solve(&mut self.levels[..self.n_levels], 0, Some((r, z)));
    }
}

/// What every level of one preconditioner application reads.
struct Cycle<'a> {
    params: MultigridParams,
    /// Level 0's matrix: the system's full rows.
    fine: Csr<'a, Stored>,
    coarse: &'a Cholesky,
    coarse_ok: bool,
}

impl Cycle<'_> {
    /// Approximately solves level `k`'s system (`levels[0]`; the rest of `levels` are the
    /// coarser ones) into its `x`: smooth from zero, restrict the residual, solve the next level
    /// (by [`Cycle::krylov`] from `krylov_from` on, else by this cycle), prolong the
    /// over-corrected coarse correction, smooth. Level 0 reads its right-hand side from `fine`
    /// and writes its result there (`(r, z)`); the others keep theirs in `b` and `x`.
    fn solve<const D: usize>(
        &self,
        levels: &mut [Level<D>],
        k: usize,
        fine: Option<(&[f64], &mut [f64])>,
    ) {
        let MultigridParams {
            sweeps,
            omega,
            coarse_scale,
            krylov_from,
            ..
        } = self.params;
        let (lvl, coarser) = levels.split_first_mut().expect("a level to solve");
        let Level {
            a,
            inv_diag,
            b,
            x,
            r,
            agg,
            start,
            members,
            ..
        } = lvl;
        let (m, b, mut out) = match fine {
            Some((rhs, z)) => (self.fine, rhs, Some(z)),
            None => (a.view(), &b[..], None),
        };
        if coarser.is_empty() {
            if self.coarse_ok {
                x.copy_from_slice(b);
                self.coarse.solve(x);
            } else {
                smooth_from_zero(m, inv_diag, b, x, r, 4 * sweeps, omega);
            }
            if let Some(z) = out {
                z.copy_from_slice(x);
            }
            return;
        }
        smooth_from_zero(m, inv_diag, b, x, r, sweeps, omega);
        m.residual(b, x, r);
        let res = &*r;
        coarser[0]
            .b
            .par_iter_mut()
            .enumerate()
            .with_min_len(PIECE / 8)
            .for_each(|(ci, b)| {
                *b = members[start[ci]..start[ci + 1]]
                    .iter()
                    .map(|&i| res[i as usize])
                    .sum();
            });
        if k + 1 >= krylov_from && coarser.len() > 1 {
            self.krylov(coarser, k + 1);
        } else {
            self.solve(coarser, k + 1, None);
        }
        let xc = &coarser[0].x;
        x.par_iter_mut()
            .zip(&*agg)
            .with_min_len(PIECE)
            .for_each(|(x, &g)| *x += coarse_scale * xc[g as usize]);
        for s in 0..sweeps {
            match out.as_deref_mut() {
                Some(z) if s + 1 == sweeps => m.jacobi_sweep(inv_diag, omega, b, x, z),
                _ => {
                    m.jacobi_sweep(inv_diag, omega, b, x, r);
                    std::mem::swap(x, r);
                }
            }
        }
    }

    /// The K-cycle's solve of level `k` (`levels[0]`, not the coarsest; Notay & Vassilevski
    /// 2008, Notay 2010): up to two steps of flexible conjugate gradients on its system, each
    /// preconditioned by [`Cycle::solve`], the second skipped when the first leaves less than
    /// [`K_CYCLE_SKIP`] of the residual; the result is the energy-optimal combination of the two
    /// corrections, which makes up for what a V-cycle's piecewise-constant interpolation loses
    /// level by level. Deterministic: its dot products are the chunked reductions of
    /// [`crate::parallel`].
    fn krylov<const D: usize>(&self, levels: &mut [Level<D>], k: usize) {
        self.solve(levels, k, None);
        let lvl = &mut levels[0];
        std::mem::swap(&mut lvl.x, &mut lvl.c1);
        let a = lvl.a.view();
        // First step: c1 = B b, v1 = A c1, x = (c1ᵀb / c1ᵀv1) c1, r2 = b − A x.
        a.mul(&lvl.c1, &mut lvl.v1);
        let rho1 = dot(&lvl.c1, &lvl.v1, &mut lvl.partials);
        let s1 = dot(&lvl.c1, &lvl.b, &mut lvl.partials) / rho1;
        let (c1, v1) = (&lvl.c1, &lvl.v1);
        if !(rho1 > 0.0 && s1.is_finite()) {
            lvl.x.copy_from_slice(c1);
            return;
        }
        lvl.r2
            .par_iter_mut()
            .zip(&lvl.b)
            .zip(v1)
            .with_min_len(PIECE)
            .for_each(|((r2, b), v)| *r2 = b - s1 * v);
        let rr = dot(&lvl.r2, &lvl.r2, &mut lvl.partials);
        let bb = dot(&lvl.b, &lvl.b, &mut lvl.partials);
        let (mut f1, mut f2) = (s1, 0.0);
        if rr > K_CYCLE_SKIP * K_CYCLE_SKIP * bb {
            // Second step: d = B r2 (into x), w = A d (into r), then the combination of c1 and d
            // that minimises the error in the energy norm.
            std::mem::swap(&mut lvl.b, &mut lvl.r2);
            self.solve(levels, k, None);
            let lvl = &mut levels[0];
            std::mem::swap(&mut lvl.b, &mut lvl.r2);
            lvl.a.view().mul(&lvl.x, &mut lvl.r);
            let gamma = dot(&lvl.x, &lvl.v1, &mut lvl.partials);
            let beta = dot(&lvl.x, &lvl.r, &mut lvl.partials);
            let alpha2 = dot(&lvl.x, &lvl.r2, &mut lvl.partials);
            let rho2 = beta - gamma * gamma / rho1;
            if rho2 > 0.0 {
                (f1, f2) = (s1 - gamma * alpha2 / (rho1 * rho2), alpha2 / rho2);
            }
        }
        let lvl = &mut levels[0];
        let c1 = &lvl.c1;
        let x = lvl.x.par_iter_mut().zip(c1).with_min_len(PIECE);
        if f2 == 0.0 {
            x.for_each(|(x, c)| *x = f1 * c);
        } else {
            x.for_each(|(x, c)| *x = f1 * c + f2 * *x);
        }
    }
}

/// The K-cycle skips its second step when the first leaves a relative residual below this
/// (Notay's `t = 0.25`).
const K_CYCLE_SKIP: f64 = 0.25;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::csr::tests::max_difference;
    use crate::linalg::pcg::{Jacobi, Pcg, PcgParams};

    /// 3D 7-point Poisson matrix on an `n³` grid, Dirichlet on the top face only.
    /// Coordinates are doubled offsets from the centre, as the solver passes them.
    fn poisson(n: usize) -> (CsrMatrix, Vec<[i32; 3]>) {
        let id = |i: usize, j: usize, k: usize| (i * n + j) * n + k;
        let mut m = CsrMatrix {
            row_ptr: vec![0],
            ..Default::default()
        };
        let mut coords = Vec::new();
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    let t = |i: usize| 2 * i as i32 - (n as i32 - 1);
                    coords.push([t(i), t(j), t(k)]);
                    let mut diag = 0.0;
                    let mut row = Vec::new();
                    for (di, dj, dk) in [
                        (-1, 0, 0),
                        (1, 0, 0),
                        (0, -1, 0),
                        (0, 1, 0),
                        (0, 0, -1),
                        (0, 0, 1),
                    ] {
                        let (a, b, c) = (i as i64 + di, j as i64 + dj, k as i64 + dk);
                        if c == n as i64 {
                            diag += 1.0; // Dirichlet neighbour above
                        } else if a >= 0 && b >= 0 && c >= 0 && a < n as i64 && b < n as i64 {
                            diag += 1.0;
                            row.push((id(a as usize, b as usize, c as usize) as u32, -1.0));
                        }
                    }
                    row.push((id(i, j, k) as u32, diag));
                    row.sort_by_key(|e| e.0);
                    for (c, v) in row {
                        m.col.push(c);
                        m.val.push(v);
                    }
                    m.row_ptr.push(m.col.len());
                }
            }
        }
        (m, coords)
    }

    /// Every coarse matrix is `Pᵀ A P` of the level above (checked densely, in the `f32` of
    /// its storage), its rows padded to whole chunks with zeros.
    #[test]
    fn coarse_matrices_are_the_galerkin_products_with_padded_rows() {
        let (a, coords) = poisson(16);
        let u = SymmetricMatrix::from_full(&a);
        let mut mg = Multigrid::<3>::new(MultigridParams::default());
        mg.setup(&u, &coords, 1.0);
        assert!(mg.n_levels >= 3, "{}", mg.n_levels);
        let dense = |m: Csr<f64>| {
            let mut d = vec![vec![0.0; m.n()]; m.n()];
            for (i, row) in d.iter_mut().enumerate() {
                let (c, v) = m.row(i);
                c.iter().zip(v).for_each(|(&j, &x)| row[j as usize] += x);
            }
            d
        };
        let mut fine = dense(a.view());
        for k in 1..mg.n_levels {
            let (lvl, agg) = (&mg.levels[k], &mg.levels[k - 1].agg);
            let mut want = vec![vec![0.0; lvl.a.n()]; lvl.a.n()];
            for (i, row) in fine.iter().enumerate() {
                for (j, &x) in row.iter().enumerate() {
                    want[agg[i] as usize][agg[j] as usize] += x;
                }
            }
            let val: Vec<f64> = lvl.a.val.iter().map(|&v| v as f64).collect();
            let got = dense(Csr {
                row_ptr: &lvl.a.row_ptr,
                col: &lvl.a.col,
                val: &val,
            });
            for (w, g) in want.iter().flatten().zip(got.iter().flatten()) {
                assert!(
                    (w - g).abs() <= 1e-6 * w.abs(),
                    "level {k}: {g} against {w}"
                );
            }
            for i in 0..lvl.a.n() {
                let (c, v) = lvl.a.row(i);
                assert_eq!(
                    c.len() % crate::linalg::csr::ROW_MULTIPLE,
                    0,
                    "level {k} row {i}"
                );
                let real = c.windows(2).take_while(|p| p[0] < p[1]).count() + 1;
                assert!(v[real..].iter().all(|&x| x == 0.0), "level {k} row {i}");
            }
            fine = got;
        }
    }

    #[test]
    fn multigrid_preconditioned_cg_converges_faster_and_to_the_same_answer() {
        let (a, coords) = poisson(24);
        let u = SymmetricMatrix::from_full(&a);
        let n = a.n();
        let b: Vec<f64> = (0..n).map(|i| ((i % 17) as f64 - 8.0) * 0.1).collect();
        let params = PcgParams {
            tolerance: 1e-10,
            max_iterations: 2000,
        };
        let mut xj = vec![0.0; n];
        let mut jac = Jacobi::default();
        jac.setup(&u);
        let ij = Pcg::default()
            .solve(&u, &b, &mut xj, &mut jac, params)
            .unwrap();
        let mut xm = vec![0.0; n];
        let mut mg = Multigrid::<3>::new(MultigridParams::default());
        mg.setup(&u, &coords, 1.0);
        assert!(mg.level_sizes().len() >= 3, "levels {:?}", mg.level_sizes());
        let im = Pcg::default()
            .solve(&u, &b, &mut xm, &mut mg, params)
            .unwrap();
        assert!(
            im.iterations * 2 < ij.iterations,
            "mg {} vs jacobi {}",
            im.iterations,
            ij.iterations
        );
        let (err, scale) = max_difference(&xj, &xm);
        assert!(err < 1e-7 * scale, "solutions differ by {err}");
    }

    /// The K-cycle takes fewer PCG iterations than the V-cycle on a problem deep enough (five
    /// levels) for level 2 not to be the coarsest, more so from level 1, and gives the same
    /// answer.
    #[test]
    fn k_cycle_takes_fewer_iterations_than_the_v_cycle() {
        let (a, coords) = poisson(64);
        let u = SymmetricMatrix::from_full(&a);
        let n = a.n();
        let b: Vec<f64> = (0..n).map(|i| ((i % 23) as f64 - 11.0) * 0.1).collect();
        let params = PcgParams {
            tolerance: 1e-10,
            max_iterations: 500,
        };
        let solve = |krylov_from: usize| {
            let mut mg = Multigrid::<3>::new(MultigridParams {
                krylov_from,
                ..Default::default()
            });
            mg.setup(&u, &coords, 1.0);
            assert_eq!(mg.level_sizes().len(), 5, "{:?}", mg.level_sizes());
            let mut x = vec![0.0; n];
            let info = Pcg::default()
                .solve(&u, &b, &mut x, &mut mg, params)
                .unwrap();
            (info.iterations, x)
        };
        let (v, xv) = solve(usize::MAX);
        let (k2, xk) = solve(2);
        let (k1, _) = solve(1);
        assert!(
            k1 <= k2 && k2 < v,
            "iterations: V {v}, K from 2 {k2}, from 1 {k1}"
        );
        let (err, scale) = max_difference(&xv, &xk);
        assert!(err < 1e-8 * scale, "solutions differ by {err}");
    }

    #[test]
    fn coarse_coordinates_pair_outward_from_the_centre() {
        // With a centre node (even doubled offsets): {0}, {±2, ±4}, {±6, ±8}, ...
        let even: Vec<i32> = [-8, -6, -4, -2, 0, 2, 4, 6, 8]
            .map(coarse_coordinate)
            .into();
        assert_eq!(even, [-4, -4, -2, -2, 0, 2, 2, 4, 4]);
        // Without one (odd offsets): {±1, ±3}, {±5, ±7}, ...
        let odd: Vec<i32> = [-7, -5, -3, -1, 1, 3, 5, 7].map(coarse_coordinate).into();
        assert_eq!(odd, [-3, -3, -1, -1, 1, 1, 3, 3]);
    }

    #[test]
    fn preconditioner_of_a_mirror_symmetric_problem_is_mirror_symmetric() {
        // 21 nodes per axis: a centre plane, which aggregating from one side cannot mirror.
        let n = 21;
        let (a, coords) = poisson(n);
        let u = SymmetricMatrix::from_full(&a);
        let id = |i: usize, j: usize, k: usize| (i * n + j) * n + k;
        let mut b = vec![0.0; a.n()];
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    let (x, y) = (i.min(n - 1 - i) as f64, j as f64);
                    b[id(i, j, k)] = (0.3 * x + 0.1 * y * y - 0.05 * k as f64).sin();
                }
            }
        }
        let mut mg = Multigrid::<3>::new(MultigridParams::default());
        mg.setup(&u, &coords, 1.0);
        let mut z = vec![0.0; a.n()];
        mg.apply(&u, &b, &mut z);
        let scale = z.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let mut worst = 0.0f64;
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    worst = worst.max((z[id(i, j, k)] - z[id(n - 1 - i, j, k)]).abs());
                }
            }
        }
        assert!(scale > 0.0);
        assert!(
            worst <= 1e-12 * scale,
            "mirror difference {worst:e} of {scale:e}"
        );
    }
}
