//! Batched SO(3)/SE(3) maps: `(N, …)` float64 arrays in, `(N, …)` arrays out, GIL released.

use cgdf_kin::lie;
use nalgebra::{Matrix3, Matrix4, Matrix6, Vector3, Vector6};
use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use rayon::prelude::*;

use crate::convert::{matrices3, matrices4, rows_of, to_numpy, value_error, vectors3, vectors6};

fn vec_data<const D: usize>(vs: &[nalgebra::SVector<f64, D>]) -> Vec<f64> {
    vs.iter().flat_map(|v| v.iter().copied()).collect()
}

/// Maps a fallible function over a batch, naming the first failing row.
fn try_map<I: Sync, O: Send, E: std::fmt::Display + Send>(
    arg: &str,
    inputs: &[I],
    f: impl Fn(&I) -> Result<O, E> + Sync + Send,
) -> PyResult<Vec<O>> {
    inputs
        .par_iter()
        .with_min_len(256)
        .map(&f)
        .collect::<Result<Vec<O>, E>>()
        .map_err(|e| {
            let row = inputs.iter().position(|x| f(x).is_err()).unwrap_or(0);
            value_error(arg, format!("row {row}: {e}"))
        })
}

fn map<I: Sync, O: Send>(inputs: &[I], f: impl Fn(&I) -> O + Sync + Send) -> Vec<O> {
    inputs.par_iter().with_min_len(256).map(f).collect()
}

#[pyfunction]
pub fn so3_exp<'py>(py: Python<'py>, w: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let w = vectors3("w", &w)?;
    let out: Vec<Matrix3<f64>> = py.detach(|| map(&w, lie::so3_exp));
    to_numpy(py, &[out.len(), 3, 3], rows_of(&out))
}

#[pyfunction]
pub fn so3_log<'py>(py: Python<'py>, r: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let r = matrices3("R", &r)?;
    let out: Vec<Vector3<f64>> = py.detach(|| try_map("R", &r, lie::so3_log))?;
    to_numpy(py, &[out.len(), 3], vec_data(&out))
}

#[pyfunction]
pub fn se3_exp<'py>(py: Python<'py>, xi: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let xi = vectors6("xi", &xi)?;
    let out: Vec<Matrix4<f64>> = py.detach(|| map(&xi, lie::se3_exp));
    to_numpy(py, &[out.len(), 4, 4], rows_of(&out))
}

#[pyfunction]
pub fn se3_log<'py>(py: Python<'py>, h: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let h = matrices4("H", &h)?;
    let out: Vec<Vector6<f64>> = py.detach(|| try_map("H", &h, lie::se3_log))?;
    to_numpy(py, &[out.len(), 6], vec_data(&out))
}

#[pyfunction]
pub fn se3_inv<'py>(py: Python<'py>, h: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let h = matrices4("H", &h)?;
    let out = py.detach(|| try_map("H", &h, lie::se3_inv))?;
    to_numpy(py, &[out.len(), 4, 4], rows_of(&out))
}

/// `A[i] · B[i]`; either batch may have length 1 and is then broadcast.
#[pyfunction]
pub fn se3_compose<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let a = matrices4("A", &a)?;
    let b = matrices4("B", &b)?;
    let n = a.len().max(b.len());
    if !(a.len() == b.len() || a.len() == 1 || b.len() == 1) {
        return Err(value_error(
            "B",
            format!("batch of {} does not broadcast against A's batch of {}", b.len(), a.len()),
        ));
    }
    // Validate each side first so the error names the right argument.
    for (arg, batch) in [("A", &a), ("B", &b)] {
        try_map(arg, batch, lie::split_transform)?;
    }
    let rows: Vec<usize> = (0..n).collect();
    let out: Vec<Matrix4<f64>> = py.detach(|| {
        try_map("A", &rows, |&i| lie::se3_compose(&a[i.min(a.len() - 1)], &b[i.min(b.len() - 1)]))
    })?;
    to_numpy(py, &[n, 4, 4], rows_of(&out))
}

#[pyfunction]
pub fn se3_adjoint<'py>(py: Python<'py>, h: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let h = matrices4("H", &h)?;
    let out: Vec<Matrix6<f64>> = py.detach(|| try_map("H", &h, lie::se3_adjoint))?;
    to_numpy(py, &[out.len(), 6, 6], rows_of(&out))
}

#[pyfunction]
pub fn so3_left_jacobian<'py>(
    py: Python<'py>,
    w: PyReadonlyArrayDyn<'py, f64>,
    inverse: bool,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let w = vectors3("w", &w)?;
    let f = if inverse { lie::so3_left_jacobian_inv } else { lie::so3_left_jacobian };
    let out: Vec<Matrix3<f64>> = py.detach(|| map(&w, f));
    to_numpy(py, &[out.len(), 3, 3], rows_of(&out))
}

#[pyfunction]
pub fn se3_left_jacobian<'py>(
    py: Python<'py>,
    xi: PyReadonlyArrayDyn<'py, f64>,
    inverse: bool,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let xi = vectors6("xi", &xi)?;
    let f = if inverse { lie::se3_left_jacobian_inv } else { lie::se3_left_jacobian };
    let out: Vec<Matrix6<f64>> = py.detach(|| map(&xi, f));
    to_numpy(py, &[out.len(), 6, 6], rows_of(&out))
}
