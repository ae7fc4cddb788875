//! The MPS operators' sums over a neighbour row in the lanes of [`crate::lanes`]: the gradient's,
//! the viscous Laplacian's, and the number density with the velocity divergence and the counts
//! of the pressure rows' entries in one pass. Each is a scalar loop here and an AVX2 twin in
//! `operator_sums_simd.rs`, bitwise equal; [`crate::operators`] runs the AVX2 one where the CPU
//! has it and scales the sums into the operators.

use crate::kernel::weight;
use crate::lanes::{combine, fold_lanes, lane_min, offset, Rows};
use crate::Vector;

/// The gradient's sums at particle `i`: `(Σ p_j f_ij, Σ f_ij, min(p_i, min_j p_j))` with
/// `f_ij = (r_j − r_i) W(r_ij) / r_ij²` over the neighbours closer than `re` (kernel radius
/// `re`).
pub fn gradient_scalar<const D: usize>(
    p: Rows<D>,
    i: usize,
    re: f64,
    field: &[f64],
) -> (Vector<D>, Vector<D>, f64) {
    let (xi, re2) = (p.positions[i], re * re);
    let init = (Vector::<D>::zeros(), Vector::<D>::zeros(), field[i]);
    let step = |s: &mut (Vector<D>, Vector<D>, f64), j: usize| {
        let (d, r2, r) = offset(&p.positions[j], &xi);
        if r2 < re2 {
            let fij = d * (weight(r, re) / (r * r));
            s.0 += fij * field[j];
            s.1 += fij;
            s.2 = lane_min(s.2, field[j]);
        }
    };
    let join = |l: [(Vector<D>, Vector<D>, f64); 4]| {
        (
            Vector::<D>::from_fn(|a, _| combine(l.map(|s| s.0[a]))),
            Vector::<D>::from_fn(|a, _| combine(l.map(|s| s.1[a]))),
            lane_min(lane_min(l[0].2, l[1].2), lane_min(l[2].2, l[3].2)),
        )
    };
    fold_lanes(p.neighbors.of(i), init, step, join)
}

/// The viscous Laplacian's sum at particle `i`: `Σ (u_j − u_i) W(r_ij)` over the neighbours
/// closer than `re`.
pub fn laplacian_scalar<const D: usize>(
    p: Rows<D>,
    i: usize,
    re: f64,
    field: &[Vector<D>],
) -> Vector<D> {
    let (xi, re2, fi) = (p.positions[i], re * re, field[i]);
    let step = |s: &mut Vector<D>, j: usize| {
        let (_, r2, r) = offset(&p.positions[j], &xi);
        if r2 < re2 {
            *s += (field[j] - fi) * weight(r, re);
        }
    };
    let join = |l: [Vector<D>; 4]| Vector::<D>::from_fn(|a, _| combine(l.map(|s| s[a])));
    fold_lanes(p.neighbors.of(i), Vector::<D>::zeros(), step, join)
}

/// The radii of [`density_divergence_scalar`], m: number density `re` (also the kernel radius of
/// both sums), divergence `re_div`, and the two counts `re_count`, `re_kept`.
#[derive(Debug, Clone, Copy)]
pub struct DensityRadii {
    pub re: f64,
    pub re_div: f64,
    pub re_count: f64,
    pub re_kept: f64,
}

/// The two terms of [`density_divergence_scalar`] of one pair, `+0` outside their radii, and its
/// squared distance.
#[inline(always)]
pub(crate) fn density_terms<const D: usize>(
    xj: &Vector<D>,
    xi: &Vector<D>,
    dv: Vector<D>,
    k: DensityRadii,
) -> (f64, f64, f64) {
    let (d, r2, r) = offset(xj, xi);
    let w = weight(r, k.re);
    let wd = if k.re_div == k.re {
        w
    } else {
        weight(r, k.re_div)
    };
    let n = if r2 < k.re * k.re { w } else { 0.0 };
    let div = if r2 < k.re_div * k.re_div {
        dv.dot(&d) / (r * r) * wd
    } else {
        0.0
    };
    (n, div, r2)
}

/// The counts of one pair into `c`.
#[inline(always)]
pub(crate) fn count(c: &mut [u32; 3], r2: f64, j: usize, i: usize, k: DensityRadii, counted: bool) {
    let n = (r2 < k.re_count * k.re_count && counted) as u32;
    c[0] += n;
    c[1] += n * (j > i) as u32;
    c[2] += n * (r2 < k.re_kept * k.re_kept) as u32;
}

