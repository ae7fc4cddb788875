//! The MPS particle operators: number density, gradient, Laplacian, divergence.
//!
//! Each operator is a gather: a parallel loop over particles `i` that writes only slot `i`.
//! The operators sum over every neighbour, dummies included: walls and dummies are at rest in the
//! tank frame, and a dummy carries the pressure of its wall particle (see `Simulation`), so that
//! a fluid particle next to a wall sees a full, symmetric neighbourhood. Leaving the dummies out
//! would leave the `p_i Σ (r_j − r_i) W / r²` part of the gradient unbalanced and push the fluid
//! into the walls (the 2D dam break blows up at its corner without them).

use crate::config::{GradientModel, SourceModel};
use crate::kernel::{weight, weight_derivative};
use crate::lanes::{dispatch, Rows};
use crate::neighbors::NeighborList;
use crate::operator_sums::{self, DensityRadii};
#[cfg(target_arch = "x86_64")]
use crate::operator_sums_simd;
use crate::particles::Kind;
use crate::Vector;
use rayon::prelude::*;

/// What a pair loop reads: the particles' positions and kinds and their neighbour lists (a view
/// of the particle store, `particles::Particles`, beside the workspace's lists).
#[derive(Clone, Copy)]
pub struct Pairs<'a, const D: usize> {
    pub positions: &'a [Vector<D>],
    pub kind: &'a [Kind],
    pub neighbors: &'a NeighborList,
}

impl<const D: usize> Pairs<'_, D> {
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The positions and neighbour rows, for the four-lane pair sums.
    pub fn rows(&self) -> Rows<'_, D> {
        Rows {
            positions: self.positions,
            neighbors: self.neighbors,
        }
    }

    /// Calls `f(j, r_ij_vector, r_ij)` for each neighbour `j` of `i` with `r < re` whose
    /// kind passes `keep`. `r_ij_vector = r_j − r_i`.
    #[inline(always)]
    pub fn for_each_within(
        &self,
        i: usize,
        re: f64,
        keep: impl Fn(Kind) -> bool,
        mut f: impl FnMut(usize, Vector<D>, f64),
    ) {
        let xi = self.positions[i];
        let re2 = re * re;
        for &j in self.neighbors.of(i) {
            let j = j as usize;
            if !keep(self.kind[j]) {
                continue;
            }
            let d = self.positions[j] - xi;
            let r2 = d.norm_squared();
            if r2 < re2 {
                f(j, d, r2.sqrt());
            }
        }
    }
}

/// Every neighbour.
pub fn all(_: Kind) -> bool {
    true
}

/// Number density `n_i = Σ_{j≠i} W(r_ij)` over all neighbours, for every non-dummy particle
/// (dummies get 0). `re` in m.
pub fn number_density<const D: usize>(p: Pairs<D>, re: f64, out: &mut [f64]) {
    out.par_iter_mut().enumerate().for_each(|(i, n)| {
        let mut s = 0.0;
        if p.kind[i].has_pressure() {
            p.for_each_within(i, re, all, |_, _, r| s += weight(r, re));
        }
        *n = s;
    });
}

