//! The inner loop of every sparse product, `Σ_j a_ij x_j` row by row, in scalar code or with
//! AVX2 where the CPU has it (see [`crate::cpu`]).
//!
//! The AVX2 loop is the scalar one four lanes wide: lane `k` is the partial sum over the
//! entries `k mod 4`, each step a gather of four `x`, a product and a sum, rounded as the scalar
//! `s[k] += v·x` (no fused multiply-add), so both give bitwise the same sums and results do not
//! depend on the CPU. Per chunk it issues
//! a load of the columns, one of the values, one gather, a multiply and an add instead of four
//! of each with four bounds checks: the scalar loop is bound by its instructions (1.6 cycles per
//! entry at B2), not by memory.

use std::ops::Range;

/// `Σ_j a_ij x_j` of the rows `rows` of a matrix in compressed rows (`row_ptr`, `col`, `val`),
/// each passed to `f(i, sum)` in row order: four partial sums over the entries `k mod 4` of the
/// row's whole chunks (so that the additions of a row overlap instead of waiting on each
/// other), combined as `(s0 + s1) + (s2 + s3)`, then the remainder one by one. A fixed order:
/// deterministic, and the same on the AVX2 path.
#[inline(always)]
pub fn each_row<V: Lanes>(
    row_ptr: &[usize],
    col: &[u32],
    val: &[V],
    rows: Range<usize>,
    x: &[f64],
    f: impl FnMut(usize, f64),
) {
    #[cfg(target_arch = "x86_64")]
    if crate::cpu::has_avx2() {
        // SAFETY: the CPU has AVX2 (checked above).
        return unsafe { V::each_row_avx2(row_ptr, col, val, rows, x, f) };
    }
    each_row_scalar(row_ptr, col, val, rows, x, f)
}

/// [`each_row`] in scalar code (the reference, and the path on CPUs without AVX2).
#[inline(always)]
pub fn each_row_scalar<V: Copy + Into<f64>>(
    row_ptr: &[usize],
    col: &[u32],
    val: &[V],
    rows: Range<usize>,
    x: &[f64],
    mut f: impl FnMut(usize, f64),
) {
    for i in rows {
        let r = row_ptr[i]..row_ptr[i + 1];
        let (c, v) = (&col[r.clone()], &val[r]);
        let mut s = [0.0f64; 4];
        let mut cc = c.chunks_exact(4);
        let mut vc = v.chunks_exact(4);
        for (c4, v4) in (&mut cc).zip(&mut vc) {
            for k in 0..4 {
                s[k] += v4[k].into() * x[c4[k] as usize];
            }
        }
        let mut t = (s[0] + s[1]) + (s[2] + s[3]);
        for (&j, &a) in cc.remainder().iter().zip(vc.remainder()) {
            t += a.into() * x[j as usize];
        }
        f(i, t);
    }
}

/// Entries ahead of the row being summed at which the AVX2 loop prefetches the columns and
/// values (2 KiB of columns ahead). The hardware prefetchers alone leave the product well short
/// of the triad's bandwidth on the machines measured; with this software prefetch it comes close
/// to it (docs/performance.md, the roofline). Anything from 256 to 2,048 entries ahead does as
/// well. The sums are bitwise the same.
const PREFETCH_AHEAD: usize = 512;

/// Prefetches into L1 the columns and values of the entries `range` of a matrix in compressed
/// rows (clipped to the arrays), a cache line of columns (16 entries) at a time with its values.
/// Nothing off x86-64.
#[inline(always)]
pub fn prefetch<V>(col: &[u32], val: &[V], range: Range<usize>) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let (cp, vp) = (col.as_ptr(), val.as_ptr());
        let end = range.end.min(col.len()).min(val.len());
        let mut e = range.start;
        while e < end {
            // SAFETY: SSE is part of the x86-64 baseline, and a prefetch reads nothing and
            // cannot fault (the addresses are formed without `add`'s in-bounds requirement).
            unsafe {
                _mm_prefetch::<_MM_HINT_T0>(cp.wrapping_add(e) as *const i8);
                _mm_prefetch::<_MM_HINT_T0>(vp.wrapping_add(e) as *const i8);
                if std::mem::size_of::<V>() > 4 {
                    _mm_prefetch::<_MM_HINT_T0>(vp.wrapping_add(e + 8) as *const i8);
                }
            }
            e += 16;
        }
    }
}

