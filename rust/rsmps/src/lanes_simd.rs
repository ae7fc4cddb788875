//! The AVX2 side of [`crate::lanes`], shared by the operator sums' and the pressure rows' AVX2
//! loops: a chunk of four pairs (their offsets, `r²` and `r` in the four `f64` lanes), the kernel
//! and the radius test in lanes, the lanes as an array, and the bounds every chunk relies on.

use crate::lanes::Rows;
use crate::Vector;
use std::arch::x86_64::*;

/// One chunk of four pairs: the offsets per axis, `r²`, `r`, and the neighbours' indices.
pub(crate) struct Chunk {
    pub(crate) d: [__m256d; 3],
    pub(crate) r2: __m256d,
    pub(crate) r: __m256d,
    pub(crate) j: __m128i,
}

/// The values of the pairs `row[k..k + 4]` of the particle at `xi`.
///
/// # Safety
/// AVX2; `k + 4 ≤ row.len()`, every `row` entry an index of `positions`, and
/// `positions.len() · D` below `i32::MAX`.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) unsafe fn chunk<const D: usize>(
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

/// `W(r)` at radius `re` in each lane, as [`weight`](crate::kernel::weight).
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) fn weight4(r: __m256d, re: f64) -> __m256d {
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
pub(crate) fn within(r2: __m256d, radius: f64) -> __m256d {
    _mm256_cmp_pd::<_CMP_LT_OQ>(r2, _mm256_set1_pd(radius * radius))
}

/// The four lanes as an array.
#[inline]
#[target_feature(enable = "avx2")]
pub(crate) fn lanes(v: __m256d) -> [f64; 4] {
    let mut t = [0.0; 4];
    // SAFETY: t holds four f64.
    unsafe { _mm256_storeu_pd(t.as_mut_ptr(), v) };
    t
}

/// The bounds every chunk relies on: the row's entries index `positions` (they come from
/// the neighbour list built for it) and 32-bit offsets reach every coordinate.
pub(crate) fn check<const D: usize>(p: &Rows<D>, fields: usize) {
    assert!(
        p.neighbors.particles() == p.positions.len()
            && p.positions.len() * D < i32::MAX as usize
            && fields >= p.positions.len(),
        "pair lanes: neighbour lists or fields not of these particles"
    );
}
