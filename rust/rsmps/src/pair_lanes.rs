//! The sums of the pair loops over a neighbour row, four pairs at a time.
//!
//! The number density, velocity divergence, viscous Laplacian and pressure gradient each sum a
//! term over the neighbours of a particle, and each term needs the pair's square root and one or
//! two divisions (the kernel's, and `1/r²`): scalar code waits on the divider (about 14 cycles
//! a pair on the development machine) whatever else it does. Summed in four lanes the divider
//! takes four pairs at once. The order is that of the sparse products
//! ([`crate::linalg::chunk_sums`]): lane `k` is the partial sum over the row's entries `k mod 4`
//! of its whole chunks of four, the lanes are combined as `(s0 + s1) + (s2 + s3)`, then the
//! remaining entries are added one by one. Every lane repeats the scalar arithmetic of one pair
//! (no fused multiply-adds), and a term outside its radius adds an exact `+0`, so the scalar
//! path (CPUs without AVX2, and the reference of the tests) gives bitwise the same sums.
//!
//! The pressure matrix's rows ([`pressure_row`]) are assembled the same way: the weights, the
//! neighbours' row numbers and the tests of four pairs at once, the diagonal in lanes, and each
//! four's entries packed by a permutation and stored together, in row order.

use crate::kernel::weight;
use crate::linalg::symmetric::Stored;
use crate::neighbors::NeighborList;
use crate::particles::Kind;
use crate::Vector;

/// The positions and the neighbour rows a pair loop reads.
#[derive(Clone, Copy)]
pub struct Rows<'a, const D: usize> {
    pub positions: &'a [Vector<D>],
    pub neighbors: &'a NeighborList,
}

/// `(r_j − r_i, |r_j − r_i|², |r_j − r_i|)` as the scalar loops compute them.
#[inline(always)]
fn offset<const D: usize>(xj: &Vector<D>, xi: &Vector<D>) -> (Vector<D>, f64, f64) {
    let d = xj - xi;
    let r2 = d.norm_squared();
    (d, r2, r2.sqrt())
}

/// `(s0 + s1) + (s2 + s3)`.
#[inline(always)]
fn combine(s: [f64; 4]) -> f64 {
    (s[0] + s[1]) + (s[2] + s[3])
}

