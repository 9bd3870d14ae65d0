//! Validated triangle meshes with BVH-accelerated ray casts, closest points, signed distances
//! and point containment (parry's `TriMesh` underneath).
//!
//! The inside/outside sign is decided in one of two ways, reported by [`Mesh::sign_method`]:
//! - **pseudo-normals** (angle-weighted vertex and edge normals) when the mesh is watertight and
//!   consistently oriented: exact and as fast as the closest-point query itself;
//! - **generalised winding number** otherwise (inside where the winding number exceeds ½): robust
//!   to holes and flipped patches, but O(faces) per point.
//!
//! If a watertight mesh is oriented inside out (negative volume), its faces are flipped so that
//! normals point outward; [`Mesh::flipped`] reports it.

use std::collections::HashMap;

use nalgebra::{Point3, Vector3};
use parry3d_f64::query::{PointQueryWithLocation, Ray};
use parry3d_f64::shape::{CompositeShapeRef, TriMesh, TriMeshFlags};
use rayon::prelude::*;

/// Why vertices and faces do not make a usable mesh.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    /// No vertices or no faces were given.
    #[error("mesh is empty ({vertices} vertices, {faces} faces)")]
    Empty {
        /// Number of vertices given.
        vertices: usize,
        /// Number of faces given.
        faces: usize,
    },
    /// A vertex coordinate is NaN or infinite.
    #[error("vertex {0} has a non-finite coordinate")]
    NonFiniteVertex(usize),
    /// A face refers to a vertex that does not exist.
    #[error("face {face} refers to vertex {index}, but there are only {vertices} vertices")]
    IndexOutOfRange {
        /// The offending face.
        face: usize,
        /// The index it holds.
        index: i64,
        /// Number of vertices.
        vertices: usize,
    },
    /// Every face has (near) zero area.
    #[error("all {0} faces are degenerate (zero area)")]
    AllDegenerate(usize),
    /// More vertices or faces than a `u32` index can address.
    #[error("mesh is too large ({0} elements; at most 2^32 - 1)")]
    TooLarge(usize),
}

/// How [`Mesh::contains`] and [`Mesh::signed_distance`] decide inside from outside.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SignMethod {
    /// Angle-weighted pseudo-normals at the closest feature (watertight, oriented meshes).
    PseudoNormals,
    /// Generalised winding number > ½ (any mesh).
    WindingNumber,
}

/// The first intersection of a ray with the mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Distance along the (unit) ray direction.
    pub distance: f64,
    /// Outward unit normal of the face that was hit (not flipped toward the ray).
    pub normal: Vector3<f64>,
    /// Index of the face that was hit, in the caller's original face numbering.
    pub face: usize,
}

/// The closest surface point to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    /// The closest point on the surface.
    pub point: Point3<f64>,
    /// Unsigned distance to it.
    pub distance: f64,
    /// Face it lies on, in the caller's original face numbering.
    pub face: usize,
    /// Whether the query point is inside (by [`Mesh::sign_method`]).
    pub inside: bool,
}

/// A validated triangle mesh ready for queries. Cheap to share between threads.
pub struct Mesh {
    trimesh: TriMesh,
    /// Outward unit normal of each kept face.
    face_normals: Vec<Vector3<f64>>,
    /// Original index of each kept face.
    source_face: Vec<usize>,
    dropped_faces: usize,
    watertight: bool,
    flipped: bool,
}

impl std::fmt::Debug for Mesh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mesh")
            .field("vertices", &self.trimesh.vertices().len())
            .field("faces", &self.face_normals.len())
            .field("dropped_faces", &self.dropped_faces)
            .field("watertight", &self.watertight)
            .finish()
    }
}

/// Twice the area below which a face counts as degenerate, relative to the squared bounding-box
/// diagonal.
const DEGENERATE_RELATIVE_AREA: f64 = 1e-14;

