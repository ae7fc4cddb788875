//! Dense Cholesky factorisation for the coarsest multigrid level.

/// Lower-triangular Cholesky factor `L` (row-major, `n × n`) of a symmetric positive definite
/// matrix, so that `A = L Lᵀ`.
#[derive(Debug, Clone, Default)]
pub struct Cholesky {
    n: usize,
    l: Vec<f64>,
}

impl Cholesky {
    /// Factorises `a` (row-major, `n × n`). Returns `None` when `a` is not positive definite.
    pub fn factor(&mut self, a: &[f64], n: usize) -> Option<()> {
        assert_eq!(a.len(), n * n, "cholesky: matrix size");
        self.n = n;
        self.l.clear();
        self.l.resize(n * n, 0.0);
        let l = &mut self.l;
        for j in 0..n {
            let mut d = a[j * n + j];
            for k in 0..j {
                d -= l[j * n + k] * l[j * n + k];
            }
            if !(d > 0.0) {
                return None;
            }
            let d = d.sqrt();
            l[j * n + j] = d;
            for i in j + 1..n {
                let mut s = a[i * n + j];
                for k in 0..j {
                    s -= l[i * n + k] * l[j * n + k];
                }
                l[i * n + j] = s / d;
            }
        }
        Some(())
    }

    /// Solves `A x = b` in place.
    pub fn solve(&self, x: &mut [f64]) {
        let (n, l) = (self.n, &self.l);
        for i in 0..n {
            let mut s = x[i];
            for k in 0..i {
                s -= l[i * n + k] * x[k];
            }
            x[i] = s / l[i * n + i];
        }
        for i in (0..n).rev() {
            let mut s = x[i];
            for k in i + 1..n {
                s -= l[k * n + i] * x[k];
            }
            x[i] = s / l[i * n + i];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves() {
        let a = crate::linalg::csr::tests::random_spd(40, 3);
        let flat: Vec<f64> = a.iter().flatten().copied().collect();
        let mut c = Cholesky::default();
        c.factor(&flat, 40).unwrap();
        let b: Vec<f64> = (0..40).map(|i| i as f64 - 7.0).collect();
        let mut x = b.clone();
        c.solve(&mut x);
        for i in 0..40 {
            let ax: f64 = (0..40).map(|j| a[i][j] * x[j]).sum();
            assert!((ax - b[i]).abs() < 1e-10);
        }
        let not_pd = vec![1.0, 2.0, 2.0, 1.0];
        assert!(c.factor(&not_pd, 2).is_none());
    }
}
