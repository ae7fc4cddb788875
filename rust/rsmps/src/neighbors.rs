//! Neighbour lists in compressed rows, built once per step from the cell grid and shared by
//! every operator and the pressure equation.

use crate::grid::CellGrid;
use crate::parallel::{prefix_sum, DisjointSlice};
use crate::Vector;
use rayon::prelude::*;

/// For each particle, the indices of all other particles closer than `radius`.
#[derive(Debug, Clone, Default)]
pub struct NeighborList {
    offsets: Vec<usize>,
    indices: Vec<u32>,
    counts: Vec<u32>,
    radius: f64,
}

impl NeighborList {
    /// The neighbours of particle `i`, in grid order.
    #[inline(always)]
    pub fn of(&self, i: usize) -> &[u32] {
        &self.indices[self.offsets[i]..self.offsets[i + 1]]
    }

    pub fn radius(&self) -> f64 {
        self.radius
    }

    pub fn total(&self) -> usize {
        self.indices.len()
    }

    /// Rebuilds the lists for `positions` with pairs `r < radius`; `grid` must be built for the
    /// same positions with `cell_size ≥ radius`. Two parallel passes (count, fill); each particle
    /// writes only its own row, so the result does not depend on the thread count.
    /// Rows where `skip[i]` is true are left empty (dummy particles need no list).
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
        let r2 = radius * radius;
        self.radius = radius;
        self.counts.resize(n, 0);
        self.counts
            .par_iter_mut()
            .enumerate()
            .for_each(|(i, count)| {
                if skip(i) {
                    *count = 0;
                    return;
                }
                let xi = positions[i];
                let mut c = 0u32;
                grid.for_each_near(&xi, 1, |j| {
                    if j != i && (positions[j] - xi).norm_squared() < r2 {
                        c += 1;
                    }
                });
                *count = c;
            });
        prefix_sum(&self.counts, &mut self.offsets);
        self.indices.resize(self.offsets[n], 0);
        let out = DisjointSlice::new(&mut self.indices);
        let offsets = &self.offsets;
        (0..n).into_par_iter().for_each(|i| {
            // SAFETY: rows i are disjoint ranges of the prefix sum.
            let row = unsafe { out.range(offsets[i]..offsets[i + 1]) };
            if row.is_empty() {
                return;
            }
            let xi = positions[i];
            let mut k = 0;
            grid.for_each_near(&xi, 1, |j| {
                if j != i && (positions[j] - xi).norm_squared() < r2 {
                    row[k] = j as u32;
                    k += 1;
                }
            });
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn jittered_lattice(n: usize, l0: f64) -> Vec<Vector<3>> {
        let mut v = Vec::new();
        let mut s = 12345u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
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

    #[test]
    fn particle_outside_grid_is_reported() {
        let mut grid = CellGrid::<2>::new(Vector::<2>::zeros(), Vector::<2>::repeat(1.0), 0.1);
        let pos = vec![Vector::<2>::new(0.5, 0.5), Vector::<2>::new(1.5, 0.5)];
        assert_eq!(grid.build(&pos), Err(1));
        let pos = vec![Vector::<2>::new(f64::NAN, 0.5)];
        assert_eq!(grid.build(&pos), Err(0));
    }
}
