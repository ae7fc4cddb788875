//! Tank motion in six degrees of freedom, its kinematics and the frame forces (docs/method.md,
//! "Tank motion" and "Frame forces").
//!
//! The solve runs in the tank-fixed frame, where walls and probes stay put. A tank point at
//! `ρ = r − pivot` (tank axes) sits in the inertial frame at `X = X_O(t) + R(t) ρ`, with
//! `X_O = pivot + (x, y, z)(t)` and `R = Rz(yaw) Ry(pitch) Rx(roll)` (right-handed, radians).
//! The fluid then feels, per unit mass, `f = Rᵀg − Rᵀa_O − α×ρ − 2Ω×u − Ω×(Ω×ρ)`, with `Ω`, `α`
//! the angular velocity and acceleration in tank axes. Names follow the seed paper: sway is x
//! (along the length), surge is y, heave is z; roll, pitch, yaw turn about x, y, z.

use nalgebra::{Matrix3, Vector3};
use std::fmt;

/// A degree of freedom; the index is its column in `[x, y, z, roll, pitch, yaw]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dof {
    Sway,
    Surge,
    Heave,
    Roll,
    Pitch,
    Yaw,
}

impl Dof {
    pub const ALL: [Dof; 6] = [
        Dof::Sway,
        Dof::Surge,
        Dof::Heave,
        Dof::Roll,
        Dof::Pitch,
        Dof::Yaw,
    ];

    pub fn index(self) -> usize {
        self as usize
    }

    pub fn parse(name: &str) -> Option<Dof> {
        Some(match name {
            "sway" | "x" => Dof::Sway,
            "surge" | "y" => Dof::Surge,
            "heave" | "z" => Dof::Heave,
            "roll" => Dof::Roll,
            "pitch" => Dof::Pitch,
            "yaw" => Dof::Yaw,
            _ => return None,
        })
    }

    /// Whether a 2D (x, z) simulation can move this way.
    pub fn in_plane(self) -> bool {
        matches!(self, Dof::Sway | Dof::Heave | Dof::Pitch)
    }

    /// Whether this is a rotation (amplitudes in rad here, in degrees in a case file).
    pub fn is_rotation(self) -> bool {
        matches!(self, Dof::Roll | Dof::Pitch | Dof::Yaw)
    }

    /// Its column in a motion table: `x`, `y`, `z`, `roll`, `pitch`, `yaw`.
    pub fn column(self) -> &'static str {
        ["x", "y", "z", "roll", "pitch", "yaw"][self.index()]
    }

    /// One line: what it is (the case file's documentation of the key).
    pub fn doc(self) -> &'static str {
        match self {
            Dof::Sway => "translation along x (length): see motion.<dof>.*",
            Dof::Surge => "translation along y (width), 3D only",
            Dof::Heave => "translation along z (up)",
            Dof::Roll => "rotation about x, right-handed, 3D only",
            Dof::Pitch => "rotation about y, right-handed: positive pitch lowers the +x end",
            Dof::Yaw => "rotation about z, right-handed, 3D only",
        }
    }
}

impl fmt::Display for Dof {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = ["sway", "surge", "heave", "roll", "pitch", "yaw"][self.index()];
        f.write_str(s)
    }
}

/// A value and its first two time derivatives.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Jet {
    pub value: f64,
    pub rate: f64,
    pub accel: f64,
}

/// `amplitude · r(t) · sin(omega t + phase)` with the C² ramp `r = 6s⁵ − 15s⁴ + 10s³`,
/// `s = t / ramp`, for `t < ramp` (no ramp when `ramp = 0`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Harmonic {
    pub dof: Dof,
    /// m for translations, rad for rotations.
    pub amplitude: f64,
    /// rad/s.
    pub omega: f64,
    /// rad.
    pub phase: f64,
    /// s.
    pub ramp: f64,
}

impl Harmonic {
    pub fn eval(&self, t: f64) -> Jet {
        let (r, dr, ddr) = if self.ramp > 0.0 && t < self.ramp {
            let s = t.max(0.0) / self.ramp;
            let h = self.ramp;
            (
                s * s * s * (10.0 + s * (-15.0 + 6.0 * s)),
                s * s * (30.0 + s * (-60.0 + 30.0 * s)) / h,
                s * (60.0 + s * (-180.0 + 120.0 * s)) / (h * h),
            )
        } else {
            (1.0, 0.0, 0.0)
        };
        let (a, w) = (self.amplitude, self.omega);
        let (sn, cs) = (w * t + self.phase).sin_cos();
        Jet {
            value: a * r * sn,
            rate: a * (dr * sn + r * w * cs),
            accel: a * (ddr * sn + 2.0 * dr * w * cs - r * w * w * sn),
        }
    }
}

