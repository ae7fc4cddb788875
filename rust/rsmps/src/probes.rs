//! Wall pressure sensors sampled at a fixed rate.
//!
//! A sensor is a point on a wall with its inward normal and a sensing radius `rs`. Its sample is
//! the kernel-weighted mean of the pressures of the fluid and wall particles within `rs`:
//! `p = Σ W(|x_j − x_s|, rs) p_j / Σ W(|x_j − x_s|, rs)` (seed eq. 2 as the weight), raw, without
//! filtering. Its validity is how much fluid it saw: `Σ_fluid W / Σ_ref W`, where the reference
//! sums the same weight over the lattice nodes at least one spacing inside the wall, i.e. a
//! fully wetted sensor reads about 1 and a dry one 0.

use crate::grid::CellGrid;
use crate::kernel::weight;
use crate::lattice::for_each_offset;
use crate::particles::Kind;
use crate::Vector;

/// One sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct PressureProbe<const D: usize> {
    pub position: Vector<D>,
    /// Unit inward normal.
    pub normal: Vector<D>,
    /// Sensing radius, m.
    pub radius: f64,
    reference: f64,
}

impl<const D: usize> PressureProbe<D> {
    /// A sensor at `position` with inward `normal` (normalised here) and radius `rs` (m);
    /// `l0` is the particle spacing, used for the wetted reference weight.
    pub fn new(position: Vector<D>, normal: Vector<D>, radius: f64, l0: f64) -> Option<Self> {
        let len = normal.norm();
        if !(len > 0.0 && radius > 0.0 && radius.is_finite()) {
            return None;
        }
        let normal = normal / len;
        let m = (radius / l0).ceil() as i64 + 1;
        let mut reference = 0.0;
        for_each_offset::<D>(m, |k| {
            let off = Vector::<D>::from_fn(|d, _| k[d] as f64 * l0);
            if off.dot(&normal) >= l0 * (1.0 - 1e-9) {
                reference += weight(off.norm(), radius);
            }
        });
        Some(PressureProbe {
            position,
            normal,
            radius,
            reference,
        })
    }

    /// `(pressure in Pa, validity)` at the current state.
    pub fn sample(
        &self,
        grid: &CellGrid<D>,
        positions: &[Vector<D>],
        kind: &[Kind],
        pressure: &[f64],
    ) -> (f64, f64) {
        let reach = (self.radius / grid.cell_size()).ceil() as usize + 1;
        let (mut sw, mut swp, mut fluid) = (0.0, 0.0, 0.0);
        grid.for_each_near(&self.position, reach, |j| {
            if kind[j] == Kind::Dummy {
                return;
            }
            let w = weight((positions[j] - self.position).norm(), self.radius);
            sw += w;
            swp += w * pressure[j];
            if kind[j] == Kind::Fluid {
                fluid += w;
            }
        });
        let p = if sw > 0.0 { swp / sw } else { 0.0 };
        let validity = if self.reference > 0.0 {
            fluid / self.reference
        } else {
            0.0
        };
        (p, validity)
    }
}

/// All sensors, their sampling clock and the buffered samples not yet taken by the caller.
#[derive(Debug, Clone, Default)]
pub struct ProbeSet<const D: usize> {
    pub probes: Vec<PressureProbe<D>>,
    /// Seconds between samples; 0 samples every step.
    pub interval: f64,
    next: f64,
    pub times: Vec<f64>,
    /// Row-major `(samples, probes)`.
    pub values: Vec<f64>,
    pub validity: Vec<f64>,
}

impl<const D: usize> ProbeSet<D> {
    /// Sets the interval; the next sample is due at the current `time`.
    pub fn set_interval(&mut self, interval: f64, time: f64) {
        self.interval = interval.max(0.0);
        self.next = time;
    }

    /// Whether a sample is due at `time` (with half a step `dt` of slack).
    pub fn due(&self, time: f64, dt: f64) -> bool {
        !self.probes.is_empty() && time >= self.next - 0.5 * dt
    }

    /// Takes one sample of every sensor at `time`.
    pub fn record(
        &mut self,
        time: f64,
        grid: &CellGrid<D>,
        positions: &[Vector<D>],
        kind: &[Kind],
        pressure: &[f64],
    ) {
        self.times.push(time);
        for pr in &self.probes {
            let (p, v) = pr.sample(grid, positions, kind, pressure);
            self.values.push(p);
            self.validity.push(v);
        }
        self.next = if self.interval > 0.0 {
            // Stay on the fixed clock `k · interval`.
            ((time / self.interval + 0.5).floor() + 1.0) * self.interval
        } else {
            time
        };
    }
}
