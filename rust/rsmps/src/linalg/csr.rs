//! Compressed sparse rows, with values stored in `f64` or `f32`.

use super::chunk_sums::{self, Lanes};
use rayon::prelude::*;

/// Rows per task of the row-wise products (`mul`, `residual`, `jacobi_sweep`; each row a gather,
/// so the pieces do not change a result). Rayon splits a loop only as far as its threads take
/// the pieces, so small pieces cost little on a large matrix, and they let a multigrid level
/// of 10,000 rows (B2's first coarse one) run in 20 pieces instead of 5: the pieces of 2,048 rows
/// left one of two threads a piece behind on every pass (the coarse levels' part of a
/// preconditioner application went from 1.15–1.28× to 1.40–1.46× faster on two threads than
/// on one, `tank_bench` steps alternately on both).
pub const ROW_PIECE: usize = 512;

/// A stored matrix value: products and sums are carried out in `f64` whatever the storage.
///
/// The PCG's operator (the pressure matrix by its upper triangle, [`crate::linalg::upper`]) is
/// `f64`. `f32` storage halves the bytes of a value (a product moves 8 instead of 12 bytes per
/// entry, the bulk of the PCG's memory traffic), but as the PCG's operator it raises the
/// round-off that the flow's chaos amplifies from 1e-16 to 6e-8: the seed's mirror-image cases
/// 2 and 4 (l0 = 20 mm) then differ by 4.9/18.9/7.1 % of the peak at B1/B2/B3 within 1.5
/// periods, against 0.13/0.15/0.00 % in `f64`. The multigrid preconditioner's matrices (the
/// pressure matrix's full rows and the coarse levels) are `f32` (see
/// [`crate::linalg::multigrid`]): there the rounding changes the path of the iteration, not the
/// system it converges to.
pub trait Entry: Copy + Default + Send + Sync + Into<f64> + Lanes + 'static {
    /// The nearest stored value.
    fn from_f64(v: f64) -> Self;
}

impl Entry for f64 {
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
}

impl Entry for f32 {
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v as f32
    }
}

/// Rows of the solver's matrices (the pressure matrix and the multigrid's coarse levels) are
/// stored padded to a multiple of this many entries, with explicit zeros: a product sums a row
/// in chunks of 4 and then its remainder ([`chunk_sums::each_row`]), and in a disordered
/// particle arrangement the row lengths, and so the remainder's trip count, vary from row to
/// row, a mispredicted branch or two per row. Padded, every row is whole chunks (the remainder
/// loop never runs): in a disordered flow the solve takes about a fifth less for a few per cent
/// more bytes. Any CSR matrix still works; padding only makes it faster.
pub const ROW_MULTIPLE: usize = 4;

/// The stored length of a row of `len` entries.
#[inline(always)]
pub fn padded_len(len: usize) -> usize {
    len.next_multiple_of(ROW_MULTIPLE)
}

/// Fills the padding `cols[len..]`, `vals[len..]` of a row whose first `len` entries are set
/// (`len ≥ 1`): zeros in the last entry's column, a value already in the cache.
#[inline(always)]
pub fn pad_row<V: Entry>(cols: &mut [u32], vals: &mut [V], len: usize) {
    let last = cols[len - 1];
    cols[len..].fill(last);
    vals[len..].fill(V::default());
}

/// Sizes compressed rows (`row_ptr`, `col`, `val`) for `n` rows of `count(i)` entries, each
/// stored padded ([`padded_len`]); `counts` is scratch. The entries are left to the caller.
pub fn size_padded_rows<V: Entry>(
    n: usize,
    count: impl Fn(usize) -> usize + Sync,
    counts: &mut Vec<u32>,
    row_ptr: &mut Vec<usize>,
    col: &mut Vec<u32>,
    val: &mut Vec<V>,
) {
    counts.resize(n, 0);
    counts
        .par_iter_mut()
        .enumerate()
        .with_min_len(1024)
        .for_each(|(i, c)| *c = padded_len(count(i)) as u32);
    crate::parallel::prefix_sum(counts, row_ptr);
    let nnz = row_ptr[n];
    col.resize(nnz, 0);
    val.resize(nnz, V::default());
}

