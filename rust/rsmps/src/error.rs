//! Errors a user can cause: bad parameters or input arrays, and numerical trouble during a run.

use std::fmt;

/// Everything that can go wrong and is not a programming error.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// A parameter is out of its allowed range; `name` is the parameter key.
    InvalidParameter {
        name: &'static str,
        value: String,
        reason: String,
    },
    /// The particle arrays given to the simulation are unusable.
    InvalidInput(String),
    /// The run cannot continue: NaN, an escaped particle, a Courant number too large, or a
    /// pressure solve that failed. The message names the particle and value.
    Solver {
        time: f64,
        step: u64,
        message: String,
    },
}

impl Error {
    pub(crate) fn param(name: &'static str, value: impl fmt::Display, reason: &str) -> Self {
        Error::InvalidParameter {
            name,
            value: value.to_string(),
            reason: reason.to_string(),
        }
    }
}

/// A number as a message shows it: in full where that is short, else in exponent form (Rust's
/// plain `{}` writes 1e-300 with 300 digits).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Number(pub f64);

impl fmt::Display for Number {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        let a = v.abs();
        if v == 0.0 || !v.is_finite() || (1e-4..1e15).contains(&a) {
            write!(f, "{v}")
        } else {
            write!(f, "{v:e}")
        }
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::InvalidParameter {
                name,
                value,
                reason,
            } => {
                write!(f, "parameter {name} = {value}: {reason}")
            }
            Error::InvalidInput(msg) => write!(f, "{msg}"),
            Error::Solver {
                time,
                step,
                message,
            } => {
                write!(f, "at t = {time:.6} s (step {step}): {message}")
            }
        }
    }
}

impl std::error::Error for Error {}

#[cfg(test)]
mod tests {
    use super::Number;

    #[test]
    fn numbers_show_short() {
        let shown = [
            1e-300,
            1e-5,
            1e-4,
            0.5,
            0.0,
            123.25,
            1e15,
            -2e20,
            f64::INFINITY,
            f64::NAN,
        ]
        .map(|v| Number(v).to_string());
        assert_eq!(
            shown,
            ["1e-300", "1e-5", "0.0001", "0.5", "0", "123.25", "1e15", "-2e20", "inf", "NaN"]
        );
    }
}
