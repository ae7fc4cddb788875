//! Solver parameters. Defaults are the seed paper's values where it gives them.

use crate::error::Error;
use crate::linalg::pcg::PcgParams;
use crate::Vector;

/// Which preconditioner the pressure solve uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PreconditionerKind {
    /// Diagonal scaling.
    Jacobi,
    /// Aggregation multigrid on the cell lattice, one V-cycle per application.
    Multigrid,
}

impl PreconditionerKind {
    pub fn parse(name: &str) -> Result<Self, Error> {
        match name {
            "jacobi" => Ok(Self::Jacobi),
            "multigrid" => Ok(Self::Multigrid),
            _ => Err(Error::param(
                "preconditioner",
                name,
                "expected \"jacobi\" or \"multigrid\"",
            )),
        }
    }
}

/// The pressure-gradient model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GradientModel {
    /// `(p_j + p_i)`: Zhang & Wan's momentum-conserving form, seed eq. (3).
    Sum,
    /// `(p_j − p_i)`: first-order consistent on any particle arrangement.
    Difference,
    /// `(p_j − p̂_i)`, `p̂_i` the least pressure around `i` (Koshizuka & Oka 1996): every pair
    /// repels.
    Minimum,
}

impl GradientModel {
    pub fn parse(name: &str) -> Result<Self, Error> {
        match name {
            "sum" => Ok(Self::Sum),
            "difference" => Ok(Self::Difference),
            "minimum" => Ok(Self::Minimum),
            _ => Err(Error::param(
                "gradient_model",
                name,
                "expected \"sum\", \"difference\" or \"minimum\"",
            )),
        }
    }
}

/// Every parameter of one run. Radii are in units of the spacing `l0`; all else SI.
#[derive(Debug, Clone, PartialEq)]
pub struct Params<const D: usize> {
    /// Particle spacing `l0`, m.
    pub spacing: f64,
    /// Time step `Δt`, s.
    pub time_step: f64,
    /// Density `ρ`, kg/m³.
    pub density: f64,
    /// Kinematic viscosity `ν`, m²/s.
    pub viscosity: f64,
    /// Body acceleration in the tank frame (gravity), m/s².
    pub gravity: Vector<D>,
    /// Radius of number density, free-surface vector and collision, in l0 (seed: 2.1).
    pub re_number_density: f64,
    /// Radius of the pressure gradient and the velocity divergence, in l0 (2.1).
    pub re_gradient: f64,
    /// The pressure-gradient model (see [`GradientModel`]).
    pub gradient_model: GradientModel,
    /// Radius of the Laplacian (viscosity and pressure Poisson equation), in l0 (2.1).
    pub re_laplacian: f64,
    /// `n* ≤ surface_n_low · n0`: surface particle (seed: 0.8).
    pub surface_n_low: f64,
    /// `n* ≥ surface_n_high · n0`: interior particle (seed: 0.97).
    pub surface_n_high: f64,
    /// In between: surface when `|F| > surface_alpha`, seed eq. (6) (seed: 0.5).
    pub surface_alpha: f64,
    /// `γ` of the mixed source term (Tanaka & Masunaga 2010): 0.01.
    pub source_gamma: f64,
    /// Pairs closer than this (in l0) and approaching are pushed apart: 0.85.
    pub collision_distance: f64,
    /// Coefficient of restitution of the collision model: 0.2.
    pub collision_coefficient: f64,
    /// Fluid particles closer than this (in l0) to the plane of their nearest wall particle are
    /// put back at it, their velocity into the wall removed (see `wall_guard`): 0.5; 0 = off.
    pub wall_clearance: f64,
    /// Set negative pressures to zero after the solve.
    pub clamp_negative_pressure: bool,
    /// Tolerance and iteration cap of the conjugate gradients.
    pub pcg: PcgParams,
    pub preconditioner: PreconditionerKind,
    /// Compressibility `β`, 1/Pa, added to fluid bodies that touch no free surface (the
    /// pressure equation is singular there without it). Water: 4.5e-10.
    pub compressibility: f64,
    /// Largest allowed Courant number `max |u| Δt / l0` before the run stops.
    pub courant_max: f64,
    /// Height (m, last axis) of an open tank's walls: a fluid particle that leaves the domain
    /// above it has spilled over them and is taken out of the flow (see `Simulation::spill`);
    /// every other exit stops the run. Infinite (the default): a closed tank.
    pub spill_height: f64,
}