/// A borrowed matrix in compressed rows: row `i` holds `col[row_ptr[i]..row_ptr[i+1]]`, its
/// values `val[..]` at the same positions. A view may pair one matrix's structure with values
/// stored elsewhere.
#[derive(Debug, Clone, Copy)]
pub struct Csr<'a, V> {
    pub row_ptr: &'a [usize],
    pub col: &'a [u32],
    pub val: &'a [V],
}

/// A square sparse matrix in compressed rows, owning its arrays.
#[derive(Debug, Clone, Default)]
pub struct CsrMatrix<V = f64> {
    pub row_ptr: Vec<usize>,
    pub col: Vec<u32>,
    pub val: Vec<V>,
}

impl<V: Entry> CsrMatrix<V> {
    pub fn view(&self) -> Csr<'_, V> {
        Csr {
            row_ptr: &self.row_ptr,
            col: &self.col,
            val: &self.val,
        }
    }

    /// Number of rows.
    pub fn n(&self) -> usize {
        self.view().n()
    }

    pub fn nnz(&self) -> usize {
        self.col.len()
    }

    /// The entries of row `i`.
    #[inline(always)]
    pub fn row(&self, i: usize) -> (&[u32], &[V]) {
        self.view().row(i)
    }

    /// `y = A x` (see [`Csr::mul`]).
    pub fn mul(&self, x: &[f64], y: &mut [f64]) {
        self.view().mul(x, y)
    }

    /// The diagonal entries (see [`Csr::diagonal`]).
    pub fn diagonal(&self, out: &mut Vec<f64>) {
        self.view().diagonal(out)
    }

    /// Builds a matrix from dense rows (tests and small coarse problems).
    pub fn from_dense(a: &[Vec<f64>]) -> Self {
        let mut m = CsrMatrix {
            row_ptr: vec![0],
            col: Vec::new(),
            val: Vec::new(),
        };
        for row in a {
            for (j, &v) in row.iter().enumerate() {
                if v != 0.0 {
                    m.col.push(j as u32);
                    m.val.push(V::from_f64(v));
                }
            }
            m.row_ptr.push(m.col.len());
        }
        m
    }
}

impl<'a, V: Entry> Csr<'a, V> {
    /// Number of rows.
    pub fn n(&self) -> usize {
        self.row_ptr.len().saturating_sub(1)
    }

    /// The entries of row `i`.
    #[inline(always)]
    pub fn row(&self, i: usize) -> (&'a [u32], &'a [V]) {
        let r = self.row_ptr[i]..self.row_ptr[i + 1];
        (&self.col[r.clone()], &self.val[r])
    }

    /// Calls `f(i, Σ_j a_ij x_j)` for the rows `rows` in order (see [`chunk_sums::each_row`]:
    /// a fixed summation order, deterministic, the same with or without AVX2).
    #[inline(always)]
    fn each_row(&self, rows: std::ops::Range<usize>, x: &[f64], f: impl FnMut(usize, f64)) {
        chunk_sums::each_row(self.row_ptr, self.col, self.val, rows, x, f)
    }

    /// Calls `f(first_row, y_piece)` for [`ROW_PIECE`]-row pieces of `y` in parallel.
    #[inline(always)]
    fn for_row_chunks(&self, y: &mut [f64], f: impl Fn(usize, &mut [f64]) + Sync + Send) {
        assert_eq!(y.len(), self.n(), "length of the output");
        y.par_chunks_mut(ROW_PIECE)
            .enumerate()
            .for_each(|(c, yc)| f(c * ROW_PIECE, yc));
    }

    /// `y = A x`, parallel over rows (each row a gather: deterministic).
    pub fn mul(&self, x: &[f64], y: &mut [f64]) {
        assert_eq!(x.len(), self.n(), "mul: x length");
        self.for_row_chunks(y, |o, yc| {
            self.each_row(o..o + yc.len(), x, |i, t| yc[i - o] = t);
        });
    }

    /// The residual `r = b − A x`.
    pub fn residual(&self, b: &[f64], x: &[f64], r: &mut [f64]) {
        assert!(
            b.len() == self.n() && x.len() == self.n(),
            "residual: lengths"
        );
        self.for_row_chunks(r, |o, rc| {
            self.each_row(o..o + rc.len(), x, |i, t| rc[i - o] = b[i] - t);
        });
    }

