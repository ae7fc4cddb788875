//! The tank: the domain that holds every particle of the flow, which cells of the grid lie
//! next to its walls, and the height of its walls when it is open.
//!
//! Walls and dummies are at rest in the tank frame, so all of this is set once, when the
//! simulation is built.

use crate::grid::CellGrid;
use crate::particles::Kind;
use crate::Vector;

#[derive(Debug, Clone)]
pub struct Tank<const D: usize> {
    /// Lower corner of the domain, m.
    pub min: Vector<D>,
    /// Upper corner of the domain, m.
    pub max: Vector<D>,
    /// Per grid cell: whether a wall or dummy particle lies in it or next to it. Fluid particles
    /// in the other cells have no solid neighbour, which the wall guard skips.
    pub near_solid: Vec<bool>,
    /// Height (m, last axis) of an open tank's walls (`Params::spill_height`; infinite: closed).
    pub spill_height: f64,
}

impl<const D: usize> Tank<D> {
    /// The tank of the domain `[min, max]`; its solid cells are marked by
    /// [`mark_solid`](Self::mark_solid).
    pub fn new(min: Vector<D>, max: Vector<D>, spill_height: f64) -> Self {
        Tank {
            min,
            max,
            near_solid: Vec::new(),
            spill_height,
        }
    }

    /// Marks the cells of `grid` (built on the particles of `kind`) in or next to which a wall
    /// or dummy particle lies.
    pub fn mark_solid(&mut self, grid: &CellGrid<D>, kind: &[Kind]) {
        grid.mark_near(|j| kind[j] != Kind::Fluid, &mut self.near_solid);
    }

    /// Whether `x` lies outside the domain (its boundary is inside; a NaN coordinate is not
    /// outside: finiteness is checked apart).
    pub fn outside(&self, x: &Vector<D>) -> bool {
        (0..D).any(|d| x[d] < self.min[d] || x[d] > self.max[d])
    }

    /// The cell grid's upper corner: the domain's, raised on the last axis by two cells of
    /// `radius`, where spilled particles are parked (see [`Tank::park`]).
    pub fn grid_top(&self, radius: f64) -> Vector<D> {
        let mut top = self.max;
        top[D - 1] += 2.0 * radius;
        top
    }

    /// Where spilled particles wait: above the middle of the domain's top, 1.5 neighbour radii
    /// (`radius`, m) out of it, so that no particle of the flow (which stays in the domain) has
    /// them for neighbours, and inside the cell grid, so that the grid holds every particle.
    pub fn park(&self, radius: f64) -> Vector<D> {
        let mut x = (self.min + self.max) * 0.5;
        x[D - 1] = self.max[D - 1] + 1.5 * radius;
        x
    }
}
