//! The input limits of the geometry core, in one place.
//!
//! Within these limits every query gives finite results or an error, never a panic, and its cost
//! is bounded by the size of its input (checked by the property tests in `tests/boundary.rs`).
//! The functions of this crate do not check them all themselves: the bindings (`cgdf._kin`)
//! refuse arguments beyond them with a `ValueError` naming the argument, and export them as
//! module constants of the same names.
//!
//! Why these values:
//! - [`MAX_COORDINATE`]: objects and workspaces are metres across; ±1000 km leaves six orders of
//!   magnitude of headroom, while squared distances (≤ 1.2e13 m²), cross products and solid
//!   angles stay far from overflow and underflow. Beyond about 1e154 m, squares overflow to
//!   infinity and distances and signs come out wrong.
//! - [`MAX_BATCH_ROWS`]: a memory estimate. The largest per-row result is a 6×6 float64 matrix
//!   (288 B), so one call returns at most about 4.8 GB; bigger batches are to be split.
//! - [`MAX_QUERY_POINTS`]: models use 16 to 30 gripper query points; a million (24 MB) is ample,
//!   and no count can ask for terabytes.
//! - [`MAX_CONE_EDGES`] and [`MAX_CONTACT_WRENCHES`]: the friction-cone test takes a 6-D convex
//!   hull of `k × cone_edges` wrenches, whose cost grows with about the third power of their
//!   number: 32 wrenches (4 contacts × the default 8 edges) take ~2 ms a set, 128 take ~0.1 s,
//!   256 half a second, 1024 over a minute.
//! - [`MAX_FRICTION`]: real Coulomb coefficients are below ~2; beyond 10 the linearised cone is
//!   nearly a half-space and the normal force no longer matters.
//! - [`MIN_TORQUE_RADIUS`]: the same floor the default torque radius has; smaller radii blow the
//!   torques up toward overflow. The largest is [`MAX_COORDINATE`].
//! - [`MAX_AUDIT_PROBES`]: a sign audit costs probes × faces solid angles; 1000 probes on 20 000
//!   faces take about a second, so 100 000 probes stay within minutes.

/// Largest absolute value of any coordinate the core accepts (m): mesh vertices, query points,
/// ray origins and directions, pose entries, contact points and normals, tangent vectors
/// (whose rotation part is in rad), sweep distances and sign-audit bands.
pub const MAX_COORDINATE: f64 = 1e6;

/// Most rows of one batched call.
pub const MAX_BATCH_ROWS: usize = 1 << 24;

/// Most gripper query points of one call.
pub const MAX_QUERY_POINTS: usize = 1_000_000;

/// Most edges of a linearised friction cone (at least 3).
pub const MAX_CONE_EDGES: usize = 32;

/// Most primitive wrenches (contacts × cone edges) of one friction-cone contact set.
pub const MAX_CONTACT_WRENCHES: usize = 128;

/// Largest Coulomb friction coefficient.
pub const MAX_FRICTION: f64 = 10.0;

/// Smallest torque radius of the friction-cone test (m).
pub const MIN_TORQUE_RADIUS: f64 = 1e-6;

/// Most probes of one sign audit.
pub const MAX_AUDIT_PROBES: usize = 100_000;

/// Whether `x` is finite and within ±[`MAX_COORDINATE`].
///
/// # Examples
/// ```
/// use cgdf_kin::limits::in_range;
/// assert!(in_range(-1e6) && in_range(0.5));
/// assert!(!in_range(1.5e6) && !in_range(f64::NAN) && !in_range(f64::INFINITY));
/// ```
#[inline]
pub fn in_range(x: f64) -> bool {
    x.abs() <= MAX_COORDINATE
}

/// Index of the first value that is finite but beyond ±[`MAX_COORDINATE`], if any (NaN and
/// infinities are left to the caller's non-finite check).
///
/// # Examples
/// ```
/// use cgdf_kin::limits::first_beyond;
/// assert_eq!(first_beyond(&[0.0, 2e6, f64::NAN]), Some(1));
/// assert_eq!(first_beyond(&[0.0, f64::NAN, f64::INFINITY]), None);
/// ```
pub fn first_beyond(values: &[f64]) -> Option<usize> {
    values
        .iter()
        .position(|x| x.is_finite() && x.abs() > MAX_COORDINATE)
}
