//! Results are bitwise identical for any number of threads (rapier's `thread_count_determinism`
//! is the model): a small 3D sloshing run of 50 steps with 1 and 2 threads.

mod common;

use common::sloshing_tank;
use rsmps::{Params, Simulation, Vector};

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
