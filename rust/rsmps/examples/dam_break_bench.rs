//! Developer benchmark of the core alone: the 2D dam break (column 0.146 × 0.292 m in a 0.584 m
//! tank, l0 = 0.146/50), `STEPS` steps, time per phase. For profiling:
//! `cargo run --release --example dam_break_bench -- 500`

use rsmps::{Kind, Params, Simulation, Vector};
use std::time::Instant;

fn main() {
    let steps: usize = std::env::args().nth(1).map_or(500, |s| s.parse().unwrap());
    let l0 = 0.146 / 50.0;
    let (nx, nz) = (200i64, 137i64);
    let (mut pos, mut kind) = (Vec::new(), Vec::new());
    for i in -2..=nx + 2 {
        for k in -2..=nz {
            let x = Vector::<2>::new(-0.292 + i as f64 * l0, k as f64 * l0);
            if i > 0 && i < nx && k > 0 {
                if i < 50 && k < 100 {
                    pos.push(x);
                    kind.push(Kind::Fluid);
                }
                continue;
            }
            let wall = ((i == 0 || i == nx) && k >= 0) || (k == 0 && (0..=nx).contains(&i));
            pos.push(x);
            kind.push(if wall { Kind::Wall } else { Kind::Dummy });
        }
    }
    let n = pos.len();
    let lo = Vector::<2>::new(-0.3, -0.01);
    let hi = Vector::<2>::new(0.3, 0.8);
    let params = Params::new(l0, 2e-4, Vector::<2>::new(0.0, -9.81));
    let vel = vec![Vector::<2>::zeros(); n];
    let mut sim = Simulation::new(params, pos, vel, kind, lo, hi).unwrap();
    let t0 = Instant::now();
    let mut done = 0;
    sim.advance_to(steps as f64 * 2e-4, || {
        done += 1;
        false
    })
    .unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let st = sim.stats();
    println!(
        "{n} particles, {} threads: {:.3} ms/step, {:.1} PCG it/step",
        rayon::current_num_threads(),
        1e3 * wall / steps as f64,
        st.pcg_iterations as f64 / steps as f64
    );
    for (name, s) in st.seconds.named() {
        println!("  {name:<13} {:.3} ms/step", 1e3 * s / steps as f64);
    }
}
