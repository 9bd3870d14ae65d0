//! The `Gripper` class: named models, collision, jaw contacts and drawing geometry.

use cgdf_kin::gripper::{Gripper, JawContacts};
use cgdf_kin::limits::{MAX_COORDINATE, MAX_QUERY_POINTS};
use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::prelude::*;

use crate::convert::{count, finite_output, matrices4, to_numpy};
use crate::error::{self, value_error};
use crate::mesh::PyMesh;

type Array<'py, T> = Bound<'py, PyArrayDyn<T>>;

/// `(ok, points, inward_normals)` of [`PyGripper::contacts`].
type ContactArrays<'py> = (Array<'py, bool>, Array<'py, f64>, Array<'py, f64>);

/// A parallel-jaw gripper model (see `cgdf.kin.Gripper`).
#[pyclass(name = "Gripper", module = "cgdf._kin", frozen)]
pub struct PyGripper {
    inner: Gripper,
}

#[pymethods]
impl PyGripper {
    #[staticmethod]
    fn named(name: &str) -> PyResult<Self> {
        Gripper::named(name)
            .map(|inner| Self { inner })
            .map_err(|e| error::gripper("poses", &e))
    }

    #[getter]
    fn name(&self) -> &'static str {
        self.inner.name
    }
    #[getter]
    fn max_opening(&self) -> f64 {
        self.inner.max_opening
    }
    #[getter]
    fn contact_depth(&self) -> f64 {
        self.inner.contact_depth
    }
    /// `[(name, center, half_extents), …]`, boxes in the gripper frame.
    #[getter]
    fn parts(&self) -> Vec<(&'static str, [f64; 3], [f64; 3])> {
        self.inner
            .parts
            .iter()
            .map(|p| (p.name, p.center, p.half_extents))
            .collect()
    }

    fn swept_back(&self, distance: f64) -> PyResult<Self> {
        if !(0.0..=MAX_COORDINATE).contains(&distance) {
            return Err(value_error(
                "distance",
                format!(
                    "must be finite and >= 0 and <= MAX_COORDINATE = {MAX_COORDINATE:e} m, \
                     got {distance:?}"
                ),
            ));
        }
        Ok(Self {
            inner: self.inner.swept_back(distance),
        })
    }

    fn marker_segments<'py>(&self, py: Python<'py>) -> PyResult<Array<'py, f64>> {
        let s = self.inner.marker_segments();
        to_numpy(
            py,
            &[s.len(), 2, 3],
            s.iter().flatten().flatten().copied().collect(),
        )
    }

    fn query_points<'py>(
        &self,
        py: Python<'py>,
        n: &Bound<'py, PyAny>,
    ) -> PyResult<Array<'py, f64>> {
        let n = count("n", n, 1, MAX_QUERY_POINTS as u64)?;
        let q = self.inner.query_points(n);
        to_numpy(py, &[n, 3], q.into_iter().flatten().collect())
    }

    fn in_collision<'py>(
        &self,
        py: Python<'py>,
        mesh: &PyMesh,
        poses: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py, bool>> {
        let poses = matrices4("poses", &poses)?;
        let out = py
            .detach(|| self.inner.in_collision_batch(&mesh.inner, &poses))
            .map_err(|e| error::gripper("poses", &e))?;
        to_numpy(py, &[out.len()], out)
    }

    fn overlaps<'py>(
        &self,
        py: Python<'py>,
        poses_a: PyReadonlyArrayDyn<'py, f64>,
        poses_b: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py, bool>> {
        let a = matrices4("poses_a", &poses_a)?;
        let b = matrices4("poses_b", &poses_b)?;
        if a.len() != b.len() {
            return Err(value_error(
                "poses_b",
                format!("expected {} poses like poses_a, got {}", a.len(), b.len()),
            ));
        }
        // Name the batch holding the first bad pose.
        if let Err(e) = cgdf_kin::gripper::isometries(&a) {
            return Err(error::gripper("poses_a", &e));
        }
        let out = py
            .detach(|| self.inner.overlaps_batch(&a, &b))
            .map_err(|e| error::gripper("poses_b", &e))?;
        to_numpy(py, &[out.len()], out)
    }

    /// Returns `(ok (N,), points (N,2,3), inward_normals (N,2,3))`.
    fn contacts<'py>(
        &self,
        py: Python<'py>,
        mesh: &PyMesh,
        poses: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<ContactArrays<'py>> {
        let poses = matrices4("poses", &poses)?;
        let out: Vec<JawContacts> = py
            .detach(|| self.inner.contacts_batch(&mesh.inner, &poses))
            .map_err(|e| error::gripper("poses", &e))?;
        let n = out.len();
        let pts: Vec<f64> = out
            .iter()
            .flat_map(|c| c.points.iter().flat_map(|p| [p.x, p.y, p.z]))
            .collect();
        let nrm: Vec<f64> = out
            .iter()
            .flat_map(|c| c.inward_normals.iter().flat_map(|v| [v.x, v.y, v.z]))
            .collect();
        finite_output("poses", &pts, 6)?;
        finite_output("poses", &nrm, 6)?;
        Ok((
            to_numpy(py, &[n], out.iter().map(|c| c.ok).collect())?,
            to_numpy(py, &[n, 2, 3], pts)?,
            to_numpy(py, &[n, 2, 3], nrm)?,
        ))
    }

    fn __repr__(&self) -> String {
        format!("Gripper.named({:?})", self.inner.name)
    }
}
