//! The pressure matrix's rows over a neighbour row in the lanes of [`crate::lanes`]: the weights,
//! the neighbours' row numbers and the tests of four pairs at once, the diagonal and its lumped
//! part summed in lanes, and each four's entries stored in row order. A scalar loop here and an
//! AVX2 twin in `pressure_rows_simd.rs`, bitwise equal; [`crate::pressure`] runs the AVX2 one
//! where the CPU has it and assembles the matrix from these rows.

use crate::kernel::weight;
use crate::lanes::{combine, fold_lanes, offset, Rows};
use crate::linalg::symmetric::Stored;
use crate::particles::Kind;

/// The coefficients of one row of the pressure matrix: Laplacian radius `re` and factor `c`
/// (an entry is `−c W(r_ij)`), and the squared radius of the entries the preconditioner keeps.
#[derive(Debug, Clone, Copy)]
pub struct RowCoefficients {
    pub re: f64,
    pub c: f64,
    pub kept2: f64,
}

/// Where [`pressure_row_scalar`] writes: the preconditioner's row after its diagonal (`f32`, the kept
/// entries) and the upper triangle's row (`f64`), each at least as long as its entries.
pub struct RowSlots<'a> {
    pub kept_cols: &'a mut [u32],
    pub kept_vals: &'a mut [Stored],
    pub upper_cols: &'a mut [u32],
    pub upper_vals: &'a mut [f64],
}

/// What [`pressure_row_scalar`] found: the diagonal `Σ c W` over the neighbours that carry a pressure,
/// the part of it lumped (couplings to unknowns beyond the kept radius), the entries written
/// into each slot array, the row's off-diagonal entries, and whether a neighbour is on the
/// free surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowSums {
    pub diag: f64,
    pub lumped: f64,
    pub kept: usize,
    pub upper: usize,
    pub entries: usize,
    pub grounded: bool,
}

/// One neighbour of [`pressure_row_scalar`]: returns `(w, lumped w)`, both 0 where it adds nothing.
#[inline(always)]
pub(crate) fn row_entry<const D: usize>(
    p: &Rows<D>,
    (i, r, j): (usize, usize, usize),
    k: RowCoefficients,
    (kind, row_of): (&[Kind], &[u32]),
    out: &mut RowSlots,
    s: &mut RowSums,
) -> (f64, f64) {
    let (_, r2, dist) = offset(&p.positions[j], &p.positions[i]);
    if !(r2 < k.re * k.re && kind[j].has_pressure()) {
        return (0.0, 0.0);
    }
    let w = k.c * weight(dist, k.re);
    let rj = row_of[j];
    if rj == u32::MAX {
        s.grounded = true;
        return (w, 0.0);
    }
    s.entries += 1;
    let mut lumped = 0.0;
    if r2 < k.kept2 {
        (out.kept_cols[s.kept], out.kept_vals[s.kept]) = (rj, -w as Stored);
        s.kept += 1;
    } else {
        lumped = w;
    }
    if rj as usize > r {
        (out.upper_cols[s.upper], out.upper_vals[s.upper]) = (rj, -w);
        s.upper += 1;
    }
    (w, lumped)
}

