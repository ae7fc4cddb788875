//! Neighbour lists in compressed rows, built once per step from the cell grid and shared by
//! every operator and the pressure equation.

use crate::grid::CellGrid;
use crate::Vector;
use rayon::prelude::*;
use std::cell::RefCell;

/// Particles per block of rows: each block is filled by one task, in one pass.
const BLOCK_SHIFT: usize = 10;
const BLOCK: usize = 1 << BLOCK_SHIFT;

/// The rows of `BLOCK` consecutive particles.
#[derive(Debug, Clone, Default)]
struct Block {
    /// `offsets[k]..offsets[k+1]` indexes `indices` for the block's particle `k`.
    offsets: Vec<u32>,
    indices: Vec<u32>,
}

/// Relative margin on the squared radius of the `f32` pre-test: far above its rounding (about
/// 1e-6 relative, see [`NeighborList::build`]), so no pair within the radius is missed.
const F32_MARGIN: f64 = 1e-4;

/// Per-thread scratch of the search: the candidates of one cell's neighbourhood, coordinates
/// relative to `origin` in `f32`, stored axis by axis (`coords[d * m + k]`) so that the
/// distance test vectorises over twice as many lanes as in `f64`.
#[derive(Default)]
struct Scratch {
    cell: usize,
    /// The first `D` entries are used (D ≤ 3).
    origin: [f64; 3],
    idx: Vec<u32>,
    coords: Vec<f32>,
    r2: Vec<f32>,
    /// Positions in `idx` of the pre-test's hits.
    hits: Vec<u32>,
}

thread_local! {
    static SCRATCH: RefCell<Scratch> = RefCell::new(Scratch::default());
}

/// For each particle, the indices of all other particles closer than `radius`.
#[derive(Debug, Clone, Default)]
pub struct NeighborList {
    blocks: Vec<Block>,
    total: usize,
    radius: f64,
    /// The number of particles of the last build (every index in the rows is below it).
    particles: usize,
}

