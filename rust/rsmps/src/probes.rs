//! Probes sampled at a fixed rate: wall pressure sensors, wave gauges and wall forces.
//!
//! A sensor is a face on a wall: a disc (a segment in 2D) of diameter `ds` centred on a point of
//! the wall plane, with the wall's inward normal. Its sample is the mean pressure over the face,
//! raw, without filtering: every point of the face takes the pressure of its nearest wall
//! particle in the plane (the wall particles sit on it, each the centre of an `l0`-wide patch),
//! averaged over points spread evenly on the face, so a particle's share is the part of the face
//! its patch covers. Its validity is how much fluid is near: `Σ_fluid W / Σ_ref W` within the
//! sensing radius `rs` (seed eq. 2 as the weight), where the reference sums the same weight over
//! the lattice nodes at least one spacing inside the wall, i.e. a fully wetted sensor reads
//! about 1 and a dry one 0.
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

/// The largest sensing radius of a pressure sensor or a wave gauge, in particle spacings: a few
/// kernel radii (2.1 l0 by default). A probe's set-up sums over a lattice of its radius, so its
/// cost grows as (radius / spacing)^D. The case file's bound too (as `probe_radius_max` of
/// `rsmps._rsmps.LIMITS`).
pub const RADIUS_MAX_SPACINGS: f64 = 10.0;

/// `Err` naming `what`'s `radius` (m) unless it is in (0, [`RADIUS_MAX_SPACINGS`] · `l0`].
pub fn check_radius(what: &str, radius: f64, l0: f64) -> Result<(), String> {
    let largest = RADIUS_MAX_SPACINGS * l0;
    if !(radius > 0.0 && radius <= largest) {
        return Err(format!(
            "{what} radius {radius:?} m must be > 0 and at most {RADIUS_MAX_SPACINGS} spacings \
             = {largest:?} m"
        ));
    }
    Ok(())
}

/// One sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct PressureProbe<const D: usize> {
    pub position: Vector<D>,
    /// Unit inward normal.
    pub normal: Vector<D>,
    /// Sensing radius of the validity, m.
    pub radius: f64,
    /// Diameter of the face, m.
    pub diameter: f64,
    /// The face's points, offsets from `position` in the wall plane, m.
    face: Vec<Vector<D>>,
    l0: f64,
    reference: f64,
}

impl<const D: usize> PressureProbe<D> {
    /// A sensor at `position` with inward `normal` (normalised here), validity radius `rs` and
    /// face diameter `ds` (m); `l0` is the particle spacing, used for the wetted reference weight
    /// and the density of the face's points.
    pub fn new(
        position: Vector<D>,
        normal: Vector<D>,
        radius: f64,
        diameter: f64,
        l0: f64,
    ) -> Option<Self> {
        let len = normal.norm();
        let positive = |x: f64| x > 0.0 && x.is_finite();
        if !(positive(len) && positive(radius) && positive(diameter)) {
            return None;
        }
        let normal = normal / len;
        let face = face_points(&normal, diameter, l0);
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
            diameter,
            face,
            l0,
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
        let l0 = self.l0;
        let near = 0.5 * self.diameter + l0;
        let reach = grid.reach(self.radius.max(near));
        let (mut fluid, mut walls) = (0.0, Vec::new());
        grid.for_each_near(&self.position, reach, |j| {
            let offset = positions[j] - self.position;
            match kind[j] {
                Kind::Fluid => fluid += weight(offset.norm(), self.radius),
                Kind::Wall
                    if offset.dot(&self.normal).abs() <= 0.5 * l0 && offset.norm() < near =>
                {
                    walls.push((j, offset))
                }
                _ => {}
            }
        });
        // The nearest wall particle of each point (the first of equals in grid order).
        let mut sum = 0.0;
        if !walls.is_empty() {
            for q in &self.face {
                let mut best = (f64::INFINITY, 0.0);
                for &(j, offset) in &walls {
                    let d2 = (offset - q).norm_squared();
                    if d2 < best.0 {
                        best = (d2, pressure[j]);
                    }
                }
                sum += best.1;
            }
        }
        let p = sum / self.face.len() as f64;
        let validity = if self.reference > 0.0 {
            fluid / self.reference
        } else {
            0.0
        };
        (p, validity)
    }
}

