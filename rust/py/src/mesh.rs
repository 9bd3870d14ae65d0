//! The `Mesh` class: validated construction, batched queries, the sign audit.

use cgdf_kin::limits::{first_beyond, MAX_AUDIT_PROBES, MAX_COORDINATE};
use cgdf_kin::mesh::Mesh;
use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{count, finite_output, points, rows, to_numpy, vectors3};
use crate::error::{self, value_error};

type Array<'py, T> = Bound<'py, PyArrayDyn<T>>;

/// `(hit, distance, normal, face)` of [`PyMesh::ray_cast`].
type RayArrays<'py> = (
    Array<'py, bool>,
    Array<'py, f64>,
    Array<'py, f64>,
    Array<'py, i64>,
);

/// `(closest, distance, face, inside)` of [`PyMesh::closest_point`].
type ClosestArrays<'py> = (
    Array<'py, f64>,
    Array<'py, f64>,
    Array<'py, i64>,
    Array<'py, bool>,
);

/// A validated triangle mesh with BVH-accelerated queries (see `cgdf.kin.Mesh`).
#[pyclass(name = "Mesh", module = "cgdf._kin", frozen)]
pub struct PyMesh {
    pub inner: Mesh,
}

impl PyMesh {
    /// Runs `f` on every row of `(N, 3)` `query` with the GIL released; an `(N,)` array.
    fn per_point<'py, T: numpy::Element + Send>(
        &self,
        py: Python<'py>,
        query: &PyReadonlyArrayDyn<'py, f64>,
        f: impl Fn(&Mesh, &nalgebra::Point3<f64>) -> T + Sync + Send,
    ) -> PyResult<Array<'py, T>> {
        let out = self.per_point_vec(py, query, f)?;
        to_numpy(py, &[out.len()], out)
    }

    /// [`PyMesh::per_point`] for float results, which must be finite.
    fn per_point_finite<'py>(
        &self,
        py: Python<'py>,
        query: &PyReadonlyArrayDyn<'py, f64>,
        f: impl Fn(&Mesh, &nalgebra::Point3<f64>) -> f64 + Sync + Send,
    ) -> PyResult<Array<'py, f64>> {
        let out = self.per_point_vec(py, query, f)?;
        finite_output("points", &out, 1)?;
        to_numpy(py, &[out.len()], out)
    }

    fn per_point_vec<T: Send>(
        &self,
        py: Python<'_>,
        query: &PyReadonlyArrayDyn<'_, f64>,
        f: impl Fn(&Mesh, &nalgebra::Point3<f64>) -> T + Sync + Send,
    ) -> PyResult<Vec<T>> {
        let q = points("points", query)?;
        Ok(py.detach(|| self.inner.map_points(&q, |p| f(&self.inner, p))))
    }
}

#[pymethods]
impl PyMesh {
    #[new]
    fn new(
        vertices: PyReadonlyArrayDyn<'_, f64>,
        faces: PyReadonlyArrayDyn<'_, i64>,
    ) -> PyResult<Self> {
        let v = rows("vertices", &vertices, &[3])?;
        // NaN and infinity are left to `Mesh::new`, which names the vertex.
        if let Some(i) = first_beyond(&v) {
            return Err(value_error(
                "vertices",
                format!(
                    "coordinates beyond ±{MAX_COORDINATE:e} m (row {}; limit MAX_COORDINATE)",
                    i / 3
                ),
            ));
        }
        let f = rows("faces", &faces, &[3])?;
        let v: Vec<[f64; 3]> = v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let f: Vec<[i64; 3]> = f.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let inner = vertices
            .py()
            .detach(|| Mesh::new(&v, &f))
            .map_err(|e| error::mesh(&e))?;
        Ok(Self { inner })
    }