impl Mesh {
    /// Validates vertices and faces and builds the acceleration structures.
    ///
    /// Exactly coincident vertices are merged (so that meshes stored as triangle soups, as STL
    /// is, are still recognised as watertight); faces with a repeated index or near-zero area are
    /// dropped and counted ([`Mesh::dropped_faces`]).
    ///
    /// # Errors
    /// Empty input, non-finite vertices, out-of-range indices, or no face left.
    pub fn new(vertices: &[[f64; 3]], faces: &[[i64; 3]]) -> Result<Self, MeshError> {
        if vertices.is_empty() || faces.is_empty() {
            return Err(MeshError::Empty {
                vertices: vertices.len(),
                faces: faces.len(),
            });
        }
        if vertices.len() >= u32::MAX as usize || faces.len() >= u32::MAX as usize {
            return Err(MeshError::TooLarge(vertices.len().max(faces.len())));
        }
        if let Some(i) = vertices
            .iter()
            .position(|v| v.iter().any(|c| !c.is_finite()))
        {
            return Err(MeshError::NonFiniteVertex(i));
        }
        for (f, face) in faces.iter().enumerate() {
            if let Some(&index) = face
                .iter()
                .find(|&&i| i < 0 || i as usize >= vertices.len())
            {
                return Err(MeshError::IndexOutOfRange {
                    face: f,
                    index,
                    vertices: vertices.len(),
                });
            }
        }
        let (points, remap) = merge_duplicate_vertices(vertices);
        let diag2 = bbox_diagonal_squared(&points);
        let mut kept = Vec::with_capacity(faces.len());
        let mut source_face = Vec::with_capacity(faces.len());
        for (f, face) in faces.iter().enumerate() {
            let tri = face.map(|i| remap[i as usize]);
            if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
                continue;
            }
            let n = triangle_cross(&points, tri);
            if n.norm() <= DEGENERATE_RELATIVE_AREA * diag2 {
                continue;
            }
            kept.push(tri);
            source_face.push(f);
        }
        if kept.is_empty() {
            return Err(MeshError::AllDegenerate(faces.len()));
        }
        let dropped_faces = faces.len() - kept.len();
        let watertight = is_closed_and_oriented(&kept);
        let mut flipped = false;
        if watertight && signed_volume(&points, &kept) < 0.0 {
            for tri in &mut kept {
                tri.swap(1, 2);
            }
            flipped = true;
        }
        let face_normals = kept
            .iter()
            .map(|&tri| triangle_cross(&points, tri).normalize())
            .collect();
        let flags = if watertight {
            TriMeshFlags::ORIENTED
        } else {
            TriMeshFlags::empty()
        };
        // `with_flags` only fails on an empty index list, excluded above.
        let trimesh = TriMesh::with_flags(points, kept, flags).map_err(|_| MeshError::Empty {
            vertices: vertices.len(),
            faces: 0,
        })?;
        let watertight = watertight && trimesh.pseudo_normals_if_oriented().is_some();
        Ok(Self {
            trimesh,
            face_normals,
            source_face,
            dropped_faces,
            watertight,
            flipped,
        })
    }

    /// The parry mesh (for collision queries in sibling modules).
    pub fn trimesh(&self) -> &TriMesh {
        &self.trimesh
    }

    /// Number of faces kept after dropping degenerate ones.
    pub fn n_faces(&self) -> usize {
        self.face_normals.len()
    }

    /// Number of distinct vertices after merging exact duplicates.
    pub fn n_vertices(&self) -> usize {
        self.trimesh.vertices().len()
    }

    /// Number of input faces dropped as degenerate.
    pub fn dropped_faces(&self) -> usize {
        self.dropped_faces
    }

    /// Whether every edge is shared by exactly two faces with opposite orientation.
    pub fn is_watertight(&self) -> bool {
        self.watertight
    }

    /// Whether the faces were flipped because the input was oriented inside out.
    pub fn flipped(&self) -> bool {
        self.flipped
    }

    /// How inside/outside is decided for this mesh.
    pub fn sign_method(&self) -> SignMethod {
        if self.watertight {
            SignMethod::PseudoNormals
        } else {
            SignMethod::WindingNumber
        }
    }

    /// Axis-aligned bounds `(min, max)`.
    pub fn bounds(&self) -> (Point3<f64>, Point3<f64>) {
        let aabb = self.trimesh.local_aabb();
        (aabb.mins, aabb.maxs)
    }

    /// First hit of the ray `origin + t·dir`, `0 ≤ t ≤ max_distance`; `dir` need not be unit
    /// length (it is normalised, so `t` is a distance). Returns `None` on a miss or a zero `dir`.
    pub fn ray_cast(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        max_distance: f64,
    ) -> Option<RayHit> {
        let len = dir.norm();
        if len <= 0.0 || !len.is_finite() {
            return None;
        }
        let ray = Ray::new(*origin, dir / len);
        let (tri, hit) =
            CompositeShapeRef(&self.trimesh).cast_local_ray_and_get_normal(&ray, max_distance, false)?;
        let tri = tri as usize;
        Some(RayHit {
            distance: hit.time_of_impact,
            normal: self.face_normals[tri],
            face: self.source_face[tri],
        })
    }

    /// The closest surface point to `point`, with the inside flag.
    pub fn closest_point(&self, point: &Point3<f64>) -> Closest {
        let (proj, (tri, _)) = self.trimesh.project_local_point_and_get_location(point, false);
        let inside = match self.sign_method() {
            SignMethod::PseudoNormals => proj.is_inside,
            SignMethod::WindingNumber => self.winding_number(point) > 0.5,
        };
        Closest {
            point: proj.point,
            distance: (proj.point - point).norm(),
            face: self.source_face[tri as usize],
            inside,
        }
    }

    /// Signed distance to the surface, negative inside.
    pub fn signed_distance(&self, point: &Point3<f64>) -> f64 {
        let c = self.closest_point(point);
        if c.inside {
            -c.distance
        } else {
            c.distance
        }
    }

    /// Whether `point` is inside the solid bounded by the mesh (see [`Mesh::sign_method`]).
    pub fn contains(&self, point: &Point3<f64>) -> bool {
        match self.sign_method() {
            SignMethod::PseudoNormals => {
                let (min, max) = self.bounds();
                let outside_box = (0..3).any(|i| point[i] < min[i] || point[i] > max[i]);
                !outside_box && self.closest_point(point).inside
            }
            SignMethod::WindingNumber => self.winding_number(point) > 0.5,
        }
    }

    /// Generalised winding number of the surface around `point` (1 inside a closed outward
    /// surface, 0 outside), by the solid angle of each triangle (Van Oosterom & Strackee).
    pub fn winding_number(&self, point: &Point3<f64>) -> f64 {
        let v = self.trimesh.vertices();
        let total: f64 = self
            .trimesh
            .indices()
            .iter()
            .map(|tri| {
                let a = v[tri[0] as usize] - point;
                let b = v[tri[1] as usize] - point;
                let c = v[tri[2] as usize] - point;
                let (la, lb, lc) = (a.norm(), b.norm(), c.norm());
                let det = a.dot(&b.cross(&c));
                let den = la * lb * lc + a.dot(&b) * lc + b.dot(&c) * la + c.dot(&a) * lb;
                2.0 * det.atan2(den)
            })
            .sum();
        total / (4.0 * std::f64::consts::PI)
    }

    /// Applies `f` to every point in parallel, keeping order.
    pub fn map_points<T: Send, F: Fn(&Point3<f64>) -> T + Sync + Send>(
        &self,
        points: &[Point3<f64>],
        f: F,
    ) -> Vec<T> {
        points.par_iter().with_min_len(64).map(f).collect()
    }
}

