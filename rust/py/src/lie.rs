//! Batched SO(3)/SE(3) maps: `(N, …)` float64 arrays in, `(N, …)` arrays out. Rows are read from
//! the numpy buffer without copying and results written straight into the output, in parallel,
//! with the GIL released.

use std::convert::Infallible;

use cgdf_kin::lie::{self, LieError};
use nalgebra::{Matrix3, SMatrix, Vector3, Vector6};
use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use rayon::prelude::*;

use crate::convert::{finite_output, finite_rows, map_rows, to_numpy, Values};
use crate::error::{self, value_error};

type Array<'py> = Bound<'py, PyArrayDyn<f64>>;

/// Writes a matrix into `dst` in row-major order.
fn put<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>, dst: &mut [f64]) {
    for r in 0..R {
        for c in 0..C {
            dst[r * C + c] = m[(r, c)];
        }
    }
}

fn matrix<const R: usize, const C: usize>(src: &[f64]) -> SMatrix<f64, R, C> {
    SMatrix::<f64, R, C>::from_row_slice(src)
}

/// Errors of rows that cannot fail.
trait RowError: Send {
    fn to_py(&self, arg: &str, row: usize) -> PyErr;
}

impl RowError for Infallible {
    fn to_py(&self, _: &str, _: usize) -> PyErr {
        match *self {}
    }
}

impl RowError for LieError {
    fn to_py(&self, arg: &str, row: usize) -> PyErr {
        error::lie(arg, row, self)
    }
}

/// Runs `f` over the rows of `input` (shape `(N, *inner)`) giving an `(N, *outer)` array.
fn apply<'py, E: RowError>(
    py: Python<'py>,
    arg: &str,
    input: &PyReadonlyArrayDyn<'py, f64>,
    inner: &[usize],
    outer: &[usize],
    f: impl Fn(&[f64], &mut [f64]) -> Result<(), E> + Sync + Send,
) -> PyResult<Array<'py>> {
    let rows = finite_rows(arg, input, inner, Values::Plain)?;
    let (in_len, out_len): (usize, usize) = (inner.iter().product(), outer.iter().product());
    let out = py
        .detach(|| map_rows(&rows, in_len, out_len, f))
        .map_err(|(row, e)| e.to_py(arg, row))?;
    finite_output(arg, &out, out_len)?;
    let shape: Vec<usize> = std::iter::once(rows.len() / in_len.max(1))
        .chain(outer.iter().copied())
        .collect();
    to_numpy(py, &shape, out)
}

#[pyfunction]
pub fn so3_exp<'py>(py: Python<'py>, w: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Array<'py>> {
    apply(py, "w", &w, &[3], &[3, 3], |s, d| {
        put(&lie::so3_exp(&Vector3::from_row_slice(s)), d);
        Ok::<_, Infallible>(())
    })
}

#[pyfunction]
pub fn so3_log<'py>(py: Python<'py>, r: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Array<'py>> {
    apply(py, "R", &r, &[3, 3], &[3], |s, d| {
        d.copy_from_slice(lie::so3_log(&matrix::<3, 3>(s))?.as_slice());
        Ok::<_, LieError>(())
    })
}

#[pyfunction]
pub fn se3_exp<'py>(py: Python<'py>, xi: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Array<'py>> {
    apply(py, "xi", &xi, &[6], &[4, 4], |s, d| {
        put(&lie::se3_exp(&Vector6::from_row_slice(s)), d);
        Ok::<_, Infallible>(())
    })
}

#[pyfunction]
pub fn se3_log<'py>(py: Python<'py>, h: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Array<'py>> {
    apply(py, "H", &h, &[4, 4], &[6], |s, d| {
        d.copy_from_slice(lie::se3_log(&matrix::<4, 4>(s))?.as_slice());
        Ok::<_, LieError>(())
    })
}