impl<const D: usize> Params<D> {
    /// The seed paper's parameters for spacing `l0` (m), time step `dt` (s) and gravity.
    pub fn new(spacing: f64, time_step: f64, gravity: Vector<D>) -> Self {
        Params {
            spacing,
            time_step,
            density: 1000.0,
            viscosity: 1.01e-6,
            gravity,
            re_number_density: 2.1,
            re_gradient: 2.1,
            re_laplacian: 2.1,
            gradient_model: GradientModel::Minimum,
            surface_n_low: 0.8,
            surface_n_high: 0.97,
            surface_alpha: 0.5,
            source_gamma: 0.01,
            collision_distance: 0.85,
            collision_coefficient: 0.2,
            wall_clearance: 0.5,
            clamp_negative_pressure: true,
            pcg: PcgParams::default(),
            preconditioner: PreconditionerKind::Multigrid,
            compressibility: 4.5e-10,
            courant_max: 1.0,
            spill_height: f64::INFINITY,
        }
    }

    /// The largest effective radius, m: the neighbour-list and cell size.
    pub fn max_radius(&self) -> f64 {
        self.spacing
            * self
                .re_number_density
                .max(self.re_gradient)
                .max(self.re_laplacian)
    }

    /// Checks every parameter; the error names the first bad one.
    pub fn validate(&self) -> Result<(), Error> {
        let positive = [
            ("spacing", self.spacing),
            ("time_step", self.time_step),
            ("density", self.density),
            ("re_number_density", self.re_number_density),
            ("re_gradient", self.re_gradient),
            ("re_laplacian", self.re_laplacian),
            ("pcg_tolerance", self.pcg.tolerance),
            ("courant_max", self.courant_max),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::param(name, v, "must be a finite number > 0"));
            }
        }
        let non_negative = [
            ("viscosity", self.viscosity),
            ("source_gamma", self.source_gamma),
            ("collision_distance", self.collision_distance),
            ("collision_coefficient", self.collision_coefficient),
            ("wall_clearance", self.wall_clearance),
            ("compressibility", self.compressibility),
            ("surface_alpha", self.surface_alpha),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::param(name, v, "must be a finite number ≥ 0"));
            }
        }
        for (name, re) in [
            ("re_number_density", self.re_number_density),
            ("re_gradient", self.re_gradient),
            ("re_laplacian", self.re_laplacian),
        ] {
            if !(1.0..=6.0).contains(&re) {
                return Err(Error::param(
                    name,
                    re,
                    "must be between 1 and 6 (units of l0)",
                ));
            }
        }
        if self.spill_height.is_nan() {
            return Err(Error::param(
                "spill_height",
                self.spill_height,
                "must be a number (infinite: a closed tank)",
            ));
        }
        if self.source_gamma > 1.0 {
            return Err(Error::param(
                "source_gamma",
                self.source_gamma,
                "must be ≤ 1",
            ));
        }
        if self.collision_coefficient > 1.0 {
            return Err(Error::param(
                "collision_coefficient",
                self.collision_coefficient,
                "≤ 1",
            ));
        }
        if self.wall_clearance >= 1.0 {
            return Err(Error::param(
                "wall_clearance",
                self.wall_clearance,
                "must be < 1",
            ));
        }
        if self.collision_distance >= 1.0 {
            return Err(Error::param(
                "collision_distance",
                self.collision_distance,
                "must be < 1",
            ));
        }
        if !(self.surface_n_low > 0.0
            && self.surface_n_low <= self.surface_n_high
            && self.surface_n_high <= 1.0)
        {
            return Err(Error::param(
                "surface_n_low",
                format!(
                    "{} (surface_n_high = {})",
                    self.surface_n_low, self.surface_n_high
                ),
                "need 0 < surface_n_low ≤ surface_n_high ≤ 1",
            ));
        }
        if self.pcg.max_iterations == 0 {
            return Err(Error::param("pcg_max_iterations", 0, "must be ≥ 1"));
        }
        if self.gravity.iter().any(|g| !g.is_finite()) {
            return Err(Error::param(
                "gravity",
                format!("{:?}", self.gravity.as_slice()),
                "finite",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_name_the_key() {
        let p = Params::<2>::new(0.01, 5e-4, Vector::<2>::new(0.0, -9.81));
        p.validate().unwrap();
        let mut q = p.clone();
        q.surface_n_low = 0.99;
        let e = q.validate().unwrap_err().to_string();
        assert!(e.contains("surface_n_low"), "{e}");
        let mut q = p.clone();
        q.time_step = -1.0;
        assert!(q.validate().unwrap_err().to_string().contains("time_step"));
    }
}
