//! Results are bitwise identical for any number of threads (rapier's `thread_count_determinism`
//! is the model): a small 3D sloshing run of 50 steps with 1 and 2 threads.

use rsmps::{Kind, Params, Simulation, Vector};

/// A closed 3D box tank (one wall layer, two dummy layers) with a tilted free surface, so the
/// liquid sloshes from the first step.
fn sloshing_tank() -> (Vec<Vector<3>>, Vec<Kind>, Vector<3>, Vector<3>) {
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

fn run(threads: usize) -> (Vec<Vector<3>>, Vec<f64>, u64) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let (pos, kind, lo, hi) = sloshing_tank();
        let vel = vec![Vector::<3>::zeros(); pos.len()];
        let params = Params::new(0.01, 5e-4, Vector::<3>::new(0.0, 0.0, -9.81));
        let mut sim = Simulation::new(params, pos, vel, kind, lo, hi).unwrap();
        sim.add_pressure_probe(Vector::<3>::new(0.0, 0.04, 0.03), Vector::<3>::x(), 0.021)
            .unwrap();
        sim.set_probe_interval(0.0).unwrap();
        for _ in 0..50 {
            sim.step().unwrap();
        }
        assert!(sim.stats().pcg_iterations > 0);
        (
            sim.positions().to_vec(),
            sim.pressure().to_vec(),
            sim.stats().pcg_iterations,
        )
    })
}

#[test]
fn thread_count_determinism() {
    let (p1, q1, it1) = run(1);
    let (p2, q2, it2) = run(2);
    assert_eq!(it1, it2, "PCG iterations differ");
    assert!(
        q1.iter().any(|p| *p > 100.0),
        "the run must build up pressure"
    );
    let moved = p1
        .iter()
        .zip(sloshing_tank().0)
        .any(|(a, b)| (a - b).norm() > 1e-4);
    assert!(moved, "the liquid must move");
    for (i, (a, b)) in p1.iter().zip(&p2).enumerate() {
        for d in 0..3 {
            assert_eq!(a[d].to_bits(), b[d].to_bits(), "position {i} axis {d}");
        }
    }
    for (i, (a, b)) in q1.iter().zip(&q2).enumerate() {
        assert_eq!(a.to_bits(), b.to_bits(), "pressure {i}");
    }
}