impl NeighborList {
    /// The neighbours of particle `i`, in grid order.
    #[inline(always)]
    pub fn of(&self, i: usize) -> &[u32] {
        let b = &self.blocks[i >> BLOCK_SHIFT];
        let k = i & (BLOCK - 1);
        &b.indices[b.offsets[k] as usize..b.offsets[k + 1] as usize]
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    pub fn total(&self) -> usize {
        self.total
    }

    /// The number of particles the lists were built for; every neighbour index is below it.
    pub fn particles(&self) -> usize {
        self.particles
    }

    /// Rebuilds the lists for `positions` with pairs `r < radius`; `grid` must be built for the
    /// same positions with `cell_size ≥ radius`. One parallel pass over blocks of consecutive
    /// particles: the candidates of a cell's 3^D neighbourhood are gathered once for all the
    /// particles of that cell that follow each other in storage (particles are kept sorted by
    /// cell), and tested with a vectorised distance loop and a branch-free compaction. The
    /// vectorised test runs in `f32` on coordinates relative to a point of the cell (offsets
    /// below 3 cells, so rounded to 2e-8 of a cell; the squared distance to about 1e-6 relative)
    /// against the squared radius enlarged by [`F32_MARGIN`], so that it passes every pair
    /// within `radius`; the candidates it passes (about one in six) are then decided by the
    /// exact `f64` test. The lists are exactly those of an `f64` test: an `f32` decision would
    /// depend on the rounding of coordinates relative to a particle of the cell, which differs
    /// between a flow and its mirror image (with it the seed's mirror cases part by 15 % of a
    /// peak). Each
    /// block writes only its own rows, in the order of [`CellGrid::for_each_near`], so the result
    /// does not depend on the thread count. Rows where `skip[i]` is true are left empty (dummy
    /// particles need no list). No allocation once the buffers have grown to their size.
    pub fn build<const D: usize>(
        &mut self,
        grid: &CellGrid<D>,
        positions: &[Vector<D>],
        radius: f64,
        skip: impl Fn(usize) -> bool + Sync,
    ) {
        assert!(
            grid.cell_size() >= radius,
            "cell size below the neighbour radius"
        );
        let n = positions.len();
        assert_eq!(grid.cell_of().len(), n, "grid built for other particles");
        let r2max = radius * radius;
        let pre = (r2max * (1.0 + F32_MARGIN)) as f32;
        self.radius = radius;
        self.particles = n;
        let nb = n.div_ceil(BLOCK);
        if self.blocks.len() != nb {
            self.blocks.resize_with(nb, Block::default);
        }
        let cell_of = grid.cell_of();
        self.blocks.par_iter_mut().enumerate().for_each(|(b, blk)| {
            SCRATCH.with(|s| {
                let s = &mut *s.borrow_mut();
                s.cell = usize::MAX;
                blk.offsets.clear();
                blk.indices.clear();
                blk.offsets.push(0);
                for i in b * BLOCK..((b + 1) * BLOCK).min(n) {
                    if !skip(i) {
                        let c = cell_of[i] as usize;
                        if c != s.cell {
                            gather(grid, positions, c, &positions[i], s);
                        }
                        select(s, positions, i, pre, r2max, &mut blk.indices);
                    }
                    blk.offsets.push(blk.indices.len() as u32);
                }
            });
        });
        self.total = self.blocks.iter().map(|b| b.indices.len()).sum();
    }
}

/// Candidates of cell `c`'s neighbourhood into the scratch, relative to `origin` (a point of
/// the cell).
fn gather<const D: usize>(
    grid: &CellGrid<D>,
    positions: &[Vector<D>],
    c: usize,
    origin: &Vector<D>,
    s: &mut Scratch,
) {
    s.cell = c;
    for d in 0..D {
        s.origin[d] = origin[d];
    }
    s.idx.clear();
    grid.for_each_near_run(c, |run| s.idx.extend_from_slice(run));
    let m = s.idx.len();
    s.coords.resize(D * m, 0.0);
    for (k, &j) in s.idx.iter().enumerate() {
        let x = &positions[j as usize];
        for d in 0..D {
            s.coords[d * m + k] = (x[d] - s.origin[d]) as f32;
        }
    }
}

/// The `f32` pre-test of the `m` candidates (coordinates axis by axis in `coords`) against the
/// point `xi` of the same frame: the positions `k` of those with squared distance below `pre`,
/// in order, into `hits[..h]`; returns `h`. The squared distance is summed axis by axis into
/// `r2` (scratch), then the hits are compacted without branches (a store per candidate, the
/// count advanced by the test): a branch per hit pattern would mispredict on a disordered
/// fluid, whose neighbourhoods differ from particle to particle.
#[inline(always)]
fn pre_test<const D: usize>(
    coords: &[f32],
    m: usize,
    xi: &[f32; 3],
    pre: f32,
    r2: &mut Vec<f32>,
    hits: &mut [u32],
) -> usize {
    r2.resize(m, 0.0);
    let r2 = &mut r2[..m];
    for (r, &x) in r2.iter_mut().zip(&coords[..m]) {
        let t = x - xi[0];
        *r = t * t;
    }
    for d in 1..D {
        for (r, &x) in r2.iter_mut().zip(&coords[d * m..(d + 1) * m]) {
            let t = x - xi[d];
            *r += t * t;
        }
    }
    let mut h = 0;
    for (k, &r) in r2.iter().enumerate() {
        hits[h] = k as u32;
        h += (r < pre) as usize;
    }
    h
}

/// `PACK[mask]`: the positions of the set bits of an 8-bit mask, in order (then zeros), the
/// permutation that packs an AVX2 pre-test's hits to the left (and, its first four entries,
/// the four lanes of the pressure rows' entries, [`crate::pressure_rows`]).
#[cfg(target_arch = "x86_64")]
pub(crate) static PACK: [[u32; 8]; 256] = {
    let mut t = [[0u32; 8]; 256];
    let mut mask = 0;
    while mask < 256 {
        let (mut n, mut b) = (0, 0);
        while b < 8 {
            if (mask >> b) & 1 == 1 {
                t[mask][n] = b as u32;
                n += 1;
            }
            b += 1;
        }
        mask += 1;
    }
    t
};

/// [`pre_test`] eight candidates at a time: the same `f32` operations lane by lane (so the same
/// hits), the hits of each eight packed by [`PACK`] and stored at once.
///
/// # Safety
/// The CPU must have AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn pre_test_avx2<const D: usize>(
    coords: &[f32],
    m: usize,
    xi: &[f32; 3],
    pre: f32,
    hits: &mut [u32],
) -> usize {
    use std::arch::x86_64::*;
    assert!(
        coords.len() >= D * m && hits.len() >= m,
        "pre-test: scratch lengths"
    );
    let whole = m / 8 * 8;
    let limit = _mm256_set1_ps(pre);
    let mut h = 0;
    let mut k = 0;
    while k < whole {
        // SAFETY: k + 8 ≤ whole ≤ m, so every load reads inside coords[d·m..(d+1)·m]; the store
        // writes hits[h..h + 8] with h ≤ k (at most one hit per candidate before k), inside
        // hits[..m].
        unsafe {
            let p = coords.as_ptr().add(k);
            let t = _mm256_sub_ps(_mm256_loadu_ps(p), _mm256_set1_ps(xi[0]));
            let mut r = _mm256_mul_ps(t, t);
            for d in 1..D {
                let t = _mm256_sub_ps(_mm256_loadu_ps(p.add(d * m)), _mm256_set1_ps(xi[d]));
                r = _mm256_add_ps(r, _mm256_mul_ps(t, t));
            }
            let mask = _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LT_OQ>(r, limit)) as usize;
            let at = _mm256_loadu_si256(PACK[mask].as_ptr() as *const __m256i);
            let ks = _mm256_add_epi32(at, _mm256_set1_epi32(k as i32));
            _mm256_storeu_si256(hits.as_mut_ptr().add(h) as *mut __m256i, ks);
            h += mask.count_ones() as usize;
        }
        k += 8;
    }
    for k in whole..m {
        let t = coords[k] - xi[0];
        let mut r = t * t;
        for d in 1..D {
            let t = coords[d * m + k] - xi[d];
            r += t * t;
        }
        hits[h] = k as u32;
        h += (r < pre) as usize;
    }
    h
}

