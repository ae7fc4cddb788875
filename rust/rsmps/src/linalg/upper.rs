//! A symmetric matrix stored by its upper triangle: the diagonal apart, and the entries right
//! of it in compressed rows. A product then reads each off-diagonal value once for two entries,
//! `a_ij` for row `i` (a gather of `x_j`) and for row `j` (a scatter into `y_j`): half the bytes
//! of the full rows, which is what bounds a product of a matrix larger than the caches.
//!
//! Deterministic in parallel without atomics: the rows are cut into blocks of at least the
//! matrix's bandwidth (the largest `j − i` of an entry), so that a block's scatter stays within
//! itself and the next block. The even blocks run in parallel, then the odd ones; a block
//! starts from the zeros its even predecessor wrote. Every `y_i` is summed in an order fixed by
//! the rows and the blocks, which depend on the matrix alone, so the result is bitwise the same
//! for any thread count, and the same on the AVX2 path.

use super::chunk_sums::{gather_chunk, prefetched_row};
use super::csr::{pad_row, size_padded_rows, Csr, Entry};
use crate::parallel::DisjointSlice;
use rayon::prelude::*;
use std::ops::Range;

/// Fewest rows in a block (a block is a task; fewer rows would not pay for it).
const MIN_BLOCK: usize = 2048;

/// A symmetric matrix by its upper triangle, values stored as `V`.
#[derive(Debug, Clone, Default)]
pub struct UpperCsr<V = f64> {
    diag: Vec<V>,
    /// Row `i`'s entries right of the diagonal: `col[row_ptr[i]..row_ptr[i + 1]]`, padded to
    /// whole chunks of [`super::csr::ROW_MULTIPLE`] (explicit zeros in the last column).
    row_ptr: Vec<usize>,
    col: Vec<u32>,
    val: Vec<V>,
    /// First row of each block, and `n` last.
    blocks: Vec<usize>,
    counts: Vec<u32>,
}

impl<V: Entry + Lanes> UpperCsr<V> {
    /// Number of rows.
    pub fn n(&self) -> usize {
        self.diag.len()
    }

    /// Stored entries right of the diagonal, padding included.
    pub fn nnz(&self) -> usize {
        self.col.len()
    }

    /// Number of blocks of the parallel product.
    pub fn blocks(&self) -> usize {
        self.blocks.len().saturating_sub(1)
    }

    /// The upper triangle of `a` (see [`UpperCsr::assign`]).
    pub fn from_full(a: Csr<f64>) -> Self {
        let mut u = UpperCsr::default();
        u.assign(a);
        u
    }

    /// Row `i`'s entries right of the diagonal (with the padding).
    pub fn row(&self, i: usize) -> (&[u32], &[V]) {
        let r = self.row_ptr[i]..self.row_ptr[i + 1];
        (&self.col[r.clone()], &self.val[r])
    }

    /// The diagonal.
    pub fn diagonal(&self) -> &[V] {
        &self.diag
    }

    /// The diagonal, to change in place.
    pub fn diagonal_mut(&mut self) -> &mut [V] {
        &mut self.diag
    }

    /// The upper triangle of the full matrix `a` (square and symmetric; its lower triangle is
    /// not read, its explicit zeros are dropped and a repeated diagonal entry is summed), the
    /// values rounded to `V`.
    pub fn assign(&mut self, a: Csr<f64>) {
        let n = a.n();
        self.reserve(n, |i| {
            let (c, v) = a.row(i);
            c.iter()
                .zip(v)
                .filter(|(&j, &x)| j as usize > i && x != 0.0)
                .count()
        });
        let rows = self.rows_mut();
        let band = (0..n)
            .into_par_iter()
            .with_min_len(MIN_BLOCK)
            .map(|i| {
                // SAFETY: each row is written by one task.
                let (oc, ov, diag) = unsafe { rows.row(i) };
                let (c, v) = a.row(i);
                let (mut e, mut d) = (0, 0.0);
                for (&j, &x) in c.iter().zip(v) {
                    if j as usize == i {
                        d += x;
                    } else if j as usize > i && x != 0.0 {
                        (oc[e], ov[e]) = (j, V::from_f64(x));
                        e += 1;
                    }
                }
                *diag = V::from_f64(d);
                pad_upper_row(i, oc, ov, e)
            })
            .max()
            .unwrap_or(0);
        self.set_band(band);
    }

