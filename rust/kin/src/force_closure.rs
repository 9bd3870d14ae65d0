//! Force-closure algebra for k point contacts with inward unit normals (k = 4 for two grippers).
//!
//! Two tests live here:
//! - [`da2_qualities`]: the estimator the DA² dataset uses (after Liu et al. 2021), which
//!   approximates each contact force by its normal: grasp matrix `G = [I … I; [p₁]× … [p_k]×]`,
//!   `l_b = ‖G n‖²` (net wrench of unit normal forces), `l_a = Σ ReLU(ε − λ(GGᵀ))²` (a rank test),
//!   `Force_closure = 1 − l_b`, `Dexterity = 2 / √λ_max(GGᵀ)`.
//!   At gripper scale the rank test is inert: four contacts within two 8.5 cm jaws have a scatter
//!   about any line of at most ~0.007 m², below ε = 0.01 m², so `λ_min(GGᵀ) < ε` always and
//!   `l_a < 6e-4` never rejects anything. We keep it for label compatibility and rely on
//!   [`friction_cone_closure`] for the real test.
//! - [`friction_cone_closure`]: Coulomb friction cones linearised by `m` edges; the grasp is
//!   force closure when the origin lies strictly inside the convex hull of the primitive contact
//!   wrenches, and the Ferrari–Canny ε (radius of the largest origin-centred ball in that hull) is
//!   its quality. Torques are divided by a torque radius so force and torque are commensurate.

use nalgebra::{DMatrix, Matrix6, SymmetricEigen, Vector3, Vector6};
use rayon::prelude::*;

use crate::hull::convex_hull_6d;
use crate::lie::hat;
use crate::limits::{MAX_CONE_EDGES, MAX_CONTACT_WRENCHES, MAX_FRICTION, MIN_TORQUE_RADIUS};

/// The rank threshold ε of the DA² estimator (m²).
pub const DA2_RANK_EPSILON: f64 = 0.01;

/// DA²-style scores of one contact set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Da2Quality {
    /// Rank penalty `Σ ReLU(ε − λ_k(GGᵀ))²`.
    pub l_a: f64,
    /// Net-wrench penalty `‖G n‖²`.
    pub l_b: f64,
    /// `1 − l_b`, DA²'s `Force_closure`.
    pub force_closure: f64,
    /// `2 / √λ_max(GGᵀ)`, DA²'s `Dexterity` (1 when the contacts centre on the origin).
    pub dexterity: f64,
    /// `½ + ½ |v_z| / ‖v_force‖` for the eigenvector `v` of `λ_max(GGᵀ)`: how much the stiffest
    /// wrench direction aligns with the vertical. DA² reads a row of the eigenvector matrix with
    /// an arbitrary sign (a noisy value); we read the column and take the sign-free magnitude.
    pub torque_optimization: f64,
    /// DA²'s acceptance `l_a < ε` and `l_b < 1`. (DA² also rejects a product of exactly zero,
    /// which only throws away perfect grasps; we do not.)
    pub accepted: bool,
}

/// Friction-cone force-closure result of one contact set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionClosure {
    /// Origin strictly inside the hull of the primitive wrenches.
    pub force_closure: bool,
    /// Ferrari–Canny ε when in force closure; otherwise the (non-positive) signed margin of the
    /// most violated hull facet, or 0 when the wrenches do not span the 6-D wrench space.
    pub epsilon: f64,
    /// Rank of the primitive wrench set (6 is needed for closure).
    pub rank: usize,
}

/// Why a force-closure computation failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ForceClosureError {
    /// Points and normals differ in count, or there are none.
    #[error("need the same positive number of points and normals, got {points} and {normals}")]
    Count {
        /// Number of points.
        points: usize,
        /// Number of normals.
        normals: usize,
    },
    /// A value is NaN or infinite, or a normal has zero length.
    #[error("contact {0} has a non-finite coordinate or a zero normal")]
    BadContact(usize),
    /// Parameters out of range.
    #[error("invalid parameter: {0}")]
    Parameter(String),
}

