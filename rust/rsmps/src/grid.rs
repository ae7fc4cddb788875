//! Uniform cell grid (cell list) over a fixed domain, rebuilt by counting sort.

use crate::lattice::for_each_offset;
use crate::Vector;
use rayon::prelude::*;

/// Particles binned into cubic cells of side `cell_size` covering `[origin, origin + dims·h)`.
#[derive(Debug, Clone)]
pub struct CellGrid<const D: usize> {
    origin: Vector<D>,
    cell_size: f64,
    dims: [usize; D],
    /// `cell_start[c]..cell_start[c+1]` indexes `sorted` for the particles of cell `c`.
    cell_start: Vec<usize>,
    sorted: Vec<u32>,
    cell_of: Vec<u32>,
    counts: Vec<u32>,
    /// Scratch of [`CellGrid::build`]: per piece of particles, counts and then slots per cell.
    piece_counts: Vec<u32>,
}

impl<const D: usize> CellGrid<D> {
    /// The number of cells of `new(min, max, cell_size)`, as a float (no overflow: inf or NaN
    /// for a box or cell size no grid can take), to check before building it.
    pub fn cells(min: Vector<D>, max: Vector<D>, cell_size: f64) -> f64 {
        (0..D)
            .map(|d| ((max[d] - min[d]) / cell_size).floor().max(0.0) + 1.0)
            .product()
    }

    /// A grid covering the box `[min, max]` with cells of side `cell_size`.
    pub fn new(min: Vector<D>, max: Vector<D>, cell_size: f64) -> Self {
        assert!(cell_size > 0.0, "cell size must be positive");
        let mut dims = [1usize; D];
        for d in 0..D {
            dims[d] = (((max[d] - min[d]) / cell_size).floor() as usize + 1).max(1);
        }
        let n_cells: usize = dims.iter().product();
        CellGrid {
            origin: min,
            cell_size,
            dims,
            cell_start: vec![0; n_cells + 1],
            sorted: Vec::new(),
            cell_of: Vec::new(),
            counts: vec![0; n_cells],
            piece_counts: Vec::new(),
        }
    }

    pub fn cell_size(&self) -> f64 {
        self.cell_size
    }

    pub fn dims(&self) -> [usize; D] {
        self.dims
    }

    /// The least `reach` of [`CellGrid::for_each_near`] that visits every particle closer than
    /// `radius` to the point: a particle `r < radius` away lies within `⌈radius / h⌉` cells of
    /// the point's cell along each axis (cell coordinates differ by less than `radius / h`, so
    /// their floors by at most its ceiling). The ratio is enlarged by 1e-9 against the rounding
    /// of the two cell coordinates (below 1e-13 of a cell), so a radius of exactly one cell
    /// still reaches two.
    pub fn reach(&self, radius: f64) -> usize {
        (radius / self.cell_size * (1.0 + 1e-9)).ceil() as usize
    }

    /// Integer cell coordinates of a point, or `None` outside the grid.
    #[inline]
    pub fn coords(&self, x: &Vector<D>) -> Option<[usize; D]> {
        let mut c = [0usize; D];
        for d in 0..D {
            let f = (x[d] - self.origin[d]) / self.cell_size;
            if !(f >= 0.0) || f >= self.dims[d] as f64 {
                return None;
            }
            c[d] = f as usize;
        }
        Some(c)
    }

    #[inline]
    fn linear(&self, c: [usize; D]) -> usize {
        let mut idx = 0;
        for d in 0..D {
            idx = idx * self.dims[d] + c[d];
        }
        idx
    }