    /// Sizes the rows of `n` for a fill by [`UpperCsr::rows_mut`]: row `i` gets room for
    /// `count(i)` entries right of the diagonal, padded to whole chunks; then
    /// [`UpperCsr::set_band`].
    pub fn reserve(&mut self, n: usize, count: impl Fn(usize) -> usize + Sync) {
        let (counts, row_ptr) = (&mut self.counts, &mut self.row_ptr);
        size_padded_rows(n, count, counts, row_ptr, &mut self.col, &mut self.val);
        self.diag.resize(n, V::default());
    }

    /// Writable rows, for parallel tasks that fill disjoint rows.
    pub fn rows_mut(&mut self) -> RowsMut<'_, V> {
        RowsMut {
            row_ptr: &self.row_ptr,
            col: DisjointSlice::new(&mut self.col),
            val: DisjointSlice::new(&mut self.val),
            diag: DisjointSlice::new(&mut self.diag),
        }
    }

    /// Ends a fill: `band` is the largest `j − i` of an entry (a product panics at a column
    /// beyond it). Sets the blocks of the parallel product: at least `band` (and
    /// [`MIN_BLOCK`]) rows each, as equal as they come.
    pub fn set_band(&mut self, band: usize) {
        let n = self.n();
        let nb = (n / band.max(MIN_BLOCK)).max(1);
        self.blocks.clear();
        self.blocks.extend((0..=nb).map(|b| b * n / nb));
    }

    /// `out_i = finish(i, (A x)_i)` for every row (`finish` sees each row once, when its sum is
    /// complete).
    pub fn apply(&self, x: &[f64], out: &mut [f64], finish: impl Fn(usize, f64) -> f64 + Sync) {
        let n = self.n();
        assert!(
            x.len() == n && out.len() == n,
            "upper-triangle product: lengths"
        );
        if n == 0 {
            return;
        }
        let nb = self.blocks();
        let b = &self.blocks;
        let out = DisjointSlice::new(out);
        // Block `k`'s task writes the rows of blocks `k` and `k + 1`; tasks of one parity are
        // disjoint.
        let task = |k: usize, f: &dyn Fn(&mut [f64], usize)| {
            let o = b[k];
            // SAFETY: see above; the even tasks end before the odd ones start.
            let y = unsafe { out.range(o..b[(k + 2).min(nb)]) };
            f(y, o);
        };
        let finish_rows = |y: &mut [f64], o: usize, rows: Range<usize>| {
            for i in rows {
                y[i - o] = finish(i, y[i - o]);
            }
        };
        (0..nb.div_ceil(2)).into_par_iter().for_each(|h| {
            let k = 2 * h;
            task(k, &|y, o| {
                y.fill(0.0);
                self.block(b[k]..b[k + 1], x, y, o);
                if k == 0 {
                    finish_rows(y, o, b[0]..b[1]);
                }
            });
        });
        (0..nb / 2).into_par_iter().for_each(|h| {
            let k = 2 * h + 1;
            task(k, &|y, o| {
                self.block(b[k]..b[k + 1], x, y, o);
                finish_rows(y, o, b[k]..b[(k + 2).min(nb)]);
            });
        });
    }

    /// `y = A x`.
    pub fn mul(&self, x: &[f64], y: &mut [f64]) {
        self.apply(x, y, |_, t| t);
    }

    /// `y = A x` and returns `xᵀ y` (by [`crate::parallel::dot`]).
    pub fn mul_dot(&self, x: &[f64], y: &mut [f64], partials: &mut Vec<f64>) -> f64 {
        self.mul(x, y);
        crate::parallel::dot(x, y, partials)
    }

    /// Bytes one product moves: the entries (column and value), the row pointers and the
    /// diagonal, `x` once and `y` twice (zeroed and summed).
    pub fn product_bytes(&self) -> f64 {
        let v = std::mem::size_of::<V>() as f64;
        let n = self.n() as f64;
        self.nnz() as f64 * (4.0 + v) + (n + 1.0) * 8.0 + n * v + 3.0 * n * 8.0
    }

    /// The rows `rows` of the product into `y` (rows from `o` on), adding to what is there.
    #[inline(always)]
    fn block(&self, rows: Range<usize>, x: &[f64], y: &mut [f64], o: usize) {
        #[cfg(target_arch = "x86_64")]
        if crate::cpu::has_avx2() {
            // SAFETY: the CPU has AVX2 (checked above).
            return unsafe { V::block_avx2(self.parts(), rows, x, y, o) };
        }
        block_scalar(self.parts(), rows, x, y, o)
    }

    fn parts(&self) -> Parts<'_, V> {
        Parts {
            diag: &self.diag,
            rows: Csr {
                row_ptr: &self.row_ptr,
                col: &self.col,
                val: &self.val,
            },
        }
    }
}

