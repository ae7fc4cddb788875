//! Solver parameters: [`Params`], and [`table`], the one list of them with each one's type,
//! unit, default, allowed range and meaning.
//!
//! The table is the single source of the parameters: [`Params::new`] takes its defaults from
//! it, [`Params::validate`] checks its ranges, the bindings parse their parameter dict by it
//! and export it to Python (`rsmps._rsmps.PARAMS`), from which the case file's schema and both
//! parameter docs are generated. A new parameter is a field of [`Params`] and a row of the
//! table. Defaults are the seed paper's values where it gives them.

use crate::error::{Error, Number};
use crate::linalg::pcg::PcgParams;
use crate::Vector;
use std::fmt;

/// A parameter whose value is one of a few names.
pub trait Choice {
    /// The names, in the order of [`Choice::index`].
    fn names(&self) -> &'static [&'static str];
    fn index(&self) -> usize;
    fn set_index(&mut self, index: usize);
}

/// Which preconditioner the pressure solve uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PreconditionerKind {
    /// Diagonal scaling.
    Jacobi,
    /// Aggregation multigrid on the cell lattice, one V-cycle per application.
    #[default]
    Multigrid,
}

impl Choice for PreconditionerKind {
    fn names(&self) -> &'static [&'static str] {
        &["jacobi", "multigrid"]
    }
    fn index(&self) -> usize {
        *self as usize
    }
    fn set_index(&mut self, index: usize) {
        *self = [Self::Jacobi, Self::Multigrid][index];
    }
}

impl PreconditionerKind {
    pub fn parse(name: &str) -> Result<Self, Error> {
        let mut k = Self::default();
        parse_choice("preconditioner", &mut k, name)?;
        Ok(k)
    }
}

/// The pressure-gradient model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GradientModel {
    /// `(p_j + p_i)`: Zhang & Wan's momentum-conserving form, seed eq. (3).
    Sum,
    /// `(p_j − p_i)`: first-order consistent on any particle arrangement.
    Difference,
    /// `(p_j − p̂_i)`, `p̂_i` the least pressure around `i` (Koshizuka & Oka 1996): every pair
    /// repels.
    #[default]
    Minimum,
    /// `(p_i + p_j − p̂_i − p̂_j)`, Khayyer & Gotoh's CMPS (2008): pair-antisymmetric, each
    /// particle's pressure taken over its own least neighbour pressure.
    Cmps,
    /// `C_i (p_j − p_i)`, the difference form with the gradient correction matrix
    /// `C_i = (Σ W r_ij ⊗ r_ij / r²)⁻¹` (Khayyer & Gotoh 2011): exact for a linear field on any
    /// arrangement whose neighbours span the space.
    Corrected,
}

impl Choice for GradientModel {
    fn names(&self) -> &'static [&'static str] {
        &["sum", "difference", "minimum", "cmps", "corrected"]
    }
    fn index(&self) -> usize {
        *self as usize
    }
    fn set_index(&mut self, index: usize) {
        *self = [
            Self::Sum,
            Self::Difference,
            Self::Minimum,
            Self::Cmps,
            Self::Corrected,
        ][index];
    }
}

impl GradientModel {
    pub fn parse(name: &str) -> Result<Self, Error> {
        let mut k = Self::default();
        parse_choice("gradient_model", &mut k, name)?;
        Ok(k)
    }
}

/// How the pressure equation's source estimates the velocity divergence of `u*`; the
/// number-density term, weighed by `source_gamma`, is added to each (docs/method.md, "Pressure
/// Poisson equation").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SourceModel {
    /// The MPS divergence operator (with `source_gamma`, Tanaka & Masunaga's mixed source).
    #[default]
    Divergence,
    /// `−(1/n0) Dn/Dt`, the rate of the number density from the kernel's derivative (Khayyer &
    /// Gotoh 2009, HS).
    DensityRate,
    /// The same with the error-compensating term of Khayyer & Gotoh 2011 (ECS).
    Compensated,
}