/// Row `i` of a matrix in compressed rows for an AVX2 loop: its columns and values, the length
/// of their whole chunks of four, and a prefetch of the streams [`PREFETCH_AHEAD`] entries on.
#[inline(always)]
pub fn prefetched_row<'a, V>(
    row_ptr: &[usize],
    col: &'a [u32],
    val: &'a [V],
    i: usize,
) -> (&'a [u32], &'a [V], usize) {
    let r = row_ptr[i]..row_ptr[i + 1];
    prefetch(col, val, r.start + PREFETCH_AHEAD..r.end + PREFETCH_AHEAD);
    let (c, v) = (&col[r.clone()], &val[r]);
    (c, v, c.len().min(v.len()) / 4 * 4)
}

/// In an AVX2 row loop, the chunk of four entries at `k` of a row's columns `c` and values `v`:
/// `(columns, values as f64 by $load of the pointer $p, the four x gathered)`, the columns
/// clamped to `x.len() − 1` for the gather (`last`), any beyond it or'd into `beyond` (checked
/// after the rows). Must run inside `unsafe`, with AVX2 and `k + 4` within `c` and `v`.
macro_rules! gather_chunk {
    ($c:expr, $v:expr, $k:expr, $x:expr, $last:expr, $beyond:expr, $p:ident => $load:expr) => {{
        let j = _mm_loadu_si128($c.as_ptr().add($k) as *const __m128i);
        let jc = _mm_min_epu32(j, $last);
        $beyond = _mm_or_si128($beyond, _mm_xor_si128(j, jc));
        let xs = _mm256_i32gather_pd::<8>($x.as_ptr(), jc);
        let $p = $v.as_ptr().add($k);
        (j, $load, xs)
    }};
}
pub(crate) use gather_chunk;

/// A stored value type with an AVX2 row loop.
pub trait Lanes: Copy + Into<f64> {
    /// [`each_row`] with AVX2.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[cfg(target_arch = "x86_64")]
    unsafe fn each_row_avx2(
        row_ptr: &[usize],
        col: &[u32],
        val: &[Self],
        rows: Range<usize>,
        x: &[f64],
        f: impl FnMut(usize, f64),
    );
}

