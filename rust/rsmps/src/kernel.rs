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
}