impl Choice for SourceModel {
    fn names(&self) -> &'static [&'static str] {
        &["divergence", "hs", "ecs"]
    }
    fn index(&self) -> usize {
        *self as usize
    }
    fn set_index(&mut self, index: usize) {
        *self = [Self::Divergence, Self::DensityRate, Self::Compensated][index];
    }
}

fn parse_choice(key: &'static str, c: &mut dyn Choice, name: &str) -> Result<(), Error> {
    let names = c.names();
    match names.iter().position(|n| *n == name) {
        Some(i) => {
            c.set_index(i);
            Ok(())
        }
        None => Err(Error::param(
            key,
            format!("{name:?}"),
            &format!("expected one of {names:?}"),
        )),
    }
}

/// Every parameter of one run. Radii are in units of the spacing `l0`; all else SI. The meaning,
/// unit and default of each field is its row of [`table`].
#[derive(Debug, Clone, PartialEq)]
pub struct Params<const D: usize> {
    /// Particle spacing `l0`, m.
    pub spacing: f64,
    /// Time step `Δt`, s.
    pub time_step: f64,
    /// Body acceleration in the tank frame (gravity), m/s².
    pub gravity: Vector<D>,
    pub density: f64,
    pub viscosity: f64,
    pub re_number_density: f64,
    pub re_gradient: f64,
    pub re_laplacian: f64,
    pub gradient_model: GradientModel,
    pub surface_n_low: f64,
    pub surface_n_high: f64,
    pub surface_alpha: f64,
    pub source_gamma: f64,
    pub source_model: SourceModel,
    pub collision_distance: f64,
    pub collision_coefficient: f64,
    pub stabilization_distance: f64,
    pub wall_clearance: f64,
    pub clamp_negative_pressure: bool,
    /// Tolerance and iteration cap of the conjugate gradients.
    pub pcg: PcgParams,
    pub preconditioner: PreconditionerKind,
    pub compressibility: f64,
    pub courant_max: f64,
    pub spill_height: f64,
}

/// Zeros, before the table's defaults are set ([`Params::new`]).
impl<const D: usize> Default for Params<D> {
    fn default() -> Self {
        Params {
            spacing: 0.0,
            time_step: 0.0,
            gravity: Vector::<D>::zeros(),
            density: 0.0,
            viscosity: 0.0,
            re_number_density: 0.0,
            re_gradient: 0.0,
            re_laplacian: 0.0,
            gradient_model: GradientModel::default(),
            surface_n_low: 0.0,
            surface_n_high: 0.0,
            surface_alpha: 0.0,
            source_gamma: 0.0,
            source_model: SourceModel::default(),
            collision_distance: 0.0,
            collision_coefficient: 0.0,
            stabilization_distance: 0.0,
            wall_clearance: 0.0,
            clamp_negative_pressure: false,
            pcg: PcgParams::default(),
            preconditioner: PreconditionerKind::default(),
            compressibility: 0.0,
            courant_max: 0.0,
            spill_height: 0.0,
        }
    }
}

/// The interval a number must lie in (a NaN never does; an infinite bound admits infinity
/// only when inclusive).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub low: f64,
    pub low_inclusive: bool,
    pub high: f64,
    pub high_inclusive: bool,
}

impl Bounds {
    /// Every finite number.
    pub const FINITE: Bounds = Bounds::new(f64::NEG_INFINITY, false, f64::INFINITY, false);
    /// `> 0`, finite.
    pub const POSITIVE: Bounds = Bounds::new(0.0, false, f64::INFINITY, false);
    /// `≥ 0`, finite.
    pub const NON_NEGATIVE: Bounds = Bounds::new(0.0, true, f64::INFINITY, false);

    pub const fn new(low: f64, low_inclusive: bool, high: f64, high_inclusive: bool) -> Self {
        Bounds {
            low,
            low_inclusive,
            high,
            high_inclusive,
        }
    }