/// `impl Lanes` for a value type whose four values at `$p` load as `f64` by `$load`: the AVX2
/// row loop, per row the four partial sums as four lanes, each step a gather of four `x`, a
/// product and a sum, rounded as the scalar `s[k] += v·x` (no fused multiply-add). Columns are
/// clamped to `x.len() − 1` before the gather, so no lane reads outside `x`; a column that was
/// beyond it panics after the rows, as the scalar loop's bounds check would.
macro_rules! lanes {
    ($v:ty, $p:ident => $load:expr) => {
        impl Lanes for $v {
            #[cfg(target_arch = "x86_64")]
            unsafe fn each_row_avx2(
                row_ptr: &[usize],
                col: &[u32],
                val: &[Self],
                rows: Range<usize>,
                x: &[f64],
                f: impl FnMut(usize, f64),
            ) {
                #[target_feature(enable = "avx2")]
                unsafe fn avx2(
                    row_ptr: &[usize],
                    col: &[u32],
                    val: &[$v],
                    rows: Range<usize>,
                    x: &[f64],
                    mut f: impl FnMut(usize, f64),
                ) {
                    use std::arch::x86_64::*;
                    assert!(
                        !x.is_empty() && x.len() <= i32::MAX as usize,
                        "row product: length of x"
                    );
                    let last = _mm_set1_epi32((x.len() - 1) as i32);
                    let mut beyond = _mm_setzero_si128();
                    for i in rows {
                        let (c, v, whole) = prefetched_row(row_ptr, col, val, i);
                        let mut s = _mm256_setzero_pd();
                        let mut k = 0;
                        while k < whole {
                            // SAFETY: k + 4 ≤ whole ≤ the lengths of c and v; every gathered index is
                            // at most x.len() − 1.
                            unsafe {
                                let (_, a, xs) =
                                    gather_chunk!(c, v, k, x, last, beyond, $p => $load);
                                s = _mm256_add_pd(s, _mm256_mul_pd(a, xs));
                            }
                            k += 4;
                        }
                        let mut q = [0.0f64; 4];
                        // SAFETY: q holds four f64.
                        unsafe { _mm256_storeu_pd(q.as_mut_ptr(), s) };
                        let mut t = (q[0] + q[1]) + (q[2] + q[3]);
                        for (&j, &a) in c[whole..].iter().zip(&v[whole..]) {
                            t += f64::from(a) * x[j as usize];
                        }
                        f(i, t);
                    }
                    assert!(
                        _mm_testz_si128(beyond, beyond) == 1,
                        "row product: a column index beyond x (length {})",
                        x.len()
                    );
                }
                // SAFETY: the caller's contract: the CPU has AVX2.
                unsafe { avx2(row_ptr, col, val, rows, x, f) }
            }
        }
    };
}

lanes!(f64, p => _mm256_loadu_pd(p));
lanes!(f32, p => _mm256_cvtps_pd(_mm_loadu_ps(p)));

#[cfg(test)]
mod tests {
    use super::*;

    /// A random matrix in compressed rows of the given lengths, and an `x`.
    fn random(lens: &[usize], n: usize, seed: u64) -> (Vec<usize>, Vec<u32>, Vec<f64>, Vec<f64>) {
        let mut rnd = crate::test_rng::uniform(seed);
        let mut row_ptr = vec![0];
        for l in lens {
            row_ptr.push(row_ptr.last().unwrap() + l);
        }
        let nnz = *row_ptr.last().unwrap();
        let c = (0..nnz).map(|_| (rnd() * n as f64) as u32).collect();
        let v = (0..nnz).map(|_| rnd() - 0.5).collect();
        let x = (0..n).map(|_| 1e3 * (rnd() - 0.5)).collect();
        (row_ptr, c, v, x)
    }

    fn sums<V: Lanes>(rp: &[usize], c: &[u32], v: &[V], x: &[f64], scalar: bool) -> Vec<u64> {
        let mut out = vec![];
        let rows = 0..rp.len() - 1;
        let f = |i: usize, t: f64| out.push((i as u64) << 32 ^ t.to_bits());
        if scalar {
            each_row_scalar(rp, c, v, rows, x, f)
        } else {
            each_row(rp, c, v, rows, x, f)
        }
        out
    }

    /// The dispatched loop (AVX2 on this CPU if it has it) gives bitwise the scalar sums, in
    /// `f64` and `f32`, for rows of any length, remainders included.
    #[test]
    fn dispatched_rows_are_bitwise_the_scalar_ones() {
        let lens = [0, 3, 4, 37, 64, 1001, 1, 8, 6];
        let (rp, c, v, x) = random(&lens, 500, 3);
        assert_eq!(sums(&rp, &c, &v, &x, false), sums(&rp, &c, &v, &x, true));
        let v32: Vec<f32> = v.iter().map(|&a| a as f32).collect();
        assert_eq!(
            sums(&rp, &c, &v32, &x, false),
            sums(&rp, &c, &v32, &x, true)
        );
    }

    #[test]
    #[should_panic]
    fn a_column_beyond_x_panics() {
        let (rp, mut c, v, x) = random(&[40, 12], 100, 7);
        c[21] = 100;
        sums(&rp, &c, &v, &x, false);
    }
}