    #[getter]
    fn n_faces(&self) -> usize {
        self.inner.n_faces()
    }
    #[getter]
    fn n_vertices(&self) -> usize {
        self.inner.n_vertices()
    }
    #[getter]
    fn dropped_faces(&self) -> usize {
        self.inner.dropped_faces()
    }
    #[getter]
    fn is_watertight(&self) -> bool {
        self.inner.is_watertight()
    }
    #[getter]
    fn flipped(&self) -> bool {
        self.inner.flipped()
    }
    #[getter]
    fn sign_method(&self) -> &'static str {
        self.inner.sign_method().name()
    }
    #[getter]
    fn certified_faces(&self) -> usize {
        self.inner.certified_faces()
    }
    #[getter]
    fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        let (a, b) = self.inner.bounds();
        ([a.x, a.y, a.z], [b.x, b.y, b.z])
    }

    /// Returns `(hit (N,), distance (N,), normal (N,3), face (N,))`; misses have distance inf,
    /// normal 0 and face -1.
    fn ray_cast<'py>(
        &self,
        py: Python<'py>,
        origins: PyReadonlyArrayDyn<'py, f64>,
        dirs: PyReadonlyArrayDyn<'py, f64>,
        max_dist: f64,
    ) -> PyResult<RayArrays<'py>> {
        let o = points("origins", &origins)?;
        let d = vectors3("dirs", &dirs)?;
        if o.len() != d.len() {
            return Err(value_error(
                "dirs",
                format!("{} rows for {} origins", d.len(), o.len()),
            ));
        }
        if let Some(i) = d.iter().position(|v| v.norm() == 0.0) {
            return Err(value_error("dirs", format!("row {i} is a zero vector")));
        }
        if max_dist.is_nan() || max_dist < 0.0 {
            return Err(value_error(
                "max_dist",
                format!("must be >= 0, got {max_dist:?}"),
            ));
        }
        let hits = py.detach(|| self.inner.ray_cast_batch(&o, &d, max_dist));
        let n = hits.len();
        let hit = hits.iter().map(Option::is_some).collect();
        // Misses are infinitely far by design; hits must be finite.
        let found: Vec<f64> = hits.iter().flatten().map(|h| h.distance).collect();
        finite_output("origins", &found, 1)?;
        let dist = hits
            .iter()
            .map(|h| h.map_or(f64::INFINITY, |h| h.distance))
            .collect();
        let normal: Vec<f64> = hits
            .iter()
            .flat_map(|h| h.map_or([0.0; 3], |h| [h.normal.x, h.normal.y, h.normal.z]))
            .collect();
        finite_output("origins", &normal, 3)?;
        let face = hits
            .iter()
            .map(|h| h.map_or(-1, |h| h.face as i64))
            .collect();
        Ok((
            to_numpy(py, &[n], hit)?,
            to_numpy(py, &[n], dist)?,
            to_numpy(py, &[n, 3], normal)?,
            to_numpy(py, &[n], face)?,
        ))
    }

    /// Returns `(closest (N,3), distance (N,), face (N,), inside (N,))`.
    fn closest_point<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<ClosestArrays<'py>> {
        let q = crate::convert::points("points", &points)?;
        let res = py.detach(|| self.inner.map_points(&q, |p| self.inner.closest_point(p)));
        let n = res.len();
        let closest: Vec<f64> = res
            .iter()
            .flat_map(|c| [c.point.x, c.point.y, c.point.z, c.distance])
            .collect();
        finite_output("points", &closest, 4)?;
        Ok((
            to_numpy(
                py,
                &[n, 3],
                res.iter()
                    .flat_map(|c| [c.point.x, c.point.y, c.point.z])
                    .collect(),
            )?,
            to_numpy(py, &[n], res.iter().map(|c| c.distance).collect())?,
            to_numpy(py, &[n], res.iter().map(|c| c.face as i64).collect())?,
            to_numpy(py, &[n], res.iter().map(|c| c.inside).collect())?,
        ))
    }

    fn signed_distance<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py, f64>> {
        self.per_point_finite(py, &points, Mesh::signed_distance)
    }

    fn contains<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py, bool>> {
        self.per_point(py, &points, Mesh::contains)
    }

    fn winding_number<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py, f64>> {
        self.per_point_finite(py, &points, Mesh::winding_number)
    }

    fn fast_winding_number<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Array<'py, f64>> {
        self.per_point_finite(py, &points, Mesh::fast_winding_number)
    }

    /// The sign audit as a dict (see `cgdf.kin.Mesh.sign_audit`).
    fn sign_audit<'py>(
        &self,
        py: Python<'py>,
        n_points: &Bound<'py, PyAny>,
        seed: &Bound<'py, PyAny>,
        band: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let n_points = count("n_points", n_points, 1, MAX_AUDIT_PROBES as u64)?;
        let seed = count("seed", seed, 0, u64::MAX)? as u64;
        let a = py
            .detach(|| self.inner.sign_audit(n_points, seed, band))
            .map_err(|e| error::mesh(&e))?;
        let dict = PyDict::new(py);
        dict.set_item("method", a.method.name())?;
        dict.set_item("certified_faces", self.inner.certified_faces())?;
        dict.set_item("n_faces", self.inner.n_faces())?;
        dict.set_item("drawn", a.drawn)?;
        dict.set_item("probes", a.probes)?;
        dict.set_item("disagreements", a.disagreements)?;
        dict.set_item("inside", a.inside)?;
        dict.set_item("ambiguous", a.ambiguous)?;
        dict.set_item("worst_distance", a.worst_distance)?;
        dict.set_item("max_winding_error", a.max_winding_error)?;
        Ok(dict)
    }

    fn __repr__(&self) -> String {
        format!(
            "Mesh(n_vertices={}, n_faces={}, watertight={}, dropped_faces={}, sign_method={:?})",
            self.inner.n_vertices(),
            self.inner.n_faces(),
            self.inner.is_watertight(),
            self.inner.dropped_faces(),
            self.inner.sign_method().name(),
        )
    }
}
