//! Validation and conversion between numpy arrays and the core's types. Every error is a
//! `ValueError` (made by [`crate::error`]) that names the argument and says what was received.

use std::borrow::Cow;

use cgdf_kin::limits::{in_range, MAX_BATCH_ROWS, MAX_COORDINATE};
use nalgebra::{Matrix4, Point3, Vector3};
use numpy::ndarray::{ArrayD, IxDyn};
use numpy::{IntoPyArray, PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyOverflowError;
use pyo3::prelude::*;
use rayon::prelude::*;

use crate::error::value_error;

/// The data of an array of shape `(N, *inner)` in row-major order, borrowed from the numpy
/// buffer when it is C-contiguous (what the façade passes), copied otherwise.
pub fn rows<'a, T: Copy + numpy::Element>(
    arg: &str,
    array: &'a PyReadonlyArrayDyn<'_, T>,
    inner: &[usize],
) -> PyResult<Cow<'a, [T]>> {
    check_shape(arg, array.shape(), inner)?;
    Ok(match array.as_slice() {
        Ok(slice) => Cow::Borrowed(slice),
        // Iterating an IxDyn view is slow; only strided input takes this path.
        Err(_) => Cow::Owned(array.as_array().iter().copied().collect()),
    })
}

/// What the values of an array measure, for the message that refuses them.
#[derive(Clone, Copy)]
pub enum Values {
    /// Coordinates in metres (points, poses, contacts).
    Metres,
    /// Anything else (tangent vectors, whose rotation part is in radians).
    Plain,
}

/// [`rows`] for float arrays, also rejecting NaN, infinity and values beyond
/// ±[`MAX_COORDINATE`].
pub fn finite_rows<'a>(
    arg: &str,
    array: &'a PyReadonlyArrayDyn<'_, f64>,
    inner: &[usize],
    values: Values,
) -> PyResult<Cow<'a, [f64]>> {
    let data = rows(arg, array, inner)?;
    check_values(arg, &data, inner.iter().product::<usize>().max(1), values)?;
    Ok(data)
}

/// Rejects the first value of `data` (rows of `per` values) that is non-finite or beyond
/// ±[`MAX_COORDINATE`].
pub fn check_values(arg: &str, data: &[f64], per: usize, values: Values) -> PyResult<()> {
    let Some(i) = data
        .par_iter()
        .with_min_len(4096)
        .position_first(|&x| !in_range(x))
    else {
        return Ok(());
    };
    let row = i / per.max(1);
    Err(if data[i].is_finite() {
        let what = match values {
            Values::Metres => format!("coordinates beyond ±{MAX_COORDINATE:e} m"),
            Values::Plain => format!("values beyond ±{MAX_COORDINATE:e}"),
        };
        value_error(arg, format!("{what} (row {row}; limit MAX_COORDINATE)"))
    } else {
        value_error(arg, format!("non-finite value in row {row}"))
    })
}

fn check_shape(arg: &str, shape: &[usize], inner: &[usize]) -> PyResult<()> {
    if shape.len() != inner.len() + 1 || shape[1..] != *inner {
        let expected: Vec<String> = std::iter::once("N".to_string())
            .chain(inner.iter().map(|d| d.to_string()))
            .collect();
        return Err(value_error(
            arg,
            format!("expected shape ({}), got {:?}", expected.join(", "), shape),
        ));
    }
    if shape[0] > MAX_BATCH_ROWS {
        return Err(value_error(
            arg,
            format!(
                "{} rows exceed MAX_BATCH_ROWS = {MAX_BATCH_ROWS}; split the batch",
                shape[0]
            ),
        ));
    }
    Ok(())
}

/// A Python integer in `lo..=hi`: a `ValueError` naming `arg` when it is outside (however large),
/// a `TypeError` when it is not an integer.
pub fn count(arg: &str, value: &Bound<'_, PyAny>, lo: u64, hi: u64) -> PyResult<usize> {
    let out_of_range = || value_error(arg, format!("must be >= {lo} and <= {hi}, got {value}"));
    let n: i128 = match value.extract() {
        Ok(n) => n,
        // An int too large for i128 (pyo3 raises OverflowError): out of range all the same.
        Err(e) if e.is_instance_of::<PyOverflowError>(value.py()) => return Err(out_of_range()),
        Err(e) => return Err(e),
    };
    if n < i128::from(lo) || n > i128::from(hi) {
        return Err(out_of_range());
    }
    usize::try_from(n).map_err(|_| out_of_range())
}

/// `Err` naming `arg` and the row of the first non-finite value of `out` (rows of `per`
/// values): a guard, since within the limits the core's results from finite input are finite.
pub fn finite_output(arg: &str, out: &[f64], per: usize) -> PyResult<()> {
    match out
        .par_iter()
        .with_min_len(4096)
        .position_first(|x| !x.is_finite())
    {
        None => Ok(()),
        Some(i) => Err(value_error(
            arg,
            format!("row {}: the result is not finite", i / per.max(1)),
        )),
    }
}

/// Applies `f` to every `in_len`-float row in parallel, each writing `out_len` floats; on failure
/// the first failing row and its error.
pub fn map_rows<E: Send>(
    input: &[f64],
    in_len: usize,
    out_len: usize,
    f: impl Fn(&[f64], &mut [f64]) -> Result<(), E> + Sync + Send,
) -> Result<Vec<f64>, (usize, E)> {
    if in_len == 0 || out_len == 0 {
        return Ok(Vec::new());
    }
    let n = input.len() / in_len;
    let mut out = vec![0.0; n * out_len];
    let failed = out
        .par_chunks_mut(out_len)
        .zip(input.par_chunks(in_len))
        .enumerate()
        .with_min_len(512)
        .map(|(i, (dst, src))| f(src, dst).err().map(|e| (i, e)))
        .find_first(Option::is_some)
        .flatten();
    match failed {
        Some(row_error) => Err(row_error),
        None => Ok(out),
    }
}

/// `(N, 3)` rows as points.
pub fn points(arg: &str, array: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<Point3<f64>>> {
    let data = finite_rows(arg, array, &[3], Values::Metres)?;
    Ok(data
        .chunks_exact(3)
        .map(|c| Point3::new(c[0], c[1], c[2]))
        .collect())
}

/// `(N, 3)` rows as vectors.
pub fn vectors3(arg: &str, array: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<Vector3<f64>>> {
    Ok(points(arg, array)?.into_iter().map(|p| p.coords).collect())
}

/// `(N, 4, 4)` matrices.
pub fn matrices4(arg: &str, array: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<Matrix4<f64>>> {
    let data = finite_rows(arg, array, &[4, 4], Values::Metres)?;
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
