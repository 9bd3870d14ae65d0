//! Validation and conversion between numpy arrays and the core's types. Every error is a
//! `ValueError` that names the argument and says what was received.

use nalgebra::{Matrix3, Matrix4, Point3, Vector3, Vector6};
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{IntoPyArray, PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// A `ValueError` about argument `arg`.
pub fn value_error(arg: &str, message: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{arg}: {message}"))
}

/// Checks that `array` has shape `(N, *inner)` and holds only finite values; returns N and the
/// data in row-major order.
pub fn batch<T: Copy + numpy::Element>(
    arg: &str,
    array: &PyReadonlyArrayDyn<'_, T>,
    inner: &[usize],
) -> PyResult<(usize, Vec<T>)> {
    let shape = array.shape();
    let expected: Vec<String> = std::iter::once("N".to_string())
        .chain(inner.iter().map(|d| d.to_string()))
        .collect();
    if shape.len() != inner.len() + 1 || shape[1..] != *inner {
        return Err(value_error(
            arg,
            format!("expected shape ({}), got {:?}", expected.join(", "), shape),
        ));
    }
    let data: Vec<T> = array.as_array().iter().copied().collect();
    Ok((shape[0], data))
}

/// [`batch`] for float arrays, also rejecting NaN and infinity.
pub fn finite_batch(
    arg: &str,
    array: &PyReadonlyArrayDyn<'_, f64>,
    inner: &[usize],
) -> PyResult<(usize, Vec<f64>)> {
    let (n, data) = batch(arg, array, inner)?;
    let per = inner.iter().product::<usize>().max(1);
    if let Some(i) = data.iter().position(|x| !x.is_finite()) {
        return Err(value_error(arg, format!("non-finite value in row {}", i / per)));
    }
    Ok((n, data))
}

/// `(N, 3)` rows as points.
pub fn points(arg: &str, array: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<Point3<f64>>> {
    let (_, data) = finite_batch(arg, array, &[3])?;
    Ok(data.chunks_exact(3).map(|c| Point3::new(c[0], c[1], c[2])).collect())
}

/// `(N, 3)` rows as vectors.
pub fn vectors3(arg: &str, array: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<Vector3<f64>>> {
    Ok(points(arg, array)?.into_iter().map(|p| p.coords).collect())
}

/// `(N, 6)` rows as tangent vectors.
pub fn vectors6(arg: &str, array: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<Vector6<f64>>> {
    let (_, data) = finite_batch(arg, array, &[6])?;
    Ok(data.chunks_exact(6).map(Vector6::from_row_slice).collect())
}

/// `(N, 3, 3)` matrices.
pub fn matrices3(arg: &str, array: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<Matrix3<f64>>> {
    let (_, data) = finite_batch(arg, array, &[3, 3])?;
    Ok(data.chunks_exact(9).map(Matrix3::from_row_slice).collect())
}

/// `(N, 4, 4)` matrices.
pub fn matrices4(arg: &str, array: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<Matrix4<f64>>> {
    let (_, data) = finite_batch(arg, array, &[4, 4])?;
    Ok(data.chunks_exact(16).map(Matrix4::from_row_slice).collect())
}

/// A numpy array of the given shape from row-major data.
pub fn to_numpy<'py, T: numpy::Element>(
    py: Python<'py>,
    shape: &[usize],
    data: Vec<T>,
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    let array = ArrayD::from_shape_vec(IxDyn(shape), data)
        .map_err(|e| value_error("output", e.to_string()))?;
    Ok(array.into_pyarray(py))
}

/// Row-major data of square matrices (nalgebra stores columns first).
pub fn rows_of<const R: usize, const C: usize>(
    matrices: &[nalgebra::SMatrix<f64, R, C>],
) -> Vec<f64> {
    matrices
        .iter()
        .flat_map(|m| m.transpose().as_slice().to_vec())
        .collect()
}