/// Natural cubic spline through `(t_k, y_k)`: continuous value, rate and acceleration.
#[derive(Debug, Clone, PartialEq)]
pub struct Spline {
    t: Vec<f64>,
    y: Vec<f64>,
    /// Second derivatives at the knots.
    m: Vec<f64>,
}

impl Spline {
    /// `t` strictly increasing, at least two points.
    pub fn new(t: Vec<f64>, y: Vec<f64>) -> Result<Self, String> {
        let n = t.len();
        if n < 2 || y.len() != n {
            return Err(format!(
                "a table needs at least 2 rows and equal columns (got {n})"
            ));
        }
        if let Some(k) = (1..n).find(|&k| !(t[k] > t[k - 1])) {
            return Err(format!(
                "time must increase strictly: row {k} has t = {} after t = {}",
                t[k],
                t[k - 1]
            ));
        }
        if let Some(k) = (0..n).find(|&k| !t[k].is_finite() || !y[k].is_finite()) {
            return Err(format!("row {k} is not a finite number"));
        }
        // Tridiagonal system for the interior second derivatives (Thomas algorithm).
        let mut m = vec![0.0; n];
        if n > 2 {
            let mut c = vec![0.0; n];
            let mut d = vec![0.0; n];
            for i in 1..n - 1 {
                let (h0, h1) = (t[i] - t[i - 1], t[i + 1] - t[i]);
                let rhs = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0);
                let b = 2.0 * (h0 + h1) - h0 * c[i - 1];
                c[i] = h1 / b;
                d[i] = (rhs - h0 * d[i - 1]) / b;
            }
            for i in (1..n - 1).rev() {
                m[i] = d[i] - c[i] * m[i + 1];
            }
        }
        Ok(Spline { t, y, m })
    }

    pub fn range(&self) -> (f64, f64) {
        (self.t[0], self.t[self.t.len() - 1])
    }

    /// Value and derivatives at `t`, or `None` outside the table.
    pub fn eval(&self, t: f64) -> Option<Jet> {
        let (t0, t1) = self.range();
        if !(t >= t0 && t <= t1) {
            return None;
        }
        let k = match self.t.partition_point(|&x| x <= t) {
            0 => 0,
            p => (p - 1).min(self.t.len() - 2),
        };
        let h = self.t[k + 1] - self.t[k];
        let (a, b) = ((self.t[k + 1] - t) / h, (t - self.t[k]) / h);
        let (m0, m1, y0, y1) = (self.m[k], self.m[k + 1], self.y[k], self.y[k + 1]);
        Some(Jet {
            value: a * y0 + b * y1 + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * h * h / 6.0,
            rate: (y1 - y0) / h - (3.0 * a * a - 1.0) * h * m0 / 6.0
                + (3.0 * b * b - 1.0) * h * m1 / 6.0,
            accel: a * m0 + b * m1,
        })
    }
}

/// The state of the tank at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// Translation of the pivot, inertial frame: m, m/s, m/s².
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub acceleration: Vector3<f64>,
    /// (roll, pitch, yaw), rad.
    pub angles: Vector3<f64>,
    /// Angular velocity and acceleration in tank axes, rad/s and rad/s².
    pub omega: Vector3<f64>,
    pub alpha: Vector3<f64>,
    /// Tank axes → inertial axes.
    pub rotation: Matrix3<f64>,
}

impl Kinematics {
    /// Acceleration felt per unit mass at tank-frame offset `rho` from the pivot moving at `u`
    /// (tank frame), with inertial gravity `g`.
    #[inline]
    pub fn frame_acceleration(
        &self,
        g: &Vector3<f64>,
        rho: &Vector3<f64>,
        u: &Vector3<f64>,
    ) -> Vector3<f64> {
        let rt = self.rotation.transpose();
        rt * (g - self.acceleration)
            - self.alpha.cross(rho)
            - 2.0 * self.omega.cross(u)
            - self.omega.cross(&self.omega.cross(rho))
    }
}

/// Rotation about one axis with its first two time derivatives.
fn axis_rotation(axis: usize, q: Jet) -> [Matrix3<f64>; 3] {
    let (s, c) = q.value.sin_cos();
    // R(θ) and dR/dθ, d²R/dθ² = −R on the plane of the axis.
    let (mut r, mut d1, mut d2) = (Matrix3::identity(), Matrix3::zeros(), Matrix3::zeros());
    let (i, j) = ((axis + 1) % 3, (axis + 2) % 3);
    r[(i, i)] = c;
    r[(i, j)] = -s;
    r[(j, i)] = s;
    r[(j, j)] = c;
    d1[(i, i)] = -s;
    d1[(i, j)] = -c;
    d1[(j, i)] = c;
    d1[(j, j)] = -s;
    for (a, b) in [(i, i), (i, j), (j, i), (j, j)] {
        d2[(a, b)] = -r[(a, b)];
    }
    // Chain rule in time.
    [r, d1 * q.rate, d2 * (q.rate * q.rate) + d1 * q.accel]
}

