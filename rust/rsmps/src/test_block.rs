//! Test support: a jittered block of the lattice with its neighbour rows and two fields, on which
//! the pair loops' lanes are checked ([`crate::operator_sums`], [`crate::pressure_rows`]).

use crate::grid::CellGrid;
use crate::lattice::for_each_offset;
use crate::neighbors::NeighborList;
use crate::Vector;

/// A block `[-m, m]^D` of the unit lattice, each point moved by up to ±0.35 per axis, its
/// neighbour lists at radius 2.3 (rows of 20 to 40 entries, of every length mod 4, with
/// pairs beyond the sums' radii), and a pressure and a velocity field.
pub(crate) fn block<const D: usize>(
    m: i64,
) -> (Vec<Vector<D>>, NeighborList, Vec<f64>, Vec<Vector<D>>) {
    let mut rnd = crate::test_rng::uniform(7 + D as u64);
    let mut pos = Vec::new();
    for_each_offset::<D>(m, |k| {
        pos.push(Vector::<D>::from_fn(|a, _| {
            k[a] as f64 + 0.7 * (rnd() - 0.5)
        }));
    });
    let ext = Vector::<D>::repeat(m as f64 + 1.0);
    let mut grid = CellGrid::new(-ext, ext, 2.3);
    grid.build(&pos).unwrap();
    let mut nl = NeighborList::default();
    nl.build(&grid, &pos, 2.3, |_| false);
    let p: Vec<f64> = pos
        .iter()
        .map(|x| 1e3 * (x[0] * 0.9).sin() + 50.0)
        .collect();
    let u: Vec<Vector<D>> = pos.iter().map(|x| x.map(|c| (1.3 * c).cos())).collect();
    (pos, nl, p, u)
}