    /// Bins all particles. Returns the index of the first particle outside the grid, if any.
    pub fn build(&mut self, positions: &[Vector<D>]) -> Result<(), usize> {
        let n = positions.len();
        self.cell_of.resize(n, 0);
        let sentinel = u32::MAX;
        let mut cell_of = std::mem::take(&mut self.cell_of);
        cell_of
            .par_iter_mut()
            .zip(positions.par_iter())
            .for_each(|(c, x)| {
                *c = match self.coords(x) {
                    Some(cc) => self.linear(cc) as u32,
                    None => sentinel,
                };
            });
        self.cell_of = cell_of;
        // Counting sort by cell, stable (by index within a cell), in `p` pieces of consecutive
        // particles: each piece counts its cells into its own row of `piece_counts`, the rows
        // become each piece's first slot per cell, and each piece scatters its particles. The
        // result is the serial sort's for any `p` (serial, the passes are a visible part of a
        // B3 step).
        let cells = self.counts.len();
        let p = rayon::current_num_threads()
            .clamp(1, 16)
            .min(n.div_ceil(1 << 14).max(1));
        let piece = n.div_ceil(p).max(1);
        let cell_of = &self.cell_of;
        self.piece_counts.clear();
        self.piece_counts.resize(p * cells, 0);
        let bad = self
            .piece_counts
            .par_chunks_mut(cells)
            .enumerate()
            .filter_map(|(k, count)| {
                for i in k * piece..((k + 1) * piece).min(n) {
                    let c = cell_of[i];
                    if c == sentinel {
                        return Some(i);
                    }
                    count[c as usize] += 1;
                }
                None
            })
            .min();
        if let Some(bad) = bad {
            return Err(bad);
        }
        // Totals per cell, then each piece's first slot in each cell, by blocks of cells.
        const CELLS: usize = 4096;
        let pc = &self.piece_counts;
        self.counts
            .par_chunks_mut(CELLS)
            .enumerate()
            .for_each(|(b, total)| {
                total.fill(0);
                for k in 0..p {
                    let row = &pc[k * cells + b * CELLS..][..total.len()];
                    for (t, &c) in total.iter_mut().zip(row) {
                        *t += c;
                    }
                }
            });
        crate::parallel::prefix_sum(&self.counts, &mut self.cell_start);
        let first = crate::parallel::DisjointSlice::new(&mut self.piece_counts);
        let start = &self.cell_start;
        (0..cells.div_ceil(CELLS)).into_par_iter().for_each(|b| {
            for c in b * CELLS..((b + 1) * CELLS).min(cells) {
                let mut next = start[c];
                for k in 0..p {
                    // SAFETY: blocks of cells cover disjoint entries of each row.
                    let slot = unsafe { &mut first.range(k * cells + c..k * cells + c + 1)[0] };
                    let count = *slot as usize;
                    *slot = next as u32;
                    next += count;
                }
            }
        });
        self.sorted.resize(n, 0);
        let sorted = crate::parallel::DisjointSlice::new(&mut self.sorted);
        self.piece_counts
            .par_chunks_mut(cells)
            .enumerate()
            .for_each(|(k, slot)| {
                for i in k * piece..((k + 1) * piece).min(n) {
                    let c = cell_of[i] as usize;
                    // SAFETY: the slots of piece k in cell c follow each other and no other
                    // piece's, by the offsets above.
                    unsafe { sorted.range(slot[c] as usize..slot[c] as usize + 1)[0] = i as u32 };
                    slot[c] += 1;
                }
            });
        Ok(())
    }

    /// Particle indices in cell order (within a cell, by index), as of the last build.
    pub fn cell_order(&self) -> &[u32] {
        &self.sorted
    }

    /// The linear cell index of every particle, as of the last build.
    pub fn cell_of(&self) -> &[u32] {
        &self.cell_of
    }

    /// One flag per cell into `out`: whether a particle `j` with `pick(j)` lies in the cell or
    /// one next to it, i.e. whether the neighbour lists (radius ≤ the cell size) of the cell's
    /// particles can hold such a particle, as of the last build.
    pub fn mark_near(&self, pick: impl Fn(usize) -> bool, out: &mut Vec<bool>) {
        out.clear();
        out.resize(self.counts.len(), false);
        for (j, &cell) in self.cell_of.iter().enumerate() {
            if !pick(j) {
                continue;
            }
            self.for_each_cell_near(self.unlinear(cell as usize), 1, |c| out[c] = true);
        }
    }