fn merge_duplicate_vertices(vertices: &[[f64; 3]]) -> (Vec<Point3<f64>>, Vec<u32>) {
    let mut index: HashMap<[u64; 3], u32> = HashMap::with_capacity(vertices.len());
    let mut points = Vec::with_capacity(vertices.len());
    let remap = vertices
        .iter()
        .map(|v| {
            // +0.0 normalises -0.0 so both hash alike.
            let key = v.map(|c| (c + 0.0).to_bits());
            *index.entry(key).or_insert_with(|| {
                points.push(Point3::new(v[0], v[1], v[2]));
                (points.len() - 1) as u32
            })
        })
        .collect();
    (points, remap)
}

fn bbox_diagonal_squared(points: &[Point3<f64>]) -> f64 {
    let mut min = points[0];
    let mut max = points[0];
    for p in points {
        min = min.inf(p);
        max = max.sup(p);
    }
    (max - min).norm_squared()
}

fn triangle_cross(points: &[Point3<f64>], tri: [u32; 3]) -> Vector3<f64> {
    let [a, b, c] = tri.map(|i| points[i as usize]);
    (b - a).cross(&(c - a))
}

/// Every directed edge appears once and its reverse once: closed, manifold, consistently oriented.
fn is_closed_and_oriented(faces: &[[u32; 3]]) -> bool {
    let mut directed: HashMap<(u32, u32), u32> = HashMap::with_capacity(faces.len() * 3);
    for tri in faces {
        for k in 0..3 {
            *directed.entry((tri[k], tri[(k + 1) % 3])).or_insert(0) += 1;
        }
    }
    directed
        .iter()
        .all(|(&(a, b), &count)| count == 1 && directed.get(&(b, a)) == Some(&1))
}