fn validate(points: &[Vector3<f64>], normals: &[Vector3<f64>]) -> Result<(), ForceClosureError> {
    if points.is_empty() || points.len() != normals.len() {
        return Err(ForceClosureError::Count {
            points: points.len(),
            normals: normals.len(),
        });
    }
    for (i, (p, n)) in points.iter().zip(normals).enumerate() {
        let finite = p.iter().chain(n.iter()).all(|x| x.is_finite());
        if !finite || n.norm() < 1e-12 {
            return Err(ForceClosureError::BadContact(i));
        }
    }
    Ok(())
}

/// `G Gᵀ` for the grasp matrix `G = [I … I; [p₁]× … [p_k]×]` (6×6, symmetric).
fn grasp_gram(points: &[Vector3<f64>]) -> Matrix6<f64> {
    let mut gram = Matrix6::zeros();
    for p in points {
        let px = hat(p);
        let mut block = nalgebra::Matrix6x3::zeros();
        block
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&nalgebra::Matrix3::identity());
        block.fixed_view_mut::<3, 3>(3, 0).copy_from(&px);
        gram += block * block.transpose();
    }
    gram
}

/// DA²'s force-closure, dexterity and torque scores (see the module docs).
///
/// # Errors
/// [`ForceClosureError::Count`] or [`ForceClosureError::BadContact`].
///
/// # Examples
/// ```
/// use cgdf_kin::force_closure::da2_qualities;
/// use nalgebra::Vector3;
/// // Two antipodal contacts: no net force or torque from the normals.
/// let points = [Vector3::new(-0.03, 0.0, 0.0), Vector3::new(0.03, 0.0, 0.0)];
/// let normals = [Vector3::x(), -Vector3::x()];
/// let q = da2_qualities(&points, &normals).unwrap();
/// assert!(q.l_b < 1e-24 && q.accepted);
/// ```
pub fn da2_qualities(
    points: &[Vector3<f64>],
    inward_normals: &[Vector3<f64>],
) -> Result<Da2Quality, ForceClosureError> {
    validate(points, inward_normals)?;
    let mut force = Vector3::zeros();
    let mut torque = Vector3::zeros();
    for (p, n) in points.iter().zip(inward_normals) {
        let n = n.normalize();
        force += n;
        torque += p.cross(&n);
    }
    let l_b = force.norm_squared() + torque.norm_squared();
    let eig = SymmetricEigen::new(grasp_gram(points));
    let l_a: f64 = eig
        .eigenvalues
        .iter()
        .map(|&l| (DA2_RANK_EPSILON - l).max(0.0).powi(2))
        .sum();
    let imax = eig.eigenvalues.imax();
    let lambda_max = eig.eigenvalues[imax];
    let v: Vector6<f64> = eig.eigenvectors.column(imax).into_owned();
    let force_part = v.fixed_rows::<3>(0).norm();
    let torque_optimization = if force_part > 1e-12 {
        0.5 + 0.5 * v[2].abs() / force_part
    } else {
        0.5
    };
    Ok(Da2Quality {
        l_a,
        l_b,
        force_closure: 1.0 - l_b,
        dexterity: 2.0 / lambda_max.sqrt(),
        torque_optimization,
        accepted: l_a < DA2_RANK_EPSILON && l_b < 1.0,
    })
}

/// Two unit vectors completing `n` (unit) to a right-handed orthonormal basis.
fn tangent_basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let helper = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let t1 = n.cross(&helper).normalize();
    (t1, n.cross(&t1))
}

/// Primitive wrenches `[f; (p × f)/ρ]` of the linearised friction cones, one per cone edge,
/// with unit normal force component (`f = n + μ (cos φ t₁ + sin φ t₂)`).
pub fn primitive_wrenches(
    points: &[Vector3<f64>],
    inward_normals: &[Vector3<f64>],
    mu: f64,
    cone_edges: usize,
    torque_radius: f64,
) -> Vec<Vector6<f64>> {
    let mut out = Vec::with_capacity(points.len() * cone_edges);
    for (p, n) in points.iter().zip(inward_normals) {
        let n = n.normalize();
        let (t1, t2) = tangent_basis(&n);
        for j in 0..cone_edges {
            let phi = std::f64::consts::TAU * j as f64 / cone_edges as f64;
            let f = n + (t1 * phi.cos() + t2 * phi.sin()) * mu;
            let tau = p.cross(&f) / torque_radius;
            out.push(Vector6::new(f.x, f.y, f.z, tau.x, tau.y, tau.z));
        }
    }
    out
}