/// The number density `Σ W(r_ij)` (within `re`) and the divergence sum
/// `Σ (u_j − u_i)·(r_j − r_i) / r_ij² W_div(r_ij)` (within `re_div`, its kernel at radius
/// `re_div`) at particle `i`, and the counts of the neighbours `j` with `counted(j)` within
/// `re_count`: all, those after `i`, those within `re_kept`.
pub fn density_divergence_scalar<const D: usize>(
    p: Rows<D>,
    i: usize,
    k: DensityRadii,
    velocity: &[Vector<D>],
    counted: impl Fn(usize) -> bool,
) -> (f64, f64, [u32; 3]) {
    let (xi, ui) = (p.positions[i], velocity[i]);
    let mut c = [0u32; 3];
    let step = |s: &mut (f64, f64), j: usize| {
        let (n, div, r2) = density_terms(&p.positions[j], &xi, velocity[j] - ui, k);
        count(&mut c, r2, j, i, k, counted(j));
        s.0 += n;
        s.1 += div;
    };
    let join = |l: [(f64, f64); 4]| (combine(l.map(|s| s.0)), combine(l.map(|s| s.1)));
    let (n, div) = fold_lanes(p.neighbors.of(i), (0.0, 0.0), step, join);
    (n, div, c)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[cfg(target_arch = "x86_64")]
    use crate::operator_sums_simd;
    use crate::test_block::block;

    fn same<const D: usize>(a: &Vector<D>, b: &Vector<D>) -> bool {
        a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    /// The four-lane sums against the plain ones in row order, to rounding; the AVX2 lanes
    /// against the scalar ones, bit for bit; the counts against brute force.
    fn lanes_match<const D: usize>(m: i64) {
        let (pos, nl, p, u) = block::<D>(m);
        let rows = Rows {
            positions: &pos,
            neighbors: &nl,
        };
        let counted = |j: usize| !j.is_multiple_of(5);
        let (re, re_div) = (2.1, 1.9);
        let mut lengths = [0usize; 4];
        for i in 0..pos.len() {
            let row = nl.of(i);
            lengths[row.len() % 4] += 1;
            // The plain sums.
            let (mut pf, mut f, mut mn) = (Vector::<D>::zeros(), Vector::<D>::zeros(), p[i]);
            let (mut lap, mut n, mut div) = (Vector::<D>::zeros(), 0.0, 0.0);
            let mut c = [0u32; 3];
            for &j in row {
                let j = j as usize;
                let d = pos[j] - pos[i];
                let r = d.norm();
                if r < re {
                    let fij = d * (weight(r, re) / (r * r));
                    pf += fij * p[j];
                    f += fij;
                    mn = mn.min(p[j]);
                    lap += (u[j] - u[i]) * weight(r, re);
                    n += weight(r, re);
                }
                if r < re_div {
                    div += (u[j] - u[i]).dot(&d) / (r * r) * weight(r, re_div);
                }
                if r < 2.0 && counted(j) {
                    c[0] += 1;
                    c[1] += u32::from(j > i);
                    c[2] += u32::from(r < 1.5);
                }
            }
            let k = DensityRadii {
                re,
                re_div,
                re_count: 2.0,
                re_kept: 1.5,
            };
            let g = gradient_scalar(rows, i, re, &p);
            let l = laplacian_scalar(rows, i, re, &u);
            let dd = density_divergence_scalar(rows, i, k, &u, counted);
            let near = |a: f64, b: f64, scale: f64| (a - b).abs() <= 1e-13 * scale;
            let scale = pf.norm().max(1e3 * f.norm());
            assert!((g.0 - pf).norm() <= 1e-13 * scale, "gradient at {i}");
            assert!(
                (g.1 - f).norm() <= 1e-13 * f.norm().max(1.0),
                "gradient at {i}"
            );
            assert_eq!(g.2, mn, "least pressure at {i}");
            assert!(
                (l - lap).norm() <= 1e-13 * (1.0 + lap.norm()),
                "Laplacian at {i}"
            );
            assert!(
                near(dd.0, n, n) && near(dd.1, div, 1.0 + div.abs()),
                "density at {i}"
            );
            assert_eq!(dd.2, c, "counts at {i}");
            #[cfg(target_arch = "x86_64")]
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2 (checked).
                let (gv, lv, dv) = unsafe {
                    (
                        operator_sums_simd::gradient(rows, i, re, &p),
                        operator_sums_simd::laplacian(rows, i, re, &u),
                        operator_sums_simd::density_divergence(rows, i, k, &u, counted),
                    )
                };
                assert!(
                    same(&gv.0, &g.0) && same(&gv.1, &g.1),
                    "gradient lanes at {i}"
                );
                assert_eq!(gv.2.to_bits(), g.2.to_bits(), "least pressure lanes at {i}");
                assert!(same(&lv, &l), "Laplacian lanes at {i}");
                assert_eq!(dv.0.to_bits(), dd.0.to_bits(), "density lanes at {i}");
                assert_eq!(dv.1.to_bits(), dd.1.to_bits(), "divergence lanes at {i}");
                assert_eq!(dv.2, dd.2, "count lanes at {i}");
            }
        }
        assert!(
            lengths.iter().all(|&n| n > 10),
            "row lengths mod 4: {lengths:?}"
        );
    }

    #[test]
    fn lane_sums_are_the_row_sums_2d() {
        lanes_match::<2>(8);
    }

    #[test]
    fn lane_sums_are_the_row_sums_3d() {
        lanes_match::<3>(4);
    }
}
