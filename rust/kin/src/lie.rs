//! SO(3) and SE(3): exponential and logarithm maps, inverse, composition, adjoint and the left
//! Jacobians, all smooth through θ = 0 and stable up to θ = π.
//!
//! Conventions:
//! - a rotation vector `ω` has angle θ = ‖ω‖ ∈ [0, π] after `so3_log`;
//! - an SE(3) tangent vector is ordered `ξ = [ρ, ω]` (translation part first) and `se3_exp` is the
//!   true group exponential, `H = [[R, V(ω) ρ], [0, 1]]` with `V` the SO(3) left Jacobian;
//! - transforms are 4×4 homogeneous matrices acting on column vectors (`world_from_body`).
//!
//! Small-angle branches use Taylor series below θ = [`SMALL_ANGLE`], where the closed forms lose
//! digits to cancellation; the series are carried far enough that both branches agree to ~1e-15
//! relative at the switch (the `(θ − sin θ)/θ³`-type terms are accurate to ~1e-10 just above it).

use nalgebra::{Matrix3, Matrix4, Matrix6, Rotation3, Vector3, Vector6};

/// Below this angle (rad) the Jacobian coefficients are evaluated by their Taylor series.
pub const SMALL_ANGLE: f64 = 0.1;

/// Largest Frobenius norm of `RᵀR − I` (and deviation of `det R` from 1) that `so3_log`,
/// `se3_log` and the SE(3) operations accept; such matrices are projected onto the nearest
/// rotation (polar decomposition by SVD) before use. Anything further off is rejected.
pub const ORTHONORMAL_TOLERANCE: f64 = 1e-4;

/// Largest absolute deviation of a homogeneous matrix's bottom row from `[0, 0, 0, 1]`.
pub const BOTTOM_ROW_TOLERANCE: f64 = 1e-9;

/// Why a matrix is not accepted as a rotation or rigid transform.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LieError {
    /// The matrix holds NaN or infinity.
    #[error("matrix has non-finite entries")]
    NonFinite,
    /// `RᵀR − I` is larger than [`ORTHONORMAL_TOLERANCE`].
    #[error(
        "rotation block is not orthonormal (|RᵀR − I|_F = {0:.3e} > {ORTHONORMAL_TOLERANCE:e})"
    )]
    NotOrthonormal(f64),
    /// The rotation block is a reflection.
    #[error("rotation block has determinant {0:.6} (a reflection, not a rotation)")]
    Reflection(f64),
    /// The bottom row of a homogeneous matrix is not `[0, 0, 0, 1]`.
    #[error("bottom row of the transform is not [0, 0, 0, 1]")]
    BadBottomRow,
}

/// The skew-symmetric matrix `[v]×` with `[v]× u = v × u`.
#[inline]
pub fn hat(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The inverse of [`hat`] applied to `(M − Mᵀ)/2`.
#[inline]
pub fn vee_skew(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    ) * 0.5
}

/// `sin θ / θ`, `(1 − cos θ) / θ²` and `(θ − sin θ) / θ³`, smooth at θ = 0.
fn rodrigues_coefficients(theta: f64) -> (f64, f64, f64) {
    let t2 = theta * theta;
    if theta < SMALL_ANGLE {
        let a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0)));
        let b = 0.5 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0 * (1.0 - t2 / 90.0))));
        let c =
            (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0 * (1.0 - t2 / 110.0)))) / 6.0;
        (a, b, c)
    } else {
        let (s, co) = theta.sin_cos();
        (s / theta, (1.0 - co) / t2, (theta - s) / (t2 * theta))
    }
}

/// `(1 − (θ/2) cot(θ/2)) / θ²`, the `[ω]×²` coefficient of the inverse SO(3) left Jacobian.
fn inverse_jacobian_coefficient(theta: f64) -> f64 {
    let t2 = theta * theta;
    if theta < SMALL_ANGLE {
        1.0 / 12.0
            + t2 / 720.0
            + t2 * t2 / 30240.0
            + t2 * t2 * t2 / 1_209_600.0
            + t2 * t2 * t2 * t2 / 47_900_160.0
    } else {
        let half = 0.5 * theta;
        (1.0 - half * half.cos() / half.sin()) / t2
    }
}

