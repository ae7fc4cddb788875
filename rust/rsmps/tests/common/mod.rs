//! Particle set-ups shared by the integration tests.

use rsmps::{Kind, Vector};

/// A closed 3D box tank (one wall layer, two dummy layers) with a tilted free surface, so the
/// liquid sloshes from the first step.
pub fn sloshing_tank() -> (Vec<Vector<3>>, Vec<Kind>, Vector<3>, Vector<3>) {
    let l0 = 0.01;
    let (nx, ny, nz) = (24i64, 8i64, 14i64);
    let (mut pos, mut kind) = (Vec::new(), Vec::new());
    for i in -2..=nx + 2 {
        for j in -2..=ny + 2 {
            for k in -2..=nz + 2 {
                let x = Vector::<3>::new(i as f64 * l0, j as f64 * l0, k as f64 * l0);
                let inside = i > 0 && i < nx && j > 0 && j < ny && k > 0 && k < nz;
                if inside {
                    // free surface z = 0.06 + 0.03 (x − 0.12)/0.12
                    if x[2] < 0.06 + 0.03 * (x[0] - 0.12) / 0.12 {
                        pos.push(x);
                        kind.push(Kind::Fluid);
                    }
                    continue;
                }
                let on = |c: i64, n: i64| c == 0 || c == n;
                let within = |c: i64, n: i64| (0..=n).contains(&c);
                let wall = (on(i, nx) && within(j, ny) && within(k, nz))
                    || (on(j, ny) && within(i, nx) && within(k, nz))
                    || (on(k, nz) && within(i, nx) && within(j, ny));
                pos.push(x);
                kind.push(if wall { Kind::Wall } else { Kind::Dummy });
            }
        }
    }
    let lo = Vector::<3>::repeat(-0.03);
    let hi = Vector::<3>::new(0.27, 0.11, 0.17);
    (pos, kind, lo, hi)
}
