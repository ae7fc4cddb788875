//! The AVX2 twins of [`crate::operator_sums`]: the same sums, four pairs to a chunk of lanes
//! ([`crate::lanes`]), bitwise those of the scalar loops.

use crate::kernel::weight;
use crate::lanes::{combine, lane_min, offset, Rows};
use crate::lanes_simd::{check, chunk, lanes, weight4, within};
use crate::operator_sums::{count, density_terms, DensityRadii};
use crate::Vector;
use std::arch::x86_64::*;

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

/// [`crate::operator_sums::gradient`].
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

/// [`crate::operator_sums::laplacian`].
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

/// [`crate::operator_sums::density_divergence`].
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