    /// The cell coordinates of a linear cell index.
    #[inline]
    fn unlinear(&self, cell: usize) -> [usize; D] {
        let mut c = [0usize; D];
        let mut rest = cell;
        for d in (0..D).rev() {
            c[d] = rest % self.dims[d];
            rest /= self.dims[d];
        }
        c
    }

    /// Calls `f(cell)` for the linear index of every cell of the grid within `reach` cells of
    /// the cell `c` along each axis, in cell order.
    #[inline]
    fn for_each_cell_near(&self, c: [usize; D], reach: usize, mut f: impl FnMut(usize)) {
        for_each_offset::<D>(reach as i64, |k| {
            let mut cc = [0usize; D];
            for d in 0..D {
                let v = c[d] as i64 + k[d];
                if v < 0 || v >= self.dims[d] as i64 {
                    return;
                }
                cc[d] = v as usize;
            }
            f(self.linear(cc));
        });
    }

    /// Calls `f(run)` for the particles of the cells within one cell of cell `cell` (a linear
    /// index from [`cell_of`](Self::cell_of)), each `run` a slice of [`cell_order`](Self::cell_order)
    /// covering up to three cells adjacent along the last axis. The concatenated runs visit the
    /// particles in exactly the order of [`for_each_near`](Self::for_each_near) with reach 1.
    #[inline]
    pub fn for_each_near_run(&self, cell: usize, mut f: impl FnMut(&[u32])) {
        let c = self.unlinear(cell);
        let last = D - 1;
        let lo = c[last].saturating_sub(1);
        let hi = (c[last] + 1).min(self.dims[last] - 1);
        for_each_offset::<D>(1, |k| {
            if k[last] != 0 {
                return;
            }
            let mut cc = [0usize; D];
            for d in 0..last {
                let v = c[d] as i64 + k[d];
                if v < 0 || v >= self.dims[d] as i64 {
                    return;
                }
                cc[d] = v as usize;
            }
            cc[last] = lo;
            let first = self.linear(cc);
            let end = first + (hi - lo);
            f(&self.sorted[self.cell_start[first]..self.cell_start[end + 1]]);
        });
    }

