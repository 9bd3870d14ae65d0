//! Validated triangle meshes with BVH-accelerated ray casts, closest points, signed distances
//! and point containment.
//!
//! **Inside** means: the generalised winding number of the surface around the point exceeds ½
//! (Jacobson et al. 2013). On a closed, embedded, outward surface that is the ordinary interior;
//! it stays well defined where the surface self-intersects, where closed pieces overlap or nest,
//! and where there are holes. Every sign in this crate reads it: [`Mesh::contains`],
//! [`Mesh::signed_distance`], [`Closest::inside`], gripper containment and jaw contacts
//! ([`Mesh::ray_entry`]).
//!
//! It is evaluated two ways, so that it costs little where the mesh allows and stays right where
//! it does not ([`SignMethod`], [`Mesh::certified_faces`]):
//! - where the closest point lies on *certified* faces (closed and consistently wound around
//!   them, no other triangle touching them, winding number 0 in front and 1 behind), the
//!   angle-weighted pseudo-normal of the closest feature gives it at no extra cost;
//! - elsewhere, a hierarchical winding-number sum (Barill et al. 2018) gives it: exact near the
//!   surface, where the sign is delicate, and within about 0.01 elsewhere, where a closed
//!   surface's winding number is an integer far from the threshold. Values that land near ½
//!   anyway (on the surface, or by a hole) are settled by the exact sum.
//!
//! Pseudo-normals alone, as this module used them, assume an embedded surface. A watertight,
//! consistently wound mesh can still self-intersect: a thin wall whose inner and outer sheets
//! cross between tessellation vertices, or overlapping convex pieces. There the closest face can
//! belong to the wrong sheet and face away from the point, which called points deep inside an
//! open cavity "inside". [`Mesh::sign_audit`] checks a mesh against the exact sum.
//!
//! If a watertight mesh is oriented inside out (negative volume), its faces are flipped so that
//! normals point outward; [`Mesh::flipped`] reports it.

mod audit;
mod certify;
mod shapes;
mod topology;
mod tree;
mod triangle;

pub use audit::SignAudit;
pub use shapes::{box_mesh, thin_vase};

use nalgebra::{Point3, Vector3};
use parry3d_f64::query::Ray;
use parry3d_f64::shape::{CompositeShapeRef, TriMesh, TriMeshFlags};
use rayon::prelude::*;

use certify::Certificate;
use topology::{
    bbox_diagonal_squared, is_closed_and_oriented, merge_duplicate_vertices, signed_volume,
    triangle_cross,
};
use tree::SurfaceTree;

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
    /// A query parameter is out of range.
    #[error("{name} must be {expected}, got {value:?}")]
    Parameter {
        /// The parameter.
        name: &'static str,
        /// What it must be.
        expected: &'static str,
        /// What it was.
        value: f64,
    },
}

/// How inside/outside is evaluated for a mesh. Every method computes the same thing, winding
/// number > ½; they differ in how fast they get there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SignMethod {
    /// Every face is certified (see [`Mesh::certified_faces`]): the sign is read off the
    /// angle-weighted pseudo-normal of the closest feature, at no cost beyond the closest point.
    PseudoNormals,
    /// Some faces are certified: pseudo-normals where the closest point lies on one of them, the
    /// hierarchical winding number elsewhere (near self-intersections, overlapping or inside-out
    /// pieces).
    Mixed,
    /// No face is certified (open surfaces, or nothing clean): the generalised winding number,
    /// summed over a bounding-volume hierarchy (Barill et al. 2018): triangles near the point
    /// exactly, distant groups of triangles by a second-order expansion; values within
    /// [`AMBIGUOUS_WINDING`] of ½ are recomputed by the exact sum.
    FastWindingNumber,
}

