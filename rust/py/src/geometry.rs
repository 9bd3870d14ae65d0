//! `Mesh` and `Gripper` classes and the force-closure functions.

use cgdf_kin::force_closure::{self, Da2Quality, FrictionClosure};
use cgdf_kin::gripper::{Gripper, JawContacts};
use cgdf_kin::mesh::{Mesh, SignMethod};
use nalgebra::Vector3;
use numpy::{PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;

use crate::convert::{finite_rows, matrices4, points, rows, to_numpy, value_error, vectors3};

type Array<'py, T> = Bound<'py, PyArrayDyn<T>>;

/// A validated triangle mesh with BVH-accelerated queries (see `cgdf.kin.Mesh`).
#[pyclass(name = "Mesh", module = "cgdf._kin", frozen)]
pub struct PyMesh {
    pub inner: Mesh,
}

#[pymethods]
impl PyMesh {
    #[new]
    fn new(vertices: PyReadonlyArrayDyn<'_, f64>, faces: PyReadonlyArrayDyn<'_, i64>) -> PyResult<Self> {
        let v = rows("vertices", &vertices, &[3])?;
        let f = rows("faces", &faces, &[3])?;
        let v: Vec<[f64; 3]> = v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let f: Vec<[i64; 3]> = f.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let arg = |e: &cgdf_kin::mesh::MeshError| match e {
            cgdf_kin::mesh::MeshError::NonFiniteVertex(_) => "vertices",
            cgdf_kin::mesh::MeshError::IndexOutOfRange { .. } | cgdf_kin::mesh::MeshError::AllDegenerate(_) => "faces",
            _ => "mesh",
        };
        Mesh::new(&v, &f).map(|inner| Self { inner }).map_err(|e| value_error(arg(&e), &e))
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
        match self.inner.sign_method() {
            SignMethod::PseudoNormals => "pseudo_normals",
            SignMethod::WindingNumber => "winding_number",
        }
    }
    #[getter]
    fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        let (a, b) = self.inner.bounds();
        ([a.x, a.y, a.z], [b.x, b.y, b.z])
    }

    /// Returns `(hit (N,), distance (N,), normal (N,3), face (N,))`; misses have distance inf,
    /// normal 0 and face -1.
    #[allow(clippy::type_complexity)]
    fn ray_cast<'py>(
        &self,
        py: Python<'py>,
        origins: PyReadonlyArrayDyn<'py, f64>,
        dirs: PyReadonlyArrayDyn<'py, f64>,
        max_dist: f64,
    ) -> PyResult<(Array<'py, bool>, Array<'py, f64>, Array<'py, f64>, Array<'py, i64>)> {
        let o = points("origins", &origins)?;
        let d = vectors3("dirs", &dirs)?;
        if o.len() != d.len() {
            return Err(value_error("dirs", format!("{} rows for {} origins", d.len(), o.len())));
        }
        if let Some(i) = d.iter().position(|v| v.norm() == 0.0) {
            return Err(value_error("dirs", format!("row {i} is a zero vector")));
        }
        if max_dist.is_nan() || max_dist < 0.0 {
            return Err(value_error("max_dist", format!("must be >= 0, got {max_dist}")));
        }
        let hits = py.detach(|| {
            (0..o.len())
                .into_par_iter()
                .with_min_len(256)
                .map(|i| self.inner.ray_cast(&o[i], &d[i], max_dist))
                .collect::<Vec<_>>()
        });
        let n = hits.len();
        let hit = hits.iter().map(Option::is_some).collect();
        let dist = hits.iter().map(|h| h.map_or(f64::INFINITY, |h| h.distance)).collect();
        let normal = hits
            .iter()
            .flat_map(|h| h.map_or([0.0; 3], |h| [h.normal.x, h.normal.y, h.normal.z]))
            .collect();
        let face = hits.iter().map(|h| h.map_or(-1, |h| h.face as i64)).collect();
        Ok((
            to_numpy(py, &[n], hit)?,
            to_numpy(py, &[n], dist)?,
            to_numpy(py, &[n, 3], normal)?,
            to_numpy(py, &[n], face)?,
        ))
    }

    /// Returns `(closest (N,3), distance (N,), face (N,), inside (N,))`.
    #[allow(clippy::type_complexity)]
    fn closest_point<'py>(
        &self,
        py: Python<'py>,
        query: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<(Array<'py, f64>, Array<'py, f64>, Array<'py, i64>, Array<'py, bool>)> {
        let q = points("points", &query)?;
        let res = py.detach(|| self.inner.map_points(&q, |p| self.inner.closest_point(p)));
        let n = res.len();
        Ok((
            to_numpy(py, &[n, 3], res.iter().flat_map(|c| [c.point.x, c.point.y, c.point.z]).collect())?,
            to_numpy(py, &[n], res.iter().map(|c| c.distance).collect())?,
            to_numpy(py, &[n], res.iter().map(|c| c.face as i64).collect())?,
            to_numpy(py, &[n], res.iter().map(|c| c.inside).collect())?,
        ))
    }

    fn signed_distance<'py>(&self, py: Python<'py>, query: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Array<'py, f64>> {
        let q = points("points", &query)?;
        let d = py.detach(|| self.inner.map_points(&q, |p| self.inner.signed_distance(p)));
        to_numpy(py, &[d.len()], d)
    }

    fn contains<'py>(&self, py: Python<'py>, query: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Array<'py, bool>> {
        let q = points("points", &query)?;
        let c = py.detach(|| self.inner.map_points(&q, |p| self.inner.contains(p)));
        to_numpy(py, &[c.len()], c)
    }

    fn winding_number<'py>(&self, py: Python<'py>, query: PyReadonlyArrayDyn<'py, f64>) -> PyResult<Array<'py, f64>> {
        let q = points("points", &query)?;
        let w = py.detach(|| self.inner.map_points(&q, |p| self.inner.winding_number(p)));
        to_numpy(py, &[w.len()], w)
    }

    fn __repr__(&self) -> String {
        format!(
            "Mesh(n_vertices={}, n_faces={}, watertight={}, dropped_faces={})",
            self.inner.n_vertices(),
            self.inner.n_faces(),
            self.inner.is_watertight(),
            self.inner.dropped_faces()
        )
    }
}