/// Number density (as [`number_density`], radius `radii.re`) and the velocity divergence (as
/// [`divergence`], radius `radii.re_div` with its `n0_div`) at every non-dummy particle, in one
/// pass over the neighbours: the step needs both at the same positions `r*`. Summed in four
/// lanes ([`crate::lanes`]), so equal to the two separate operators up to rounding. The same pass
/// counts into `with_pressure[i]` the neighbours within `radii.re_count` that carry a pressure
/// (fluid and wall; 0 at dummies), of them those after `i` in particle order, and those within
/// `radii.re_kept ≤ re_count`: the pressure equation's rows, assembled at the same positions,
/// have at most that many off-diagonal entries, that many right of the diagonal, and that many
/// in the preconditioner's rows.
pub fn number_density_and_divergence<const D: usize>(
    p: Pairs<D>,
    radii: DensityRadii,
    n0_div: f64,
    velocity: &[Vector<D>],
    density: &mut [f64],
    div: &mut [f64],
    with_pressure: &mut [[u32; 3]],
) {
    let c = D as f64 / n0_div;
    let rows = p.rows();
    density
        .par_iter_mut()
        .zip(div.par_iter_mut())
        .zip(with_pressure.par_iter_mut())
        .enumerate()
        .for_each(|(i, ((n, dv), np))| {
            let (sn, sd, counts) = if p.kind[i].has_pressure() {
                let carries = |j: usize| p.kind[j].has_pressure();
                density_divergence_sums(rows, i, radii, velocity, carries)
            } else {
                (0.0, 0.0, [0; 3])
            };
            *n = sn;
            *dv = sd * c;
            *np = counts;
        });
}

/// Laplacian of a vector field at fluid particles, seed eq. (4):
/// `⟨∇²φ⟩_i = (2D/(n0 λ)) Σ (φ_j − φ_i) W(r_ij)`; zero at wall and dummy rows.
pub fn laplacian_vector<const D: usize>(
    p: Pairs<D>,
    re: f64,
    n0: f64,
    lambda: f64,
    field: &[Vector<D>],
    out: &mut [Vector<D>],
) {
    let c = 2.0 * D as f64 / (n0 * lambda);
    out.par_iter_mut().enumerate().for_each(|(i, o)| {
        *o = if p.kind[i] == Kind::Fluid {
            laplacian_sum(p.rows(), i, re, field) * c
        } else {
            Vector::<D>::zeros()
        };
    });
}

/// Pressure gradient at fluid particles, `(D/n0) Σ (p_j ± p̂_i)/r² (r_j − r_i) W(r_ij)`, with
/// the reference pressure `p̂_i` of the chosen [`GradientModel`]; zero at wall and dummy rows.
/// [`GradientModel::Cmps`] is the sum model of the pressure's excess over its local minimum,
/// which `field` is then ([`excess_over_minimum`]); [`GradientModel::Corrected`] replaces
/// `D/n0` by each particle's correction matrix (`corrected_gradient`).
/// One pass over the neighbours: with `f_ij = (r_j − r_i) W / r²` the sum is
/// `Σ p_j f_ij − p̂_i Σ f_ij`, so the least pressure of the minimum model is found in the same
/// loop (equal to the two-pass form up to rounding).
pub fn gradient<const D: usize>(
    p: Pairs<D>,
    re: f64,
    n0: f64,
    model: GradientModel,
    field: &[f64],
    out: &mut [Vector<D>],
) {
    let c = D as f64 / n0;
    out.par_iter_mut().enumerate().for_each(|(i, o)| {
        if p.kind[i] != Kind::Fluid {
            *o = Vector::<D>::zeros();
            return;
        }
        if model == GradientModel::Corrected {
            *o = corrected_gradient(p, i, re, c, field);
            return;
        }
        let (pf, f, m) = gradient_sums(p.rows(), i, re, field);
        let reference = match model {
            GradientModel::Sum | GradientModel::Cmps => -field[i],
            GradientModel::Difference => field[i],
            GradientModel::Minimum => m,
            GradientModel::Corrected => unreachable!(),
        };
        *o = (pf - f * reference) * c;
    });
}