impl SignMethod {
    /// The method's name as the Python API reports it.
    ///
    /// # Examples
    /// ```
    /// use cgdf_kin::mesh::SignMethod;
    /// assert_eq!(SignMethod::FastWindingNumber.name(), "fast_winding_number");
    /// assert_eq!(SignMethod::PseudoNormals.name(), "pseudo_normals");
    /// ```
    pub fn name(self) -> &'static str {
        match self {
            SignMethod::PseudoNormals => "pseudo_normals",
            SignMethod::Mixed => "mixed",
            SignMethod::FastWindingNumber => "fast_winding_number",
        }
    }
}

/// Winding numbers closer than this to ½ are re-evaluated exactly (O(faces)) before deciding
/// inside from outside. On a closed surface the value is an integer off the surface, so only
/// points on it or beside a hole get here.
pub const AMBIGUOUS_WINDING: f64 = 0.25;

/// A point within this fraction of the bounding-box diagonal from the surface, whose winding
/// number is ambiguous, lies on the surface and counts as inside.
const ON_SURFACE_RELATIVE: f64 = 1e-9;

/// Ray-march step past a hit, as a fraction of the bounding-box diagonal, when looking for the
/// next hit along the same ray.
const RAY_STEP_RELATIVE: f64 = 1e-9;

/// Most surface crossings [`Mesh::ray_entry`] walks through before giving up.
const MAX_RAY_CROSSINGS: usize = 64;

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

/// How a ray meets the solid (see [`Mesh::ray_entry`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RayEntry {
    /// The ray enters the solid at this surface crossing, within range.
    Enters(RayHit),
    /// It does not: the origin is already inside the solid, or the ray reaches no entry within
    /// range. Holds the first surface crossing within range, if any.
    NoEntry(Option<RayHit>),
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
    /// Whether the query point is inside (winding number > ½, see [`SignMethod`]).
    pub inside: bool,
}