/// A parallel-jaw gripper model (see `cgdf.kin.Gripper`).
#[pyclass(name = "Gripper", module = "cgdf._kin", frozen)]
pub struct PyGripper {
    inner: Gripper,
}

#[pymethods]
impl PyGripper {
    #[staticmethod]
    fn named(name: &str) -> PyResult<Self> {
        Gripper::named(name).map(|inner| Self { inner }).map_err(|e| value_error("name", e))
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
        self.inner.parts.iter().map(|p| (p.name, p.center, p.half_extents)).collect()
    }

    fn swept_back(&self, distance: f64) -> PyResult<Self> {
        if !(distance.is_finite() && distance >= 0.0) {
            return Err(value_error("distance", format!("must be finite and >= 0, got {distance}")));
        }
        Ok(Self { inner: self.inner.swept_back(distance) })
    }

    fn marker_segments<'py>(&self, py: Python<'py>) -> PyResult<Array<'py, f64>> {
        let s = self.inner.marker_segments();
        to_numpy(py, &[s.len(), 2, 3], s.iter().flatten().flatten().copied().collect())
    }

    fn query_points<'py>(&self, py: Python<'py>, n: usize) -> PyResult<Array<'py, f64>> {
        if n == 0 {
            return Err(value_error("n", "must be positive"));
        }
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
            .map_err(|e| value_error("poses", e))?;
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
            return Err(value_error("poses_b", format!("expected {} poses like poses_a, got {}", a.len(), b.len())));
        }
        let out = py
            .detach(|| self.inner.overlaps_batch(&a, &b))
            .map_err(|e| value_error("poses", e))?;
        to_numpy(py, &[out.len()], out)
    }

    /// Returns `(ok (N,), points (N,2,3), inward_normals (N,2,3))`.
    #[allow(clippy::type_complexity)]
    fn contacts<'py>(
        &self,
        py: Python<'py>,
        mesh: &PyMesh,
        poses: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<(Array<'py, bool>, Array<'py, f64>, Array<'py, f64>)> {
        let poses = matrices4("poses", &poses)?;
        let out: Vec<JawContacts> = py
            .detach(|| self.inner.contacts_batch(&mesh.inner, &poses))
            .map_err(|e| value_error("poses", e))?;
        let n = out.len();
        let pts = out.iter().flat_map(|c| c.points.iter().flat_map(|p| [p.x, p.y, p.z])).collect();
        let nrm = out
            .iter()
            .flat_map(|c| c.inward_normals.iter().flat_map(|v| [v.x, v.y, v.z]))
            .collect();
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

/// Reads `(N, k, 3)` points and normals into per-set vectors.
fn contact_sets(
    points: &PyReadonlyArrayDyn<'_, f64>,
    normals: &PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<Vec<(Vec<Vector3<f64>>, Vec<Vector3<f64>>)>> {
    let k = points.shape().get(1).copied().unwrap_or(0);
    if k == 0 {
        return Err(value_error("points", format!("expected shape (N, k, 3) with k >= 1, got {:?}", points.shape())));
    }
    let p = finite_rows("points", points, &[k, 3])?;
    let q = finite_rows("normals", normals, &[k, 3])?;
    let (n, m) = (points.shape()[0], normals.shape()[0]);
    if n != m {
        return Err(value_error("normals", format!("{m} contact sets for {n} point sets")));
    }
    let per = 3 * k;
    Ok((0..n)
        .map(|i| {
            (
                force_closure::vectors_from_rows(&p[i * per..(i + 1) * per]),
                force_closure::vectors_from_rows(&q[i * per..(i + 1) * per]),
            )
        })
        .collect())
}

fn first_error<T, E: std::fmt::Display>(results: Vec<Result<T, E>>) -> PyResult<Vec<T>> {
    let mut out = Vec::with_capacity(results.len());
    for (i, r) in results.into_iter().enumerate() {
        out.push(r.map_err(|e| value_error("normals", format!("contact set {i}: {e}")))?);
    }
    Ok(out)
}

/// DA² scores for `(N, k, 3)` contact sets: a dict of `(N,)` arrays.
#[pyfunction]
pub fn da2_qualities<'py>(
    py: Python<'py>,
    points: PyReadonlyArrayDyn<'py, f64>,
    normals: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let sets = contact_sets(&points, &normals)?;
    let res = py.detach(|| {
        sets.par_iter().map(|(p, n)| force_closure::da2_qualities(p, n)).collect::<Vec<_>>()
    });
    let q: Vec<Da2Quality> = first_error(res)?;
    let n = q.len();
    let dict = PyDict::new(py);
    let column = |f: fn(&Da2Quality) -> f64| q.iter().map(f).collect::<Vec<f64>>();
    dict.set_item("l_a", to_numpy(py, &[n], column(|x| x.l_a))?)?;
    dict.set_item("l_b", to_numpy(py, &[n], column(|x| x.l_b))?)?;
    dict.set_item("force_closure", to_numpy(py, &[n], column(|x| x.force_closure))?)?;
    dict.set_item("dexterity", to_numpy(py, &[n], column(|x| x.dexterity))?)?;
    dict.set_item("torque_optimization", to_numpy(py, &[n], column(|x| x.torque_optimization))?)?;
    dict.set_item("accepted", to_numpy(py, &[n], q.iter().map(|x| x.accepted).collect())?)?;
    Ok(dict)
}

/// Friction-cone force closure for `(N, k, 3)` contact sets: `(closure (N,), epsilon (N,),
/// rank (N,))`.
#[pyfunction]
#[pyo3(signature = (points, normals, mu, cone_edges, torque_radius=None))]
#[allow(clippy::type_complexity)]
pub fn friction_cone_closure<'py>(
    py: Python<'py>,
    points: PyReadonlyArrayDyn<'py, f64>,
    normals: PyReadonlyArrayDyn<'py, f64>,
    mu: f64,
    cone_edges: usize,
    torque_radius: Option<f64>,
) -> PyResult<(Array<'py, bool>, Array<'py, f64>, Array<'py, i64>)> {
    if !(mu >= 0.0 && mu.is_finite()) {
        return Err(value_error("mu", format!("must be a finite value >= 0, got {mu}")));
    }
    if cone_edges < 3 {
        return Err(value_error("cone_edges", format!("must be >= 3, got {cone_edges}")));
    }
    if let Some(r) = torque_radius {
        if !(r > 0.0 && r.is_finite()) {
            return Err(value_error("torque_radius", format!("must be > 0, got {r}")));
        }
    }
    let sets = contact_sets(&points, &normals)?;
    let res = py.detach(|| {
        sets.par_iter()
            .map(|(p, n)| force_closure::friction_cone_closure(p, n, mu, cone_edges, torque_radius))
            .collect::<Vec<_>>()
    });
    let q: Vec<FrictionClosure> = first_error(res)?;
    let n = q.len();
    Ok((
        to_numpy(py, &[n], q.iter().map(|x| x.force_closure).collect())?,
        to_numpy(py, &[n], q.iter().map(|x| x.epsilon).collect())?,
        to_numpy(py, &[n], q.iter().map(|x| x.rank as i64).collect())?,
    ))
}