/// The rows of an [`UpperCsr`] being filled (see [`UpperCsr::rows_mut`]).
pub struct RowsMut<'a, V> {
    row_ptr: &'a [usize],
    col: DisjointSlice<'a, u32>,
    val: DisjointSlice<'a, V>,
    diag: DisjointSlice<'a, V>,
}

impl<V> RowsMut<'_, V> {
    /// Row `i`'s room for its entries right of the diagonal (columns, values) and its diagonal.
    ///
    /// # Safety
    /// No two live borrows may be of the same row.
    #[allow(clippy::type_complexity, clippy::mut_from_ref)]
    pub unsafe fn row(&self, i: usize) -> (&mut [u32], &mut [V], &mut V) {
        let r = self.row_ptr[i]..self.row_ptr[i + 1];
        // SAFETY: rows are disjoint ranges of the entries; the caller borrows each row once.
        unsafe {
            (
                self.col.range(r.clone()),
                self.val.range(r),
                &mut self.diag.range(i..i + 1)[0],
            )
        }
    }
}

/// Pads row `i`'s room (`cols`, `vals`) after its first `len` entries (see
/// [`super::csr::pad_row`]; a row with no entries is padded with zeros in its own column) and
/// returns the row's largest `j − i`.
#[inline(always)]
pub fn pad_upper_row<V: Entry>(i: usize, cols: &mut [u32], vals: &mut [V], len: usize) -> usize {
    if len > 0 {
        pad_row(cols, vals, len);
    } else {
        cols.fill(i as u32);
        vals.fill(V::default());
    }
    cols[..len]
        .iter()
        .map(|&j| j as usize)
        .max()
        .map_or(0, |j| j.saturating_sub(i))
}

/// The arrays a block's product reads.
#[derive(Clone, Copy)]
pub struct Parts<'a, V> {
    diag: &'a [V],
    rows: Csr<'a, V>,
}

/// A block's rows in scalar code (the reference): for row `i`, four partial sums of
/// `a_ij x_j` over the entries `k mod 4` of its chunks, combined as
/// `d_i x_i + ((s0 + s1) + (s2 + s3))`, then the remainder one by one, added to `y_i`; and
/// `y_j += a_ij x_i` entry by entry in row order.
#[inline(always)]
pub fn block_scalar<V: Entry>(m: Parts<V>, rows: Range<usize>, x: &[f64], y: &mut [f64], o: usize) {
    for i in rows {
        let (c, v) = m.rows.row(i);
        let xi = x[i];
        let mut s = [0.0f64; 4];
        let mut cc = c.chunks_exact(4);
        let mut vc = v.chunks_exact(4);
        for (c4, v4) in (&mut cc).zip(&mut vc) {
            for k in 0..4 {
                let (j, a) = (c4[k] as usize, v4[k].into());
                s[k] += a * x[j];
                y[j - o] += a * xi;
            }
        }
        let mut t = m.diag[i].into() * xi + ((s[0] + s[1]) + (s[2] + s[3]));
        for (&j, &a) in cc.remainder().iter().zip(vc.remainder()) {
            let (j, a) = (j as usize, a.into());
            t += a * x[j];
            y[j - o] += a * xi;
        }
        y[i - o] += t;
    }
}

/// A stored value type with an AVX2 block loop.
pub trait Lanes: Sized {
    /// [`block_scalar`] with AVX2, bitwise the same.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[cfg(target_arch = "x86_64")]
    unsafe fn block_avx2(m: Parts<Self>, rows: Range<usize>, x: &[f64], y: &mut [f64], o: usize);
}