/// `step(acc, j)` over the row's entries in the lanes' order, each lane from `init`: lane `k`
/// takes the entries `k mod 4` of the whole chunks of four, `join` combines the four lanes, the
/// remaining entries are taken one by one into the result.
#[inline(always)]
fn fold_lanes<A: Copy>(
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

/// Runs `avx2::$f` where the CPU has AVX2, else `$scalar`, with the same arguments.
macro_rules! dispatch {
    ($f:ident, $scalar:ident, $($arg:expr),*) => {{
        #[cfg(target_arch = "x86_64")]
        if crate::cpu::has_avx2() {
            // SAFETY: the CPU has AVX2 (checked).
            return unsafe { avx2::$f($($arg),*) };
        }
        $scalar($($arg),*)
    }};
}

/// The least of `a` and `b` as the AVX2 `min` takes it: `a` if `a < b`, else `b`.
#[inline(always)]
fn lane_min(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}

/// The gradient's sums at particle `i`: `(Σ p_j f_ij, Σ f_ij, min(p_i, min_j p_j))` with
/// `f_ij = (r_j − r_i) W(r_ij) / r_ij²` over the neighbours closer than `re` (kernel radius
/// `re`).
pub fn gradient<const D: usize>(
    p: Rows<D>,
    i: usize,
    re: f64,
    field: &[f64],
) -> (Vector<D>, Vector<D>, f64) {
    dispatch!(gradient, gradient_scalar, p, i, re, field)
}

/// [`gradient`] in scalar code.
pub fn gradient_scalar<const D: usize>(
    p: Rows<D>,
    i: usize,
    re: f64,
    field: &[f64],
) -> (Vector<D>, Vector<D>, f64) {
    let (xi, re2) = (p.positions[i], re * re);
    let init = (Vector::<D>::zeros(), Vector::<D>::zeros(), field[i]);
    let step = |s: &mut (Vector<D>, Vector<D>, f64), j: usize| {
        let (d, r2, r) = offset(&p.positions[j], &xi);
        if r2 < re2 {
            let fij = d * (weight(r, re) / (r * r));
            s.0 += fij * field[j];
            s.1 += fij;
            s.2 = lane_min(s.2, field[j]);
        }
    };
    let join = |l: [(Vector<D>, Vector<D>, f64); 4]| {
        (
            Vector::<D>::from_fn(|a, _| combine(l.map(|s| s.0[a]))),
            Vector::<D>::from_fn(|a, _| combine(l.map(|s| s.1[a]))),
            lane_min(lane_min(l[0].2, l[1].2), lane_min(l[2].2, l[3].2)),
        )
    };
    fold_lanes(p.neighbors.of(i), init, step, join)
}

/// The viscous Laplacian's sum at particle `i`: `Σ (u_j − u_i) W(r_ij)` over the neighbours
/// closer than `re`.
pub fn laplacian<const D: usize>(p: Rows<D>, i: usize, re: f64, field: &[Vector<D>]) -> Vector<D> {
    dispatch!(laplacian, laplacian_scalar, p, i, re, field)
}

/// [`laplacian`] in scalar code.
pub fn laplacian_scalar<const D: usize>(
    p: Rows<D>,
    i: usize,
    re: f64,
    field: &[Vector<D>],
) -> Vector<D> {
    let (xi, re2, fi) = (p.positions[i], re * re, field[i]);
    let step = |s: &mut Vector<D>, j: usize| {
        let (_, r2, r) = offset(&p.positions[j], &xi);
        if r2 < re2 {
            *s += (field[j] - fi) * weight(r, re);
        }
    };
    let join = |l: [Vector<D>; 4]| Vector::<D>::from_fn(|a, _| combine(l.map(|s| s[a])));
    fold_lanes(p.neighbors.of(i), Vector::<D>::zeros(), step, join)
}

/// The radii of [`density_divergence`], m: number density `re` (also the kernel radius of
/// both sums), divergence `re_div`, and the two counts `re_count`, `re_kept`.
#[derive(Debug, Clone, Copy)]
pub struct DensityRadii {
    pub re: f64,
    pub re_div: f64,
    pub re_count: f64,
    pub re_kept: f64,
}

/// The number density `Σ W(r_ij)` (within `re`) and the divergence sum
/// `Σ (u_j − u_i)·(r_j − r_i) / r_ij² W_div(r_ij)` (within `re_div`, its kernel at radius
/// `re_div`) at particle `i`, and the counts of the neighbours `j` with `counted(j)` within
/// `re_count`: all, those after `i`, those within `re_kept`.
pub fn density_divergence<const D: usize>(
    p: Rows<D>,
    i: usize,
    radii: DensityRadii,
    velocity: &[Vector<D>],
    counted: impl Fn(usize) -> bool,
) -> (f64, f64, [u32; 3]) {
    dispatch!(
        density_divergence,
        density_divergence_scalar,
        p,
        i,
        radii,
        velocity,
        counted
    )
}

/// The two terms of [`density_divergence`] of one pair, `+0` outside their radii, and its
/// squared distance.
#[inline(always)]
fn density_terms<const D: usize>(
    xj: &Vector<D>,
    xi: &Vector<D>,
    dv: Vector<D>,
    k: DensityRadii,
) -> (f64, f64, f64) {
    let (d, r2, r) = offset(xj, xi);
    let w = weight(r, k.re);
    let wd = if k.re_div == k.re {
        w
    } else {
        weight(r, k.re_div)
    };
    let n = if r2 < k.re * k.re { w } else { 0.0 };
    let div = if r2 < k.re_div * k.re_div {
        dv.dot(&d) / (r * r) * wd
    } else {
        0.0
    };
    (n, div, r2)
}

/// The counts of one pair into `c`.
#[inline(always)]
fn count(c: &mut [u32; 3], r2: f64, j: usize, i: usize, k: DensityRadii, counted: bool) {
    let n = (r2 < k.re_count * k.re_count && counted) as u32;
    c[0] += n;
    c[1] += n * (j > i) as u32;
    c[2] += n * (r2 < k.re_kept * k.re_kept) as u32;
}

/// [`density_divergence`] in scalar code.
pub fn density_divergence_scalar<const D: usize>(
    p: Rows<D>,
    i: usize,
    k: DensityRadii,
    velocity: &[Vector<D>],
    counted: impl Fn(usize) -> bool,
) -> (f64, f64, [u32; 3]) {
    let (xi, ui) = (p.positions[i], velocity[i]);
    let mut c = [0u32; 3];
    let step = |s: &mut (f64, f64), j: usize| {
        let (n, div, r2) = density_terms(&p.positions[j], &xi, velocity[j] - ui, k);
        count(&mut c, r2, j, i, k, counted(j));
        s.0 += n;
        s.1 += div;
    };
    let join = |l: [(f64, f64); 4]| (combine(l.map(|s| s.0)), combine(l.map(|s| s.1)));
    let (n, div) = fold_lanes(p.neighbors.of(i), (0.0, 0.0), step, join);
    (n, div, c)
}

/// The coefficients of one row of the pressure matrix: Laplacian radius `re` and factor `c`
/// (an entry is `−c W(r_ij)`), and the squared radius of the entries the preconditioner keeps.
#[derive(Debug, Clone, Copy)]
pub struct RowCoefficients {
    pub re: f64,
    pub c: f64,
    pub kept2: f64,
}

/// Where [`pressure_row`] writes: the preconditioner's row after its diagonal (`f32`, the kept
/// entries) and the upper triangle's row (`f64`), each at least as long as its entries.
pub struct RowSlots<'a> {
    pub kept_cols: &'a mut [u32],
    pub kept_vals: &'a mut [Stored],
    pub upper_cols: &'a mut [u32],
    pub upper_vals: &'a mut [f64],
}

/// What [`pressure_row`] found: the diagonal `Σ c W` over the neighbours that carry a pressure,
/// the part of it lumped (couplings to unknowns beyond the kept radius), the entries written
/// into each slot array, the row's off-diagonal entries, and whether a neighbour is on the
/// free surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowSums {
    pub diag: f64,
    pub lumped: f64,
    pub kept: usize,
    pub upper: usize,
    pub entries: usize,
    pub grounded: bool,
}

