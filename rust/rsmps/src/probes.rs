//! Probes sampled at a fixed rate: wall pressure sensors, wave gauges and wall forces.
//!
//! A sensor is a point on a wall with its inward normal and a sensing radius `rs`. Its sample is
//! the kernel-weighted mean of the pressures of the fluid and wall particles within `rs`:
//! `p = Σ W(|x_j − x_s|, rs) p_j / Σ W(|x_j − x_s|, rs)` (seed eq. 2 as the weight), raw, without
//! filtering. Its validity is how much fluid it saw: `Σ_fluid W / Σ_ref W`, where the reference
//! sums the same weight over the lattice nodes at least one spacing inside the wall, i.e. a
//! fully wetted sensor reads about 1 and a dry one 0.
//!
//! A wave gauge is a vertical line at `x` (2D) or `(x, y)` (3D). Along it, the fluid fraction
//! `φ(z) = Σ_fluid w(|x_j − p(z)|) / w_full` uses the smooth Wendland C² weight `w` of support
//! `2 · radius` (`w_full`: the same sum over a full lattice); the elevation is the first height
//! above the tank floor where `φ` drops below 1/2, interpolated between samples `l0/4` apart. For
//! a flat lattice surface it lies half a spacing above the top particles.
//!
//! A wall-force probe sums `p_w l0^(D−1)` over the wall particles of one wall plane: the pressure
//! force pushing that wall outwards, N in 3D, N per metre of breadth in 2D.

use crate::grid::CellGrid;
use crate::kernel::weight;
use crate::lattice::for_each_offset;
use crate::particles::Kind;
use crate::Vector;
use rayon::prelude::*;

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
        let reach = grid.reach(self.radius);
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

/// Wendland C² weight of support `2h` in D dimensions, up to a constant.
#[inline]
fn wendland(r: f64, h: f64) -> f64 {
    let q = r / h;
    if q < 2.0 {
        let a = 1.0 - 0.5 * q;
        a * a * a * a * (2.0 * q + 1.0)
    } else {
        0.0
    }
}

/// A wave gauge (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct ElevationProbe<const D: usize> {
    /// A point on the line at the height of the tank floor, m.
    pub base: Vector<D>,
    /// Weight length `h`, m.
    pub radius: f64,
    /// Top of the scanned line, m.
    pub top: f64,
    pub l0: f64,
    full: f64,
}

impl<const D: usize> ElevationProbe<D> {
    pub fn new(base: Vector<D>, radius: f64, top: f64, l0: f64) -> Self {
        let m = (2.0 * radius / l0).ceil() as i64 + 1;
        let mut full = 0.0;
        for_each_offset::<D>(m, |k| {
            let off = Vector::<D>::from_fn(|d, _| k[d] as f64 * l0);
            full += wendland(off.norm(), radius);
        });
        ElevationProbe {
            base,
            radius,
            top,
            l0,
            full,
        }
    }

    fn fraction(&self, grid: &CellGrid<D>, positions: &[Vector<D>], kind: &[Kind], z: f64) -> f64 {
        let mut p = self.base;
        p[D - 1] = z;
        let reach = grid.reach(2.0 * self.radius);
        let mut s = 0.0;
        grid.for_each_near(&p, reach, |j| {
            if kind[j] == Kind::Fluid {
                s += wendland((positions[j] - p).norm(), self.radius);
            }
        });
        s / self.full
    }

    /// `(elevation in m, 1 if a surface was found else 0)`.
    pub fn sample(&self, grid: &CellGrid<D>, positions: &[Vector<D>], kind: &[Kind]) -> (f64, f64) {
        let dz = 0.25 * self.l0;
        let mut z = self.base[D - 1];
        let mut prev = self.fraction(grid, positions, kind, z);
        if prev < 0.5 {
            return (z, 0.0);
        }
        while z < self.top {
            let f = self.fraction(grid, positions, kind, z + dz);
            if f < 0.5 {
                return (z + dz * (prev - 0.5) / (prev - f), 1.0);
            }
            prev = f;
            z += dz;
        }
        (self.top, 0.0)
    }
}

/// The pressure force on one wall plane.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceProbe {
    pub axis: usize,
    /// Coordinate of the wall plane along `axis`, m.
    pub plane: f64,
    /// Particle spacing, m: each wall particle stands for `l0^(D−1)` of wall.
    pub l0: f64,
}

impl ForceProbe {
    pub fn sample<const D: usize>(
        &self,
        positions: &[Vector<D>],
        kind: &[Kind],
        pressure: &[f64],
    ) -> f64 {
        let area = self.l0.powi(D as i32 - 1);
        positions
            .iter()
            .zip(kind)
            .zip(pressure)
            .filter(|((x, k), _)| {
                **k == Kind::Wall && (x[self.axis] - self.plane).abs() < 0.25 * self.l0
            })
            .map(|(_, p)| p * area)
            .sum()
    }
}

/// Any probe.
#[derive(Debug, Clone, PartialEq)]
pub enum Probe<const D: usize> {
    Pressure(PressureProbe<D>),
    Elevation(ElevationProbe<D>),
    Force(ForceProbe),
}

/// All sensors, their sampling clock and the buffered samples not yet taken by the caller.
#[derive(Debug, Clone, Default)]
pub struct ProbeSet<const D: usize> {
    pub probes: Vec<Probe<D>>,
    /// Seconds between samples; 0 samples every step.
    pub interval: f64,
    next: f64,
    pub times: Vec<f64>,
    /// Row-major `(samples, probes)`.
    pub values: Vec<f64>,
    pub validity: Vec<f64>,
    /// This sample's `(value, validity)` per probe (scratch of [`ProbeSet::record`]).
    samples: Vec<(f64, f64)>,
}

impl<const D: usize> ProbeSet<D> {
    /// Sets the interval; the next sample is due at the current `time`.
    pub fn set_interval(&mut self, interval: f64, time: f64) {
        self.interval = interval.max(0.0);
        self.next = time;
    }

    /// Simulated time (s) the next sample is due at.
    pub fn next_due(&self) -> f64 {
        self.next
    }

    /// Sets the sampling clock as a checkpoint recorded it: `interval` (s) and the time the next
    /// sample is due (s).
    pub fn set_clock(&mut self, interval: f64, next: f64) {
        self.interval = interval;
        self.next = next;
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
        // One task per probe (each sums in its own fixed order, so the samples do not depend
        // on the thread count); the wave gauges, a hundred kernel sums each, dominate.
        self.probes
            .par_iter()
            .with_max_len(1)
            .map(|pr| match pr {
                Probe::Pressure(s) => s.sample(grid, positions, kind, pressure),
                Probe::Elevation(s) => s.sample(grid, positions, kind),
                Probe::Force(s) => (s.sample(positions, kind, pressure), 1.0),
            })
            .collect_into_vec(&mut self.samples);
        for &(p, v) in &self.samples {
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