    pub fn contains(&self, x: f64) -> bool {
        (x > self.low || (self.low_inclusive && x == self.low))
            && (x < self.high || (self.high_inclusive && x == self.high))
    }
}

impl fmt::Display for Bounds {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (lo, hi) = (Number(self.low), Number(self.high));
        match (self.low == f64::NEG_INFINITY, self.high == f64::INFINITY) {
            (true, true) if !self.low_inclusive && !self.high_inclusive => write!(f, "finite"),
            (false, true) if !self.high_inclusive => {
                write!(f, "{} {lo}", if self.low_inclusive { "≥" } else { ">" })
            }
            _ => write!(
                f,
                "in {}{lo}, {hi}{}",
                if self.low_inclusive { "[" } else { "(" },
                if self.high_inclusive { "]" } else { ")" }
            ),
        }
    }
}

/// The type and place of one parameter in [`Params`].
pub enum Field<'a> {
    Float(&'a mut f64),
    Int(&'a mut usize),
    Bool(&'a mut bool),
    Choice(&'a mut dyn Choice),
}

/// A parameter's value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    Float(f64),
    Int(usize),
    Bool(bool),
    /// The name of a choice.
    Choice(&'static str),
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Value::Float(v) => write!(f, "{}", Number(*v)),
            Value::Int(v) => write!(f, "{v}"),
            Value::Bool(v) => write!(f, "{v}"),
            Value::Choice(v) => write!(f, "{v:?}"),
        }
    }
}

/// One row of the parameter table.
pub struct Param<const D: usize> {
    pub key: &'static str,
    /// The case file's section that holds the key (`"solver"`, `"fluid"`), or `""` for a
    /// parameter the Python layer derives from other keys.
    pub section: &'static str,
    pub unit: &'static str,
    pub default: Value,
    /// The range of a number (`Bounds::FINITE` for other types).
    pub bounds: Bounds,
    /// The key of the parameter this one must not exceed.
    pub at_most: Option<&'static str>,
    /// One line: what it is.
    pub doc: &'static str,
    pub field: fn(&mut Params<D>) -> Field<'_>,
}

impl<const D: usize> Param<D> {
    /// The type's name, as the case file says it: `float`, `int`, `bool`, `str`.
    pub fn type_name(&self) -> &'static str {
        match self.default {
            Value::Float(_) => "float",
            Value::Int(_) => "int",
            Value::Bool(_) => "bool",
            Value::Choice(_) => "str",
        }
    }

    /// The names of a choice (empty for other types).
    pub fn choices(&self) -> &'static [&'static str] {
        let mut p = Params::<D>::default();
        match (self.field)(&mut p) {
            Field::Choice(c) => c.names(),
            _ => &[],
        }
    }

    /// The parameter's value in `p`.
    pub fn get(&self, p: &Params<D>) -> Value {
        let mut p = p.clone();
        match (self.field)(&mut p) {
            Field::Float(v) => Value::Float(*v),
            Field::Int(v) => Value::Int(*v),
            Field::Bool(v) => Value::Bool(*v),
            Field::Choice(c) => Value::Choice(c.names()[c.index()]),
        }
    }

    /// Sets the parameter in `p` to `value`, which must be of its type (an integer may be given
    /// for a float); a choice by name. Ranges are [`Params::validate`]'s.
    pub fn set(&self, p: &mut Params<D>, value: Value) -> Result<(), Error> {
        match ((self.field)(p), value) {
            (Field::Float(f), Value::Float(v)) => *f = v,
            (Field::Float(f), Value::Int(v)) => *f = v as f64,
            (Field::Int(f), Value::Int(v)) => *f = v,
            (Field::Bool(f), Value::Bool(v)) => *f = v,
            (Field::Choice(c), Value::Choice(name)) => parse_choice(self.key, c, name)?,
            (_, v) => {
                return Err(Error::param(
                    self.key,
                    v,
                    &format!("must be of type {}", self.type_name()),
                ))
            }
        }
        Ok(())
    }
}

