//! The AVX2 twin of [`crate::pressure_rows`]: a row's weights, row numbers and tests four pairs
//! at a time ([`crate::lanes`]), each four's entries packed to the left by a permutation
//! ([`PACK`]) and stored at once, bitwise the rows of the scalar loop.

use crate::lanes::{combine, Rows};
use crate::lanes_simd::{check, chunk, lanes, weight4, within};
use crate::linalg::symmetric::Stored;
use crate::neighbors::PACK;
use crate::particles::Kind;
use crate::pressure_rows::{row_entry, RowCoefficients, RowSlots, RowSums};
use std::arch::x86_64::*;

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

/// [`crate::pressure_rows::pressure_row`]: the weights, the row indices and the tests four at a time, the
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
                    _mm256_storeu_ps(out.upper_vals.as_mut_ptr().add(s.upper) as *mut f32, vals);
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
