//! Batched force-closure tests of `(N, k, 3)` contact sets.

use cgdf_kin::force_closure::{self, Da2Quality, FrictionClosure};
use numpy::{PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use cgdf_kin::limits::{
    MAX_CONE_EDGES, MAX_CONTACT_WRENCHES, MAX_COORDINATE, MAX_FRICTION, MIN_TORQUE_RADIUS,
};

use crate::convert::{count, finite_output, finite_rows, to_numpy, Values};
use crate::error::{self, value_error};

type Array<'py, T> = Bound<'py, PyArrayDyn<T>>;

/// `(closure, epsilon, rank)` columns of [`friction_cone_closure`].
type ClosureColumns<'py> = (Array<'py, bool>, Array<'py, f64>, Array<'py, i64>);

/// Reads `(N, k, 3)` points and normals as flat rows with their `k`.
fn contact_rows(
    points: &PyReadonlyArrayDyn<'_, f64>,
    normals: &PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<(Vec<f64>, Vec<f64>, usize)> {
    let k = points.shape().get(1).copied().unwrap_or(0);
    if k == 0 {
        return Err(value_error(
            "points",
            format!(
                "expected shape (N, k, 3) with k >= 1, got {:?}",
                points.shape()
            ),
        ));
    }
    let p = finite_rows("points", points, &[k, 3], Values::Metres)?;
    let q = finite_rows("normals", normals, &[k, 3], Values::Plain)?;
    let (n, m) = (points.shape()[0], normals.shape()[0]);
    if n != m {
        return Err(value_error(
            "normals",
            format!("{m} contact sets for {n} point sets"),
        ));
    }
    Ok((p.into_owned(), q.into_owned(), k))
}

/// The results, or the error of the first set that failed.
fn all_ok<T>(results: Vec<Result<T, force_closure::ForceClosureError>>) -> PyResult<Vec<T>> {
    results
        .into_iter()
        .enumerate()
        .map(|(i, r)| r.map_err(|e| error::contact_set(i, &e)))
        .collect()
}

/// DA² scores for `(N, k, 3)` contact sets: a dict of `(N,)` arrays.
#[pyfunction]
pub fn da2_qualities<'py>(
    py: Python<'py>,
    points: PyReadonlyArrayDyn<'py, f64>,
    normals: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let (p, q, k) = contact_rows(&points, &normals)?;
    let q: Vec<Da2Quality> = all_ok(py.detach(|| force_closure::da2_qualities_batch(&p, &q, k)))?;
    let n = q.len();
    let scores: Vec<f64> = q
        .iter()
        .flat_map(|x| {
            [
                x.l_a,
                x.l_b,
                x.force_closure,
                x.dexterity,
                x.torque_optimization,
            ]
        })
        .collect();
    finite_output("points", &scores, 5)?;
    let dict = PyDict::new(py);
    let column = |f: fn(&Da2Quality) -> f64| q.iter().map(f).collect::<Vec<f64>>();
    dict.set_item("l_a", to_numpy(py, &[n], column(|x| x.l_a))?)?;
    dict.set_item("l_b", to_numpy(py, &[n], column(|x| x.l_b))?)?;
    dict.set_item(
        "force_closure",
        to_numpy(py, &[n], column(|x| x.force_closure))?,
    )?;
    dict.set_item("dexterity", to_numpy(py, &[n], column(|x| x.dexterity))?)?;
    dict.set_item(
        "torque_optimization",
        to_numpy(py, &[n], column(|x| x.torque_optimization))?,
    )?;
    dict.set_item(
        "accepted",
        to_numpy(py, &[n], q.iter().map(|x| x.accepted).collect())?,
    )?;
    Ok(dict)
}

/// Friction-cone force closure for `(N, k, 3)` contact sets: `(closure (N,), epsilon (N,),
/// rank (N,))`.
#[pyfunction]
#[pyo3(signature = (points, normals, mu, cone_edges, torque_radius=None))]
pub fn friction_cone_closure<'py>(
    py: Python<'py>,
    points: PyReadonlyArrayDyn<'py, f64>,
    normals: PyReadonlyArrayDyn<'py, f64>,
    mu: f64,
    cone_edges: &Bound<'py, PyAny>,
    torque_radius: Option<f64>,
) -> PyResult<ClosureColumns<'py>> {
    if !(0.0..=MAX_FRICTION).contains(&mu) {
        return Err(value_error(
            "mu",
            format!("must be a finite value >= 0 and <= MAX_FRICTION = {MAX_FRICTION}, got {mu:?}"),
        ));
    }
    let cone_edges = count("cone_edges", cone_edges, 3, MAX_CONE_EDGES as u64)?;
    if let Some(r) = torque_radius {
        if !(MIN_TORQUE_RADIUS..=MAX_COORDINATE).contains(&r) {
            return Err(value_error(
                "torque_radius",
                format!(
                    "must be in [{MIN_TORQUE_RADIUS:e}, {MAX_COORDINATE:e}] m \
                     (MIN_TORQUE_RADIUS, MAX_COORDINATE), got {r:?}"
                ),
            ));
        }
    }
    let k = points.shape().get(1).copied().unwrap_or(0);
    if k.saturating_mul(cone_edges) > MAX_CONTACT_WRENCHES {
        return Err(value_error(
            "cone_edges",
            format!(
                "{k} contacts × {cone_edges} cone edges exceed MAX_CONTACT_WRENCHES = \
                 {MAX_CONTACT_WRENCHES} per contact set"
            ),
        ));
    }
    let (p, q, k) = contact_rows(&points, &normals)?;
    let q: Vec<FrictionClosure> = all_ok(py.detach(|| {
        force_closure::friction_cone_closure_batch(&p, &q, k, mu, cone_edges, torque_radius)
    }))?;
    let n = q.len();
    let epsilon: Vec<f64> = q.iter().map(|x| x.epsilon).collect();
    finite_output("points", &epsilon, 1)?;
    Ok((
        to_numpy(py, &[n], q.iter().map(|x| x.force_closure).collect())?,
        to_numpy(py, &[n], epsilon)?,
        to_numpy(py, &[n], q.iter().map(|x| x.rank as i64).collect())?,
    ))
}