/// SO(3) exponential: rotation vector (axis × angle, rad) to rotation matrix.
///
/// # Examples
/// ```
/// use cgdf_kin::lie::{so3_exp, so3_log};
/// use nalgebra::Vector3;
/// // A quarter turn about z takes x to y; the logarithm gives the rotation vector back.
/// let w = Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
/// let r = so3_exp(&w);
/// assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-15);
/// assert!((so3_log(&r).unwrap() - w).norm() < 1e-15);
/// ```
pub fn so3_exp(w: &Vector3<f64>) -> Matrix3<f64> {
    let theta = w.norm();
    let (a, b, _) = rodrigues_coefficients(theta);
    let k = hat(w);
    Matrix3::identity() + k * a + k * k * b
}

/// Checks that `r` is finite and within [`ORTHONORMAL_TOLERANCE`] of a rotation, and returns
/// the nearest rotation matrix (the orthogonal polar factor).
///
/// # Errors
/// [`LieError::NonFinite`], [`LieError::NotOrthonormal`] or [`LieError::Reflection`].
pub fn orthonormalize(r: &Matrix3<f64>) -> Result<Matrix3<f64>, LieError> {
    if r.iter().any(|x| !x.is_finite()) {
        return Err(LieError::NonFinite);
    }
    let det = r.determinant();
    // Entries so large that the determinant overflows are no rotation either.
    if !det.is_finite() {
        return Err(LieError::NotOrthonormal(f64::INFINITY));
    }
    if det <= 0.0 {
        return Err(LieError::Reflection(det));
    }
    let err = (r.transpose() * r - Matrix3::identity()).norm();
    // Written so that a NaN (from entries whose products overflow) is rejected too.
    if !(err <= ORTHONORMAL_TOLERANCE && (det - 1.0).abs() <= ORTHONORMAL_TOLERANCE) {
        return Err(LieError::NotOrthonormal(err.max((det - 1.0).abs())));
    }
    if err < 1e-15 {
        return Ok(*r);
    }
    let svd = r.svd(true, true);
    // Both factors exist because they were requested; det > 0 keeps U Vᵀ a proper rotation.
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => Ok(u * v_t),
        _ => Err(LieError::NotOrthonormal(err)),
    }
}

/// SO(3) logarithm: rotation matrix to rotation vector with angle in [0, π].
///
/// Stable near θ = 0 (series) and near θ = π (the axis is read from the symmetric part of `R`,
/// its sign from the skew part), for matrices within [`ORTHONORMAL_TOLERANCE`] of a rotation.
///
/// # Errors
/// As [`orthonormalize`].
///
/// # Examples
/// ```
/// use cgdf_kin::lie::{so3_exp, so3_log, LieError};
/// use nalgebra::{Matrix3, Vector3};
/// // Half a turn: the angle comes back as exactly π.
/// let half_turn = so3_exp(&Vector3::new(std::f64::consts::PI, 0.0, 0.0));
/// assert!((so3_log(&half_turn)?.norm() - std::f64::consts::PI).abs() < 1e-12);
/// let mirror = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0));
/// assert!(matches!(so3_log(&mirror), Err(LieError::Reflection(_))));
/// # Ok::<(), LieError>(())
/// ```
pub fn so3_log(r: &Matrix3<f64>) -> Result<Vector3<f64>, LieError> {
    let r = orthonormalize(r)?;
    Ok(so3_log_unchecked(&r))
}

/// [`so3_log`] for a matrix already known to be a rotation.
pub fn so3_log_unchecked(r: &Matrix3<f64>) -> Vector3<f64> {
    let v = vee_skew(r); // = sin θ · axis
    let s = v.norm();
    let c = ((r.trace() - 1.0) * 0.5).clamp(-1.0, 1.0);
    let theta = s.atan2(c);
    if c > -0.5 {
        // θ < 2π/3: sin θ is large enough relative to θ for ω = θ / sin θ · v.
        let (a, _, _) = rodrigues_coefficients(theta);
        return v / a;
    }
    // Near π: R + Rᵀ = 2 cos θ I + 2 (1 − cos θ) a aᵀ, so a aᵀ is well conditioned.
    let aat = ((r + r.transpose()) * 0.5 - Matrix3::identity() * c) / (1.0 - c);
    let (mut best, mut best_val) = (0, aat[(0, 0)]);
    for i in 1..3 {
        if aat[(i, i)] > best_val {
            best = i;
            best_val = aat[(i, i)];
        }
    }
    let mut axis: Vector3<f64> = aat.column(best).into_owned() / best_val.max(1e-300).sqrt();
    axis.normalize_mut();
    if axis.dot(&v) < 0.0 {
        axis = -axis;
    }
    axis * theta
}

