//! Developer benchmark of the core alone: the seed tank (0.8 × 0.35 × 0.5 m, closed, 50 % fill)
//! at spacing `L0` for `STEPS` steps, printing time per phase.
//! `cargo run --release --example tank_bench -- 0.01 50 multigrid` (`TANK_BENCH_JITTER=0.1`: the fluid
//! moved off its lattice by up to ±0.1 l0 per axis, a disordered state like a developed flow)

use rsmps::{Kind, Params, PreconditionerKind, Simulation, Vector};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};
use std::time::Instant;

#[path = "../tests/common/mod.rs"]
mod common;

/// The system allocator, counting allocations and the bytes they asked for (to check that a
/// step does not allocate once its workspaces are warm).
struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static ALLOCATED: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Relaxed);
        ALLOCATED.fetch_add(layout.size(), Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Relaxed);
        ALLOCATED.fetch_add(new_size, Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let l0: f64 = args.get(1).map_or(0.01, |s| s.parse().unwrap());
    let steps: usize = args.get(2).map_or(50, |s| s.parse().unwrap());
    let pc = args.get(3).map_or("multigrid", |s| s.as_str());
    let (nx, ny, nz) = (
        (0.8 / l0).round() as i64,
        (0.35 / l0).round() as i64,
        (0.5 / l0).round() as i64,
    );
    let depth = 0.25;
    let origin = Vector::<3>::new(-0.4, -0.175, 0.0);
    let (mut pos, kind) = common::closed_box(l0, [nx, ny, nz], origin, |x| x[2] < depth - 1e-9);
    // TANK_BENCH_JITTER=f moves every fluid particle off its lattice node by up to ±f·l0 per
    // axis (a fixed pseudo-random sequence): a disordered fluid, as in a developed flow, whose
    // neighbourhoods and matrix rows no longer all have the same shape.
    let jitter: f64 = std::env::var("TANK_BENCH_JITTER").map_or(0.0, |v| v.parse().unwrap());
    let mut seed = 0x9e3779b97f4a7c15u64;
    for (x, k) in pos.iter_mut().zip(&kind) {
        if *k == Kind::Fluid && jitter > 0.0 {
            for d in 0..3 {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
                x[d] += (2.0 * u - 1.0) * jitter * l0;
            }
        }
    }
    let n = pos.len();
    let fluid = kind.iter().filter(|k| **k == Kind::Fluid).count();
    let lo = Vector::<3>::new(-0.4 - 3.0 * l0, -0.175 - 3.0 * l0, -3.0 * l0);
    let hi = Vector::<3>::new(0.4 + 3.0 * l0, 0.175 + 3.0 * l0, 0.5 + 3.0 * l0);
    let mut params = Params::new(l0, 5e-4, Vector::<3>::new(0.0, 0.0, -9.81));
    params.preconditioner = PreconditionerKind::parse(pc).unwrap();
    let vel = vec![Vector::<3>::zeros(); n];
    let mut sim = Simulation::new(params, pos, vel, kind, lo, hi).unwrap();
    // The steps on a busy pool, as the Python layer runs them (`RAYON_NUM_THREADS` threads).
    let mut pool = rsmps::parallel::BusyPool::new(None).unwrap();
    println!("particles {n}, fluid {fluid}, threads {}", pool.threads());
    let t0 = Instant::now();
    // Allocations of the steps after the first five (workspaces grow during those).
    let mut counted = (0, 0);
    for s in 0..steps {
        if s == 5 {
            counted = (ALLOCATIONS.load(Relaxed), ALLOCATED.load(Relaxed));
        }
        let before = ALLOCATIONS.load(Relaxed);
        let st = pool.run(|| *sim.step().unwrap());
        let during = ALLOCATIONS.load(Relaxed) - before;
        if s >= 5 && during > 0 && std::env::var_os("TANK_BENCH_ALLOCS").is_some() {
            println!("step {s}: {during} allocations");
        }
        if s % 10 == 0 || s + 1 == steps {
            println!(
                "step {s}: pcg {} it, unknowns {}, {:.4} s",
                st.pcg_iterations,
                st.unknowns,
                st.seconds.total()
            );
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    if steps > 5 {
        let k = (steps - 5) as f64;
        println!(
            "allocations per step after step 5: {:.1} ({:.0} bytes)",
            (ALLOCATIONS.load(Relaxed) - counted.0) as f64 / k,
            (ALLOCATED.load(Relaxed) - counted.1) as f64 / k
        );
    }
    let st = sim.stats();
    println!(
        "{:.4} s/step, {:.3e} particle-steps/s, {:.1} PCG it/step",
        wall / steps as f64,
        n as f64 * steps as f64 / wall,
        st.pcg_iterations as f64 / steps as f64
    );
    for (name, s) in st.seconds.named() {
        println!("  {name:<13} {:.4} s/step", s / steps as f64);
    }
    let (rows, nnz) = rsmps::bench::multigrid_levels(&sim);
    println!("multigrid levels: rows {rows:?}, entries {nnz:?}");
    let mv = rsmps::bench::matvec_rate(&sim, 20);
    let tr = rsmps::bench::triad((mv.bytes / 24.0) as usize, 20).expect("triad arrays");
    let big = rsmps::bench::triad(1 << 25, 5).expect("triad arrays");
    println!(
        "matvec {:.1} GB/s ({:.1} MB, {:.3} ms); triad {:.1} GB/s at the same size, {:.1} GB/s at 768 MiB",
        mv.gigabytes_per_second(),
        mv.bytes / 1e6,
        mv.seconds * 1e3,
        tr.gigabytes_per_second(),
        big.gigabytes_per_second()
    );
    println!(
        "preconditioner application {:.3} ms (best of 20)",
        rsmps::bench::preconditioner_seconds(&mut sim, 20) * 1e3
    );
    // Fingerprint of the final state (FNV-1a over the bits of positions and pressures): equal
    // fingerprints mean bitwise equal results.
    let mut h = 0xcbf29ce484222325u64;
    let mut eat = |v: f64| {
        h ^= v.to_bits();
        h = h.wrapping_mul(0x100000001b3);
    };
    for x in sim.positions() {
        x.iter().for_each(|v| eat(*v));
    }
    sim.pressure().into_iter().for_each(&mut eat);
    println!("fingerprint {h:016x}");
}