/// Friction-cone force closure with the Ferrari–Canny ε (see the module docs).
///
/// `torque_radius` (m) scales torques; `None` uses the largest contact distance from the origin
/// (the object frame's centre), which makes ε independent of object scale.
///
/// # Errors
/// Bad contacts, `mu` outside `[0, MAX_FRICTION]`, cone edges outside `[3, MAX_CONE_EDGES]`,
/// more than [`MAX_CONTACT_WRENCHES`] contacts × cone edges, or a torque radius below
/// [`MIN_TORQUE_RADIUS`] (see [`crate::limits`]).
///
/// # Examples
/// ```
/// use cgdf_kin::force_closure::friction_cone_closure;
/// use nalgebra::Vector3;
/// // Two jaws squeezing a bar near each end: four contacts in closure with friction, not without.
/// let points = [[-0.2f64, -0.02], [-0.2, 0.02], [0.2, -0.02], [0.2, 0.02]]
///     .map(|[x, y]| Vector3::new(x, y, 0.0));
/// let normals = points.map(|p| Vector3::new(0.0, -p.y.signum(), 0.0));
/// let with = friction_cone_closure(&points, &normals, 0.5, 8, None).unwrap();
/// let without = friction_cone_closure(&points, &normals, 0.0, 8, None).unwrap();
/// assert!(with.force_closure && with.epsilon > 0.0 && with.rank == 6);
/// assert!(!without.force_closure);
/// ```
pub fn friction_cone_closure(
    points: &[Vector3<f64>],
    inward_normals: &[Vector3<f64>],
    mu: f64,
    cone_edges: usize,
    torque_radius: Option<f64>,
) -> Result<FrictionClosure, ForceClosureError> {
    validate(points, inward_normals)?;
    if !(0.0..=MAX_FRICTION).contains(&mu) {
        return Err(ForceClosureError::Parameter(format!(
            "mu must be >= 0 and <= {MAX_FRICTION}, got {mu:?}"
        )));
    }
    if !(3..=MAX_CONE_EDGES).contains(&cone_edges) {
        return Err(ForceClosureError::Parameter(format!(
            "cone_edges must be >= 3 and <= {MAX_CONE_EDGES}, got {cone_edges}"
        )));
    }
    if points.len().saturating_mul(cone_edges) > MAX_CONTACT_WRENCHES {
        return Err(ForceClosureError::Parameter(format!(
            "{} contacts × {cone_edges} cone edges exceed {MAX_CONTACT_WRENCHES} wrenches",
            points.len()
        )));
    }
    let rho = torque_radius.unwrap_or_else(|| {
        points
            .iter()
            .map(|p| p.norm())
            .fold(0.0, f64::max)
            .max(MIN_TORQUE_RADIUS)
    });
    if !(rho >= MIN_TORQUE_RADIUS && rho.is_finite()) {
        return Err(ForceClosureError::Parameter(format!(
            "torque_radius must be >= {MIN_TORQUE_RADIUS:e}, got {rho:?}"
        )));
    }
    let wrenches = primitive_wrenches(points, inward_normals, mu, cone_edges, rho);
    let rank = wrench_rank(&wrenches);
    if rank < 6 {
        return Ok(FrictionClosure {
            force_closure: false,
            epsilon: 0.0,
            rank,
        });
    }
    let epsilon = origin_margin(&wrenches).unwrap_or(0.0);
    Ok(FrictionClosure {
        force_closure: epsilon > 1e-12,
        epsilon,
        rank,
    })
}

/// Numerical rank of a set of 6-vectors (relative tolerance 1e-9 on the singular values).
fn wrench_rank(wrenches: &[Vector6<f64>]) -> usize {
    let mut gram = Matrix6::zeros();
    for w in wrenches {
        gram += w * w.transpose();
    }
    let eig = SymmetricEigen::new(gram);
    let max = eig.eigenvalues.max().max(0.0);
    eig.eigenvalues
        .iter()
        .filter(|&&l| l > max * 1e-18 && l > 0.0)
        .count()
}