/// The SO(3) left Jacobian `J(ω) = I + (1 − cos θ)/θ² [ω]× + (θ − sin θ)/θ³ [ω]×²`.
///
/// It is also the `V` of the SE(3) exponential: `t = J(ω) ρ`.
pub fn so3_left_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    let (_, b, c) = rodrigues_coefficients(w.norm());
    let k = hat(w);
    Matrix3::identity() + k * b + k * k * c
}

/// The inverse of [`so3_left_jacobian`], finite for θ < 2π.
pub fn so3_left_jacobian_inv(w: &Vector3<f64>) -> Matrix3<f64> {
    let d = inverse_jacobian_coefficient(w.norm());
    let k = hat(w);
    Matrix3::identity() - k * 0.5 + k * k * d
}

/// Splits a homogeneous transform into rotation and translation after validating it.
///
/// # Errors
/// Non-finite entries, a bottom row other than `[0, 0, 0, 1]`, or a rotation block rejected by
/// [`orthonormalize`].
pub fn split_transform(h: &Matrix4<f64>) -> Result<(Matrix3<f64>, Vector3<f64>), LieError> {
    if h.iter().any(|x| !x.is_finite()) {
        return Err(LieError::NonFinite);
    }
    let bottom = [h[(3, 0)], h[(3, 1)], h[(3, 2)], h[(3, 3)] - 1.0];
    if bottom.iter().any(|x| x.abs() > BOTTOM_ROW_TOLERANCE) {
        return Err(LieError::BadBottomRow);
    }
    let r = orthonormalize(&h.fixed_view::<3, 3>(0, 0).into_owned())?;
    Ok((r, h.fixed_view::<3, 1>(0, 3).into_owned()))
}

/// Builds a homogeneous transform from a rotation and a translation.
pub fn make_transform(r: &Matrix3<f64>, t: &Vector3<f64>) -> Matrix4<f64> {
    let mut h = Matrix4::identity();
    h.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    h.fixed_view_mut::<3, 1>(0, 3).copy_from(t);
    h
}

/// SE(3) exponential of `ξ = [ρ, ω]`.
///
/// # Examples
/// ```
/// use cgdf_kin::lie::{se3_exp, se3_log};
/// use nalgebra::{Vector4, Vector6};
/// // ξ = [ρ, ω]: a screw along z, 0.1 m per quarter turn.
/// let xi = Vector6::new(0.0, 0.0, 0.1, 0.0, 0.0, std::f64::consts::FRAC_PI_2);
/// let h = se3_exp(&xi);
/// assert!((h * Vector4::new(0.0, 0.0, 0.0, 1.0) - Vector4::new(0.0, 0.0, 0.1, 1.0)).norm() < 1e-15);
/// assert!((se3_log(&h).unwrap() - xi).norm() < 1e-14);
/// ```
pub fn se3_exp(xi: &Vector6<f64>) -> Matrix4<f64> {
    let rho = xi.fixed_rows::<3>(0).into_owned();
    let w = xi.fixed_rows::<3>(3).into_owned();
    make_transform(&so3_exp(&w), &(so3_left_jacobian(&w) * rho))
}

/// SE(3) logarithm, returning `ξ = [ρ, ω]` with ‖ω‖ ≤ π.
///
/// # Errors
/// As [`split_transform`].
///
/// # Examples
/// ```
/// use cgdf_kin::lie::{se3_log, LieError};
/// use nalgebra::{Matrix4, Vector6};
/// // A pure translation has ω = 0 and ρ = t.
/// let h = Matrix4::new_translation(&nalgebra::Vector3::new(0.1, -0.2, 0.3));
/// assert!((se3_log(&h)? - Vector6::new(0.1, -0.2, 0.3, 0.0, 0.0, 0.0)).norm() < 1e-15);
/// let mut bad = h;
/// bad[(3, 0)] = 1.0;
/// assert_eq!(se3_log(&bad), Err(LieError::BadBottomRow));
/// # Ok::<(), LieError>(())
/// ```
pub fn se3_log(h: &Matrix4<f64>) -> Result<Vector6<f64>, LieError> {
    let (r, t) = split_transform(h)?;
    let w = so3_log_unchecked(&r);
    let rho = so3_left_jacobian_inv(&w) * t;
    Ok(Vector6::new(rho.x, rho.y, rho.z, w.x, w.y, w.z))
}

