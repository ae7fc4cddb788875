//! Particle set-ups shared by the integration tests and the `tank_bench` example (which
//! includes this file with `#[path]`).

use rsmps::{Kind, Params, Simulation, Vector};

/// A closed 3D box of `n` lattice intervals of `l0` from `origin` (one wall layer on the box
/// faces, two dummy layers outside), with fluid at the interior nodes where `fluid(x)` holds.
pub fn closed_box(
    l0: f64,
    n: [i64; 3],
    origin: Vector<3>,
    fluid: impl Fn(&Vector<3>) -> bool,
) -> (Vec<Vector<3>>, Vec<Kind>) {
    let [nx, ny, nz] = n;
    let (mut pos, mut kind) = (Vec::new(), Vec::new());
    for i in -2..=nx + 2 {
        for j in -2..=ny + 2 {
            for k in -2..=nz + 2 {
                let x = origin + Vector::<3>::new(i as f64 * l0, j as f64 * l0, k as f64 * l0);
                let inside = i > 0 && i < nx && j > 0 && j < ny && k > 0 && k < nz;
                if inside {
                    if fluid(&x) {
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
    (pos, kind)
}

/// A closed 3D box tank (one wall layer, two dummy layers) with a tilted free surface, so the
/// liquid sloshes from the first step.
#[allow(dead_code)] // not every test binary uses every set-up
pub fn sloshing_tank() -> (Vec<Vector<3>>, Vec<Kind>, Vector<3>, Vector<3>) {
    // free surface z = 0.06 + 0.03 (x − 0.12)/0.12
    let (pos, kind) = closed_box(0.01, [24, 8, 14], Vector::<3>::zeros(), |x| {
        x[2] < 0.06 + 0.03 * (x[0] - 0.12) / 0.12
    });
    let lo = Vector::<3>::repeat(-0.03);
    let hi = Vector::<3>::new(0.27, 0.11, 0.17);
    (pos, kind, lo, hi)
}

/// The sloshing tank at rest as a simulation (l0 = 10 mm, Δt = 0.5 ms, gravity along −z) with
/// a pressure sensor on its x− wall.
#[allow(dead_code)]
pub fn sloshing_simulation() -> Simulation<3> {
    let (pos, kind, lo, hi) = sloshing_tank();
    let vel = vec![Vector::<3>::zeros(); pos.len()];
    let params = Params::new(0.01, 5e-4, Vector::<3>::new(0.0, 0.0, -9.81));
    let mut sim = Simulation::new(params, pos, vel, kind, lo, hi).unwrap();
    sim.add_pressure_probe(
        Vector::<3>::new(0.0, 0.04, 0.03),
        Vector::<3>::x(),
        0.021,
        0.005,
    )
    .unwrap();
    sim
}
