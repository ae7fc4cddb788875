//! The particle store: what a particle is, and every particle's arrays (structure of arrays) in
//! storage order.
//!
//! Particles are kept sorted by cell of the grid for the locality of every neighbour loop, and
//! re-sorted now and then ([`Particles::reorder`]); `order` maps a storage index to the
//! particle's index in the caller's arrays, and every accessor of the simulation returns the
//! caller's order. The arrays a step carries to the next are listed once, by their names in a
//! checkpoint ([`Particles::carried`]): the re-sort, the checkpoint and the bindings' codec walk
//! that list, so a new carried array is a field here and a row in each of its two lists.

use crate::grid::CellGrid;
use crate::Vector;

/// The role of a particle. Wall particles take part in the pressure equation (their pressure is
/// what wall probes read); dummy particles behind them only fill the number density. A fluid
/// particle that has left an open tank over its walls is spilled: out of the flow for good
/// (see `spill`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    Fluid = 0,
    Wall = 1,
    Dummy = 2,
    Spilled = 3,
}

impl Kind {
    /// From the integer code used by the Python side (0 fluid, 1 wall, 2 dummy).
    pub fn from_code(code: u8) -> Option<Kind> {
        match code {
            0 => Some(Kind::Fluid),
            1 => Some(Kind::Wall),
            2 => Some(Kind::Dummy),
            _ => None,
        }
    }

    /// Fluid and wall particles carry a pressure (and have neighbour lists); dummies and
    /// spilled particles do not.
    #[inline(always)]
    pub fn has_pressure(self) -> bool {
        matches!(self, Kind::Fluid | Kind::Wall)
    }
}