/// Row `r` (particle `i`) of the pressure matrix: for each neighbour `j` closer than `re` that
/// carries a pressure (`kind`), `w = c W(r_ij)` adds to the diagonal; if `j` is an unknown
/// (`row_of[j] ≠ u32::MAX`) the entry `(row_of[j], −w)` goes to the preconditioner's row when
/// `r_ij² < kept2` (else `w` is lumped) and to the upper triangle when `row_of[j] > r`, each in
/// row order. The diagonal and the lumped part are summed in four lanes.
pub fn pressure_row_scalar<const D: usize>(
    p: Rows<D>,
    (i, r): (usize, usize),
    k: RowCoefficients,
    fields: (&[Kind], &[u32]),
    mut out: RowSlots,
) -> RowSums {
    let mut s = RowSums {
        diag: 0.0,
        lumped: 0.0,
        kept: 0,
        upper: 0,
        entries: 0,
        grounded: false,
    };
    let step = |acc: &mut (f64, f64), j: usize| {
        let (w, lumped) = row_entry(&p, (i, r, j), k, fields, &mut out, &mut s);
        acc.0 += w;
        acc.1 += lumped;
    };
    let join = |l: [(f64, f64); 4]| (combine(l.map(|a| a.0)), combine(l.map(|a| a.1)));
    let (diag, lumped) = fold_lanes(p.neighbors.of(i), (0.0, 0.0), step, join);
    RowSums { diag, lumped, ..s }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[cfg(target_arch = "x86_64")]
    use crate::pressure_rows_simd;
    use crate::test_block::block;

    /// The pressure matrix's rows in lanes against the plain ones (entries exact, in row order;
    /// the sums to rounding), and the AVX2 lanes against the scalar ones, bit for bit; with
    /// neighbours that carry no pressure and unknowns on the free surface among them.
    fn pressure_rows_match<const D: usize>(m: i64) {
        let (pos, nl, _, _) = block::<D>(m);
        let rows = Rows {
            positions: &pos,
            neighbors: &nl,
        };
        let kind: Vec<Kind> = (0..pos.len())
            .map(|j| if j % 5 == 0 { Kind::Dummy } else { Kind::Fluid })
            .collect();
        let mut row_of = vec![u32::MAX; pos.len()];
        let mut n = 0;
        for j in 0..pos.len() {
            if kind[j].has_pressure() && j % 7 != 3 {
                row_of[j] = n;
                n += 1;
            }
        }
        let k = RowCoefficients {
            re: 2.1,
            c: 0.37,
            kept2: 1.5 * 1.5,
        };
        let run = |i: usize, avx: bool| {
            let (mut kc, mut kv) = (vec![0u32; 64], vec![0.0 as Stored; 64]);
            let (mut uc, mut uv) = (vec![0u32; 64], vec![0.0f64; 64]);
            let slots = RowSlots {
                kept_cols: &mut kc,
                kept_vals: &mut kv,
                upper_cols: &mut uc,
                upper_vals: &mut uv,
            };
            let r = row_of[i] as usize;
            let s = if avx {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: called only where the CPU has AVX2.
                unsafe {
                    pressure_rows_simd::pressure_row(rows, (i, r), k, (&kind, &row_of), slots)
                }
                #[cfg(not(target_arch = "x86_64"))]
                unreachable!()
            } else {
                pressure_row_scalar(rows, (i, r), k, (&kind, &row_of), slots)
            };
            kc.truncate(s.kept);
            kv.truncate(s.kept);
            uc.truncate(s.upper);
            uv.truncate(s.upper);
            (s, kc, kv, uc, uv)
        };
        let avx2 = cfg!(target_arch = "x86_64") && std::is_x86_feature_detected!("avx2");
        let (mut lumped_rows, mut grounded_rows) = (0, 0);
        for i in (0..pos.len()).filter(|&i| row_of[i] != u32::MAX) {
            let r = row_of[i] as usize;
            let (s, kc, kv, uc, uv) = run(i, false);
            // The plain row.
            let (mut diag, mut lumped, mut grounded) = (0.0, 0.0, false);
            let (mut want_kc, mut want_uc, mut entries) = (Vec::new(), Vec::new(), 0);
            for &j in nl.of(i) {
                let j = j as usize;
                let d = pos[j] - pos[i];
                if d.norm_squared() < k.re * k.re && kind[j].has_pressure() {
                    let w = k.c * weight(d.norm(), k.re);
                    diag += w;
                    if row_of[j] == u32::MAX {
                        grounded = true;
                        continue;
                    }
                    entries += 1;
                    if d.norm_squared() < k.kept2 {
                        want_kc.push((row_of[j], -w as Stored));
                    } else {
                        lumped += w;
                    }
                    if row_of[j] as usize > r {
                        want_uc.push((row_of[j], -w));
                    }
                }
            }
            assert!((s.diag - diag).abs() <= 1e-14 * diag, "diagonal at {i}");
            assert!((s.lumped - lumped).abs() <= 1e-14 * diag, "lumped at {i}");
            assert_eq!((s.entries, s.grounded), (entries, grounded), "row {r}");
            let got_kc: Vec<_> = kc.iter().copied().zip(kv.iter().copied()).collect();
            let got_uc: Vec<_> = uc.iter().copied().zip(uv.iter().copied()).collect();
            assert_eq!(got_kc, want_kc, "kept entries of row {r}");
            assert_eq!(got_uc, want_uc, "upper entries of row {r}");
            lumped_rows += usize::from(lumped > 0.0);
            grounded_rows += usize::from(grounded);
            if avx2 {
                let v = run(i, true);
                assert_eq!(
                    v.0.diag.to_bits(),
                    s.diag.to_bits(),
                    "diagonal lanes, row {r}"
                );
                assert_eq!(
                    v.0.lumped.to_bits(),
                    s.lumped.to_bits(),
                    "lumped lanes, row {r}"
                );
                assert_eq!(v.0, s, "row {r}");
                assert_eq!((&v.1, &v.3, &v.4), (&kc, &uc, &uv), "entries of row {r}");
                assert!(v.2.iter().zip(&kv).all(|(a, b)| a.to_bits() == b.to_bits()));
            }
        }
        assert!(
            lumped_rows > 10 && grounded_rows > 10,
            "{lumped_rows} {grounded_rows}"
        );
    }

    #[test]
    fn pressure_rows_in_lanes_2d() {
        pressure_rows_match::<2>(8);
    }

    #[test]
    fn pressure_rows_in_lanes_3d() {
        pressure_rows_match::<3>(4);
    }
}