/// Inverse of a rigid transform, `[[Rᵀ, −Rᵀ t], [0, 1]]`.
///
/// # Errors
/// As [`split_transform`].
///
/// # Examples
/// ```
/// use cgdf_kin::lie::{se3_compose, se3_exp, se3_inv};
/// use nalgebra::{Matrix4, Vector6};
/// let h = se3_exp(&Vector6::new(0.3, 0.1, -0.2, 0.4, -0.5, 0.6));
/// let identity = se3_compose(&h, &se3_inv(&h).unwrap()).unwrap();
/// assert!((identity - Matrix4::identity()).norm() < 1e-14);
/// ```
pub fn se3_inv(h: &Matrix4<f64>) -> Result<Matrix4<f64>, LieError> {
    let (r, t) = split_transform(h)?;
    let rt = r.transpose();
    Ok(make_transform(&rt, &(-(rt * t))))
}

/// Composition `a · b` of two rigid transforms (apply `b` first).
///
/// # Errors
/// As [`split_transform`], for either argument.
pub fn se3_compose(a: &Matrix4<f64>, b: &Matrix4<f64>) -> Result<Matrix4<f64>, LieError> {
    let (ra, ta) = split_transform(a)?;
    let (rb, tb) = split_transform(b)?;
    Ok(make_transform(&(ra * rb), &(ra * tb + ta)))
}

/// The 6×6 adjoint of `H = (R, t)` for tangent vectors ordered `[ρ, ω]`:
/// `Ad_H = [[R, [t]× R], [0, R]]`, so that `H exp(ξ) H⁻¹ = exp(Ad_H ξ)`.
///
/// # Errors
/// As [`split_transform`].
///
/// # Examples
/// ```
/// use cgdf_kin::lie::{se3_adjoint, se3_compose, se3_exp, se3_inv};
/// use nalgebra::Vector6;
/// let h = se3_exp(&Vector6::new(0.3, 0.1, -0.2, 0.4, -0.5, 0.6));
/// let xi = Vector6::new(0.01, 0.02, 0.03, -0.1, 0.2, 0.05);
/// let conjugated = se3_compose(&se3_compose(&h, &se3_exp(&xi)).unwrap(), &se3_inv(&h).unwrap()).unwrap();
/// assert!((conjugated - se3_exp(&(se3_adjoint(&h).unwrap() * xi))).norm() < 1e-14);
/// ```
pub fn se3_adjoint(h: &Matrix4<f64>) -> Result<Matrix6<f64>, LieError> {
    let (r, t) = split_transform(h)?;
    let mut ad = Matrix6::zeros();
    ad.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    ad.fixed_view_mut::<3, 3>(0, 3).copy_from(&(hat(&t) * r));
    ad.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
    Ok(ad)
}

/// The off-diagonal block `Q(ρ, ω)` of the SE(3) left Jacobian (Barfoot, eq. 7.86).
fn se3_q_block(rho: &Vector3<f64>, w: &Vector3<f64>) -> Matrix3<f64> {
    let theta = w.norm();
    let t2 = theta * theta;
    let (_, _, c1) = rodrigues_coefficients(theta);
    let (c2, c3) = if theta < SMALL_ANGLE {
        (
            1.0 / 24.0 - t2 / 720.0 + t2 * t2 / 40320.0 - t2 * t2 * t2 / 3_628_800.0,
            1.0 / 120.0 - t2 / 2520.0 + t2 * t2 / 120_960.0 - t2 * t2 * t2 / 9_979_200.0,
        )
    } else {
        let (s, co) = theta.sin_cos();
        (
            (t2 + 2.0 * co - 2.0) / (2.0 * t2 * t2),
            (2.0 * theta - 3.0 * s + theta * co) / (2.0 * t2 * t2 * theta),
        )
    };
    let p = hat(rho);
    let k = hat(w);
    let kp = k * p;
    let pk = p * k;
    let kpk = k * p * k;
    let kk = k * k;
    p * 0.5 + (kp + pk + kpk) * c1 + (kk * p + p * kk - kpk * 3.0) * c2 + (kpk * k + k * kpk) * c3
}