/// One carried array, borrowed.
#[derive(Debug, Clone, Copy)]
pub enum Column<'a, const D: usize> {
    Vectors(&'a [Vector<D>]),
    Reals(&'a [f64]),
    Flags(&'a [bool]),
}

/// One carried array, to write.
#[derive(Debug)]
pub enum ColumnMut<'a, const D: usize> {
    Vectors(&'a mut Vec<Vector<D>>),
    Reals(&'a mut Vec<f64>),
    Flags(&'a mut Vec<bool>),
}

/// One carried array, owned (a checkpoint's).
#[derive(Debug, Clone, PartialEq)]
pub enum Values<const D: usize> {
    Vectors(Vec<Vector<D>>),
    Reals(Vec<f64>),
    Flags(Vec<bool>),
}

impl<const D: usize> Column<'_, D> {
    /// Whether `values` are of this column's type.
    pub fn holds(&self, values: &Values<D>) -> bool {
        matches!(
            (self, values),
            (Column::Vectors(_), Values::Vectors(_))
                | (Column::Reals(_), Values::Reals(_))
                | (Column::Flags(_), Values::Flags(_))
        )
    }

    pub fn to_values(self) -> Values<D> {
        match self {
            Column::Vectors(v) => Values::Vectors(v.to_vec()),
            Column::Reals(v) => Values::Reals(v.to_vec()),
            Column::Flags(v) => Values::Flags(v.to_vec()),
        }
    }
}

impl<const D: usize> ColumnMut<'_, D> {
    fn permute(&mut self, perm: &[u32], done: &mut [bool]) {
        match self {
            ColumnMut::Vectors(v) => permute(v, perm, done),
            ColumnMut::Reals(v) => permute(v, perm, done),
            ColumnMut::Flags(v) => permute(v, perm, done),
        }
    }

    /// Replaces the array by `values` of the same type; `Err(values)` for another type.
    pub fn set(self, values: Values<D>) -> Result<(), Values<D>> {
        match (self, values) {
            (ColumnMut::Vectors(a), Values::Vectors(v)) => *a = v,
            (ColumnMut::Reals(a), Values::Reals(v)) => *a = v,
            (ColumnMut::Flags(a), Values::Flags(v)) => *a = v,
            (_, v) => return Err(v),
        }
        Ok(())
    }
}

impl<const D: usize> Values<D> {
    pub fn len(&self) -> usize {
        match self {
            Values::Vectors(v) => v.len(),
            Values::Reals(v) => v.len(),
            Values::Flags(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether entry `i` is finite (flags always are).
    pub fn is_finite(&self, i: usize) -> bool {
        match self {
            Values::Vectors(v) => v[i].iter().all(|x| x.is_finite()),
            Values::Reals(v) => v[i].is_finite(),
            Values::Flags(_) => true,
        }
    }
}

/// Every particle's arrays, in storage order.
#[derive(Debug, Clone, Default)]
pub struct Particles<const D: usize> {
    /// m, tank frame.
    pub positions: Vec<Vector<D>>,
    /// m/s, tank frame.
    pub velocities: Vec<Vector<D>>,
    pub kind: Vec<Kind>,
    /// Pa (0 for surface particles; a dummy carries its wall particle's).
    pub pressure: Vec<f64>,
    /// The pressure equation's last solution at each particle, Pa, unclamped (0 where the
    /// particle was not an unknown): the next solve's warm start.
    pub solution: Vec<f64>,
    pub number_density: Vec<f64>,
    pub surface: Vec<bool>,
    /// For each dummy particle the wall particle whose pressure it carries (`u32::MAX` for
    /// fluid and wall particles, and for a dummy with no wall particle near it).
    pub wall_of: Vec<u32>,
    /// Storage index → index in the caller's arrays.
    pub order: Vec<u32>,
    /// Fluid particles spilled over an open tank's walls so far (see `spill`).
    pub spilled: usize,
    /// Scratch of [`Particles::reorder`].
    reorder_done: Vec<bool>,
    reorder_inverse: Vec<u32>,
}

impl<const D: usize> Particles<D> {
    /// The store of the given particles (arrays of equal length), in the caller's order, at
    /// rest in pressure.
    pub fn new(positions: Vec<Vector<D>>, velocities: Vec<Vector<D>>, kind: Vec<Kind>) -> Self {
        let n = positions.len();
        Particles {
            positions,
            velocities,
            kind,
            pressure: vec![0.0; n],
            solution: vec![0.0; n],
            number_density: vec![0.0; n],
            surface: vec![false; n],
            wall_of: vec![u32::MAX; n],
            order: (0..n as u32).collect(),
            ..Default::default()
        }
    }

    /// The arrays a step carries to the next, by their names in a checkpoint. Besides these a
    /// step reads the storage `order` and the kinds (see `checkpoint`).
    pub fn carried(&self) -> [(&'static str, Column<'_, D>); 6] {
        [
            ("positions", Column::Vectors(&self.positions)),
            ("velocities", Column::Vectors(&self.velocities)),
            ("pressure", Column::Reals(&self.pressure)),
            ("solution", Column::Reals(&self.solution)),
            ("number_density", Column::Reals(&self.number_density)),
            ("free_surface", Column::Flags(&self.surface)),
        ]
    }

    /// [`carried`](Self::carried), to write (the same names, in the same order).
    pub fn carried_mut(&mut self) -> [(&'static str, ColumnMut<'_, D>); 6] {
        [
            ("positions", ColumnMut::Vectors(&mut self.positions)),
            ("velocities", ColumnMut::Vectors(&mut self.velocities)),
            ("pressure", ColumnMut::Reals(&mut self.pressure)),
            ("solution", ColumnMut::Reals(&mut self.solution)),
            ("number_density", ColumnMut::Reals(&mut self.number_density)),
            ("free_surface", ColumnMut::Flags(&mut self.surface)),
        ]
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// `internal` (an array in storage order) in the caller's order.
    pub fn in_caller_order<T: Copy>(&self, internal: &[T]) -> Vec<T> {
        let mut out = internal.to_vec();
        for (i, &o) in self.order.iter().enumerate() {
            out[o as usize] = internal[i];
        }
        out
    }

    /// Sorts the particles by cell of `grid` (for locality of every neighbour loop). Leaves the
    /// order alone if a particle is outside the grid (the next step reports it). Permutes in
    /// place, cycle by cycle, with scratch kept between calls: no allocation once warm.
    pub fn reorder(&mut self, grid: &mut CellGrid<D>) {
        if grid.build(&self.positions).is_err() {
            return;
        }
        let perm = grid.cell_order();
        let n = perm.len();
        let mut done = std::mem::take(&mut self.reorder_done);
        let mut inverse = std::mem::take(&mut self.reorder_inverse);
        inverse.resize(n, 0);
        for (new, &old) in perm.iter().enumerate() {
            inverse[old as usize] = new as u32;
        }
        done.resize(n, false);
        for (_, mut column) in self.carried_mut() {
            column.permute(perm, &mut done);
        }
        permute(&mut self.kind, perm, &mut done);
        permute(&mut self.order, perm, &mut done);
        permute(&mut self.wall_of, perm, &mut done);
        for w in &mut self.wall_of {
            if *w != u32::MAX {
                *w = inverse[*w as usize];
            }
        }
        self.reorder_done = done;
        self.reorder_inverse = inverse;
    }
}

/// `v[k] = old v[perm[k]]` for every `k`, in place by following the permutation's cycles
/// (`done` is scratch of `v.len()`).
fn permute<T: Copy>(v: &mut [T], perm: &[u32], done: &mut [bool]) {
    assert!(
        v.len() == perm.len() && done.len() == perm.len(),
        "permute: lengths"
    );
    done.iter_mut().for_each(|d| *d = false);
    for start in 0..v.len() {
        if done[start] {
            continue;
        }
        let first = v[start];
        let mut j = start;
        loop {
            done[j] = true;
            let k = perm[j] as usize;
            if k == start {
                v[j] = first;
                break;
            }
            v[j] = v[k];
            j = k;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The two lists of the carried arrays name the same arrays in the same order, each array
    /// once.
    #[test]
    fn the_carried_lists_agree() {
        let mut p = Particles::<2>::new(
            vec![Vector::<2>::zeros(); 3],
            vec![Vector::<2>::zeros(); 3],
            vec![Kind::Fluid; 3],
        );
        let names: Vec<_> = p.carried().iter().map(|c| c.0).collect();
        let names_mut: Vec<_> = p.carried_mut().iter().map(|c| c.0).collect();
        assert_eq!(names, names_mut);
        let mut unique = names.clone();
        unique.sort();
        unique.dedup();
        assert_eq!(unique.len(), names.len());
        assert!(p.carried().iter().all(|(_, c)| c.to_values().len() == 3));
    }
}