/// Appends to `out` the candidates `j ≠ i` with `|x_j − x_i|² < r2max`, the squared distance
/// summed axis by axis in order (exactly as `norm_squared`), in candidate order; `pre` is the
/// enlarged `f32` radius of the vectorised pre-test.
#[inline]
fn select<const D: usize>(
    s: &mut Scratch,
    positions: &[Vector<D>],
    i: usize,
    pre: f32,
    r2max: f64,
    out: &mut Vec<u32>,
) {
    let m = s.idx.len();
    let mut xr = [0.0f32; 3];
    for d in 0..D {
        xr[d] = (positions[i][d] - s.origin[d]) as f32;
    }
    if s.hits.len() < m {
        s.hits.resize(m, 0);
    }
    #[cfg(target_arch = "x86_64")]
    let h = if crate::cpu::has_avx2() {
        // SAFETY: the CPU has AVX2 (checked).
        unsafe { pre_test_avx2::<D>(&s.coords, m, &xr, pre, &mut s.hits) }
    } else {
        pre_test::<D>(&s.coords, m, &xr, pre, &mut s.r2, &mut s.hits)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let h = pre_test::<D>(&s.coords, m, &xr, pre, &mut s.r2, &mut s.hits);
    let xi = &positions[i];
    out.reserve(h);
    for &k in &s.hits[..h] {
        let j = s.idx[k as usize];
        let xj = &positions[j as usize];
        let mut r = 0.0;
        for d in 0..D {
            let t = xj[d] - xi[d];
            r += t * t;
        }
        if r < r2max && j as usize != i {
            out.push(j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn jittered_lattice(n: usize, l0: f64) -> Vec<Vector<3>> {
        let mut v = Vec::new();
        let mut uniform = crate::test_rng::uniform(12345);
        let mut rnd = || uniform() - 0.5;
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    v.push(Vector::<3>::new(
                        (i as f64 + 0.3 * rnd()) * l0,
                        (j as f64 + 0.3 * rnd()) * l0,
                        (k as f64 + 0.3 * rnd()) * l0,
                    ));
                }
            }
        }
        v
    }

    /// The grid finds exactly the brute-force neighbours, for radii just below and just above
    /// the list radius (pairs at re·(1 ± 1e-9) land on the right side).
    #[test]
    fn grid_matches_brute_force() {
        let l0 = 0.01;
        let mut pos = jittered_lattice(9, l0);
        // Put exact-distance pairs on the boundary of the radius.
        let re = 2.1 * l0;
        pos.push(Vector::<3>::new(0.03, 0.03, 0.03));
        pos.push(Vector::<3>::new(0.03 + re * (1.0 - 1e-9), 0.03, 0.03));
        pos.push(Vector::<3>::new(0.03, 0.03 + re * (1.0 + 1e-9), 0.03));
        let min = Vector::<3>::repeat(-0.01);
        let max = Vector::<3>::repeat(0.1);
        for radius in [re * (1.0 - 1e-9), re, re * (1.0 + 1e-9)] {
            let mut grid = CellGrid::new(min, max, re * (1.0 + 1e-9));
            grid.build(&pos).unwrap();
            let mut nl = NeighborList::default();
            nl.build(&grid, &pos, radius, |_| false);
            for i in 0..pos.len() {
                let mut got: Vec<u32> = nl.of(i).to_vec();
                got.sort();
                let want: Vec<u32> = (0..pos.len() as u32)
                    .filter(|&j| j as usize != i && (pos[j as usize] - pos[i]).norm() < radius)
                    .collect();
                assert_eq!(got, want, "particle {i}, radius {radius}");
            }
        }
    }

    /// The dispatched pre-test (AVX2 on this CPU if it has it) finds the same hits as the
    /// scalar one, in 2D and 3D, for candidate counts with and without a tail, NaNs and exact
    /// ties on the radius included.
    #[test]
    fn pre_test_hits_are_those_of_the_scalar_loop() {
        fn check<const D: usize>(m: usize, seed: u64) {
            let mut rnd = crate::test_rng::uniform(seed);
            let mut coords: Vec<f32> = (0..D * m).map(|_| (2.0 * rnd() - 1.0) as f32).collect();
            if m > 5 {
                coords[3] = f32::NAN;
                coords[5] = 0.5; // on the radius along axis 0 (other axes set below)
                for d in 1..D {
                    coords[d * m + 5] = 0.0;
                }
            }
            let xi = [0.0f32; 3];
            let pre = 0.25f32;
            let (mut scalar, mut r2) = (vec![0u32; m], Vec::new());
            let h0 = pre_test::<D>(&coords, m, &xi, pre, &mut r2, &mut scalar);
            assert!(m < 100 || (h0 > 0 && h0 < m), "{m}: {h0} hits");
            #[cfg(target_arch = "x86_64")]
            if crate::cpu::has_avx2() {
                let mut v = vec![0u32; m];
                // SAFETY: the CPU has AVX2.
                let h1 = unsafe { pre_test_avx2::<D>(&coords, m, &xi, pre, &mut v) };
                assert_eq!(&v[..h1], &scalar[..h0], "D = {D}, m = {m}");
            }
        }
        for (m, seed) in [(0, 1), (7, 2), (8, 3), (250, 4), (251, 5), (1000, 6)] {
            check::<2>(m, seed);
            check::<3>(m, seed);
        }
    }

    #[test]
    fn particle_outside_grid_is_reported() {
        let mut grid = CellGrid::<2>::new(Vector::<2>::zeros(), Vector::<2>::repeat(1.0), 0.1);
        let pos = vec![Vector::<2>::new(0.5, 0.5), Vector::<2>::new(1.5, 0.5)];
        assert_eq!(grid.build(&pos), Err(1));
        let pos = vec![Vector::<2>::new(f64::NAN, 0.5)];
        assert_eq!(grid.build(&pos), Err(0));
    }
}