/// `impl Lanes` for a value type whose four values at `$p` load as `f64` by `$load`: per chunk
/// one load of the columns, one of the values, a gather of four `x`, the row's four partial
/// sums as four lanes, the four products `a_ij x_i` at once and their scatter one by one (AVX2
/// has no scatter). Rounded as the scalar loop (no fused multiply-add).
macro_rules! lanes {
    ($v:ty, $p:ident => $load:expr) => {
        impl Lanes for $v {
            #[cfg(target_arch = "x86_64")]
            unsafe fn block_avx2(
                m: Parts<Self>,
                rows: Range<usize>,
                x: &[f64],
                y: &mut [f64],
                o: usize,
            ) {
                #[target_feature(enable = "avx2")]
                unsafe fn avx2(
                    m: Parts<$v>,
                    rows: Range<usize>,
                    x: &[f64],
                    y: &mut [f64],
                    o: usize,
                ) {
                    use std::arch::x86_64::*;
                    assert!(
                        !x.is_empty() && x.len() <= i32::MAX as usize,
                        "upper-triangle product: length of x"
                    );
                    let last = _mm_set1_epi32((x.len() - 1) as i32);
                    let mut beyond = _mm_setzero_si128();
                    for i in rows {
                        let (c, v, whole) =
                            prefetched_row(m.rows.row_ptr, m.rows.col, m.rows.val, i);
                        let xi = x[i];
                        let xiv = _mm256_set1_pd(xi);
                        let mut s = _mm256_setzero_pd();
                        let mut k = 0;
                        while k < whole {
                            // SAFETY: k + 4 ≤ whole ≤ the lengths of c and v; every gathered
                            // index is at most x.len() − 1.
                            unsafe {
                                let (j, a, xs) =
                                    gather_chunk!(c, v, k, x, last, beyond, $p => $load);
                                s = _mm256_add_pd(s, _mm256_mul_pd(a, xs));
                                // The scatter `y_j += a_ij x_i`, lane by lane (bounds-checked:
                                // y is the block's window).
                                let p = _mm256_mul_pd(a, xiv);
                                let (lo, hi) =
                                    (_mm256_castpd256_pd128(p), _mm256_extractf128_pd::<1>(p));
                                let w = |l: i32| (l as u32 as usize).wrapping_sub(o);
                                y[w(_mm_cvtsi128_si32(j))] += _mm_cvtsd_f64(lo);
                                y[w(_mm_extract_epi32::<1>(j))] +=
                                    _mm_cvtsd_f64(_mm_unpackhi_pd(lo, lo));
                                y[w(_mm_extract_epi32::<2>(j))] += _mm_cvtsd_f64(hi);
                                y[w(_mm_extract_epi32::<3>(j))] +=
                                    _mm_cvtsd_f64(_mm_unpackhi_pd(hi, hi));
                            }
                            k += 4;
                        }
                        let mut q = [0.0f64; 4];
                        // SAFETY: q holds four f64.
                        unsafe { _mm256_storeu_pd(q.as_mut_ptr(), s) };
                        let mut t = f64::from(m.diag[i]) * xi + ((q[0] + q[1]) + (q[2] + q[3]));
                        for (&j, &a) in c[whole..].iter().zip(&v[whole..]) {
                            let (j, a) = (j as usize, f64::from(a));
                            t += a * x[j];
                            y[j - o] += a * xi;
                        }
                        y[i - o] += t;
                    }
                    assert!(
                        _mm_testz_si128(beyond, beyond) == 1,
                        "upper-triangle product: a column index beyond x (length {})",
                        x.len()
                    );
                }
                // SAFETY: the caller's contract: the CPU has AVX2.
                unsafe { avx2(m, rows, x, y, o) }
            }
        }
    };
}