    /// One damped-Jacobi sweep on `A x = b` into `out`: `out = x + ω D⁻¹ (b − A x)`, with
    /// `inv_diag = D⁻¹`.
    pub fn jacobi_sweep(
        &self,
        inv_diag: &[f64],
        omega: f64,
        b: &[f64],
        x: &[f64],
        out: &mut [f64],
    ) {
        let n = self.n();
        assert!(
            inv_diag.len() == n && b.len() == n && x.len() == n,
            "jacobi_sweep: lengths"
        );
        self.for_row_chunks(out, |o, oc| {
            self.each_row(o..o + oc.len(), x, |i, t| {
                oc[i - o] = x[i] + omega * inv_diag[i] * (b[i] - t);
            });
        });
    }

    /// The diagonal entries (0 where a row has none).
    pub fn diagonal(&self, out: &mut Vec<f64>) {
        out.resize(self.n(), 0.0);
        out.par_iter_mut().enumerate().for_each(|(i, d)| {
            let (c, v) = self.row(i);
            *d = c
                .iter()
                .zip(v)
                .find(|(&j, _)| j as usize == i)
                .map_or(0.0, |(_, &a)| a.into());
        });
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// `(max |a − b|, max |a|)`: how far a solution `b` is from the reference `a`, and the
    /// reference's scale.
    pub fn max_difference(a: &[f64], b: &[f64]) -> (f64, f64) {
        let err = a
            .iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        (err, a.iter().map(|v| v.abs()).fold(0.0, f64::max))
    }

    /// A random sparse symmetric diagonally dominant matrix (SPD) as dense rows, its entries
    /// exact in `f32` (so that dense oracles see either stored matrix).
    pub fn random_spd(n: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut rnd = crate::test_rng::uniform(seed);
        let mut a = vec![vec![0.0; n]; n];
        for i in 0..n {
            for j in 0..i {
                if rnd() < 0.1 {
                    let v = -(rnd() as f32 as f64);
                    a[i][j] = v;
                    a[j][i] = v;
                }
            }
        }
        for i in 0..n {
            let off: f64 = a[i].iter().map(|v| v.abs()).sum();
            a[i][i] = (off + 0.05 + rnd()) as f32 as f64;
        }
        a
    }

    #[test]
    fn csr_product_matches_dense() {
        let a = random_spd(300, 7);
        let m = CsrMatrix::<f64>::from_dense(&a);
        let x: Vec<f64> = (0..300).map(|i| (i as f64).sin()).collect();
        let mut y = vec![0.0; 300];
        m.mul(&x, &mut y);
        for i in 0..300 {
            let want: f64 = (0..300).map(|j| a[i][j] * x[j]).sum();
            assert!((y[i] - want).abs() < 1e-12 * want.abs().max(1.0));
        }
        let mut d = Vec::new();
        m.diagonal(&mut d);
        assert!((0..300).all(|i| d[i] == a[i][i]));
    }

    /// The same matrix with its rows padded by [`pad_row`]: the product still matches the dense
    /// one, and every row is whole chunks.
    #[test]
    fn padded_rows_give_the_same_product() {
        let a = random_spd(300, 11);
        let m = CsrMatrix::<f64>::from_dense(&a);
        let mut p = CsrMatrix::<f64> {
            row_ptr: vec![0],
            ..Default::default()
        };
        for i in 0..m.n() {
            let (c, v) = m.row(i);
            let first = p.col.len();
            p.col.extend_from_slice(c);
            p.val.extend_from_slice(v);
            p.col.resize(first + padded_len(c.len()), 0);
            p.val.resize(first + padded_len(c.len()), 0.0);
            pad_row(&mut p.col[first..], &mut p.val[first..], c.len());
            p.row_ptr.push(p.col.len());
        }
        assert!(p.nnz() > m.nnz());
        let x: Vec<f64> = (0..300).map(|i| (i as f64 * 0.7).cos()).collect();
        let mut y = vec![0.0; 300];
        p.mul(&x, &mut y);
        for i in 0..300 {
            assert_eq!(p.row(i).0.len() % ROW_MULTIPLE, 0);
            let want: f64 = (0..300).map(|j| a[i][j] * x[j]).sum();
            assert!((y[i] - want).abs() < 1e-12 * want.abs().max(1.0));
        }
    }
}