/// `(A B, (A B)', (A B)'')` from the jets of `A` and `B`.
fn product(a: &[Matrix3<f64>; 3], b: &[Matrix3<f64>; 3]) -> [Matrix3<f64>; 3] {
    [
        a[0] * b[0],
        a[1] * b[0] + a[0] * b[1],
        a[2] * b[0] + 2.0 * a[1] * b[1] + a[0] * b[2],
    ]
}

fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    ) * 0.5
}

/// A prescribed motion: the sum of harmonics and a tabulated series.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Motion {
    pub harmonics: Vec<Harmonic>,
    /// One spline per DoF column present in the table.
    pub table: Vec<(Dof, Spline)>,
    /// Tank-frame point the rotations turn about, m.
    pub pivot: Vector3<f64>,
}

impl Motion {
    pub fn is_static(&self) -> bool {
        self.harmonics.iter().all(|h| h.amplitude == 0.0) && self.table.is_empty()
    }

    /// The time range every table column covers.
    pub fn table_range(&self) -> Option<(f64, f64)> {
        self.table
            .iter()
            .map(|(_, s)| s.range())
            .reduce(|a, b| (a.0.max(b.0), a.1.min(b.1)))
    }

    /// Kinematics at `t`; an error when `t` lies outside the table.
    pub fn state(&self, t: f64) -> Result<Kinematics, String> {
        let mut q = [Jet::default(); 6];
        for h in &self.harmonics {
            let j = h.eval(t);
            let e = &mut q[h.dof.index()];
            e.value += j.value;
            e.rate += j.rate;
            e.accel += j.accel;
        }
        for (dof, s) in &self.table {
            let j = s.eval(t).ok_or_else(|| {
                let (a, b) = s.range();
                format!("the motion table covers t = {a} to {b} s; t = {t} s is outside it")
            })?;
            let e = &mut q[dof.index()];
            e.value += j.value;
            e.rate += j.rate;
            e.accel += j.accel;
        }
        let rx = axis_rotation(0, q[3]);
        let ry = axis_rotation(1, q[4]);
        let rz = axis_rotation(2, q[5]);
        let r = product(&product(&rz, &ry), &rx);
        let rt = r[0].transpose();
        let omega = vee(&(rt * r[1]));
        let alpha = vee(&(r[1].transpose() * r[1] + rt * r[2]));
        Ok(Kinematics {
            position: Vector3::new(q[0].value, q[1].value, q[2].value),
            velocity: Vector3::new(q[0].rate, q[1].rate, q[2].rate),
            acceleration: Vector3::new(q[0].accel, q[1].accel, q[2].accel),
            angles: Vector3::new(q[3].value, q[4].value, q[5].value),
            omega,
            alpha,
            rotation: r[0],
        })
    }
}

/// A tank-frame vector in 3D: 2D runs in the (x, z) plane.
#[inline(always)]
pub fn embed<const D: usize>(v: &crate::Vector<D>) -> Vector3<f64> {
    match D {
        3 => Vector3::new(v[0], v[1], v[2]),
        2 => Vector3::new(v[0], 0.0, v[1]),
        _ => panic!("dimension {D} is not 2 or 3"),
    }
}

