//! Compressed sparse rows.

use crate::parallel::CHUNK;
use rayon::prelude::*;

/// Storage type of the matrix values; products and sums are carried out in `f64`. `f32` would
/// halve the bytes of a value (a product moves 8 instead of 12 bytes per entry, the bulk of the
/// PCG's memory traffic), and the validation figures barely move with it, but it raises the
/// round-off that the flow's chaos amplifies from 1e-16 to 6e-8: the seed's mirror-image cases
/// 2 and 4 (l0 = 20 mm) then differ by 4.9/18.9/7.1 % of the peak at B1/B2/B3 within 1.5 periods,
/// against 0.13/0.15/0.00 % in `f64`, failing the mirror-symmetry validation. Kept `f64` until
/// a mirror-exact summation or a lower-noise scheme makes `f32` safe.
pub type Value = f64;

/// A square sparse matrix in compressed rows: row `i` holds `col[row_ptr[i]..row_ptr[i+1]]`.
#[derive(Debug, Clone, Default)]
pub struct CsrMatrix {
    pub row_ptr: Vec<usize>,
    pub col: Vec<u32>,
    pub val: Vec<Value>,
}

impl CsrMatrix {
    /// Number of rows.
    pub fn n(&self) -> usize {
        self.row_ptr.len().saturating_sub(1)
    }

    pub fn nnz(&self) -> usize {
        self.col.len()
    }

    /// Bytes of one stored value.
    pub fn value_bytes(&self) -> usize {
        std::mem::size_of_val(&self.val.first().copied().unwrap_or_default())
    }

    /// The entries of row `i`.
    #[inline(always)]
    pub fn row(&self, i: usize) -> (&[u32], &[Value]) {
        let r = self.row_ptr[i]..self.row_ptr[i + 1];
        (&self.col[r.clone()], &self.val[r])
    }

    /// `Σ_j a_ij x_j` of row `i` in f64: four partial sums over the entries `k mod 4` (so that
    /// the additions of a row overlap instead of waiting on each other), combined as
    /// `(s0 + s1) + (s2 + s3)`, then the remainder. A fixed order: deterministic.
    #[inline(always)]
    fn row_dot(&self, i: usize, x: &[f64]) -> f64 {
        let (c, v) = self.row(i);
        let mut s = [0.0f64; 4];
        let mut cc = c.chunks_exact(4);
        let mut vc = v.chunks_exact(4);
        for (c4, v4) in (&mut cc).zip(&mut vc) {
            for k in 0..4 {
                s[k] += f64::from(v4[k]) * x[c4[k] as usize];
            }
        }
        let mut t = (s[0] + s[1]) + (s[2] + s[3]);
        for (&j, &a) in cc.remainder().iter().zip(vc.remainder()) {
            t += f64::from(a) * x[j as usize];
        }
        t
    }

    /// Calls `f(first_row, y_chunk)` for [`CHUNK`]-row pieces of `y` in parallel.
    #[inline(always)]
    fn for_row_chunks(&self, y: &mut [f64], f: impl Fn(usize, &mut [f64]) + Sync + Send) {
        assert_eq!(y.len(), self.n(), "length of the output");
        y.par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, yc)| f(c * CHUNK, yc));
    }

    /// `y = A x`, parallel over rows (each row a gather: deterministic).
    pub fn mul(&self, x: &[f64], y: &mut [f64]) {
        assert_eq!(x.len(), self.n(), "mul: x length");
        self.for_row_chunks(y, |o, yc| {
            for (k, yi) in yc.iter_mut().enumerate() {
                *yi = self.row_dot(o + k, x);
            }
        });
    }

    /// `y = A x` and returns `xᵀ y`, the sum taken over [`CHUNK`]-row pieces combined in order
    /// (bitwise what [`crate::parallel::dot`] gives for the same vectors).
    pub fn mul_dot(&self, x: &[f64], y: &mut [f64], partials: &mut Vec<f64>) -> f64 {
        assert_eq!(x.len(), self.n(), "mul_dot: x length");
        assert_eq!(y.len(), self.n(), "mul_dot: y length");
        y.par_chunks_mut(CHUNK)
            .enumerate()
            .map(|(c, yc)| {
                let o = c * CHUNK;
                let mut s = 0.0;
                for (k, yi) in yc.iter_mut().enumerate() {
                    *yi = self.row_dot(o + k, x);
                    s += x[o + k] * *yi;
                }
                s
            })
            .collect_into_vec(partials);
        partials.iter().sum()
    }

    /// The residual `r = b − A x`.
    pub fn residual(&self, b: &[f64], x: &[f64], r: &mut [f64]) {
        assert!(
            b.len() == self.n() && x.len() == self.n(),
            "residual: lengths"
        );
        self.for_row_chunks(r, |o, rc| {
            for (k, ri) in rc.iter_mut().enumerate() {
                *ri = b[o + k] - self.row_dot(o + k, x);
            }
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
            for (k, yi) in oc.iter_mut().enumerate() {
                let i = o + k;
                *yi = x[i] + omega * inv_diag[i] * (b[i] - self.row_dot(i, x));
            }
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
                .map_or(0.0, |(_, &a)| f64::from(a));
        });
    }

    /// Builds a matrix from dense rows (tests and small coarse problems).
    pub fn from_dense(a: &[Vec<f64>]) -> Self {
        let mut m = CsrMatrix {
            row_ptr: vec![0],
            ..Default::default()
        };
        for row in a {
            for (j, &v) in row.iter().enumerate() {
                if v != 0.0 {
                    m.col.push(j as u32);
                    m.val.push(v as Value);
                }
            }
            m.row_ptr.push(m.col.len());
        }
        m
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A random sparse symmetric diagonally dominant matrix (SPD) as dense rows, its entries
    /// exact in [`Value`] (so that dense oracles see the stored matrix).
    pub fn random_spd(n: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut s = seed;
        let mut rnd = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut a = vec![vec![0.0; n]; n];
        for i in 0..n {
            for j in 0..i {
                if rnd() < 0.1 {
                    let v = -(rnd() as Value as f64);
                    a[i][j] = v;
                    a[j][i] = v;
                }
            }
        }
        for i in 0..n {
            let off: f64 = a[i].iter().map(|v| v.abs()).sum();
            a[i][i] = (off + 0.05 + rnd()) as Value as f64;
        }
        a
    }

    #[test]
    fn csr_product_matches_dense() {
        let a = random_spd(300, 7);
        let m = CsrMatrix::from_dense(&a);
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
}