/// Row `r` (particle `i`) of the pressure matrix: for each neighbour `j` closer than `re` that
/// carries a pressure (`kind`), `w = c W(r_ij)` adds to the diagonal; if `j` is an unknown
/// (`row_of[j] ≠ u32::MAX`) the entry `(row_of[j], −w)` goes to the preconditioner's row when
/// `r_ij² < kept2` (else `w` is lumped) and to the upper triangle when `row_of[j] > r`, each in
/// row order. The diagonal and the lumped part are summed in four lanes.
pub fn pressure_row<const D: usize>(
    p: Rows<D>,
    (i, r): (usize, usize),
    k: RowCoefficients,
    (kind, row_of): (&[Kind], &[u32]),
    out: RowSlots,
) -> RowSums {
    dispatch!(
        pressure_row,
        pressure_row_scalar,
        p,
        (i, r),
        k,
        (kind, row_of),
        out
    )
}

/// One neighbour of [`pressure_row`]: returns `(w, lumped w)`, both 0 where it adds nothing.
#[inline(always)]
fn row_entry<const D: usize>(
    p: &Rows<D>,
    (i, r, j): (usize, usize, usize),
    k: RowCoefficients,
    (kind, row_of): (&[Kind], &[u32]),
    out: &mut RowSlots,
    s: &mut RowSums,
) -> (f64, f64) {
    let (_, r2, dist) = offset(&p.positions[j], &p.positions[i]);
    if !(r2 < k.re * k.re && kind[j].has_pressure()) {
        return (0.0, 0.0);
    }
    let w = k.c * weight(dist, k.re);
    let rj = row_of[j];
    if rj == u32::MAX {
        s.grounded = true;
        return (w, 0.0);
    }
    s.entries += 1;
    let mut lumped = 0.0;
    if r2 < k.kept2 {
        (out.kept_cols[s.kept], out.kept_vals[s.kept]) = (rj, -w as Stored);
        s.kept += 1;
    } else {
        lumped = w;
    }
    if rj as usize > r {
        (out.upper_cols[s.upper], out.upper_vals[s.upper]) = (rj, -w);
        s.upper += 1;
    }
    (w, lumped)
}

