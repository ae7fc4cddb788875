//! Checkpoint and restart are bitwise: 80 steps straight through against 40 steps, a
//! checkpoint, a fresh simulation restored from it and 40 more steps, with other thread counts
//! on either side of the split. The particles are re-sorted by cell at step 50, after the split.

mod common;

use common::{sloshing_simulation, sloshing_tank};
use rsmps::motion::{Dof, Harmonic, Motion};
use rsmps::particles::Values;
use rsmps::step::REORDER_INTERVAL;
use rsmps::{Error, Simulation, State, Vector};

const STEPS: u64 = 80;
const SPLIT: u64 = 40;

/// A swaying copy of the determinism tank with one probe of each kind, sampled every third
/// step.
fn tank() -> Simulation<3> {
    let mut sim = sloshing_simulation();
    sim.add_elevation_probe(&[0.2, 0.04], 0.012).unwrap();
    sim.add_force_probe(0, 1).unwrap();
    sim.set_motion(Motion {
        harmonics: vec![Harmonic {
            dof: Dof::Sway,
            amplitude: 0.01,
            omega: 12.0,
            phase: 0.3,
            ramp: 0.0,
        }],
        ..Default::default()
    })
    .unwrap();
    sim.set_probe_interval(1.5e-3).unwrap();
    sim
}

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

fn steps(sim: &mut Simulation<3>, n: u64) {
    for _ in 0..n {
        sim.step().unwrap();
    }
}

fn bits(v: &[Vector<3>]) -> Vec<[u64; 3]> {
    v.iter()
        .map(|x| [x[0].to_bits(), x[1].to_bits(), x[2].to_bits()])
        .collect()
}

fn scalar_bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Everything a caller can read, as bits.
#[derive(Debug, PartialEq)]
struct Observed {
    positions: Vec<[u64; 3]>,
    velocities: Vec<[u64; 3]>,
    pressure: Vec<u64>,
    number_density: Vec<u64>,
    free_surface: Vec<bool>,
    samples: (Vec<u64>, Vec<u64>, Vec<u64>),
    log: Vec<(u64, u32, u64)>,
    step_count: u64,
    pcg_total: u64,
    order: Vec<u32>,
}

fn observe(sim: &mut Simulation<3>) -> Observed {
    let (t, v, q) = sim.take_probe_samples();
    Observed {
        positions: bits(&sim.positions()),
        velocities: bits(&sim.velocities()),
        pressure: scalar_bits(&sim.pressure()),
        number_density: scalar_bits(&sim.number_density()),
        free_surface: sim.free_surface(),
        samples: (scalar_bits(&t), scalar_bits(&v), scalar_bits(&q)),
        log: sim
            .take_step_log()
            .iter()
            .map(|r| (r.step, r.pcg_iterations, r.pcg_residual.to_bits()))
            .collect(),
        step_count: sim.step_count(),
        pcg_total: sim.stats().pcg_iterations,
        order: sim.checkpoint().order,
    }
}

#[test]
fn restart_from_a_checkpoint_is_bitwise_the_straight_run() {
    const { assert!(SPLIT < REORDER_INTERVAL && REORDER_INTERVAL < STEPS) };
    let straight = in_pool(2, || {
        let mut sim = tank();
        steps(&mut sim, STEPS);
        observe(&mut sim)
    });
    let state = in_pool(1, || {
        let mut sim = tank();
        steps(&mut sim, SPLIT);
        sim.checkpoint()
    });
    let order_at_split = state.order.clone();
    let restarted = in_pool(2, || {
        let mut sim = tank();
        sim.restore(state).unwrap();
        steps(&mut sim, STEPS - SPLIT);
        observe(&mut sim)
    });
    assert_ne!(
        order_at_split, straight.order,
        "the re-sort after the split must change the storage order"
    );
    assert_eq!(
        straight.samples.0.len(),
        27,
        "samples after the first step, then at 1.5, 3, ..., 39 ms"
    );
    assert_eq!(straight.log.len() as u64, STEPS);
    assert!(straight.pressure.iter().any(|p| f64::from_bits(*p) > 100.0));
    assert_eq!(straight.step_count, restarted.step_count);
    assert_eq!(straight.log, restarted.log, "per-step PCG records");
    assert_eq!(straight.samples, restarted.samples, "probe samples");
    assert_eq!(straight, restarted);
}

#[test]
fn a_checkpoint_round_trips_and_restores_its_accessors() {
    let (mut sim, state) = in_pool(2, || {
        let mut sim = tank();
        steps(&mut sim, 7);
        let s = sim.checkpoint();
        (sim, s)
    });
    let mut other = tank();
    other.restore(state.clone()).unwrap();
    let mut again = other.checkpoint();
    again.last.seconds = state.last.seconds;
    assert_eq!(again, state);
    assert_eq!(other.time(), sim.time());
    assert_eq!(observe(&mut other), observe(&mut sim));
}

/// The carried array `name` of `s`, of reals.
fn reals<'a>(s: &'a mut State<3>, name: &str) -> &'a mut Vec<f64> {
    match s.column_mut(name) {
        Some(Values::Reals(v)) => v,
        other => panic!("{name}: {other:?}"),
    }
}

fn rejected(state: State<3>) -> String {
    match tank().restore(state) {
        Err(Error::InvalidInput(m)) => m,
        other => panic!("expected a rejection, got {other:?}"),
    }
}

#[test]
fn a_checkpoint_of_another_simulation_is_rejected() {
    let state = tank().checkpoint();
    let mut s = state.clone();
    s.time_step = 1e-3;
    assert!(rejected(s).contains("time step"));
    let mut s = state.clone();
    s.order.swap(0, 1);
    s.order[0] = s.order[1];
    assert!(rejected(s).contains("permutation"));
    let mut s = state.clone();
    reals(&mut s, "pressure").pop();
    assert!(rejected(s).contains("pressure has"));
    let mut s = state.clone();
    reals(&mut s, "solution").pop();
    assert!(rejected(s).contains("solution has"));
    let mut s = state.clone();
    reals(&mut s, "solution")[3] = f64::INFINITY;
    assert!(rejected(s).contains("non-finite"));
    let mut s = state.clone();
    s.probe_values.push(1.0);
    assert!(rejected(s).contains("probe"));
    // Move every wall particle: not the same tank.
    let (_, kind, _, _) = sloshing_tank();
    let mut s = state.clone();
    let Some(Values::Vectors(positions)) = s.column_mut("positions") else {
        panic!("positions are vectors")
    };
    for (i, &c) in state.order.iter().enumerate() {
        if kind[c as usize] != rsmps::Kind::Fluid {
            positions[i][0] += 1e-3;
        }
    }
    assert!(rejected(s).contains("not the same tank"));
}
