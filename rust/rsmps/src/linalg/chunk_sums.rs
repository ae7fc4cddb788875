//! The inner loop of every sparse product: the four partial sums of a row's whole chunks,
//! `s_k = Σ_m v[4m+k] x[c[4m+k]]`, in scalar code or with AVX2 where the CPU has it.
//!
//! The AVX2 loop is the scalar one four lanes wide: lane `k` is `s_k`, each step a gather of
//! four `x`, a product and a sum, rounded as the scalar `s[k] += v·x` (no fused multiply-add),
//! so both give bitwise the same sums and results do not depend on the CPU. Per chunk it issues
//! a load of the columns, one of the values, one gather, a multiply and an add instead of four
//! of each with four bounds checks: the scalar loop is bound by its instructions (1.6 cycles per
//! entry at B2), not by memory.

/// Whole-chunk partial sums in scalar code (the reference, and the path on CPUs without AVX2).
#[inline(always)]
pub fn scalar<V: Copy + Into<f64>>(c: &[u32], v: &[V], x: &[f64]) -> [f64; 4] {
    let mut s = [0.0f64; 4];
    for (c4, v4) in c.chunks_exact(4).zip(v.chunks_exact(4)) {
        for k in 0..4 {
            s[k] += v4[k].into() * x[c4[k] as usize];
        }
    }
    s
}

/// Whether this CPU runs the AVX2 loops (detected once; `RSMPS_NO_AVX2` set turns them off, to
/// compare).
#[inline(always)]
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::sync::OnceLock;
        static AVX2: OnceLock<bool> = OnceLock::new();
        *AVX2.get_or_init(|| {
            std::is_x86_feature_detected!("avx2") && std::env::var_os("RSMPS_NO_AVX2").is_none()
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Whole-chunk partial sums of a row with `f64` values.
#[inline(always)]
pub fn of_f64(c: &[u32], v: &[f64], x: &[f64]) -> [f64; 4] {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU has AVX2 (checked above).
        return unsafe { avx2::sums_f64(c, v, x) };
    }
    scalar(c, v, x)
}

/// Whole-chunk partial sums of a row with `f32` values (widened exactly to `f64`).
#[inline(always)]
pub fn of_f32(c: &[u32], v: &[f32], x: &[f64]) -> [f64; 4] {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU has AVX2 (checked above).
        return unsafe { avx2::sums_f32(c, v, x) };
    }
    scalar(c, v, x)
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    /// `sums_f64` and `sums_f32`: the whole-chunk sums, four values at `$p` loaded as `f64` by
    /// `$load`. Columns are clamped to `x.len() − 1` before the gather, so no lane reads outside
    /// `x`; a column that was beyond it panics after the row, as the scalar loop's bounds check
    /// would.
    macro_rules! sums {
        ($name:ident, $v:ty, $p:ident => $load:expr) => {
            #[target_feature(enable = "avx2")]
            pub unsafe fn $name(c: &[u32], v: &[$v], x: &[f64]) -> [f64; 4] {
                let n = c.len().min(v.len()) / 4 * 4;
                let mut out = [0.0f64; 4];
                if n == 0 {
                    return out;
                }
                assert!(
                    !x.is_empty() && x.len() <= i32::MAX as usize,
                    "row product: length of x"
                );
                let last = _mm_set1_epi32((x.len() - 1) as i32);
                let mut s = _mm256_setzero_pd();
                let mut beyond = _mm_setzero_si128();
                let mut k = 0;
                while k < n {
                    // SAFETY: k + 4 ≤ n ≤ the lengths of c and v; every gathered index is at
                    // most x.len() − 1.
                    unsafe {
                        let j = _mm_loadu_si128(c.as_ptr().add(k) as *const __m128i);
                        let jc = _mm_min_epu32(j, last);
                        beyond = _mm_or_si128(beyond, _mm_xor_si128(j, jc));
                        let xs = _mm256_i32gather_pd::<8>(x.as_ptr(), jc);
                        let $p = v.as_ptr().add(k);
                        let a = $load;
                        s = _mm256_add_pd(s, _mm256_mul_pd(a, xs));
                    }
                    k += 4;
                }
                assert!(
                    _mm_testz_si128(beyond, beyond) == 1,
                    "row product: a column index beyond x (length {})",
                    x.len()
                );
                // SAFETY: out holds four f64.
                unsafe { _mm256_storeu_pd(out.as_mut_ptr(), s) };
                out
            }
        };
    }

    sums!(sums_f64, f64, p => _mm256_loadu_pd(p));
    sums!(sums_f32, f32, p => _mm256_cvtps_pd(_mm_loadu_ps(p)));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random_row(len: usize, n: usize, seed: u64) -> (Vec<u32>, Vec<f64>, Vec<f64>) {
        let mut rnd = crate::test_rng::uniform(seed);
        let c = (0..len).map(|_| (rnd() * n as f64) as u32).collect();
        let v = (0..len).map(|_| rnd() - 0.5).collect();
        let x = (0..n).map(|_| 1e3 * (rnd() - 0.5)).collect();
        (c, v, x)
    }

    /// The dispatched sums are bitwise the scalar ones (AVX2 on this CPU if it has it), in
    /// `f64` and `f32`, for rows of any length (the remainder is left out of both).
    #[test]
    fn dispatched_sums_are_bitwise_the_scalar_ones() {
        for (len, seed) in [(0, 1), (3, 2), (4, 3), (37, 4), (64, 5), (1001, 6)] {
            let (c, v, x) = random_row(len, 500, seed);
            let bits = |s: [f64; 4]| s.map(f64::to_bits);
            assert_eq!(bits(of_f64(&c, &v, &x)), bits(scalar(&c, &v, &x)), "{len}");
            let v32: Vec<f32> = v.iter().map(|&a| a as f32).collect();
            assert_eq!(
                bits(of_f32(&c, &v32, &x)),
                bits(scalar(&c, &v32, &x)),
                "{len}"
            );
        }
    }

    #[test]
    #[should_panic]
    fn a_column_beyond_x_panics() {
        let (mut c, v, x) = random_row(40, 100, 7);
        c[21] = 100;
        of_f64(&c, &v, &x);
    }
}