/// A validated triangle mesh ready for queries. Cheap to share between threads.
pub struct Mesh {
    trimesh: TriMesh,
    tree: SurfaceTree,
    certificate: Certificate,
    /// Outward unit normal of each kept face.
    face_normals: Vec<Vector3<f64>>,
    /// Original index of each kept face.
    source_face: Vec<usize>,
    dropped_faces: usize,
    watertight: bool,
    flipped: bool,
    /// Bounding-box diagonal.
    diagonal: f64,
    /// Squared radius within which [`Mesh::contains`] looks for a certified closest face before
    /// summing the winding number.
    probe2: f64,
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

/// Twice the area (m²) below which a face counts as degenerate whatever the mesh's size: the
/// square root of the smallest normal float, so that squared lengths of face normals do not
/// underflow and normalising them cannot give NaN.
const MIN_DOUBLE_AREA: f64 = 1.5e-154;

impl Mesh {
    /// Validates vertices and faces and builds the acceleration structures.
    ///
    /// Exactly coincident vertices are merged (so that meshes stored as triangle soups, as STL
    /// is, are still recognised as watertight); faces with a repeated index or near-zero area are
    /// dropped and counted ([`Mesh::dropped_faces`]).
    ///
    /// # Arguments
    /// - `vertices`: coordinates (m).
    /// - `faces`: vertex indices, counter-clockwise seen from outside.
    ///
    /// # Errors
    /// [`MeshError::Empty`], [`MeshError::NonFiniteVertex`], [`MeshError::IndexOutOfRange`],
    /// [`MeshError::AllDegenerate`] or [`MeshError::TooLarge`].
    ///
    /// # Examples
    /// ```
    /// use cgdf_kin::mesh::{box_mesh, Mesh, MeshError};
    /// let (v, f) = box_mesh([0.1, 0.2, 0.3]);
    /// let mesh = Mesh::new(&v, &f)?;
    /// assert!(mesh.is_watertight() && mesh.n_faces() == 12);
    /// assert!(matches!(Mesh::new(&v, &[[0, 1, 8]]), Err(MeshError::IndexOutOfRange { .. })));
    /// # Ok::<(), MeshError>(())
    /// ```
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
            let area = n.norm();
            if area.is_nan() || area <= (DEGENERATE_RELATIVE_AREA * diag2).max(MIN_DOUBLE_AREA) {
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
        let face_normals: Vec<Vector3<f64>> = kept
            .iter()
            .map(|&tri| triangle_cross(&points, tri).normalize())
            .collect();
        let tree = SurfaceTree::new(&points, &kept);
        let diagonal = diag2.sqrt();
        let mean_area = kept
            .iter()
            .map(|&t| 0.5 * triangle_cross(&points, t).norm())
            .sum::<f64>()
            / kept.len() as f64;
        let certificate = if watertight {
            certify::certify(&points, &kept, &face_normals, &tree, diagonal)
        } else {
            Certificate::none(kept.len())
        };
        // `with_flags` only fails on an empty index list, excluded above.
        let trimesh = TriMesh::with_flags(points, kept, TriMeshFlags::empty()).map_err(|_| {
            MeshError::Empty {
                vertices: vertices.len(),
                faces: 0,
            }
        })?;
        Ok(Self {
            trimesh,
            tree,
            certificate,
            face_normals,
            source_face,
            dropped_faces,
            watertight,
            flipped,
            diagonal,
            probe2: 9.0 * mean_area,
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

    /// Whether every edge is shared by exactly two faces with opposite orientation. (Such a
    /// surface can still self-intersect; the sign does not rely on this.)
    pub fn is_watertight(&self) -> bool {
        self.watertight
    }

    /// Whether the faces were flipped because the input was oriented inside out.
    pub fn flipped(&self) -> bool {
        self.flipped
    }

    /// How inside/outside is decided for this mesh.
    pub fn sign_method(&self) -> SignMethod {
        match self.certificate.certified() {
            0 => SignMethod::FastWindingNumber,
            n if n == self.n_faces() => SignMethod::PseudoNormals,
            _ => SignMethod::Mixed,
        }
    }

    /// Number of faces on which the pseudo-normal sign is proven to equal the winding-number sign:
    /// no other triangle comes within 1e-9 of the bounding-box diagonal of them, none of their
    /// edges folds back, none of their vertices is pinched, and the winding number is 0 in front
    /// of them and 1 behind. A point whose closest point lies inside a certified face, on an edge
    /// between two, or on a vertex all of whose faces are certified takes the pseudo-normal sign.
    /// Only closed, consistently oriented meshes have any.
    ///
    /// # Examples
    /// ```
    /// use cgdf_kin::mesh::{box_mesh, thin_vase, Mesh, SignMethod};
    /// use nalgebra::Point3;
    /// let (v, f) = box_mesh([0.1, 0.1, 0.1]);
    /// let cube = Mesh::new(&v, &f).unwrap();
    /// assert_eq!((cube.certified_faces(), cube.sign_method()), (12, SignMethod::PseudoNormals));
    /// // A vase whose inner wall pokes through the outer one: certified only in part, and the
    /// // middle of its open cavity is outside all the same.
    /// let (v, f) = thin_vase(16, 0.003, 0.5);
    /// let vase = Mesh::new(&v, &f).unwrap();
    /// assert_eq!(vase.sign_method(), SignMethod::Mixed);
    /// assert!(vase.certified_faces() < vase.n_faces());
    /// assert!(!vase.contains(&Point3::new(0.0, 0.0, 0.3)));
    /// ```
    pub fn certified_faces(&self) -> usize {
        self.certificate.certified()
    }

    /// Axis-aligned bounds `(min, max)`.
    pub fn bounds(&self) -> (Point3<f64>, Point3<f64>) {
        let aabb = self.trimesh.local_aabb();
        (aabb.mins, aabb.maxs)
    }

    /// First hit of the ray `origin + t·dir`, `0 ≤ t ≤ max_distance`; `dir` need not be unit
    /// length (it is normalised, so `t` is a distance). Returns `None` on a miss or a zero `dir`.
    ///
    /// # Examples
    /// ```
    /// use cgdf_kin::mesh::{box_mesh, Mesh};
    /// use nalgebra::{Point3, Vector3};
    /// let (v, f) = box_mesh([0.5, 0.5, 0.5]);
    /// let mesh = Mesh::new(&v, &f).unwrap();
    /// let hit = mesh.ray_cast(&Point3::new(-2.0, 0.0, 0.0), &Vector3::x(), 10.0).unwrap();
    /// assert!((hit.distance - 1.5).abs() < 1e-12 && hit.normal == -Vector3::x());
    /// ```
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
        self.first_hit(origin, &(dir / len), max_distance)
            .map(|(_, hit)| hit)
    }

    /// First hit of the ray with unit direction `dir`, with the kept index of the face hit.
    fn first_hit(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        max_distance: f64,
    ) -> Option<(usize, RayHit)> {
        let ray = Ray::new(*origin, *dir);
        let (tri, hit) = CompositeShapeRef(&self.trimesh).cast_local_ray_and_get_normal(
            &ray,
            max_distance,
            false,
        )?;
        let tri = tri as usize;
        Some((
            tri,
            RayHit {
                distance: hit.time_of_impact,
                normal: self.face_normals[tri],
                face: self.source_face[tri],
            },
        ))
    }

    /// [`Mesh::ray_cast`] for rays `(origins[i], dirs[i])`, in parallel.
    pub fn ray_cast_batch(
        &self,
        origins: &[Point3<f64>],
        dirs: &[Vector3<f64>],
        max_distance: f64,
    ) -> Vec<Option<RayHit>> {
        origins
            .par_iter()
            .zip(dirs.par_iter())
            .with_min_len(256)
            .map(|(o, d)| self.ray_cast(o, d, max_distance))
            .collect()
    }

    /// Where the ray `origin + t·dir` (`dir` need not be unit length) first passes from outside
    /// the solid to inside it, `0 ≤ t ≤ max_distance`.
    ///
    /// The ray is followed through its surface crossings and the side of each is read from the
    /// winding number, so crossings that do not bound the solid are passed through: faces of one
    /// closed piece buried inside another, or a sheet of a self-intersecting wall that pokes out
    /// of it. On an embedded surface the entry is simply the first hit whose face looks at the ray.
    ///
    /// # Examples
    /// ```
    /// use cgdf_kin::mesh::{box_mesh, Mesh, RayEntry};
    /// use nalgebra::{Point3, Vector3};
    /// let (v, f) = box_mesh([0.5, 0.5, 0.5]);
    /// let mesh = Mesh::new(&v, &f).unwrap();
    /// let from_outside = mesh.ray_entry(&Point3::new(-2.0, 0.0, 0.0), &Vector3::x(), 10.0);
    /// assert!(matches!(from_outside, RayEntry::Enters(hit) if (hit.distance - 1.5).abs() < 1e-12));
    /// let from_inside = mesh.ray_entry(&Point3::origin(), &Vector3::x(), 10.0);
    /// assert!(matches!(from_inside, RayEntry::NoEntry(Some(exit)) if exit.normal.x > 0.0));
    /// ```
    pub fn ray_entry(
        &self,
        origin: &Point3<f64>,
        dir: &Vector3<f64>,
        max_distance: f64,
    ) -> RayEntry {
        let len = dir.norm();
        if len <= 0.0 || !len.is_finite() {
            return RayEntry::NoEntry(None);
        }
        let dir = dir / len;
        let Some((face, hit)) = self.first_hit(origin, &dir, max_distance) else {
            return RayEntry::NoEntry(None);
        };
        // The segment up to the first hit crosses nothing, so the origin is on the side of the
        // hit face it looks at: in front (winding number 0) or behind (1) a certified face, and
        // the ray enters the solid right there or starts in it.
        if self
            .certificate
            .closure_certified(face, self.trimesh.indices())
        {
            let facing = hit.normal.dot(&dir);
            if facing < 0.0 {
                return RayEntry::Enters(hit);
            }
            if facing > 0.0 {
                return RayEntry::NoEntry(Some(hit));
            }
        }
        if self.contains(origin) {
            return RayEntry::NoEntry(Some(hit));
        }
        let step = RAY_STEP_RELATIVE * self.diagonal;
        let mut current = hit;
        for _ in 0..MAX_RAY_CROSSINGS {
            let next = self.hit_after(origin, &dir, current.distance + step);
            let beyond = next.map_or(current.distance + self.diagonal, |n| {
                0.5 * (current.distance + n.distance)
            });
            if self.contains(&(origin + dir * beyond)) {
                return RayEntry::Enters(current);
            }
            match next {
                Some(n) if n.distance <= max_distance => current = n,
                _ => break,
            }
        }
        RayEntry::NoEntry(Some(hit))
    }

    /// First hit of the unit-direction ray at distance `from` or beyond, with the distance
    /// counted from `origin`.
    fn hit_after(&self, origin: &Point3<f64>, dir: &Vector3<f64>, from: f64) -> Option<RayHit> {
        self.ray_cast(&(origin + dir * from), dir, f64::INFINITY)
            .map(|h| RayHit {
                distance: h.distance + from,
                ..h
            })
    }

    /// The closest surface point to `point`, with the inside flag.
    ///
    /// # Examples
    /// ```
    /// use cgdf_kin::mesh::{box_mesh, Mesh};
    /// use nalgebra::Point3;
    /// let (v, f) = box_mesh([0.5, 0.5, 0.5]);
    /// let mesh = Mesh::new(&v, &f).unwrap();
    /// let c = mesh.closest_point(&Point3::new(0.0, 0.0, 0.4));
    /// assert!((c.point - Point3::new(0.0, 0.0, 0.5)).norm() < 1e-12);
    /// assert!((c.distance - 0.1).abs() < 1e-12 && c.inside);
    /// ```
    pub fn closest_point(&self, point: &Point3<f64>) -> Closest {
        let nearest = self.tree.closest(point);
        let distance = nearest.distance2.sqrt();
        let inside = self
            .certificate
            .inside(
                point,
                &nearest.point,
                nearest.face,
                nearest.feature,
                self.trimesh.indices(),
                &self.face_normals,
            )
            .unwrap_or_else(|| self.inside_given_distance(point, Some(distance)));
        Closest {
            point: nearest.point,
            distance,
            face: self.source_face[nearest.face],
            inside,
        }
    }

    /// Signed distance to the surface, negative inside.
    ///
    /// # Examples
    /// ```
    /// use cgdf_kin::mesh::{box_mesh, Mesh};
    /// use nalgebra::Point3;
    /// let (v, f) = box_mesh([0.5, 0.5, 0.5]);
    /// let mesh = Mesh::new(&v, &f).unwrap();
    /// assert!((mesh.signed_distance(&Point3::new(0.1, 0.0, 0.0)) + 0.4).abs() < 1e-12);
    /// assert!((mesh.signed_distance(&Point3::new(1.5, 0.0, 0.0)) - 1.0).abs() < 1e-12);
    /// ```
    pub fn signed_distance(&self, point: &Point3<f64>) -> f64 {
        let c = self.closest_point(point);
        if c.inside {
            -c.distance
        } else {
            c.distance
        }
    }

    /// Whether `point` is inside the solid: winding number > ½ (see [`SignMethod`]). Points on
    /// the surface count as inside where their winding number is ambiguous.
    ///
    /// # Examples
    /// ```
    /// use cgdf_kin::mesh::{box_mesh, Mesh};
    /// use nalgebra::Point3;
    /// let (v, f) = box_mesh([0.5, 0.5, 0.5]);
    /// let mesh = Mesh::new(&v, &f).unwrap();
    /// assert!(mesh.contains(&Point3::new(0.49, -0.49, 0.0)));
    /// assert!(!mesh.contains(&Point3::new(0.51, 0.0, 0.0)));
    /// ```
    pub fn contains(&self, point: &Point3<f64>) -> bool {
        if self.watertight {
            // A closed surface has winding number 0 on the unbounded side, which holds everything
            // outside its box.
            let (min, max) = self.bounds();
            if (0..3).any(|i| point[i] < min[i] || point[i] > max[i]) {
                return false;
            }
        }
        if self.certificate.certified() > 0 {
            // Close to the surface a certified closest face answers faster than the sum, whose
            // cost grows as the point nears the surface.
            if let Some(nearest) = self.tree.closest_within(point, self.probe2) {
                if let Some(inside) = self.certificate.inside(
                    point,
                    &nearest.point,
                    nearest.face,
                    nearest.feature,
                    self.trimesh.indices(),
                    &self.face_normals,
                ) {
                    return inside;
                }
            }
        }
        self.inside_given_distance(point, None)
    }

    /// The sign decision, reusing the distance to the surface when the caller has it.
    fn inside_given_distance(&self, point: &Point3<f64>, distance: Option<f64>) -> bool {
        let w = self.tree.winding_number(point);
        if (w - 0.5).abs() > AMBIGUOUS_WINDING {
            return w > 0.5;
        }
        let distance = distance.unwrap_or_else(|| self.tree.closest(point).distance2.sqrt());
        distance <= ON_SURFACE_RELATIVE * self.diagonal
            || self.tree.winding_number_exact(point) > 0.5
    }

    /// Generalised winding number of the surface around `point` (1 inside a closed outward
    /// surface, 0 outside), summed exactly over every triangle (Van Oosterom & Strackee solid
    /// angles): O(faces).
    ///
    /// # Examples
    /// ```
    /// use cgdf_kin::mesh::{box_mesh, Mesh};
    /// use nalgebra::Point3;
    /// let (v, f) = box_mesh([0.5, 0.5, 0.5]);
    /// let mesh = Mesh::new(&v, &f).unwrap();
    /// assert!((mesh.winding_number(&Point3::new(0.2, 0.1, 0.0)) - 1.0).abs() < 1e-12);
    /// assert!(mesh.winding_number(&Point3::new(2.0, 0.1, 0.0)).abs() < 1e-12);
    /// ```
    pub fn winding_number(&self, point: &Point3<f64>) -> f64 {
        self.tree.winding_number_exact(point)
    }

    /// The generalised winding number by the hierarchical expansion that [`Mesh::contains`]
    /// uses: O(log faces), exact close to the surface, within a few thousandths of
    /// [`Mesh::winding_number`] elsewhere.
    ///
    /// # Examples
    /// ```
    /// use cgdf_kin::mesh::{box_mesh, Mesh};
    /// use nalgebra::Point3;
    /// let (v, f) = box_mesh([0.5, 0.5, 0.5]);
    /// let mesh = Mesh::new(&v, &f).unwrap();
    /// let p = Point3::new(0.3, -0.2, 0.1);
    /// assert!((mesh.fast_winding_number(&p) - mesh.winding_number(&p)).abs() < 1e-3);
    /// ```
    pub fn fast_winding_number(&self, point: &Point3<f64>) -> f64 {
        self.tree.winding_number(point)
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
        assert_eq!(mesh.certified_faces(), 12);
        let hit = mesh
            .ray_cast(
                &Point3::new(-2.0, 0.1, 0.2),
                &Vector3::new(3.0, 0.0, 0.0),
                10.0,
            )
            .unwrap();
        assert!((hit.distance - 1.5).abs() < 1e-12);
        assert!((hit.normal - Vector3::new(-1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!(hit.face == 10 || hit.face == 11, "face {}", hit.face);
        assert!(mesh
            .ray_cast(
                &Point3::new(-2.0, 0.1, 0.2),
                &Vector3::new(1.0, 0.0, 0.0),
                1.0
            )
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
        // On a face: inside (the boundary belongs to the solid).
        assert!(mesh.contains(&Point3::new(0.5, 0.1, 0.2)));
        assert!(mesh.signed_distance(&Point3::new(0.5, 0.1, 0.2)).abs() < 1e-15);
    }

    #[test]
    fn winding_number_handles_holes() {
        let (v, mut f) = box_mesh([0.5, 0.5, 0.5]);
        let closed = Mesh::new(&v, &f).unwrap();
        assert!((closed.winding_number(&Point3::new(0.2, 0.1, 0.0)) - 1.0).abs() < 1e-12);
        assert!(closed.winding_number(&Point3::new(2.0, 0.1, 0.0)).abs() < 1e-12);
        f.pop(); // open one triangle of the -x face
        let open = Mesh::new(&v, &f).unwrap();
        assert!(!open.is_watertight());
        assert!(open.contains(&Point3::new(0.2, 0.1, 0.0)));
        assert!(!open.contains(&Point3::new(2.0, 0.1, 0.0)));
        // Right in front of the hole the winding number is near ½: settled by the exact sum.
        let by_hole = Point3::new(-0.52, 0.1, -0.1);
        let w = open.winding_number(&by_hole);
        assert!((w - 0.5).abs() < AMBIGUOUS_WINDING, "{w}");
        assert_eq!(open.contains(&by_hole), w > 0.5);
    }

    #[test]
    fn ray_entry_passes_through_sheets_that_do_not_bound_the_solid() {
        // A box, a small box buried in it and an inside-out box in front of it (winding number
        // −1 inside, so not solid). Only the big box's faces bound the solid.
        let (mut v, mut f) = box_mesh([0.5, 0.5, 0.5]);
        let (v2, f2) = box_mesh([0.2, 0.2, 0.2]);
        for (shift, inverted) in [(-0.25, false), (-1.0, true)] {
            let off = v.len() as i64;
            v.extend(v2.iter().map(|p| [p[0] + shift, p[1], p[2]]));
            f.extend(f2.iter().map(|t| {
                let t = t.map(|i| i + off);
                if inverted {
                    [t[0], t[2], t[1]]
                } else {
                    t
                }
            }));
        }
        let mesh = Mesh::new(&v, &f).unwrap();
        assert!(mesh.is_watertight() && !mesh.flipped());
        let ray = |x: f64| mesh.ray_entry(&Point3::new(x, 0.05, 0.05), &Vector3::x(), 10.0);
        // The first hit is the inverted box's face at x = -1.2, whose normal points along the ray.
        let first = mesh
            .ray_cast(&Point3::new(-2.0, 0.05, 0.05), &Vector3::x(), 10.0)
            .unwrap();
        assert!((first.distance - 0.8).abs() < 1e-12 && first.normal.x > 0.0);
        match ray(-2.0) {
            RayEntry::Enters(h) => assert!((h.distance - 1.5).abs() < 1e-12, "{h:?}"),
            other => panic!("{other:?}"),
        }
        assert!(!mesh.contains(&Point3::new(-1.0, 0.05, 0.05)));
        // Starting inside, or with the big box out of range: no entry.
        assert!(matches!(ray(-0.3), RayEntry::NoEntry(Some(_))));
        assert!(matches!(ray(0.7), RayEntry::NoEntry(None)));
        assert!(matches!(
            mesh.ray_entry(&Point3::new(-2.0, 0.05, 0.05), &Vector3::x(), 1.0),
            RayEntry::NoEntry(Some(h)) if (h.distance - 0.8).abs() < 1e-12
        ));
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
        let soup_f: Vec<[i64; 3]> = (0..f.len() as i64)
            .map(|k| [3 * k, 3 * k + 1, 3 * k + 2])
            .collect();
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
        assert_eq!(
            Mesh::new(&bad, &f).unwrap_err(),
            MeshError::NonFiniteVertex(3)
        );
        let mut oob = f.clone();
        oob[5][2] = 8;
        assert!(matches!(
            Mesh::new(&v, &oob),
            Err(MeshError::IndexOutOfRange {
                face: 5,
                index: 8,
                ..
            })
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