/// The inverse of [`embed`] (drops y in 2D).
#[inline(always)]
pub fn project<const D: usize>(v: &Vector3<f64>) -> crate::Vector<D> {
    crate::Vector::<D>::from_fn(|d, _| if D == 2 && d == 1 { v[2] } else { v[d] })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn busy_motion() -> Motion {
        let h = |dof, amplitude, omega, phase, ramp| Harmonic {
            dof,
            amplitude,
            omega,
            phase,
            ramp,
        };
        let t: Vec<f64> = (0..200).map(|k| k as f64 * 0.05).collect();
        let yaw: Vec<f64> = t.iter().map(|t| 0.1 * (1.3 * t).sin() + 0.02 * t).collect();
        Motion {
            harmonics: vec![
                h(Dof::Sway, 0.02, 5.82, 0.0, 1.0),
                h(Dof::Surge, 0.03, 4.0, 1.0, 0.0),
                h(Dof::Heave, 0.01, 7.0, 0.3, 0.5),
                h(Dof::Roll, 0.2, 3.0, 0.2, 0.7),
                h(Dof::Pitch, 0.15, 2.0, -0.4, 0.0),
            ],
            table: vec![(Dof::Yaw, Spline::new(t, yaw).unwrap())],
            pivot: Vector3::new(0.1, -0.2, 0.05),
        }
    }

    /// Rates against central differences of the values, Ω and α against differences of R.
    #[test]
    fn kinematics_match_finite_differences() {
        let m = busy_motion();
        let h = 1e-5;
        for &t in &[0.3, 0.77, 1.9, 4.2] {
            let (a, b, c) = (
                m.state(t - h).unwrap(),
                m.state(t).unwrap(),
                m.state(t + h).unwrap(),
            );
            let vel = (c.position - a.position) / (2.0 * h);
            let acc = (c.position - 2.0 * b.position + a.position) / (h * h);
            assert!((vel - b.velocity).norm() < 1e-7, "velocity at {t}");
            assert!((acc - b.acceleration).norm() < 1e-3, "acceleration at {t}");
            let omega = vee(&(b.rotation.transpose() * (c.rotation - a.rotation) / (2.0 * h)));
            assert!(
                (omega - b.omega).norm() < 1e-7,
                "omega at {t}: {omega} vs {}",
                b.omega
            );
            let alpha = (c.omega - a.omega) / (2.0 * h);
            assert!((alpha - b.alpha).norm() < 1e-5, "alpha at {t}");
            assert!((b.rotation * b.rotation.transpose() - Matrix3::identity()).norm() < 1e-12);
        }
    }

    /// A point at rest in the inertial frame, without gravity, seen from the tank: its tank-frame
    /// acceleration (by finite differences of its tank-frame path) is the frame acceleration.
    #[test]
    fn frame_forces_match_an_inertial_computation() {
        let m = busy_motion();
        let x_fixed = Vector3::new(0.3, 0.1, 0.2);
        let rho_at = |t: f64| {
            let k = m.state(t).unwrap();
            k.rotation.transpose() * (x_fixed - m.pivot - k.position)
        };
        let h = 1e-4;
        for &t in &[0.4, 1.1, 2.5] {
            let (a, b, c) = (rho_at(t - h), rho_at(t), rho_at(t + h));
            let u = (c - a) / (2.0 * h);
            let acc = (c - 2.0 * b + a) / (h * h);
            let k = m.state(t).unwrap();
            let f = k.frame_acceleration(&Vector3::zeros(), &b, &u);
            assert!(
                (f - acc).norm() < 1e-4 * acc.norm().max(1.0),
                "t = {t}: {f} vs {acc}"
            );
        }
        // At rest with gravity: only the weight, turned into tank axes.
        let rest = Motion::default().state(1.0).unwrap();
        let g = Vector3::new(0.0, 0.0, -9.81);
        let f = rest.frame_acceleration(&g, &Vector3::new(1.0, 2.0, 3.0), &Vector3::zeros());
        assert_eq!(f, g);
    }

    #[test]
    fn ramp_is_smooth_and_reaches_the_sine() {
        let h = Harmonic {
            dof: Dof::Sway,
            amplitude: 0.02,
            omega: 5.82,
            phase: 0.0,
            ramp: 2.0,
        };
        let (a, b) = (h.eval(2.0 - 1e-9), h.eval(2.0 + 1e-9));
        assert!((a.value - b.value).abs() < 1e-9 && (a.rate - b.rate).abs() < 1e-7);
        assert!((a.accel - b.accel).abs() < 1e-6);
        assert_eq!(h.eval(0.0), Jet::default());
        let late = h.eval(3.0);
        assert!((late.value - 0.02 * (5.82f64 * 3.0).sin()).abs() < 1e-15);
    }

    #[test]
    fn spline_interpolates_and_refuses_bad_tables() {
        let t: Vec<f64> = (0..=100).map(|k| k as f64 * 0.01).collect();
        let y: Vec<f64> = t.iter().map(|t| (3.0 * t).sin()).collect();
        let s = Spline::new(t, y).unwrap();
        for &x in &[0.123, 0.5, 0.871] {
            let j = s.eval(x).unwrap();
            assert!((j.value - (3.0 * x).sin()).abs() < 1e-6);
            assert!((j.rate - 3.0 * (3.0 * x).cos()).abs() < 1e-4);
            assert!((j.accel + 9.0 * (3.0 * x).sin()).abs() < 2e-2);
        }
        assert!(s.eval(1.5).is_none() && s.eval(-0.1).is_none());
        let e = Spline::new(vec![0.0, 1.0, 1.0], vec![0.0; 3]).unwrap_err();
        assert!(e.contains("row 2"), "{e}");
    }
}