lanes!(f64, p => _mm256_loadu_pd(p));
lanes!(f32, p => _mm256_cvtps_pd(_mm_loadu_ps(p)));

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::CsrMatrix;

    /// A random symmetric banded matrix of `n` rows (about `per_row` entries right of the
    /// diagonal within `band`, some explicit zeros, and every tenth row padded as the pressure
    /// matrix's rows are), its diagonal, and an `x`.
    fn random(n: usize, band: usize, per_row: usize, seed: u64) -> (CsrMatrix, Vec<f64>, Vec<f64>) {
        let mut rnd = crate::test_rng::uniform(seed);
        let mut rows = vec![std::collections::BTreeMap::new(); n];
        let diag: Vec<f64> = (0..n).map(|_| 10.0 + rnd()).collect();
        for i in 0..n {
            rows[i].insert(i, diag[i]);
            for _ in 0..per_row {
                let j = i + 1 + (rnd() * band as f64) as usize;
                if j < n {
                    let v = if rnd() < 0.1 { 0.0 } else { rnd() - 0.5 };
                    rows[i].insert(j, v);
                    rows[j].insert(i, v);
                }
            }
        }
        let mut a = CsrMatrix::<f64> {
            row_ptr: vec![0],
            ..Default::default()
        };
        for (i, row) in rows.iter().enumerate() {
            for (&j, &v) in row {
                a.col.push(j as u32);
                a.val.push(v);
            }
            if i % 10 == 0 {
                a.col.push(*a.col.last().unwrap());
                a.val.push(0.0);
            }
            a.row_ptr.push(a.col.len());
        }
        let x = (0..n).map(|_| 1e3 * (rnd() - 0.5)).collect();
        (a, diag, x)
    }

    /// All rows as one block, by the dispatched loop (AVX2 on this CPU if it has it) or the
    /// scalar one.
    fn one_sweep<V: Entry + Lanes>(u: &UpperCsr<V>, x: &[f64], scalar: bool) -> Vec<f64> {
        let mut y = vec![0.0; x.len()];
        if scalar {
            block_scalar(u.parts(), 0..x.len(), x, &mut y, 0);
        } else {
            u.block(0..x.len(), x, &mut y, 0);
        }
        y
    }

    fn product<V: Entry + Lanes>(u: &UpperCsr<V>, x: &[f64]) -> Vec<f64> {
        let mut y = vec![f64::NAN; x.len()];
        u.mul(x, &mut y);
        y
    }

    /// The product equals the full matrix's to round-off, the diagonal is the full one's, the
    /// result is bitwise the same on 1 and 3 threads, and the AVX2 loop gives bitwise the scalar
    /// one's sums, in `f64` and `f32`.
    #[test]
    fn product_is_the_full_matrix_product_on_any_thread_count() {
        for (n, band) in [(9000, 3000), (30000, 2500), (100, 7)] {
            let (a, diag, x) = random(n, band, 6, n as u64);
            let mut u = UpperCsr::<f64>::default();
            u.assign(a.view());
            assert!(u.blocks() >= 1 && (n < 2 * MIN_BLOCK.max(band) || u.blocks() > 1));
            assert_eq!(u.diagonal(), &diag[..]);
            let mut full = vec![0.0; n];
            a.mul(&x, &mut full);
            let y = product(&u, &x);
            let (diff, max) = crate::linalg::csr::tests::max_difference(&full, &y);
            assert!(diff <= 1e-12 * max, "n {n}: {diff} against {max}");
            let pool = |t| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(t)
                    .build()
                    .unwrap()
            };
            let bits = |y: Vec<f64>| y.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(pool(1).install(|| product(&u, &x))), bits(y.clone()));
            assert_eq!(bits(pool(3).install(|| product(&u, &x))), bits(y.clone()));
            assert_eq!(
                bits(one_sweep(&u, &x, true)),
                bits(one_sweep(&u, &x, false))
            );
            let mut u32 = UpperCsr::<f32>::default();
            u32.assign(a.view());
            let y32 = product(&u32, &x);
            let (diff, _) = crate::linalg::csr::tests::max_difference(&full, &y32);
            assert!(diff <= 1e-6 * max, "f32, n {n}: {diff} against {max}");
            assert_eq!(
                bits(one_sweep(&u32, &x, true)),
                bits(one_sweep(&u32, &x, false))
            );
        }
    }

    /// `apply` hands each row's complete sum to `finish` once.
    #[test]
    fn apply_finishes_every_row_once() {
        let (a, _, x) = random(20000, 2100, 5, 11);
        let mut u = UpperCsr::<f64>::default();
        u.assign(a.view());
        let y = product(&u, &x);
        let mut r = vec![0.0; x.len()];
        let seen: Vec<_> = (0..x.len())
            .map(|_| std::sync::atomic::AtomicU32::new(0))
            .collect();
        u.apply(&x, &mut r, |i, t| {
            seen[i].fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            1.0 - t
        });
        assert!(seen
            .iter()
            .all(|s| s.load(std::sync::atomic::Ordering::Relaxed) == 1));
        assert!(r.iter().zip(&y).all(|(r, y)| *r == 1.0 - y));
    }
}