/// The SE(3) left Jacobian for `ξ = [ρ, ω]`: `[[J(ω), Q(ρ, ω)], [0, J(ω)]]`, the derivative of
/// `exp` in the sense `exp(ξ + δ) ≈ exp(J(ξ) δ) exp(ξ)`.
pub fn se3_left_jacobian(xi: &Vector6<f64>) -> Matrix6<f64> {
    let rho = xi.fixed_rows::<3>(0).into_owned();
    let w = xi.fixed_rows::<3>(3).into_owned();
    let j = so3_left_jacobian(&w);
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&j);
    out.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&se3_q_block(&rho, &w));
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&j);
    out
}

/// The inverse of [`se3_left_jacobian`]: `[[J⁻¹, −J⁻¹ Q J⁻¹], [0, J⁻¹]]`.
pub fn se3_left_jacobian_inv(xi: &Vector6<f64>) -> Matrix6<f64> {
    let rho = xi.fixed_rows::<3>(0).into_owned();
    let w = xi.fixed_rows::<3>(3).into_owned();
    let ji = so3_left_jacobian_inv(&w);
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&ji);
    out.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&(-(ji * se3_q_block(&rho, &w) * ji)));
    out.fixed_view_mut::<3, 3>(3, 3).copy_from(&ji);
    out
}