/// `C_i Σ (p_j − p_i) r_ij W / r²` with `C_i = (Σ W r_ij ⊗ r_ij / r²)⁻¹` (the
/// [`GradientModel::Corrected`] gradient at particle `i`); where that matrix is near singular
/// (an eigenvalue below about a twentieth of the full lattice's `n0/D`) the lattice's own
/// `C = (D/n0) I` (`scale`).
fn corrected_gradient<const D: usize>(
    p: Pairs<D>,
    i: usize,
    re: f64,
    scale: f64,
    field: &[f64],
) -> Vector<D> {
    let mut m = nalgebra::SMatrix::<f64, D, D>::zeros();
    let mut b = Vector::<D>::zeros();
    let fi = field[i];
    p.for_each_within(i, re, all, |j, d, r| {
        let w = weight(r, re) / (r * r);
        m += d * d.transpose() * w;
        b += d * ((field[j] - fi) * w);
    });
    match m.try_inverse() {
        Some(inv) if inv.norm() <= 20.0 * scale => inv * b,
        _ => b * scale,
    }
}

/// The velocity divergence of the number density's rate at fluid and wall particles (0 at
/// dummies): `−(1/n0) Dn/Dt` with `Dn/Dt = Σ W'(r_ij) (u_j − u_i)·(r_j − r_i)/r_ij` (Khayyer &
/// Gotoh 2009, HS), and with [`SourceModel::Compensated`] the error-compensating term of
/// Khayyer & Gotoh 2011 added, `−(|ε_i| Dn/Dt + |Dn/Dt| ε_i)/n0`, `ε_i = (n_i − n0)/n0` from
/// `number_density`. `re` in m; [`SourceModel::Divergence`] leaves `out` as it is.
pub fn density_rate_divergence<const D: usize>(
    p: Pairs<D>,
    re: f64,
    n0: f64,
    model: SourceModel,
    velocity: &[Vector<D>],
    number_density: &[f64],
    out: &mut [f64],
) {
    if model == SourceModel::Divergence {
        return;
    }
    out.par_iter_mut().enumerate().for_each(|(i, o)| {
        let mut rate = 0.0;
        if p.kind[i].has_pressure() {
            let ui = velocity[i];
            p.for_each_within(i, re, all, |j, d, r| {
                rate += weight_derivative(r, re) * (velocity[j] - ui).dot(&d) / r;
            });
        }
        let e = (number_density[i] - n0) / n0;
        let compensation = match model {
            SourceModel::Compensated if p.kind[i].has_pressure() => e.abs() * rate + rate.abs() * e,
            _ => 0.0,
        };
        *o = -(rate + compensation) / n0;
    });
}

/// `p_i − p̂_i` at every particle, `p̂_i` the least of `p_i` and its neighbours' `p_j` within
/// `re` (m), for the CMPS gradient; a dummy takes its wall particle's (`wall_of`), as it does
/// the pressure.
pub fn excess_over_minimum<const D: usize>(
    p: Pairs<D>,
    re: f64,
    field: &[f64],
    wall_of: &[u32],
    out: &mut [f64],
) {
    out.par_iter_mut().enumerate().for_each(|(i, o)| {
        let i = match wall_of[i] {
            u32::MAX => i,
            w => w as usize,
        };
        let mut least = field[i];
        p.for_each_within(i, re, all, |j, _, _| least = least.min(field[j]));
        *o = field[i] - least;
    });
}

/// Divergence of a velocity field at fluid and wall particles:
/// `⟨∇·u⟩_i = (D/n0) Σ (u_j − u_i)·(r_j − r_i)/r² W(r_ij)`.
pub fn divergence<const D: usize>(
    p: Pairs<D>,
    re: f64,
    n0: f64,
    velocity: &[Vector<D>],
    out: &mut [f64],
) {
    let c = D as f64 / n0;
    out.par_iter_mut().enumerate().for_each(|(i, o)| {
        let mut s = 0.0;
        if p.kind[i].has_pressure() {
            let ui = velocity[i];
            p.for_each_within(i, re, all, |j, d, r| {
                s += (velocity[j] - ui).dot(&d) / (r * r) * weight(r, re);
            });
        }
        *o = s * c;
    });
}