/// The parameter table: every parameter of [`Params`] but the three every simulation is given
/// (`spacing`, `time_step`, `gravity`).
pub fn table<const D: usize>() -> [Param<D>; 22] {
    use Value::{Bool, Choice as Name, Float, Int};
    let re = Bounds::new(1.0, false, 6.0, true);
    let (unit, fraction) = (
        Bounds::new(0.0, true, 1.0, true),
        Bounds::new(0.0, false, 1.0, true),
    );
    let below_one = Bounds::new(0.0, true, 1.0, false);
    let (positive, non_negative, any) = (Bounds::POSITIVE, Bounds::NON_NEGATIVE, Bounds::FINITE);
    let (at_least_one, all) = (
        Bounds::new(1.0, true, f64::INFINITY, false),
        Bounds::new(f64::NEG_INFINITY, true, f64::INFINITY, true),
    );
    macro_rules! row {
        ($key:literal, $section:literal, $unit:literal, $default:expr, $bounds:expr,
         $field:ident $(. $sub:ident)?, $(at_most $at:literal,)? $doc:literal) => {
            Param {
                key: $key,
                section: $section,
                unit: $unit,
                default: $default,
                bounds: $bounds,
                at_most: None $(.or(Some($at)))?,
                doc: $doc,
                field: |p| (&mut p.$field $(. $sub)?).into(),
            }
        };
    }
    #[rustfmt::skip]
    let rows = [
        row!("density", "fluid", "kg/m^3", Float(1000.0), positive, density, "density rho"),
        row!("viscosity", "fluid", "m^2/s", Float(1.01e-6), non_negative, viscosity,
             "kinematic viscosity nu"),
        row!("re_number_density", "solver", "l0", Float(2.1), re, re_number_density,
             "radius for n, free surface, collision"),
        row!("re_gradient", "solver", "l0", Float(2.1), re, re_gradient,
             "radius for the pressure gradient and divergence"),
        row!("re_laplacian", "solver", "l0", Float(2.1), re, re_laplacian,
             "radius for the Laplacian (viscosity, PPE)"),
        row!("gradient_model", "solver", "", Name("minimum"), any, gradient_model,
             "pressure gradient: sum (p_j + p_i, seed eq. 3), difference (p_j - p_i), minimum \
              (p_j - min p, Koshizuka & Oka 1996), cmps (p_i + p_j - min p_i - min p_j, Khayyer & \
              Gotoh 2008), corrected (C_i (p_j - p_i) with the gradient correction matrix, \
              Khayyer & Gotoh 2011)"),
        row!("surface_n_low", "solver", "n0", Float(0.8), fraction, surface_n_low,
             at_most "surface_n_high", "n* <= this: surface particle"),
        row!("surface_n_high", "solver", "n0", Float(0.97), fraction, surface_n_high,
             "n* >= this: interior particle"),
        row!("surface_alpha", "solver", "", Float(0.5), non_negative, surface_alpha,
             "in between: surface when |F| > alpha (seed eq. 6)"),
        row!("source_gamma", "solver", "", Float(0.01), unit, source_gamma,
             "gamma of the mixed PPE source term (Tanaka & Masunaga 2010)"),
        row!("source_model", "solver", "", Name("divergence"), any, source_model,
             "velocity divergence of the PPE source: divergence (the MPS operator), hs (-Dn/Dt \
              / n0, Khayyer & Gotoh 2009), ecs (hs with the error-compensating term, 2011)"),
        row!("collision_distance", "solver", "l0", Float(0.85), below_one, collision_distance,
             "approaching pairs closer than this are pushed apart (0: off)"),
        row!("collision_coefficient", "solver", "", Float(0.2), unit, collision_coefficient,
             "restitution of the collision model"),
        row!("stabilization_distance", "solver", "l0", Float(0.0), below_one,
             stabilization_distance,
             "pairs closer than this are pushed back to it after the pressure correction \
              (dynamic stabilisation, Tsuruta et al. 2013; 0: off)"),
        row!("wall_clearance", "solver", "l0", Float(0.5), below_one, wall_clearance,
             "fluid closer than this to the plane of its nearest wall particle is put back \
              (0: off)"),
        row!("clamp_negative_pressure", "solver", "", Bool(true), any, clamp_negative_pressure,
             "p < 0 set to 0 after the solve"),
        row!("pcg_tolerance", "solver", "", Float(1e-8), Bounds::new(1e-14, true, 1.0, false),
             pcg.tolerance, "relative residual |r|/|b| of the PCG"),
        row!("pcg_max_iterations", "solver", "", Int(2000), at_least_one, pcg.max_iterations,
             "PCG iteration limit"),
        row!("preconditioner", "solver", "", Name("multigrid"), any, preconditioner,
             "PCG preconditioner"),
        row!("compressibility", "solver", "1/Pa", Float(4.5e-10), non_negative, compressibility,
             "added to fluid bodies that touch no free surface (water: 4.5e-10)"),
        row!("courant_max", "solver", "", Float(1.0), positive, courant_max,
             "max |u| dt / l0 before the run stops"),
        row!("spill_height", "", "m", Float(f64::INFINITY), all, spill_height,
             "height of an open tank's walls: fluid leaving the domain above it has spilled \
              (infinite: a closed tank)"),
    ];
    rows
}

