//! The lane order of the pair loops: a sum over a particle's neighbour row taken four pairs at a
//! time, in code that is scalar or AVX2 and gives bitwise the same result either way.
//!
//! The number density, velocity divergence, viscous Laplacian and pressure gradient each sum a
//! term over the neighbours of a particle ([`crate::operator_sums`]), and the pressure matrix's
//! rows sum their diagonal over them ([`crate::pressure_rows`]). Each term needs the pair's square
//! root and one or two divisions (the kernel's, and `1/r²`): scalar code waits on the divider
//! (about 14 cycles a pair on the development machine) whatever else it does. Summed in four
//! lanes the divider takes four pairs at once.
//!
//! The contract, that of the sparse products ([`crate::linalg::chunk_sums`]): lane `k` is the
//! partial sum over the row's entries `k mod 4` of its whole chunks of four, the lanes are
//! combined as `(s0 + s1) + (s2 + s3)` (`combine`), then the remaining entries are added one by
//! one (`fold_lanes`). Every lane repeats the scalar arithmetic of one pair (no fused
//! multiply-adds), and a term outside its radius adds an exact `+0`, so the scalar path (CPUs
//! without AVX2, and the reference of the tests) and the AVX2 one (`*_simd.rs`, chosen at run
//! time by [`crate::cpu::has_avx2`] through `dispatch!`) give bitwise the same sums.

use crate::neighbors::NeighborList;
use crate::Vector;

/// The positions and the neighbour rows a pair loop reads.
#[derive(Clone, Copy)]
pub struct Rows<'a, const D: usize> {
    pub positions: &'a [Vector<D>],
    pub neighbors: &'a NeighborList,
}

/// `(r_j − r_i, |r_j − r_i|², |r_j − r_i|)` as the scalar loops compute them.
#[inline(always)]
pub(crate) fn offset<const D: usize>(xj: &Vector<D>, xi: &Vector<D>) -> (Vector<D>, f64, f64) {
    let d = xj - xi;
    let r2 = d.norm_squared();
    (d, r2, r2.sqrt())
}

/// `(s0 + s1) + (s2 + s3)`.
#[inline(always)]
pub(crate) fn combine(s: [f64; 4]) -> f64 {
    (s[0] + s[1]) + (s[2] + s[3])
}

/// `step(acc, j)` over the row's entries in the lanes' order, each lane from `init`: lane `k`
/// takes the entries `k mod 4` of the whole chunks of four, `join` combines the four lanes, the
/// remaining entries are taken one by one into the result.
#[inline(always)]
pub(crate) fn fold_lanes<A: Copy>(
    row: &[u32],
    init: A,
    mut step: impl FnMut(&mut A, usize),
    join: impl FnOnce([A; 4]) -> A,
) -> A {
    let mut lanes = [init; 4];
    let mut chunks = row.chunks_exact(4);
    for ch in &mut chunks {
        for (l, acc) in lanes.iter_mut().enumerate() {
            step(acc, ch[l] as usize);
        }
    }
    let mut acc = join(lanes);
    for &j in chunks.remainder() {
        step(&mut acc, j as usize);
    }
    acc
}

/// Runs `$simd` where the CPU has AVX2, else `$scalar`, with the same arguments.
macro_rules! dispatch {
    ($simd:path, $scalar:path, $($arg:expr),*) => {{
        #[cfg(target_arch = "x86_64")]
        if crate::cpu::has_avx2() {
            // SAFETY: the CPU has AVX2 (checked).
            return unsafe { $simd($($arg),*) };
        }
        $scalar($($arg),*)
    }};
}
pub(crate) use dispatch;

/// The least of `a` and `b` as the AVX2 `min` takes it: `a` if `a < b`, else `b`.
#[inline(always)]
pub(crate) fn lane_min(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}