/// [`pressure_row`] in scalar code.
pub fn pressure_row_scalar<const D: usize>(
    p: Rows<D>,
    (i, r): (usize, usize),
    k: RowCoefficients,
    fields: (&[Kind], &[u32]),
    mut out: RowSlots,
) -> RowSums {
    let mut s = RowSums {
        diag: 0.0,
        lumped: 0.0,
        kept: 0,
        upper: 0,
        entries: 0,
        grounded: false,
    };
    let step = |acc: &mut (f64, f64), j: usize| {
        let (w, lumped) = row_entry(&p, (i, r, j), k, fields, &mut out, &mut s);
        acc.0 += w;
        acc.1 += lumped;
    };
    let join = |l: [(f64, f64); 4]| (combine(l.map(|a| a.0)), combine(l.map(|a| a.1)));
    let (diag, lumped) = fold_lanes(p.neighbors.of(i), (0.0, 0.0), step, join);
    RowSums { diag, lumped, ..s }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::*;
    use crate::neighbors::PACK;
    use std::arch::x86_64::*;

    /// One chunk of four pairs: the offsets per axis, `r²`, `r`, and the neighbours' indices.
    struct Chunk {
        d: [__m256d; 3],
        r2: __m256d,
        r: __m256d,
        j: __m128i,
    }

    /// The values of the pairs `row[k..k + 4]` of the particle at `xi`.
    ///
    /// # Safety
    /// AVX2; `k + 4 ≤ row.len()`, every `row` entry an index of `positions`, and
    /// `positions.len() · D` below `i32::MAX`.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn chunk<const D: usize>(
        positions: &[Vector<D>],
        xi: &Vector<D>,
        row: &[u32],
        k: usize,
    ) -> Chunk {
        // SAFETY: the caller's bounds: the load reads row[k..k + 4], the gathers
        // positions[j][a] for those j.
        unsafe {
            let base = positions.as_ptr() as *const f64;
            let j = _mm_loadu_si128(row.as_ptr().add(k) as *const __m128i);
            let off = _mm_mullo_epi32(j, _mm_set1_epi32(D as i32));
            let mut d = [_mm256_setzero_pd(); 3];
            let mut r2 = _mm256_setzero_pd();
            for a in 0..D {
                let x = _mm256_i32gather_pd::<8>(base.add(a), off);
                d[a] = _mm256_sub_pd(x, _mm256_set1_pd(xi[a]));
                let sq = _mm256_mul_pd(d[a], d[a]);
                r2 = if a == 0 { sq } else { _mm256_add_pd(r2, sq) };
            }
            let r = _mm256_sqrt_pd(r2);
            Chunk { d, r2, r, j }
        }
    }

    /// `W(r)` at radius `re` in each lane, as [`weight`].
    #[inline]
    #[target_feature(enable = "avx2")]
    fn weight4(r: __m256d, re: f64) -> __m256d {
        let rev = _mm256_set1_pd(re);
        let w = _mm256_sub_pd(
            _mm256_div_pd(
                rev,
                _mm256_add_pd(
                    _mm256_mul_pd(_mm256_set1_pd(0.85), r),
                    _mm256_set1_pd(0.15 * re),
                ),
            ),
            _mm256_set1_pd(1.0),
        );
        _mm256_and_pd(w, _mm256_cmp_pd::<_CMP_LT_OQ>(r, rev))
    }

    /// Lanes where `r² < radius²`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn within(r2: __m256d, radius: f64) -> __m256d {
        _mm256_cmp_pd::<_CMP_LT_OQ>(r2, _mm256_set1_pd(radius * radius))
    }

    /// The four lanes as an array.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn lanes(v: __m256d) -> [f64; 4] {
        let mut t = [0.0; 4];
        // SAFETY: t holds four f64.
        unsafe { _mm256_storeu_pd(t.as_mut_ptr(), v) };
        t
    }

    /// Gathers `field[j]` for the chunk's four `j`.
    ///
    /// # Safety
    /// AVX2; every `j` of the chunk an index of `field`.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn gather(field: &[f64], j: __m128i) -> __m256d {
        // SAFETY: the caller's bounds.
        unsafe { _mm256_i32gather_pd::<8>(field.as_ptr(), j) }
    }

    /// Gathers component `a` of `field[j]` for the chunk's four `j` (offsets `D·j`).
    ///
    /// # Safety
    /// AVX2; every `j` of the chunk an index of `field`, `field.len() · D` below `i32::MAX`.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn gather_axis<const D: usize>(field: &[Vector<D>], j: __m128i, a: usize) -> __m256d {
        // SAFETY: the caller's bounds.
        unsafe {
            let off = _mm_mullo_epi32(j, _mm_set1_epi32(D as i32));
            _mm256_i32gather_pd::<8>((field.as_ptr() as *const f64).add(a), off)
        }
    }

    /// The bounds every chunk relies on: the row's entries index `positions` (they come from
    /// the neighbour list built for it) and 32-bit offsets reach every coordinate.
    fn check<const D: usize>(p: &Rows<D>, fields: usize) {
        assert!(
            p.neighbors.particles() == p.positions.len()
                && p.positions.len() * D < i32::MAX as usize
                && fields >= p.positions.len(),
            "pair lanes: neighbour lists or fields not of these particles"
        );
    }

    /// [`super::gradient`].
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn gradient<const D: usize>(
        p: Rows<D>,
        i: usize,
        re: f64,
        field: &[f64],
    ) -> (Vector<D>, Vector<D>, f64) {
        check(&p, field.len());
        let (row, xi) = (p.neighbors.of(i), p.positions[i]);
        let whole = row.len() / 4 * 4;
        let (mut pf, mut f) = ([_mm256_setzero_pd(); 3], [_mm256_setzero_pd(); 3]);
        let mut m = _mm256_set1_pd(field[i]);
        let inf = _mm256_set1_pd(f64::INFINITY);
        let mut k = 0;
        while k < whole {
            // SAFETY: k + 4 ≤ whole ≤ row.len(); the row indexes positions and field (check).
            let (c, fj) = unsafe {
                let c = chunk(p.positions, &xi, row, k);
                let fj = gather(field, c.j);
                (c, fj)
            };
            let inside = within(c.r2, re);
            let q = _mm256_and_pd(
                _mm256_div_pd(weight4(c.r, re), _mm256_mul_pd(c.r, c.r)),
                inside,
            );
            for a in 0..D {
                let fij = _mm256_mul_pd(c.d[a], q);
                pf[a] = _mm256_add_pd(pf[a], _mm256_mul_pd(fij, fj));
                f[a] = _mm256_add_pd(f[a], fij);
            }
            m = _mm256_min_pd(m, _mm256_blendv_pd(inf, fj, inside));
            k += 4;
        }
        let mut pf = Vector::<D>::from_fn(|a, _| combine(lanes(pf[a])));
        let mut f = Vector::<D>::from_fn(|a, _| combine(lanes(f[a])));
        let t = lanes(m);
        let mut m = lane_min(lane_min(t[0], t[1]), lane_min(t[2], t[3]));
        let re2 = re * re;
        for &j in &row[whole..] {
            let j = j as usize;
            let (d, r2, r) = offset(&p.positions[j], &xi);
            if r2 < re2 {
                let fij = d * (weight(r, re) / (r * r));
                pf += fij * field[j];
                f += fij;
                m = lane_min(m, field[j]);
            }
        }
        (pf, f, m)
    }

    /// [`super::laplacian`].
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn laplacian<const D: usize>(
        p: Rows<D>,
        i: usize,
        re: f64,
        field: &[Vector<D>],
    ) -> Vector<D> {
        check(&p, field.len());
        let (row, xi, fi) = (p.neighbors.of(i), p.positions[i], field[i]);
        let whole = row.len() / 4 * 4;
        let mut s = [_mm256_setzero_pd(); 3];
        let mut k = 0;
        while k < whole {
            // SAFETY: k + 4 ≤ whole ≤ row.len(); the row indexes positions and field (check).
            let c = unsafe { chunk(p.positions, &xi, row, k) };
            let w = _mm256_and_pd(weight4(c.r, re), within(c.r2, re));
            for a in 0..D {
                // SAFETY: as above.
                let fj = unsafe { gather_axis(field, c.j, a) };
                let t = _mm256_mul_pd(_mm256_sub_pd(fj, _mm256_set1_pd(fi[a])), w);
                s[a] = _mm256_add_pd(s[a], t);
            }
            k += 4;
        }
        let mut s = Vector::<D>::from_fn(|a, _| combine(lanes(s[a])));
        let re2 = re * re;
        for &j in &row[whole..] {
            let j = j as usize;
            let (_, r2, r) = offset(&p.positions[j], &xi);
            if r2 < re2 {
                s += (field[j] - fi) * weight(r, re);
            }
        }
        s
    }

    /// [`super::density_divergence`].
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn density_divergence<const D: usize>(
        p: Rows<D>,
        i: usize,
        k: DensityRadii,
        velocity: &[Vector<D>],
        counted: impl Fn(usize) -> bool,
    ) -> (f64, f64, [u32; 3]) {
        check(&p, velocity.len());
        let (row, xi, ui) = (p.neighbors.of(i), p.positions[i], velocity[i]);
        let whole = row.len() / 4 * 4;
        let (mut sn, mut sd) = (_mm256_setzero_pd(), _mm256_setzero_pd());
        let mut c = [0u32; 3];
        let (rc, rk) = (k.re_count * k.re_count, k.re_kept * k.re_kept);
        let (rc, rk) = (_mm256_set1_pd(rc), _mm256_set1_pd(rk));
        let iv = _mm_set1_epi32(i as i32);
        let mut e = 0;
        while e < whole {
            // SAFETY: e + 4 ≤ whole ≤ row.len(); the row indexes positions and velocity (check).
            let ch = unsafe { chunk(p.positions, &xi, row, e) };
            let w = weight4(ch.r, k.re);
            let wd = if k.re_div == k.re {
                w
            } else {
                weight4(ch.r, k.re_div)
            };
            sn = _mm256_add_pd(sn, _mm256_and_pd(w, within(ch.r2, k.re)));
            let mut dot = _mm256_setzero_pd();
            for a in 0..D {
                // SAFETY: as above.
                let vj = unsafe { gather_axis(velocity, ch.j, a) };
                let t = _mm256_mul_pd(_mm256_sub_pd(vj, _mm256_set1_pd(ui[a])), ch.d[a]);
                dot = if a == 0 { t } else { _mm256_add_pd(dot, t) };
            }
            let t = _mm256_mul_pd(_mm256_div_pd(dot, _mm256_mul_pd(ch.r, ch.r)), wd);
            sd = _mm256_add_pd(sd, _mm256_and_pd(t, within(ch.r2, k.re_div)));
            // The counts as bit masks of the four lanes.
            let mut kinds = 0;
            for l in 0..4 {
                kinds |= u32::from(counted(row[e + l] as usize)) << l;
            }
            let n = kinds & _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(ch.r2, rc)) as u32;
            let after = _mm_movemask_ps(_mm_castsi128_ps(_mm_cmpgt_epi32(ch.j, iv))) as u32;
            let kept = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(ch.r2, rk)) as u32;
            c[0] += n.count_ones();
            c[1] += (n & after).count_ones();
            c[2] += (n & kept).count_ones();
            e += 4;
        }
        let (mut n, mut div) = (combine(lanes(sn)), combine(lanes(sd)));
        for &j in &row[whole..] {
            let j = j as usize;
            let (tn, td, r2) = density_terms(&p.positions[j], &xi, velocity[j] - ui, k);
            n += tn;
            div += td;
            count(&mut c, r2, j, i, k, counted(j));
        }
        (n, div, c)
    }

    /// `PACK4_64[mask]`: the `f32` lanes that pack the `f64` lanes of the set bits of a 4-bit mask
    /// to the left, in order ([`PACK`]'s permutation, each lane as its two halves).
    static PACK4_64: [[u32; 8]; 16] = {
        let mut t = [[0u32; 8]; 16];
        let mut mask = 0;
        while mask < 16 {
            let mut n = 0;
            while n < 4 {
                t[mask][2 * n] = 2 * PACK[mask][n];
                t[mask][2 * n + 1] = 2 * PACK[mask][n] + 1;
                n += 1;
            }
            mask += 1;
        }
        t
    };

    /// Lanes of a 4-bit mask as an `f64` lane mask.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn lane_mask(bits: u32) -> __m256d {
        let bit = _mm256_setr_epi64x(1, 2, 4, 8);
        let set = _mm256_and_si256(_mm256_set1_epi64x(i64::from(bits)), bit);
        _mm256_castsi256_pd(_mm256_cmpeq_epi64(set, bit))
    }

    /// [`super::pressure_row`]: the weights, the row indices and the tests four at a time, the
    /// entries of each four packed and stored at once (one by one near the end of a row).
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub unsafe fn pressure_row<const D: usize>(
        p: Rows<D>,
        (i, r): (usize, usize),
        k: RowCoefficients,
        (kind, row_of): (&[Kind], &[u32]),
        mut out: RowSlots,
    ) -> RowSums {
        check(&p, row_of.len().min(kind.len()));
        let (row, xi) = (p.neighbors.of(i), p.positions[i]);
        let whole = row.len() / 4 * 4;
        let mut s = RowSums {
            diag: 0.0,
            lumped: 0.0,
            kept: 0,
            upper: 0,
            entries: 0,
            grounded: false,
        };
        let (mut sd, mut sl) = (_mm256_setzero_pd(), _mm256_setzero_pd());
        let (cv, kept2) = (_mm256_set1_pd(k.c), _mm256_set1_pd(k.kept2));
        let (rv, none) = (_mm_set1_epi32(r as i32), _mm_set1_epi32(-1));
        let mut e = 0;
        while e < whole {
            // SAFETY: e + 4 ≤ whole ≤ row.len(); the row indexes positions and row_of (check).
            let (ch, rj) = unsafe {
                let ch = chunk(p.positions, &xi, row, e);
                let rj = _mm_i32gather_epi32::<4>(row_of.as_ptr() as *const i32, ch.j);
                (ch, rj)
            };
            let mut kinds = 0;
            for l in 0..4 {
                kinds |= u32::from(kind[row[e + l] as usize].has_pressure()) << l;
            }
            let inside = _mm256_movemask_pd(within(ch.r2, k.re)) as u32 & kinds;
            let w = _mm256_and_pd(_mm256_mul_pd(cv, weight4(ch.r, k.re)), lane_mask(inside));
            sd = _mm256_add_pd(sd, w);
            let free = _mm_movemask_ps(_mm_castsi128_ps(_mm_cmpeq_epi32(rj, none))) as u32;
            let unknown = inside & !free;
            s.grounded |= inside & free != 0;
            s.entries += unknown.count_ones() as usize;
            let near = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(ch.r2, kept2)) as u32;
            sl = _mm256_add_pd(sl, _mm256_and_pd(w, lane_mask(unknown & !near)));
            let after = _mm_movemask_ps(_mm_castsi128_ps(_mm_cmpgt_epi32(rj, rv))) as u32;
            let (kept, upper) = (unknown & near, unknown & after);
            let neg = _mm256_sub_pd(_mm256_setzero_pd(), w);
            if kept != 0 {
                if s.kept + 4 <= out.kept_cols.len().min(out.kept_vals.len()) {
                    // SAFETY: the stores write [s.kept..s.kept + 4] of both arrays (checked).
                    unsafe {
                        let at = _mm_loadu_si128(PACK[kept as usize].as_ptr() as *const __m128i);
                        let cols = _mm_permutevar_ps(_mm_castsi128_ps(rj), at);
                        let vals = _mm_permutevar_ps(_mm256_cvtpd_ps(neg), at);
                        _mm_storeu_ps(out.kept_cols.as_mut_ptr().add(s.kept) as *mut f32, cols);
                        _mm_storeu_ps(out.kept_vals.as_mut_ptr().add(s.kept), vals);
                    }
                    s.kept += kept.count_ones() as usize;
                } else {
                    let (c, v) = (lanes_i32(rj), lanes(neg));
                    for l in (0..4).filter(|l| kept >> l & 1 == 1) {
                        (out.kept_cols[s.kept], out.kept_vals[s.kept]) = (c[l], v[l] as Stored);
                        s.kept += 1;
                    }
                }
            }
            if upper != 0 {
                if s.upper + 4 <= out.upper_cols.len().min(out.upper_vals.len()) {
                    // SAFETY: the stores write [s.upper..s.upper + 4] of both arrays (checked).
                    unsafe {
                        let at = _mm_loadu_si128(PACK[upper as usize].as_ptr() as *const __m128i);
                        let at64 =
                            _mm256_loadu_si256(PACK4_64[upper as usize].as_ptr() as *const __m256i);
                        let cols = _mm_permutevar_ps(_mm_castsi128_ps(rj), at);
                        let vals = _mm256_permutevar8x32_ps(_mm256_castpd_ps(neg), at64);
                        _mm_storeu_ps(out.upper_cols.as_mut_ptr().add(s.upper) as *mut f32, cols);
                        _mm256_storeu_ps(
                            out.upper_vals.as_mut_ptr().add(s.upper) as *mut f32,
                            vals,
                        );
                    }
                    s.upper += upper.count_ones() as usize;
                } else {
                    let (c, v) = (lanes_i32(rj), lanes(neg));
                    for l in (0..4).filter(|l| upper >> l & 1 == 1) {
                        (out.upper_cols[s.upper], out.upper_vals[s.upper]) = (c[l], v[l]);
                        s.upper += 1;
                    }
                }
            }
            e += 4;
        }
        let (mut diag, mut lumped) = (combine(lanes(sd)), combine(lanes(sl)));
        for &j in &row[whole..] {
            let (w, l) = row_entry(&p, (i, r, j as usize), k, (kind, row_of), &mut out, &mut s);
            diag += w;
            lumped += l;
        }
        RowSums { diag, lumped, ..s }
    }

    /// The four `u32` lanes as an array.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn lanes_i32(v: __m128i) -> [u32; 4] {
        let mut t = [0u32; 4];
        // SAFETY: t holds four u32.
        unsafe { _mm_storeu_si128(t.as_mut_ptr() as *mut __m128i, v) };
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::CellGrid;
    use crate::lattice::for_each_offset;

    /// A block `[-m, m]^D` of the unit lattice, each point moved by up to ±0.35 per axis, its
    /// neighbour lists at radius 2.3 (rows of 20 to 40 entries, of every length mod 4, with
    /// pairs beyond the sums' radii), a pressure and a velocity field, and every fifth point
    /// taken as not carrying a pressure.
    fn block<const D: usize>(m: i64) -> (Vec<Vector<D>>, NeighborList, Vec<f64>, Vec<Vector<D>>) {
        let mut rnd = crate::test_rng::uniform(7 + D as u64);
        let mut pos = Vec::new();
        for_each_offset::<D>(m, |k| {
            pos.push(Vector::<D>::from_fn(|a, _| {
                k[a] as f64 + 0.7 * (rnd() - 0.5)
            }));
        });
        let ext = Vector::<D>::repeat(m as f64 + 1.0);
        let mut grid = CellGrid::new(-ext, ext, 2.3);
        grid.build(&pos).unwrap();
        let mut nl = NeighborList::default();
        nl.build(&grid, &pos, 2.3, |_| false);
        let p: Vec<f64> = pos
            .iter()
            .map(|x| 1e3 * (x[0] * 0.9).sin() + 50.0)
            .collect();
        let u: Vec<Vector<D>> = pos.iter().map(|x| x.map(|c| (1.3 * c).cos())).collect();
        (pos, nl, p, u)
    }

    fn same<const D: usize>(a: &Vector<D>, b: &Vector<D>) -> bool {
        a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    /// The four-lane sums against the plain ones in row order, to rounding; the AVX2 lanes
    /// against the scalar ones, bit for bit; the counts against brute force.
    fn lanes_match<const D: usize>(m: i64) {
        let (pos, nl, p, u) = block::<D>(m);
        let rows = Rows {
            positions: &pos,
            neighbors: &nl,
        };
        let counted = |j: usize| !j.is_multiple_of(5);
        let (re, re_div) = (2.1, 1.9);
        let mut lengths = [0usize; 4];
        for i in 0..pos.len() {
            let row = nl.of(i);
            lengths[row.len() % 4] += 1;
            // The plain sums.
            let (mut pf, mut f, mut mn) = (Vector::<D>::zeros(), Vector::<D>::zeros(), p[i]);
            let (mut lap, mut n, mut div) = (Vector::<D>::zeros(), 0.0, 0.0);
            let mut c = [0u32; 3];
            for &j in row {
                let j = j as usize;
                let d = pos[j] - pos[i];
                let r = d.norm();
                if r < re {
                    let fij = d * (weight(r, re) / (r * r));
                    pf += fij * p[j];
                    f += fij;
                    mn = mn.min(p[j]);
                    lap += (u[j] - u[i]) * weight(r, re);
                    n += weight(r, re);
                }
                if r < re_div {
                    div += (u[j] - u[i]).dot(&d) / (r * r) * weight(r, re_div);
                }
                if r < 2.0 && counted(j) {
                    c[0] += 1;
                    c[1] += u32::from(j > i);
                    c[2] += u32::from(r < 1.5);
                }
            }
            let k = DensityRadii {
                re,
                re_div,
                re_count: 2.0,
                re_kept: 1.5,
            };
            let g = gradient_scalar(rows, i, re, &p);
            let l = laplacian_scalar(rows, i, re, &u);
            let dd = density_divergence_scalar(rows, i, k, &u, counted);
            let near = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-13 * scale;
            let scale = pf.norm().max(1e3 * f.norm());
            assert!((g.0 - pf).norm() <= 1e-13 * scale, "gradient at {i}");
            assert!(
                (g.1 - f).norm() <= 1e-13 * f.norm().max(1.0),
                "gradient at {i}"
            );
            assert_eq!(g.2, mn, "least pressure at {i}");
            assert!(
                (l - lap).norm() <= 1e-13 * (1.0 + lap.norm()),
                "Laplacian at {i}"
            );
            assert!(
                near(dd.0, n, n) && near(dd.1, div, 1.0 + div.abs()),
                "density at {i}"
            );
            assert_eq!(dd.2, c, "counts at {i}");
            #[cfg(target_arch = "x86_64")]
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2 (checked).
                let (gv, lv, dv) = unsafe {
                    (
                        avx2::gradient(rows, i, re, &p),
                        avx2::laplacian(rows, i, re, &u),
                        avx2::density_divergence(rows, i, k, &u, counted),
                    )
                };
                assert!(
                    same(&gv.0, &g.0) && same(&gv.1, &g.1),
                    "gradient lanes at {i}"
                );
                assert_eq!(gv.2.to_bits(), g.2.to_bits(), "least pressure lanes at {i}");
                assert!(same(&lv, &l), "Laplacian lanes at {i}");
                assert_eq!(dv.0.to_bits(), dd.0.to_bits(), "density lanes at {i}");
                assert_eq!(dv.1.to_bits(), dd.1.to_bits(), "divergence lanes at {i}");
                assert_eq!(dv.2, dd.2, "count lanes at {i}");
            }
        }
        assert!(
            lengths.iter().all(|&n| n > 10),
            "row lengths mod 4: {lengths:?}"
        );
    }

    /// The pressure matrix's rows in lanes against the plain ones (entries exact, in row order;
    /// the sums to rounding), and the AVX2 lanes against the scalar ones, bit for bit; with
    /// neighbours that carry no pressure and unknowns on the free surface among them.
    fn pressure_rows_match<const D: usize>(m: i64) {
        let (pos, nl, _, _) = block::<D>(m);
        let rows = Rows {
            positions: &pos,
            neighbors: &nl,
        };
        let kind: Vec<Kind> = (0..pos.len())
            .map(|j| if j % 5 == 0 { Kind::Dummy } else { Kind::Fluid })
            .collect();
        let mut row_of = vec![u32::MAX; pos.len()];
        let mut n = 0;
        for j in 0..pos.len() {
            if kind[j].has_pressure() && j % 7 != 3 {
                row_of[j] = n;
                n += 1;
            }
        }
        let k = RowCoefficients {
            re: 2.1,
            c: 0.37,
            kept2: 1.5 * 1.5,
        };
        let run = |i: usize, avx: bool| {
            let (mut kc, mut kv) = (vec![0u32; 64], vec![0.0 as Stored; 64]);
            let (mut uc, mut uv) = (vec![0u32; 64], vec![0.0f64; 64]);
            let slots = RowSlots {
                kept_cols: &mut kc,
                kept_vals: &mut kv,
                upper_cols: &mut uc,
                upper_vals: &mut uv,
            };
            let r = row_of[i] as usize;
            let s = if avx {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: called only where the CPU has AVX2.
                unsafe {
                    avx2::pressure_row(rows, (i, r), k, (&kind, &row_of), slots)
                }
                #[cfg(not(target_arch = "x86_64"))]
                unreachable!()
            } else {
                pressure_row_scalar(rows, (i, r), k, (&kind, &row_of), slots)
            };
            kc.truncate(s.kept);
            kv.truncate(s.kept);
            uc.truncate(s.upper);
            uv.truncate(s.upper);
            (s, kc, kv, uc, uv)
        };
        let avx2 = cfg!(target_arch = "x86_64") && std::is_x86_feature_detected!("avx2");
        let (mut lumped_rows, mut grounded_rows) = (0, 0);
        for i in (0..pos.len()).filter(|&i| row_of[i] != u32::MAX) {
            let r = row_of[i] as usize;
            let (s, kc, kv, uc, uv) = run(i, false);
            // The plain row.
            let (mut diag, mut lumped, mut grounded) = (0.0, 0.0, false);
            let (mut want_kc, mut want_uc, mut entries) = (Vec::new(), Vec::new(), 0);
            for &j in nl.of(i) {
                let j = j as usize;
                let d = pos[j] - pos[i];
                if d.norm_squared() < k.re * k.re && kind[j].has_pressure() {
                    let w = k.c * weight(d.norm(), k.re);
                    diag += w;
                    if row_of[j] == u32::MAX {
                        grounded = true;
                        continue;
                    }
                    entries += 1;
                    if d.norm_squared() < k.kept2 {
                        want_kc.push((row_of[j], -w as Stored));
                    } else {
                        lumped += w;
                    }
                    if row_of[j] as usize > r {
                        want_uc.push((row_of[j], -w));
                    }
                }
            }
            assert!((s.diag - diag).abs() <= 1e-14 * diag, "diagonal at {i}");
            assert!((s.lumped - lumped).abs() <= 1e-14 * diag, "lumped at {i}");
            assert_eq!((s.entries, s.grounded), (entries, grounded), "row {r}");
            let got_kc: Vec<_> = kc.iter().copied().zip(kv.iter().copied()).collect();
            let got_uc: Vec<_> = uc.iter().copied().zip(uv.iter().copied()).collect();
            assert_eq!(got_kc, want_kc, "kept entries of row {r}");
            assert_eq!(got_uc, want_uc, "upper entries of row {r}");
            lumped_rows += usize::from(lumped > 0.0);
            grounded_rows += usize::from(grounded);
            if avx2 {
                let v = run(i, true);
                assert_eq!(
                    v.0.diag.to_bits(),
                    s.diag.to_bits(),
                    "diagonal lanes, row {r}"
                );
                assert_eq!(
                    v.0.lumped.to_bits(),
                    s.lumped.to_bits(),
                    "lumped lanes, row {r}"
                );
                assert_eq!(v.0, s, "row {r}");
                assert_eq!((&v.1, &v.3, &v.4), (&kc, &uc, &uv), "entries of row {r}");
                assert!(v.2.iter().zip(&kv).all(|(a, b)| a.to_bits() == b.to_bits()));
            }
        }
        assert!(
            lumped_rows > 10 && grounded_rows > 10,
            "{lumped_rows} {grounded_rows}"
        );
    }

    #[test]
    fn pressure_rows_in_lanes_2d() {
        pressure_rows_match::<2>(8);
    }

    #[test]
    fn pressure_rows_in_lanes_3d() {
        pressure_rows_match::<3>(4);
    }

    #[test]
    fn lane_sums_are_the_row_sums_2d() {
        lanes_match::<2>(8);
    }

    #[test]
    fn lane_sums_are_the_row_sums_3d() {
        lanes_match::<3>(4);
    }
}