impl<'a> From<&'a mut f64> for Field<'a> {
    fn from(v: &'a mut f64) -> Self {
        Field::Float(v)
    }
}

impl<'a> From<&'a mut usize> for Field<'a> {
    fn from(v: &'a mut usize) -> Self {
        Field::Int(v)
    }
}

impl<'a> From<&'a mut bool> for Field<'a> {
    fn from(v: &'a mut bool) -> Self {
        Field::Bool(v)
    }
}

impl<'a, C: Choice> From<&'a mut C> for Field<'a> {
    fn from(v: &'a mut C) -> Self {
        Field::Choice(v)
    }
}

impl<const D: usize> Params<D> {
    /// The parameters of the table's defaults for spacing `l0` (m), time step `dt` (s) and
    /// gravity.
    pub fn new(spacing: f64, time_step: f64, gravity: Vector<D>) -> Self {
        let mut p = Params {
            spacing,
            time_step,
            gravity,
            ..Default::default()
        };
        for row in table::<D>() {
            row.set(&mut p, row.default)
                .expect("a default is of its parameter's type");
        }
        p
    }

    /// The largest effective radius, m: the neighbour-list and cell size.
    pub fn max_radius(&self) -> f64 {
        self.spacing
            * self
                .re_number_density
                .max(self.re_gradient)
                .max(self.re_laplacian)
    }

