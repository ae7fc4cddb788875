//! Results are bitwise identical for any number of threads (rapier's `thread_count_determinism`
//! is the model), and with or without the AVX2 loops: a small 3D sloshing run of 50 steps.

mod common;

use common::{sloshing_simulation, sloshing_tank};
use rsmps::Vector;

fn run(threads: usize) -> (Vec<Vector<3>>, Vec<f64>, u64) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut sim = sloshing_simulation();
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

/// Asserts that two runs are bitwise equal.
fn assert_bitwise(a: &(Vec<Vector<3>>, Vec<f64>, u64), b: &(Vec<Vector<3>>, Vec<f64>, u64)) {
    assert_eq!(a.2, b.2, "PCG iterations differ");
    for (i, (a, b)) in a.0.iter().zip(&b.0).enumerate() {
        for d in 0..3 {
            assert_eq!(a[d].to_bits(), b[d].to_bits(), "position {i} axis {d}");
        }
    }
    for (i, (a, b)) in a.1.iter().zip(&b.1).enumerate() {
        assert_eq!(a.to_bits(), b.to_bits(), "pressure {i}");
    }
}

/// The AVX2 row products and neighbour pre-test give bitwise the scalar loops' run (on a CPU
/// without AVX2 both runs are scalar and the test says so).
#[test]
fn vector_loop_determinism() {
    if !rsmps::cpu::has_avx2() {
        eprintln!("no AVX2 on this CPU (or RSMPS_NO_AVX2 set): both runs are scalar");
    }
    let vector = run(2);
    rsmps::cpu::set_scalar_only(true);
    let scalar = run(2);
    rsmps::cpu::set_scalar_only(false);
    assert!(
        vector.1.iter().any(|p| *p > 100.0),
        "the run must build up pressure"
    );
    assert_bitwise(&vector, &scalar);
}

#[test]
fn thread_count_determinism() {
    let one = run(1);
    let two = run(2);
    assert!(
        one.1.iter().any(|p| *p > 100.0),
        "the run must build up pressure"
    );
    let moved = one
        .0
        .iter()
        .zip(sloshing_tank().0)
        .any(|(a, b)| (a - b).norm() > 1e-4);
    assert!(moved, "the liquid must move");
    assert_bitwise(&one, &two);
}
