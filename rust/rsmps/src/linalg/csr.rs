//! Compressed sparse rows.

use rayon::prelude::*;

/// A square sparse matrix in compressed rows: row `i` holds `col[row_ptr[i]..row_ptr[i+1]]`.
#[derive(Debug, Clone, Default)]
pub struct CsrMatrix {
    pub row_ptr: Vec<usize>,
    pub col: Vec<u32>,
    pub val: Vec<f64>,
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
    pub fn row(&self, i: usize) -> (&[u32], &[f64]) {
        let r = self.row_ptr[i]..self.row_ptr[i + 1];
        (&self.col[r.clone()], &self.val[r])
    }

    /// `y = A x`, parallel over rows (each row a gather: deterministic).
    pub fn mul(&self, x: &[f64], y: &mut [f64]) {
        assert_eq!(x.len(), self.n(), "mul: x length");
        assert_eq!(y.len(), self.n(), "mul: y length");
        y.par_iter_mut()
            .enumerate()
            .with_min_len(256)
            .for_each(|(i, yi)| {
                let (c, v) = self.row(i);
                let mut s = 0.0;
                for (&j, &a) in c.iter().zip(v) {
                    s += a * x[j as usize];
                }
                *yi = s;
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
                .map_or(0.0, |(_, &a)| a);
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
                    m.val.push(v);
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

    /// A random sparse symmetric diagonally dominant matrix (SPD) as dense rows.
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
                    let v = -rnd();
                    a[i][j] = v;
                    a[j][i] = v;
                }
            }
        }
        for i in 0..n {
            let off: f64 = a[i].iter().map(|v| v.abs()).sum();
            a[i][i] = off + 0.05 + rnd();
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