    /// Checks every parameter against its range; the error names the first bad one.
    pub fn validate(&self) -> Result<(), Error> {
        for (name, v) in [("spacing", self.spacing), ("time_step", self.time_step)] {
            if !Bounds::POSITIVE.contains(v) {
                return Err(Error::param(name, Number(v), "must be > 0"));
            }
        }
        if self.gravity.iter().any(|g| !g.is_finite()) {
            return Err(Error::param(
                "gravity",
                format!("{:?}", self.gravity.as_slice()),
                "must be finite",
            ));
        }
        let rows = table::<D>();
        for row in &rows {
            let value = row.get(self);
            let x = match value {
                Value::Float(v) => v,
                Value::Int(v) => v as f64,
                Value::Bool(_) | Value::Choice(_) => continue,
            };
            if !row.bounds.contains(x) {
                return Err(Error::param(
                    row.key,
                    value,
                    &format!("must be {}", row.bounds),
                ));
            }
            if let Some(other) = row.at_most {
                let limit = rows
                    .iter()
                    .find(|r| r.key == other)
                    .expect("a row")
                    .get(self);
                if let Value::Float(l) = limit {
                    if x > l {
                        return Err(Error::param(
                            row.key,
                            value,
                            &format!("must be ≤ {other} = {}", Number(l)),
                        ));
                    }
                }
            }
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

    /// The seed paper's values, through the table.
    #[test]
    fn the_defaults_are_the_seed_papers() {
        let p = Params::<3>::new(0.01, 5e-4, Vector::<3>::zeros());
        assert_eq!(
            (p.re_number_density, p.re_gradient, p.re_laplacian),
            (2.1, 2.1, 2.1)
        );
        assert_eq!(
            (p.surface_n_low, p.surface_n_high, p.surface_alpha),
            (0.8, 0.97, 0.5)
        );
        assert_eq!((p.collision_distance, p.collision_coefficient), (0.85, 0.2));
        assert_eq!(p.pcg, PcgParams::default());
        assert_eq!(p.gradient_model, GradientModel::Minimum);
        assert_eq!(p.preconditioner, PreconditionerKind::Multigrid);
        assert_eq!(
            (p.density, p.viscosity, p.spill_height),
            (1000.0, 1.01e-6, f64::INFINITY)
        );
    }

    /// Every row reads and writes its own field: a value set through one row changes that
    /// row's reading and no other's; keys are unique.
    #[test]
    fn every_row_has_its_own_field() {
        let rows = table::<2>();
        let base = Params::<2>::new(0.01, 5e-4, Vector::<2>::zeros());
        for (k, row) in rows.iter().enumerate() {
            assert!(
                rows[..k].iter().all(|r| r.key != row.key),
                "{} twice",
                row.key
            );
            let other = match row.default {
                Value::Float(v) => Value::Float(if v == 0.5 { 0.25 } else { 0.5 }),
                Value::Int(v) => Value::Int(v + 1),
                Value::Bool(v) => Value::Bool(!v),
                Value::Choice(name) => {
                    Value::Choice(row.choices().iter().find(|c| **c != name).unwrap())
                }
            };
            let mut p = base.clone();
            row.set(&mut p, other).unwrap();
            for r in &rows {
                let want = if r.key == row.key {
                    other
                } else {
                    r.get(&base)
                };
                assert_eq!(r.get(&p), want, "{} set, {} read", row.key, r.key);
            }
        }
    }

    /// The ends of every range: a bound is taken or refused as the table says, and NaN never
    /// passes; 0 switches the collision and the wall guard off.
    #[test]
    fn ranges_hold_at_their_ends() {
        let base = Params::<2>::new(0.01, 5e-4, Vector::<2>::new(0.0, -9.81));
        let with = |key: &str, v: f64| {
            let mut p = base.clone();
            let rows = table::<2>();
            let row = rows.iter().find(|r| r.key == key).unwrap();
            row.set(&mut p, Value::Float(v)).unwrap();
            p.validate().map_err(|e| e.to_string())
        };
        for (key, v, ok) in [
            ("collision_distance", 0.0, true),
            ("collision_distance", 1.0, false),
            ("wall_clearance", 0.0, true),
            ("re_laplacian", 1.0, false),
            ("re_laplacian", 6.0, true),
            ("source_gamma", 1.0, true),
            ("pcg_tolerance", 1.0, false),
            ("pcg_tolerance", 1e-14, true),
            ("pcg_tolerance", 1e-300, false),
            ("courant_max", f64::INFINITY, false),
            ("spill_height", f64::INFINITY, true),
            ("spill_height", f64::NAN, false),
            ("density", f64::NAN, false),
            ("surface_n_low", 0.97, true),
        ] {
            let got = with(key, v);
            assert_eq!(got.is_ok(), ok, "{key} = {v}: {got:?}");
            if let Err(m) = got {
                assert!(m.contains(key) && !m.contains("0000000"), "{m}");
            }
        }
    }
}
