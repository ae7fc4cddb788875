//! The MPS weight function.

/// Non-singular kernel of Zhang & Wan, seed eq. (2): `W(r) = re/(0.85 r + 0.15 re) − 1` for
/// `0 ≤ r < re`, else 0. `r` and `re` in the same unit. `W(0) = 1/0.15 − 1`, `W(re) = 0`.
#[inline(always)]
pub fn weight(r: f64, re: f64) -> f64 {
    if r < re {
        re / (0.85 * r + 0.15 * re) - 1.0
    } else {
        0.0
    }
}

/// The kernel's derivative `dW/dr = −0.85 re/(0.85 r + 0.15 re)²` for `0 ≤ r < re`, else 0.
#[inline(always)]
pub fn weight_derivative(r: f64, re: f64) -> f64 {
    if r < re {
        let s = 0.85 * r + 0.15 * re;
        -0.85 * re / (s * s)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_values_by_hand() {
        assert!((weight(0.0, 2.1) - (1.0 / 0.15 - 1.0)).abs() < 1e-14);
        // r = l0 = 1, re = 2.1: 2.1 / (0.85 + 0.315) - 1
        assert!((weight(1.0, 2.1) - (2.1 / 1.165 - 1.0)).abs() < 1e-14);
        assert_eq!(weight(2.1, 2.1), 0.0);
        assert_eq!(weight(3.0, 2.1), 0.0);
        assert!(weight(2.1 - 1e-12, 2.1) >= 0.0);
    }

    /// The derivative against central differences of the weight.
    #[test]
    fn derivative_is_the_weights_slope() {
        for r in [0.1, 0.5, 1.0, 1.7, 2.0] {
            let h = 1e-6;
            let fd = (weight(r + h, 2.1) - weight(r - h, 2.1)) / (2.0 * h);
            assert!((weight_derivative(r, 2.1) - fd).abs() < 1e-7, "r = {r}");
        }
        assert_eq!(weight_derivative(2.1, 2.1), 0.0);
    }
}