    /// Calls `f(j)` for every particle `j` in the cells within `reach` cells of the cell of `x`
    /// (in cell order, then particle order: deterministic). `x` must be inside the grid.
    #[inline]
    pub fn for_each_near(&self, x: &Vector<D>, reach: usize, mut f: impl FnMut(usize)) {
        let Some(c) = self.coords(x) else { return };
        self.for_each_cell_near(c, reach, |cell| {
            for &j in &self.sorted[self.cell_start[cell]..self.cell_start[cell + 1]] {
                f(j as usize);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `reach(R)` visits every particle closer than `R`: random particles and probe points, and
    /// probe points on cell faces with particles just inside `R` along an axis (the case where
    /// the cell coordinates differ by almost `R / h`).
    #[test]
    fn reach_covers_the_radius() {
        let h = 0.021;
        let (lo, hi) = (Vector::<3>::repeat(-0.2), Vector::<3>::repeat(0.2));
        let mut rnd = crate::test_rng::uniform(7);
        let mut grid = CellGrid::new(lo, hi, h);
        for radius in [0.5 * h, h, 1.2 * h, 2.4 * h] {
            let mut probes: Vec<Vector<3>> = (0..50)
                .map(|_| Vector::<3>::from_fn(|_, _| 0.3 * (rnd() - 0.5)))
                .collect();
            let mut pos: Vec<Vector<3>> = (0..4000)
                .map(|_| Vector::<3>::from_fn(|_, _| 0.38 * (rnd() - 0.5)))
                .collect();
            for k in -3..3 {
                let x = Vector::<3>::new(-0.2 + (k + 10) as f64 * h, 0.01, -0.02);
                probes.push(x);
                for s in [-1.0, 1.0] {
                    let mut y = x;
                    y[0] += s * radius * (1.0 - 1e-15);
                    pos.push(y);
                }
            }
            grid.build(&pos).unwrap();
            let reach = grid.reach(radius);
            assert!(reach <= (radius / h).ceil() as usize + 1);
            for x in &probes {
                let mut seen = vec![false; pos.len()];
                grid.for_each_near(x, reach, |j| seen[j] = true);
                for (j, y) in pos.iter().enumerate() {
                    if (y - x).norm() < radius {
                        assert!(
                            seen[j],
                            "R = {radius}: particle {j} at {y:?} missed from {x:?}"
                        );
                    }
                }
            }
        }
        // A wave gauge's support, 2.4 l0, in cells of 2.1 l0: two cells (three before).
        assert_eq!(grid.reach(2.4 / 2.1 * h), 2);
    }

    /// `mark_near` flags exactly the cells within one cell (per axis) of a picked particle's.
    #[test]
    fn mark_near_flags_the_cells_next_to_picked_particles() {
        let h = 0.1;
        let mut grid = CellGrid::new(Vector::<2>::zeros(), Vector::<2>::repeat(0.95), h);
        let mut rnd = crate::test_rng::uniform(3);
        let pos: Vec<Vector<2>> = (0..40)
            .map(|_| Vector::<2>::from_fn(|_, _| 0.95 * rnd()))
            .collect();
        grid.build(&pos).unwrap();
        let picked = |j: usize| j.is_multiple_of(7);
        let mut marks = Vec::new();
        grid.mark_near(picked, &mut marks);
        let dims = grid.dims();
        assert_eq!(marks.len(), dims[0] * dims[1]);
        for a in 0..dims[0] {
            for b in 0..dims[1] {
                let want = pos.iter().enumerate().any(|(j, x)| {
                    let c = grid.coords(x).unwrap();
                    picked(j) && c[0].abs_diff(a) <= 1 && c[1].abs_diff(b) <= 1
                });
                assert_eq!(marks[a * dims[1] + b], want, "cell ({a}, {b})");
            }
        }
    }

    /// The parallel counting sort gives the serial one's order (by cell, then by index), the
    /// same cell starts, and names the first particle outside the grid, on any pool.
    #[test]
    fn build_sorts_by_cell_then_index_on_any_pool() {
        let h = 0.05;
        let mut rnd = crate::test_rng::uniform(11);
        let mut pos: Vec<Vector<3>> = (0..40_000)
            .map(|_| Vector::<3>::from_fn(|_, _| 0.99 * rnd()))
            .collect();
        let (lo, hi) = (Vector::<3>::zeros(), Vector::<3>::repeat(1.0));
        let reference = |grid: &CellGrid<3>, pos: &[Vector<3>]| {
            let mut order: Vec<u32> = (0..pos.len() as u32).collect();
            order.sort_by_key(|&i| {
                let c = grid.coords(&pos[i as usize]).unwrap();
                (grid.linear(c), i)
            });
            order
        };
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut grid = CellGrid::new(lo, hi, h);
            pool.install(|| grid.build(&pos)).unwrap();
            assert_eq!(
                grid.cell_order(),
                reference(&grid, &pos),
                "{threads} threads"
            );
            for (c, w) in grid.cell_start.windows(2).enumerate() {
                assert!(grid.sorted[w[0]..w[1]]
                    .iter()
                    .all(|&i| grid.cell_of[i as usize] as usize == c));
            }
            pos[21_000][1] = 1.5;
            pos[35_000][0] = -0.1;
            assert_eq!(pool.install(|| grid.build(&pos)), Err(21_000));
            pos[21_000][1] = 0.5;
            pos[35_000][0] = 0.5;
        }
    }
}