/// A rotation about a unit axis by an angle, as a matrix (test and fixture helper).
pub fn axis_angle(axis: &Vector3<f64>, angle: f64) -> Matrix3<f64> {
    Rotation3::from_scaled_axis(axis.normalize() * angle).into_inner()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{rngs::SmallRng, Rng, SeedableRng};

    fn random_unit(rng: &mut SmallRng) -> Vector3<f64> {
        loop {
            let v = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            if v.norm() > 0.1 {
                return v.normalize();
            }
        }
    }

    /// Matrix exponential by scaling and squaring of a Taylor series: an independent reference.
    fn expm4(m: &Matrix4<f64>) -> Matrix4<f64> {
        let scaled = m / 1024.0;
        let mut term = Matrix4::identity();
        let mut sum = Matrix4::identity();
        for k in 1..30 {
            term = term * scaled / k as f64;
            sum += term;
        }
        (0..10).fold(sum, |acc, _| acc * acc)
    }

    fn twist_matrix(xi: &Vector6<f64>) -> Matrix4<f64> {
        let mut m = Matrix4::zeros();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&hat(&xi.fixed_rows::<3>(3).into_owned()));
        m.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&xi.fixed_rows::<3>(0).into_owned());
        m
    }

    #[test]
    fn so3_exp_matches_nalgebra_and_log_inverts_it() {
        let mut rng = SmallRng::seed_from_u64(7);
        for i in 0..2000 {
            let angle = match i % 4 {
                0 => rng.random_range(0.0..1e-7),
                1 => std::f64::consts::PI - rng.random_range(0.0..1e-6),
                2 => rng.random_range(0.05..0.15),
                _ => rng.random_range(0.0..std::f64::consts::PI),
            };
            let w = random_unit(&mut rng) * angle;
            let r = so3_exp(&w);
            let reference = axis_angle(&w, w.norm());
            assert!((r - reference).norm() < 1e-13, "exp mismatch for {w:?}");
            let back = so3_log(&r).unwrap();
            // Near π, ω and −ω describe (almost) the same rotation; compare the rotations then.
            let err = (so3_exp(&back) - r).norm();
            assert!(err < 1e-12, "log/exp round trip error {err} for {w:?}");
            if angle < 3.0 {
                assert!(
                    (back - w).norm() < 1e-12 * (1.0 + angle),
                    "log({w:?}) = {back:?}"
                );
            }
        }
    }

    #[test]
    fn so3_log_handles_exact_pi_and_slightly_non_orthonormal_input() {
        let r = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
        let w = so3_log(&r).unwrap();
        assert!((w.norm() - std::f64::consts::PI).abs() < 1e-14);
        assert!((w.normalize().x.abs() - 1.0).abs() < 1e-14);
        let noisy = so3_exp(&Vector3::new(0.3, -1.2, 0.4)) + Matrix3::repeat(2e-6);
        let w = so3_log(&noisy).unwrap();
        assert!((w - Vector3::new(0.3, -1.2, 0.4)).norm() < 1e-5);
        assert!(matches!(
            so3_log(&(Matrix3::identity() * 1.01)),
            Err(LieError::NotOrthonormal(_))
        ));
        assert!(matches!(
            so3_log(&Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0))),
            Err(LieError::Reflection(_))
        ));
    }

    #[test]
    fn se3_exp_matches_matrix_exponential_and_log_round_trips() {
        let mut rng = SmallRng::seed_from_u64(11);
        for i in 0..1000 {
            let angle = match i % 3 {
                0 => rng.random_range(0.0..1e-6),
                1 => std::f64::consts::PI - rng.random_range(0.0..1e-6),
                _ => rng.random_range(0.0..3.0),
            };
            let w = random_unit(&mut rng) * angle;
            let rho = random_unit(&mut rng) * rng.random_range(0.0..2.0);
            let xi = Vector6::new(rho.x, rho.y, rho.z, w.x, w.y, w.z);
            let h = se3_exp(&xi);
            let reference = expm4(&twist_matrix(&xi));
            assert!((h - reference).norm() < 1e-10, "se3_exp({xi:?})");
            let back = se3_log(&h).unwrap();
            assert!((se3_exp(&back) - h).norm() < 1e-11, "se3 round trip {xi:?}");
        }
    }

    #[test]
    fn inverse_compose_and_adjoint_are_consistent() {
        let mut rng = SmallRng::seed_from_u64(3);
        for _ in 0..200 {
            let a = se3_exp(&Vector6::from_fn(|_, _| rng.random_range(-2.0..2.0)));
            let b = se3_exp(&Vector6::from_fn(|_, _| rng.random_range(-2.0..2.0)));
            let xi = Vector6::from_fn(|_, _| rng.random_range(-0.5..0.5));
            let identity = se3_compose(&a, &se3_inv(&a).unwrap()).unwrap();
            assert!((identity - Matrix4::identity()).norm() < 1e-12);
            assert!((se3_compose(&a, &b).unwrap() - a * b).norm() < 1e-12);
            let lhs = a * se3_exp(&xi) * se3_inv(&a).unwrap();
            let rhs = se3_exp(&(se3_adjoint(&a).unwrap() * xi));
            assert!((lhs - rhs).norm() < 1e-10);
        }
    }

    #[test]
    fn left_jacobians_match_finite_differences_and_invert() {
        let mut rng = SmallRng::seed_from_u64(5);
        for i in 0..300 {
            let scale = if i % 3 == 0 { 1e-4 } else { 2.5 };
            let xi = Vector6::from_fn(|_, _| rng.random_range(-1.0..1.0)) * scale / 1.8;
            let j = se3_left_jacobian(&xi);
            let h0 = se3_exp(&xi);
            let eps = 1e-6;
            for k in 0..6 {
                let mut d = Vector6::zeros();
                d[k] = eps;
                let plus = se3_log(&(se3_exp(&(xi + d)) * se3_inv(&h0).unwrap())).unwrap();
                let minus = se3_log(&(se3_exp(&(xi - d)) * se3_inv(&h0).unwrap())).unwrap();
                let numeric = (plus - minus) / (2.0 * eps);
                let analytic = j.column(k).into_owned();
                assert!(
                    (numeric - analytic).norm() < 1e-7,
                    "column {k} of J({xi:?})"
                );
            }
            let prod = j * se3_left_jacobian_inv(&xi);
            assert!((prod - Matrix6::identity()).norm() < 1e-10);
        }
    }

    #[test]
    fn series_and_closed_forms_agree_at_the_switch() {
        for theta in [SMALL_ANGLE * (1.0 - 1e-9), SMALL_ANGLE * (1.0 + 1e-9)] {
            let (a, b, c) = rodrigues_coefficients(theta);
            let (s, co) = theta.sin_cos();
            assert!((a - s / theta).abs() < 1e-15);
            assert!((b - (1.0 - co) / (theta * theta)).abs() < 1e-13);
            let d = inverse_jacobian_coefficient(theta);
            let half = 0.5 * theta;
            assert!((d - (1.0 - half / half.tan()) / (theta * theta)).abs() < 1e-11);
            assert!((c - (theta - s) / theta.powi(3)).abs() < 1e-10);
        }
    }

    #[test]
    fn bad_transforms_are_rejected() {
        let mut h = Matrix4::identity();
        h[(3, 0)] = 0.5;
        assert_eq!(se3_log(&h), Err(LieError::BadBottomRow));
        let mut h = Matrix4::identity();
        h[(0, 3)] = f64::NAN;
        assert_eq!(se3_inv(&h), Err(LieError::NonFinite));
    }
}