#[pyfunction]
pub fn se3_inv<'py>(py: Python<'py>, h: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Array<'py>> {
    apply(py, "H", &h, &[4, 4], &[4, 4], |s, d| {
        put(&lie::se3_inv(&matrix::<4, 4>(s))?, d);
        Ok::<_, LieError>(())
    })
}

/// `A[i] · B[i]`; either batch may have length 1 and is then broadcast.
#[pyfunction]
pub fn se3_compose<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Array<'py>> {
    let ra = finite_rows("A", &a, &[4, 4], Values::Plain)?;
    let rb = finite_rows("B", &b, &[4, 4], Values::Plain)?;
    let (na, nb) = (ra.len() / 16, rb.len() / 16);
    if !(na == nb || na == 1 || nb == 1) {
        return Err(value_error(
            "B",
            format!("batch of {nb} does not broadcast against A's batch of {na}"),
        ));
    }
    // Validate each side on its own first so the error names the right argument.
    for (arg, rows) in [("A", &ra), ("B", &rb)] {
        let bad = py.detach(|| {
            rows.par_chunks(16)
                .map(|s| lie::split_transform(&matrix::<4, 4>(s)).err())
                .enumerate()
                .find_first(|(_, e)| e.is_some())
        });
        if let Some((row, Some(e))) = bad {
            return Err(error::lie(arg, row, &e));
        }
    }
    // Broadcasting as numpy does: a batch of one against a batch of 0 gives 0.
    let n = if na == 1 { nb } else { na };
    let mut out = vec![0.0; n * 16];
    // Row `i` of a batch of `len` rows, or its only row when it broadcasts.
    let row = |rows: &[f64], len: usize, i: usize| {
        let start = if len == 1 { 0 } else { 16 * i };
        rows.get(start..start + 16).map(matrix::<4, 4>)
    };
    py.detach(|| {
        out.par_chunks_mut(16)
            .enumerate()
            .with_min_len(512)
            .try_for_each(|(i, d)| {
                // Both exist: n is na or nb and the other side has n rows or one.
                let (Some(x), Some(y)) = (row(&ra, na, i), row(&rb, nb, i)) else {
                    return Err((i, LieError::NonFinite));
                };
                put(&lie::se3_compose(&x, &y).map_err(|e| (i, e))?, d);
                Ok::<_, (usize, LieError)>(())
            })
    })
    .map_err(|(row, e)| error::lie("A", row, &e))?;
    finite_output("A", &out, 16)?;
    to_numpy(py, &[n, 4, 4], out)
}

#[pyfunction]
pub fn se3_adjoint<'py>(py: Python<'py>, h: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Array<'py>> {
    apply(py, "H", &h, &[4, 4], &[6, 6], |s, d| {
        put(&lie::se3_adjoint(&matrix::<4, 4>(s))?, d);
        Ok::<_, LieError>(())
    })
}

#[pyfunction]
pub fn so3_left_jacobian<'py>(
    py: Python<'py>,
    w: PyReadonlyArrayDyn<'py, f64>,
    inverse: bool,
) -> PyResult<Array<'py>> {
    let f: fn(&Vector3<f64>) -> Matrix3<f64> = if inverse {
        lie::so3_left_jacobian_inv
    } else {
        lie::so3_left_jacobian
    };
    apply(py, "w", &w, &[3], &[3, 3], |s, d| {
        put(&f(&Vector3::from_row_slice(s)), d);
        Ok::<_, Infallible>(())
    })
}

#[pyfunction]
pub fn se3_left_jacobian<'py>(
    py: Python<'py>,
    xi: PyReadonlyArrayDyn<'py, f64>,
    inverse: bool,
) -> PyResult<Array<'py>> {
    let f = if inverse {
        lie::se3_left_jacobian_inv
    } else {
        lie::se3_left_jacobian
    };
    apply(py, "xi", &xi, &[6], &[6, 6], |s, d| {
        put(&f(&Vector6::from_row_slice(s)), d);
        Ok::<_, Infallible>(())
    })
}