/// Smallest signed distance from the origin to the hull's facets (positive inside), or `None`
/// when the wrenches are affinely flat (they span R⁶ linearly but lie in a hyperplane that misses
/// the origin, so the hull has no interior around it).
fn origin_margin(wrenches: &[Vector6<f64>]) -> Option<f64> {
    // Facets are `normal · x + offset = 0` with outward unit normals, so the origin's signed
    // distance to each plane is `offset` (negative inside).
    let facets = convex_hull_6d(wrenches)?;
    let margin = facets
        .iter()
        .map(|f| -f.offset)
        .fold(f64::INFINITY, f64::min);
    margin.is_finite().then_some(margin)
}

/// [`da2_qualities`] for `N` contact sets of `k` contacts each, given as flat row-major
/// `(N, k, 3)` points and inward normals; in parallel, one result per set.
///
/// # Examples
/// ```
/// use cgdf_kin::force_closure::da2_qualities_batch;
/// // Two opposed contacts pushing toward each other along x.
/// let points = [-0.02, 0.0, 0.0, 0.02, 0.0, 0.0];
/// let normals = [1.0, 0.0, 0.0, -1.0, 0.0, 0.0];
/// let q = da2_qualities_batch(&points, &normals, 2);
/// assert!((q[0].as_ref().unwrap().force_closure - 1.0).abs() < 1e-12);
/// ```
pub fn da2_qualities_batch(
    points: &[f64],
    inward_normals: &[f64],
    k: usize,
) -> Vec<Result<Da2Quality, ForceClosureError>> {
    contact_sets(points, inward_normals, k)
        .map(|(p, n)| da2_qualities(&p, &n))
        .collect()
}

/// [`friction_cone_closure`] for `N` contact sets of `k` contacts each, given as flat row-major
/// `(N, k, 3)` points and inward normals; in parallel, one result per set.
pub fn friction_cone_closure_batch(
    points: &[f64],
    inward_normals: &[f64],
    k: usize,
    mu: f64,
    cone_edges: usize,
    torque_radius: Option<f64>,
) -> Vec<Result<FrictionClosure, ForceClosureError>> {
    contact_sets(points, inward_normals, k)
        .map(|(p, n)| friction_cone_closure(&p, &n, mu, cone_edges, torque_radius))
        .collect()
}

/// The contact sets of flat `(N, k, 3)` points and normals, as a parallel iterator.
fn contact_sets<'a>(
    points: &'a [f64],
    normals: &'a [f64],
    k: usize,
) -> impl IndexedParallelIterator<Item = (Vec<Vector3<f64>>, Vec<Vector3<f64>>)> + 'a {
    let per = (3 * k).max(1);
    points
        .par_chunks(per)
        .zip(normals.par_chunks(per))
        .map(|(p, n)| (vectors_from_rows(p), vectors_from_rows(n)))
}

/// Stacks contacts from a flat row-major `(k, 3)` slice (convenience for bindings).
pub fn vectors_from_rows(flat: &[f64]) -> Vec<Vector3<f64>> {
    flat.chunks_exact(3)
        .map(|c| Vector3::new(c[0], c[1], c[2]))
        .collect()
}