fn signed_volume(points: &[Point3<f64>], faces: &[[u32; 3]]) -> f64 {
    faces
        .iter()
        .map(|tri| {
            let [a, b, c] = tri.map(|i| points[i as usize].coords);
            a.dot(&b.cross(&c))
        })
        .sum::<f64>()
        / 6.0
}

/// An axis-aligned box mesh (12 outward triangles), for tests and fixtures.
pub fn box_mesh(half_extents: [f64; 3]) -> (Vec<[f64; 3]>, Vec<[i64; 3]>) {
    let [x, y, z] = half_extents;
    let vertices = vec![
        [-x, -y, -z],
        [x, -y, -z],
        [x, y, -z],
        [-x, y, -z],
        [-x, -y, z],
        [x, -y, z],
        [x, y, z],
        [-x, y, z],
    ];
    let faces = vec![
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [2, 3, 7],
        [2, 7, 6],
        [1, 2, 6],
        [1, 6, 5],
        [0, 4, 7],
        [0, 7, 3],
    ];
    (vertices, faces)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_box() -> Mesh {
        let (v, f) = box_mesh([0.5, 0.5, 0.5]);
        Mesh::new(&v, &f).unwrap()
    }

    #[test]
    fn box_is_watertight_and_rays_hit_the_right_faces() {
        let mesh = unit_box();
        assert!(mesh.is_watertight());
        assert_eq!(mesh.sign_method(), SignMethod::PseudoNormals);
        let hit = mesh
            .ray_cast(&Point3::new(-2.0, 0.1, 0.2), &Vector3::new(3.0, 0.0, 0.0), 10.0)
            .unwrap();
        assert!((hit.distance - 1.5).abs() < 1e-12);
        assert!((hit.normal - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!(hit.face == 10 || hit.face == 11, "face {}", hit.face);
        assert!(mesh
            .ray_cast(&Point3::new(-2.0, 0.1, 0.2), &Vector3::new(1.0, 0.0, 0.0), 1.0)
            .is_none());
        // From inside, the first hit is the exit face, reported with its outward normal.
        let hit = mesh
            .ray_cast(&Point3::origin(), &Vector3::new(0.0, 0.0, 1.0), 10.0)
            .unwrap();
        assert!((hit.distance - 0.5).abs() < 1e-12);
        assert!((hit.normal - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
    }

    #[test]
    fn signed_distance_on_a_box() {
        let mesh = unit_box();
        assert!((mesh.signed_distance(&Point3::new(0.1, 0.0, 0.0)) + 0.4).abs() < 1e-12);
        assert!((mesh.signed_distance(&Point3::new(1.5, 0.0, 0.0)) - 1.0).abs() < 1e-12);
        let corner = mesh.signed_distance(&Point3::new(1.5, 1.5, 1.5));
        assert!((corner - 3f64.sqrt()).abs() < 1e-12);
        assert!(mesh.contains(&Point3::new(0.49, -0.49, 0.0)));
        assert!(!mesh.contains(&Point3::new(0.51, 0.0, 0.0)));
    }

    #[test]
    fn winding_number_agrees_with_pseudo_normals_and_handles_holes() {
        let (v, mut f) = box_mesh([0.5, 0.5, 0.5]);
        let closed = Mesh::new(&v, &f).unwrap();
        assert!((closed.winding_number(&Point3::new(0.2, 0.1, 0.0)) - 1.0).abs() < 1e-12);
        assert!(closed.winding_number(&Point3::new(2.0, 0.1, 0.0)).abs() < 1e-12);
        f.pop(); // open one triangle of the -x face
        let open = Mesh::new(&v, &f).unwrap();
        assert!(!open.is_watertight());
        assert_eq!(open.sign_method(), SignMethod::WindingNumber);
        assert!(open.contains(&Point3::new(0.2, 0.1, 0.0)));
        assert!(!open.contains(&Point3::new(2.0, 0.1, 0.0)));
    }

    #[test]
    fn inside_out_meshes_are_flipped_and_soups_are_merged() {
        let (v, f) = box_mesh([0.5, 0.5, 0.5]);
        let reversed: Vec<[i64; 3]> = f.iter().map(|t| [t[0], t[2], t[1]]).collect();
        let mesh = Mesh::new(&v, &reversed).unwrap();
        assert!(mesh.flipped());
        assert!(mesh.contains(&Point3::origin()));
        // A triangle soup: every face has its own three vertices.
        let soup_v: Vec<[f64; 3]> = f.iter().flat_map(|t| t.map(|i| v[i as usize])).collect();
        let soup_f: Vec<[i64; 3]> = (0..f.len() as i64).map(|k| [3 * k, 3 * k + 1, 3 * k + 2]).collect();
        let soup = Mesh::new(&soup_v, &soup_f).unwrap();
        assert!(soup.is_watertight());
        assert_eq!(soup.n_vertices(), 8);
    }

    #[test]
    fn bad_meshes_are_rejected_and_degenerate_faces_dropped() {
        let (v, mut f) = box_mesh([0.5, 0.5, 0.5]);
        assert!(matches!(Mesh::new(&[], &f), Err(MeshError::Empty { .. })));
        let mut bad = v.clone();
        bad[3][1] = f64::NAN;
        assert_eq!(Mesh::new(&bad, &f).unwrap_err(), MeshError::NonFiniteVertex(3));
        let mut oob = f.clone();
        oob[5][2] = 8;
        assert!(matches!(
            Mesh::new(&v, &oob),
            Err(MeshError::IndexOutOfRange { face: 5, index: 8, .. })
        ));
        f.push([0, 0, 1]);
        f.push([0, 1, 1]);
        let mesh = Mesh::new(&v, &f).unwrap();
        assert_eq!(mesh.dropped_faces(), 2);
        assert!(mesh.is_watertight());
        assert_eq!(
            Mesh::new(&v, &[[0, 1, 1]]).unwrap_err(),
            MeshError::AllDegenerate(1)
        );
    }
}
