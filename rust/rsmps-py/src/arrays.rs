//! numpy conversion: a D-vector from a Python list, D-vectors as an (N, D) array.

use crate::errors::case_error;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2};
use pyo3::prelude::*;
use rsmps::Vector;

pub(crate) fn vector<const D: usize>(name: &str, v: &[f64]) -> PyResult<Vector<D>> {
    if v.len() != D {
        return Err(case_error(format!(
            "{name} must have {D} components, got {}",
            v.len()
        )));
    }
    Ok(Vector::<D>::from_column_slice(v))
}

/// D-vectors as an (N, D) float64 array.
pub(crate) fn array2<'py, const D: usize>(
    py: Python<'py>,
    v: &[Vector<D>],
) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = v.iter().flat_map(|x| x.iter().copied()).collect();
    Array2::from_shape_vec((v.len(), D), flat)
        .expect("shape matches")
        .into_pyarray(py)
}