/// The full 6×3k grasp matrix, for inspection and tests.
pub fn grasp_matrix(points: &[Vector3<f64>]) -> DMatrix<f64> {
    let mut g = DMatrix::zeros(6, 3 * points.len());
    for (i, p) in points.iter().enumerate() {
        g.view_mut((0, 3 * i), (3, 3))
            .copy_from(&nalgebra::Matrix3::identity());
        g.view_mut((3, 3 * i), (3, 3)).copy_from(&hat(p));
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two grippers squeezing opposite faces (x = ±a) of a box, at z = ±c.
    fn opposite_faces(a: f64, c: f64) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
        let points = vec![
            Vector3::new(-a, 0.0, c),
            Vector3::new(a, 0.0, c),
            Vector3::new(-a, 0.0, -c),
            Vector3::new(a, 0.0, -c),
        ];
        let normals = vec![Vector3::x(), -Vector3::x(), Vector3::x(), -Vector3::x()];
        (points, normals)
    }

    #[test]
    fn opposite_faces_pass_both_tests() {
        let (p, n) = opposite_faces(0.05, 0.2);
        let q = da2_qualities(&p, &n).unwrap();
        assert!(q.accepted);
        assert!(q.l_b.abs() < 1e-15 && (q.force_closure - 1.0).abs() < 1e-15);
        let fc = friction_cone_closure(&p, &n, 0.5, 8, None).unwrap();
        assert!(fc.force_closure, "{fc:?}");
        assert!(fc.epsilon > 0.01);
    }

    #[test]
    fn same_face_fails_both_tests() {
        let points = vec![
            Vector3::new(-0.05, 0.1, 0.2),
            Vector3::new(-0.05, -0.1, 0.2),
            Vector3::new(-0.05, 0.1, -0.2),
            Vector3::new(-0.05, -0.1, -0.2),
        ];
        let normals = vec![Vector3::x(); 4];
        let q = da2_qualities(&points, &normals).unwrap();
        assert!(!q.accepted); // l_b = ‖4 x̂‖² = 16
        assert!((q.l_b - 16.0).abs() < 1e-12);
        let fc = friction_cone_closure(&points, &normals, 0.5, 8, None).unwrap();
        assert!(!fc.force_closure);
        assert!(fc.epsilon <= 0.0);
    }

    #[test]
    fn friction_is_needed_for_closure() {
        let (p, n) = opposite_faces(0.05, 0.2);
        let frictionless = friction_cone_closure(&p, &n, 0.0, 8, None).unwrap();
        assert!(!frictionless.force_closure);
        assert!(frictionless.rank < 6);
        assert!(
            friction_cone_closure(&p, &n, 0.5, 8, None)
                .unwrap()
                .force_closure
        );
    }

    #[test]
    fn epsilon_grows_with_friction_and_da2_rank_test_is_inert_at_gripper_scale() {
        let (p, n) = opposite_faces(0.04, 0.3);
        let e1 = friction_cone_closure(&p, &n, 0.2, 8, None).unwrap().epsilon;
        let e2 = friction_cone_closure(&p, &n, 0.6, 8, None).unwrap().epsilon;
        assert!(e2 > e1 && e1 > 0.0, "{e1} {e2}");
        // Four contacts within two jaws near the origin: λ_min(GGᵀ) < ε, yet l_a is tiny.
        let (p, n) = opposite_faces(0.0425, 0.0);
        let q = da2_qualities(&p, &n).unwrap();
        assert!(q.l_a > 0.0 && q.l_a < 1e-3);
    }

    #[test]
    fn dexterity_matches_the_gram_matrix() {
        let (p, n) = opposite_faces(0.05, 0.2);
        let centred = da2_qualities(&p, &n).unwrap();
        assert!((centred.dexterity - 1.0).abs() < 1e-12);
        let p: Vec<_> = p.iter().map(|q| q + Vector3::new(0.0, 0.3, 0.0)).collect();
        let g = grasp_matrix(&p);
        let gram = &g * g.transpose();
        let lmax = gram.symmetric_eigenvalues().max();
        let q = da2_qualities(&p, &n).unwrap();
        assert!((q.dexterity - 2.0 / lmax.sqrt()).abs() < 1e-12);
        assert!(q.dexterity < 1.0 && q.dexterity > 0.9);
    }

    #[test]
    fn bad_input_is_rejected() {
        let (p, mut n) = opposite_faces(0.05, 0.2);
        assert!(matches!(
            da2_qualities(&p[..3], &n),
            Err(ForceClosureError::Count {
                points: 3,
                normals: 4
            })
        ));
        assert!(matches!(
            friction_cone_closure(&p, &n, -1.0, 8, None),
            Err(ForceClosureError::Parameter(_))
        ));
        n[2] = Vector3::zeros();
        assert_eq!(da2_qualities(&p, &n), Err(ForceClosureError::BadContact(2)));
    }
}