/// [`operator_sums::gradient_scalar`], or its AVX2 twin where the CPU has it.
fn gradient_sums<const D: usize>(
    p: Rows<D>,
    i: usize,
    re: f64,
    field: &[f64],
) -> (Vector<D>, Vector<D>, f64) {
    dispatch!(
        operator_sums_simd::gradient,
        operator_sums::gradient_scalar,
        p,
        i,
        re,
        field
    )
}

/// [`operator_sums::laplacian_scalar`], or its AVX2 twin where the CPU has it.
fn laplacian_sum<const D: usize>(p: Rows<D>, i: usize, re: f64, field: &[Vector<D>]) -> Vector<D> {
    dispatch!(
        operator_sums_simd::laplacian,
        operator_sums::laplacian_scalar,
        p,
        i,
        re,
        field
    )
}

/// [`operator_sums::density_divergence_scalar`], or its AVX2 twin where the CPU has it.
fn density_divergence_sums<const D: usize>(
    p: Rows<D>,
    i: usize,
    radii: DensityRadii,
    velocity: &[Vector<D>],
    counted: impl Fn(usize) -> bool,
) -> (f64, f64, [u32; 3]) {
    dispatch!(
        operator_sums_simd::density_divergence,
        operator_sums::density_divergence_scalar,
        p,
        i,
        radii,
        velocity,
        counted
    )
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::grid::CellGrid;
    use crate::lattice::{for_each_offset, LatticeConstants};

    /// A full lattice `[-m, m]^D` of fluid particles with spacing `l0`, and its neighbour list.
    pub fn lattice<const D: usize>(m: i64, l0: f64, radius: f64) -> (Vec<Vector<D>>, NeighborList) {
        let mut pos = Vec::new();
        for_each_offset::<D>(m, |k| {
            let mut x = Vector::<D>::zeros();
            for d in 0..D {
                x[d] = k[d] as f64 * l0;
            }
            pos.push(x);
        });
        let ext = (m as f64 + 1.0) * l0;
        let mut grid = CellGrid::new(Vector::<D>::repeat(-ext), Vector::<D>::repeat(ext), radius);
        grid.build(&pos).unwrap();
        let mut nl = NeighborList::default();
        nl.build(&grid, &pos, radius, |_| false);
        (pos, nl)
    }

    /// The neighbour list of any set of points (a grid over their bounding box).
    pub fn neighbors_of<const D: usize>(pos: &[Vector<D>], radius: f64) -> NeighborList {
        let lo = pos
            .iter()
            .fold(Vector::<D>::repeat(f64::INFINITY), |m, x| m.inf(x));
        let hi = pos
            .iter()
            .fold(Vector::<D>::repeat(f64::NEG_INFINITY), |m, x| m.sup(x));
        let pad = Vector::<D>::repeat(radius);
        let mut grid = CellGrid::new(lo - pad, hi + pad, radius);
        grid.build(pos).unwrap();
        let mut nl = NeighborList::default();
        nl.build(&grid, pos, radius, |_| false);
        nl
    }

    fn interior<const D: usize>(x: &Vector<D>, limit: f64) -> bool {
        x.iter().all(|c| c.abs() <= limit + 1e-12)
    }

    fn exactness<const D: usize>(model: GradientModel) {
        let l0 = 0.01;
        let re = 2.1 * l0;
        let (pos, nl) = lattice::<D>(6, l0, re);
        let kind = vec![Kind::Fluid; pos.len()];
        let p = Pairs {
            positions: &pos,
            kind: &kind,
            neighbors: &nl,
        };
        let lc = LatticeConstants::full::<D>(l0, re);
        // number density equals n0 inside
        let mut n = vec![0.0; pos.len()];
        number_density(p, re, &mut n);
        // gradient of a linear field
        let g = Vector::<D>::from_fn(|d, _| 1.5 - d as f64);
        let phi: Vec<f64> = pos.iter().map(|x| 3.0 + g.dot(x)).collect();
        let mut grad = vec![Vector::<D>::zeros(); pos.len()];
        let mut excess = vec![0.0; pos.len()];
        excess_over_minimum(p, re, &phi, &vec![u32::MAX; pos.len()], &mut excess);
        let field = if model == GradientModel::Cmps {
            &excess
        } else {
            &phi
        };
        gradient(p, re, lc.n0, model, field, &mut grad);
        // CMPS subtracts each particle's own least neighbour pressure: on the full lattice
        // that is the pressure less one constant, so of a linear field it sees nothing.
        let (g, limit) = if model == GradientModel::Cmps {
            (Vector::<D>::zeros(), 2.0 * l0)
        } else {
            (g, 3.0 * l0)
        };
        // Laplacian of |x|² (componentwise field (|x|², 0, ..))
        let f: Vec<Vector<D>> = pos
            .iter()
            .map(|x| Vector::<D>::from_fn(|d, _| if d == 0 { x.norm_squared() } else { 1.0 }))
            .collect();
        let mut lap = vec![Vector::<D>::zeros(); pos.len()];
        laplacian_vector(p, re, lc.n0, lc.lambda, &f, &mut lap);
        // divergence of u = x (∇·u = D)
        let mut div = vec![0.0; pos.len()];
        divergence(p, re, lc.n0, &pos, &mut div);
        // the fused pass gives the same up to the rounding of its order, with radii that
        // differ and a field that varies
        let u: Vec<Vector<D>> = pos.iter().map(|x| x.map(|c| (37.0 * c).sin())).collect();
        for (rn, rd) in [(re, re), (re, 0.8 * re), (0.9 * re, re)] {
            let (mut n1, mut d1) = (vec![0.0; pos.len()], vec![0.0; pos.len()]);
            number_density(p, rn, &mut n1);
            divergence(p, rd, 1.7, &u, &mut d1);
            let (mut n2, mut d2) = (vec![1.0; pos.len()], vec![1.0; pos.len()]);
            let mut count = vec![[7; 3]; pos.len()];
            let radii = DensityRadii {
                re: rn,
                re_div: rd,
                re_count: 0.95 * re,
                re_kept: 0.7 * re,
            };
            number_density_and_divergence(p, radii, 1.7, &u, &mut n2, &mut d2, &mut count);
            let close = |a: &[f64], b: &[f64]| {
                let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-13 * scale)
            };
            assert!(
                close(&n1, &n2) && close(&d1, &d2),
                "fused pass, radii {rn} {rd}"
            );
            let (rc, rk) = (radii.re_count, radii.re_kept);
            for (i, &c) in count.iter().enumerate() {
                let within = |j: usize, r: f64| j != i && (pos[j] - pos[i]).norm() < r;
                let want = [
                    (0..pos.len()).filter(|&j| within(j, rc)).count(),
                    (i + 1..pos.len()).filter(|&j| within(j, rc)).count(),
                    (0..pos.len()).filter(|&j| within(j, rk)).count(),
                ];
                assert_eq!(c.map(|c| c as usize), want, "particle {i}");
            }
        }
        let mut checked = 0;
        for i in 0..pos.len() {
            if interior(&pos[i], limit) {
                checked += 1;
                assert!((n[i] - lc.n0).abs() < 1e-12 * lc.n0);
                assert!(
                    (grad[i] - g).norm() < 1e-10,
                    "grad {:?} vs {:?}",
                    grad[i],
                    g
                );
                assert!(
                    (lap[i][0] - 2.0 * D as f64).abs() < 1e-9,
                    "lap {}",
                    lap[i][0]
                );
                assert!(lap[i].iter().skip(1).all(|v| v.abs() < 1e-9));
                assert!((div[i] - D as f64).abs() < 1e-10, "div {}", div[i]);
            }
        }
        assert!(checked > 0);
    }

    /// HS's rate is the number density's time derivative: in a jittered cloud moving with a
    /// random velocity field, `−n0 ×` the divergence it gives equals the central difference
    /// of `n(r + t u)` at `t = 0`; ECS adds its term from each particle's `ε`.
    fn density_rate_is_the_derivative<const D: usize>() {
        let l0 = 0.01;
        let re = 2.1 * l0;
        let (pos, _) = lattice::<D>(4, l0, re);
        let mut u = crate::test_rng::uniform(7);
        let mut jitter = |size: f64| Vector::<D>::from_fn(|_, _| size * (2.0 * u() - 1.0));
        let pos: Vec<Vector<D>> = pos.iter().map(|x| x + jitter(0.2 * l0)).collect();
        let vel: Vec<Vector<D>> = pos.iter().map(|_| jitter(1.0)).collect();
        let kind = vec![Kind::Fluid; pos.len()];
        let n0 = 4.9;
        let density_at = |t: f64| {
            let moved: Vec<Vector<D>> = pos.iter().zip(&vel).map(|(x, v)| x + v * t).collect();
            let nl = neighbors_of(&moved, re);
            let p = Pairs {
                positions: &moved,
                kind: &kind,
                neighbors: &nl,
            };
            let mut n = vec![0.0; pos.len()];
            number_density(p, re, &mut n);
            n
        };
        let nl = neighbors_of(&pos, re);
        let p = Pairs {
            positions: &pos,
            kind: &kind,
            neighbors: &nl,
        };
        let n = density_at(0.0);
        let h = 1e-7;
        let (ahead, behind) = (density_at(h), density_at(-h));
        let mut hs = vec![0.0; pos.len()];
        density_rate_divergence(p, re, n0, SourceModel::DensityRate, &vel, &n, &mut hs);
        let mut ecs = vec![0.0; pos.len()];
        density_rate_divergence(p, re, n0, SourceModel::Compensated, &vel, &n, &mut ecs);
        let mut untouched = vec![3.0; pos.len()];
        density_rate_divergence(p, re, n0, SourceModel::Divergence, &vel, &n, &mut untouched);
        assert!(untouched.iter().all(|v| *v == 3.0));
        for i in 0..pos.len() {
            let rate = (ahead[i] - behind[i]) / (2.0 * h);
            let got = -n0 * hs[i];
            assert!(
                (got - rate).abs() <= 1e-6 * (1.0 + rate.abs()),
                "{got} vs {rate}"
            );
            let e = (n[i] - n0) / n0;
            let want = -(got + e.abs() * got + got.abs() * e) / n0;
            assert!((ecs[i] - want).abs() <= 1e-12 * (1.0 + want.abs()));
        }
    }

    #[test]
    fn density_rate_is_the_number_densitys_derivative() {
        density_rate_is_the_derivative::<2>();
        density_rate_is_the_derivative::<3>();
    }

    /// The points of the full lattice `[-m, m]^D` (spacing `l0`) that `keep` passes, each moved by
    /// up to `amplitude` along every axis (uniform draws of `u`).
    fn jittered<const D: usize>(
        m: i64,
        l0: f64,
        amplitude: f64,
        u: &mut impl FnMut() -> f64,
        keep: impl Fn(&Vector<D>) -> bool,
    ) -> Vec<Vector<D>> {
        let (pos, _) = lattice::<D>(m, l0, 2.1 * l0);
        pos.iter()
            .filter(|x| keep(x))
            .map(|x| x + Vector::<D>::from_fn(|_, _| amplitude * (2.0 * u() - 1.0)))
            .collect()
    }

    /// The pair-symmetric gradients (sum, CMPS) exchange equal and opposite forces pair by
    /// pair: in a jittered cloud with random pressures the gradients sum to zero to rounding;
    /// the difference and minimum models do not.
    fn momentum_of_the_gradients<const D: usize>() {
        let l0 = 0.01;
        let re = 2.1 * l0;
        let mut u = crate::test_rng::uniform(11);
        let pos = jittered::<D>(4, l0, 0.3 * l0, &mut u, |_| true);
        let pressure: Vec<f64> = pos.iter().map(|_| 1000.0 * u()).collect();
        let kind = vec![Kind::Fluid; pos.len()];
        let nl = neighbors_of(&pos, re);
        let p = Pairs {
            positions: &pos,
            kind: &kind,
            neighbors: &nl,
        };
        let none = vec![u32::MAX; pos.len()];
        let mut excess = vec![0.0; pos.len()];
        excess_over_minimum(p, re, &pressure, &none, &mut excess);
        for (model, symmetric) in [
            (GradientModel::Sum, true),
            (GradientModel::Cmps, true),
            (GradientModel::Difference, false),
            (GradientModel::Minimum, false),
            (GradientModel::Corrected, false),
        ] {
            let field = if model == GradientModel::Cmps {
                &excess
            } else {
                &pressure
            };
            let mut grad = vec![Vector::<D>::zeros(); pos.len()];
            gradient(p, re, 4.9, model, field, &mut grad);
            let total: Vector<D> = grad.iter().sum();
            let scale: f64 = grad.iter().map(|g| g.norm()).sum();
            let relative = total.norm() / scale;
            assert_eq!(relative < 1e-13, symmetric, "{model:?}: {relative:e}");
        }
    }

    /// The corrected gradient of a linear field is exact at every particle of a jittered cloud
    /// cut by a free surface (the half-space `x_0 ≤ 0.5 l0`, so the particles near it miss
    /// their neighbours on one side), where the difference model is not.
    fn corrected_gradient_exactness<const D: usize>() {
        let l0 = 0.01;
        let re = 2.1 * l0;
        let mut u = crate::test_rng::uniform(5);
        let pos = jittered::<D>(5, l0, 0.25 * l0, &mut u, |x| x[0] <= 0.5 * l0);
        let g = Vector::<D>::from_fn(|d, _| 2.0e4 - 7.0e3 * d as f64);
        let phi: Vec<f64> = pos.iter().map(|x| 1.0e3 + g.dot(x)).collect();
        let kind = vec![Kind::Fluid; pos.len()];
        let nl = neighbors_of(&pos, re);
        let p = Pairs {
            positions: &pos,
            kind: &kind,
            neighbors: &nl,
        };
        let n0 = LatticeConstants::full::<D>(l0, re).n0;
        let worst = |model| {
            let mut grad = vec![Vector::<D>::zeros(); pos.len()];
            gradient(p, re, n0, model, &phi, &mut grad);
            grad.iter()
                .map(|o| (o - g).norm() / g.norm())
                .fold(0.0, f64::max)
        };
        let corrected = worst(GradientModel::Corrected);
        let difference = worst(GradientModel::Difference);
        assert!(corrected < 1e-10, "corrected: {corrected:e}");
        assert!(difference > 0.1, "difference: {difference:e}");
    }

    #[test]
    fn corrected_gradient_exact_for_linear_fields_on_any_arrangement() {
        corrected_gradient_exactness::<2>();
        corrected_gradient_exactness::<3>();
    }

    #[test]
    fn pair_symmetric_gradients_conserve_momentum() {
        momentum_of_the_gradients::<2>();
        momentum_of_the_gradients::<3>();
    }

    #[test]
    fn operators_exact_on_full_lattice_2d() {
        for m in [
            GradientModel::Sum,
            GradientModel::Difference,
            GradientModel::Minimum,
            GradientModel::Cmps,
            GradientModel::Corrected,
        ] {
            exactness::<2>(m);
        }
    }

    #[test]
    fn operators_exact_on_full_lattice_3d() {
        for m in [
            GradientModel::Sum,
            GradientModel::Difference,
            GradientModel::Minimum,
            GradientModel::Cmps,
            GradientModel::Corrected,
        ] {
            exactness::<3>(m);
        }
    }
}