/// Points spread evenly over a face of diameter `diameter` perpendicular to `normal` (a unit
/// vector), as offsets from its centre: the centres of a square grid's cells inside the disc (of
/// a segment's in 2D), at least 64 across and eight per `l0`: a patch's share of the face is
/// then within 1/64 of the part it covers.
fn face_points<const D: usize>(normal: &Vector<D>, diameter: f64, l0: f64) -> Vec<Vector<D>> {
    let across = (8.0 * diameter / l0).ceil().clamp(64.0, 1024.0) as usize;
    let h = diameter / across as f64;
    let coordinate = |k: usize| (k as f64 + 0.5) * h - 0.5 * diameter;
    // An orthonormal basis of the plane: the axes least aligned with the normal, made
    // perpendicular to it and to each other.
    let mut basis: Vec<Vector<D>> = Vec::new();
    let mut axes: Vec<usize> = (0..D).collect();
    axes.sort_by(|a, b| normal[*a].abs().total_cmp(&normal[*b].abs()));
    for &a in &axes[..D - 1] {
        let mut e = Vector::<D>::zeros();
        e[a] = 1.0;
        e -= normal * normal[a];
        for b in &basis {
            e -= b * b.dot(&e);
        }
        basis.push(e.normalize());
    }
    let mut points = Vec::new();
    let r2 = 0.25 * diameter * diameter;
    let count = if D == 3 { across * across } else { across };
    for k in 0..count {
        let (s, t) = (coordinate(k % across), coordinate(k / across));
        let q = if D == 3 {
            basis[0] * s + basis[1] * t
        } else {
            basis[0] * s
        };
        if D != 3 || s * s + t * t <= r2 {
            points.push(q);
        }
    }
    points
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A wall of wall particles at spacing `l0` on the plane `x = 0` (the fluid side `x > 0`
    /// one fluid particle deep), pressures `p(y, z)`; the sensor's reading at `centre`.
    fn reading<const D: usize>(
        centre: Vector<D>,
        diameter: f64,
        p: impl Fn(&Vector<D>) -> f64,
    ) -> f64 {
        let l0 = 0.004;
        let (mut positions, mut kind) = (Vec::new(), Vec::new());
        for_each_offset::<D>(8, |k| {
            let x = Vector::<D>::from_fn(|d, _| k[d] as f64 * l0);
            if k[0] == 0 || k[0] == 1 {
                positions.push(x);
                kind.push(if k[0] == 0 { Kind::Wall } else { Kind::Fluid });
            }
        });
        let pressure: Vec<f64> = positions.iter().map(&p).collect();
        let mut grid = CellGrid::new(
            Vector::<D>::repeat(-0.04),
            Vector::<D>::repeat(0.04),
            2.1 * l0,
        );
        grid.build(&positions).unwrap();
        let normal = Vector::<D>::from_fn(|d, _| if d == 0 { 1.0 } else { 0.0 });
        let probe = PressureProbe::new(centre, normal, 2.1 * l0, diameter, l0).unwrap();
        probe.sample(&grid, &positions, &kind, &pressure).0
    }

    /// The face's mean is each wall particle's pressure weighted by the part of the face its
    /// patch covers: in 2D a 5 mm face from y = -1.5 to 3.5 mm over patches [-2, 2] and [2, 6]
    /// mm reads (3.5 p_0 + 1.5 p_4)/5, within 1/64 of the jump; a face inside one patch reads
    /// its particle's pressure; a uniform pressure reads itself in 3D.
    #[test]
    fn a_face_reads_the_mean_over_the_patches_it_covers() {
        let step = |x: &Vector<2>| if x[1] < 0.002 { 1000.0 } else { 2000.0 };
        let got = reading(Vector::<2>::new(0.0, 0.001), 0.005, step);
        let want = (3.5 * 1000.0 + 1.5 * 2000.0) / 5.0;
        assert!((got - want).abs() <= 1000.0 / 64.0, "{got} vs {want}");
        let by_particle = |x: &Vector<2>| 100.0 * (x[1] / 0.004).round();
        assert_eq!(
            reading(Vector::<2>::new(0.0, 0.0081), 0.003, by_particle),
            200.0
        );
        let got = reading(Vector::<3>::new(0.0, 0.001, -0.002), 0.005, |_| 1234.5);
        assert!((got - 1234.5).abs() < 1e-9, "{got}");
        let by_particle = |x: &Vector<3>| 100.0 * (x[1] / 0.004).round() + (x[2] / 0.004).round();
        assert_eq!(
            reading(Vector::<3>::new(0.0, 0.0081, -0.004), 0.003, by_particle),
            199.0
        );
    }
}
