//! Property tests of the crate's boundary (issue 27): for any finite input within the limits of
//! `cgdf_kin::limits`, mesh construction and every query give finite results or an `Err`, never a
//! panic. Case counts are kept small so the whole file runs in a few seconds (`--release`).
//!
//! Values are drawn from a mixture: ordinary (±1 m), anywhere up to the limit (±1e6), exactly at
//! it, zero, and tiny (1e-150, 1e-300), since overflow and underflow are what break geometry.

use cgdf_kin::force_closure::{da2_qualities, friction_cone_closure};
use cgdf_kin::gripper::{isometries, Gripper, KNOWN};
use cgdf_kin::lie;
use cgdf_kin::limits::{
    MAX_CONE_EDGES, MAX_CONTACT_WRENCHES, MAX_COORDINATE, MAX_FRICTION, MIN_TORQUE_RADIUS,
};
use cgdf_kin::mesh::{box_mesh, thin_vase, Mesh, RayEntry};
use nalgebra::{Matrix4, Point3, Vector3, Vector6};
use proptest::prelude::*;

/// One coordinate within the limits.
fn coord() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1.0..1.0f64,
        2 => -MAX_COORDINATE..=MAX_COORDINATE,
        1 => prop_oneof![Just(MAX_COORDINATE), Just(-MAX_COORDINATE), Just(0.0)],
        1 => (-1.0..1.0f64).prop_map(|x| x * 1e-150),
        1 => (-1.0..1.0f64).prop_map(|x| x * 1e-300),
    ]
}

fn point() -> impl Strategy<Value = Point3<f64>> {
    [coord(), coord(), coord()].prop_map(Point3::from)
}

fn vector() -> impl Strategy<Value = Vector3<f64>> {
    [coord(), coord(), coord()].prop_map(Vector3::from)
}

fn twist() -> impl Strategy<Value = Vector6<f64>> {
    [coord(), coord(), coord(), coord(), coord(), coord()].prop_map(Vector6::from)
}

/// A rigid transform whose translation is within the limits.
fn pose() -> impl Strategy<Value = Matrix4<f64>> {
    (vector(), vector()).prop_map(|(w, t)| lie::make_transform(&lie::so3_exp(&w), &t))
}

/// Vertices and faces: a box or a twisted vase scaled and moved anywhere within the limits, or
/// a random soup (with repeated and degenerate faces).
fn mesh_input() -> impl Strategy<Value = (Vec<[f64; 3]>, Vec<[i64; 3]>)> {
    let scale = prop_oneof![
        Just(1.0),
        1e-9..1e3f64,
        Just(MAX_COORDINATE / 2.0),
        Just(1e-150),
        Just(1e-155),
        Just(1e-160),
    ];
    let shaped = (any::<bool>(), scale, point()).prop_map(|(vase, s, c)| {
        let (v, f) = if vase {
            thin_vase(8, 0.003, 0.5)
        } else {
            box_mesh([0.5, 0.3, 0.2])
        };
        let v = v
            .iter()
            .map(|p| std::array::from_fn(|i| (p[i] * s + c[i] * 0.5).clamp(-1e6, 1e6)))
            .collect();
        (v, f)
    });
    let soup = proptest::collection::vec([coord(), coord(), coord()], 1..10).prop_flat_map(|v| {
        let n = v.len() as i64;
        let faces = proptest::collection::vec([0..n, 0..n, 0..n], 1..12);
        (Just(v), faces)
    });
    prop_oneof![shaped, soup]
}

fn all_finite(values: &[f64]) -> bool {
    values.iter().all(|x| x.is_finite())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn mesh_queries_are_finite_or_errors(
        (v, f) in mesh_input(),
        queries in proptest::collection::vec((point(), vector()), 1..6),
        band in prop_oneof![Just(0.0), 0.0..1.0f64, Just(MAX_COORDINATE)],
        seed in any::<u64>(),
    ) {
        let Ok(mesh) = Mesh::new(&v, &f) else {
            return Ok(());
        };
        let (lo, hi) = mesh.bounds();
        prop_assert!(all_finite(&[lo.x, lo.y, lo.z, hi.x, hi.y, hi.z]));
        for (p, d) in &queries {
            let c = mesh.closest_point(p);
            prop_assert!(all_finite(&[c.point.x, c.point.y, c.point.z, c.distance]), "{c:?}");
            prop_assert!(c.face < f.len());
            prop_assert!(mesh.signed_distance(p).is_finite());
            mesh.contains(p);
            prop_assert!(mesh.winding_number(p).is_finite());
            prop_assert!(mesh.fast_winding_number(p).is_finite());
            for max in [0.0, 1.0, MAX_COORDINATE, f64::INFINITY] {
                if let Some(h) = mesh.ray_cast(p, d, max) {
                    prop_assert!(h.distance.is_finite() && all_finite(h.normal.as_slice()));
                }
                let hit = match mesh.ray_entry(p, d, max) {
                    RayEntry::Enters(h) | RayEntry::NoEntry(Some(h)) => Some(h),
                    RayEntry::NoEntry(None) => None,
                };
                if let Some(h) = hit {
                    prop_assert!(h.distance.is_finite() && all_finite(h.normal.as_slice()));
                }
            }
        }
        let audit = mesh.sign_audit(8, seed, band).unwrap();
        prop_assert!(audit.worst_distance.is_finite() && audit.max_winding_error.is_finite());
    }

    #[test]
    fn gripper_queries_are_finite_or_errors(
        which in 0..KNOWN.len(),
        poses in proptest::collection::vec((pose(), pose()), 1..4),
        sweep in prop_oneof![Just(0.0), 0.0..1.0f64, Just(MAX_COORDINATE)],
        n in 0usize..200,
        scale in prop_oneof![Just(0.05), 1e-6..1e5f64],
    ) {
        let g = Gripper::named(KNOWN[which]).unwrap().swept_back(sweep);
        prop_assert!(g.query_points(n).iter().flatten().all(|x| x.is_finite()));
        prop_assert_eq!(g.query_points(n).len(), n);
        let (v, f) = box_mesh([scale, scale * 0.5, scale * 0.8]);
        let mesh = Mesh::new(&v, &f).unwrap();
        let (a, b): (Vec<Matrix4<f64>>, Vec<Matrix4<f64>>) = poses.into_iter().unzip();
        prop_assert!(isometries(&a).is_ok());
        g.in_collision_batch(&mesh, &a).unwrap();
        g.overlaps_batch(&a, &b).unwrap();
        for c in g.contacts_batch(&mesh, &a).unwrap() {
            for k in 0..2 {
                prop_assert!(all_finite(c.points[k].coords.as_slice()), "{c:?}");
                prop_assert!(all_finite(c.inward_normals[k].as_slice()), "{c:?}");
            }
        }
    }

    #[test]
    fn lie_maps_are_finite_or_errors(w in vector(), xi in twist(), h in pose(), g in pose()) {
        let finite = |m: &[f64]| all_finite(m);
        prop_assert!(finite(lie::so3_exp(&w).as_slice()));
        prop_assert!(finite(lie::so3_left_jacobian(&w).as_slice()));
        prop_assert!(finite(lie::so3_left_jacobian_inv(&w).as_slice()));
        prop_assert!(finite(lie::se3_exp(&xi).as_slice()), "{xi:?}");
        prop_assert!(finite(lie::se3_left_jacobian(&xi).as_slice()), "{xi:?}");
        prop_assert!(finite(lie::se3_left_jacobian_inv(&xi).as_slice()), "{xi:?}");
        let r = lie::so3_exp(&w);
        prop_assert!(finite(lie::so3_log(&r).unwrap().as_slice()));
        // Any matrix, rotation or not, within the limits: a finite result or an error.
        let mut m = h;
        m[(0, 1)] += w.x;
        for x in [h, m, Matrix4::from_fn(|i, j| w[(i + j) % 3])] {
            if let Ok(l) = lie::se3_log(&x) {
                prop_assert!(finite(l.as_slice()));
            }
            if let Ok(i) = lie::se3_inv(&x) {
                prop_assert!(finite(i.as_slice()));
            }
            if let Ok(a) = lie::se3_adjoint(&x) {
                prop_assert!(finite(a.as_slice()));
            }
            if let Ok(c) = lie::se3_compose(&x, &g) {
                prop_assert!(finite(c.as_slice()));
            }
        }
        prop_assert!(lie::se3_log(&h).is_ok() && lie::se3_compose(&h, &g).is_ok());
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn force_closure_is_finite_or_errors(
        contacts in proptest::collection::vec((vector(), vector()), 1..9),
        mu in prop_oneof![Just(0.0), 0.0..1.0f64, Just(MAX_FRICTION)],
        edges in 3..=MAX_CONE_EDGES,
        rho in prop_oneof![
            Just(None),
            Just(Some(MIN_TORQUE_RADIUS)),
            Just(Some(MAX_COORDINATE)),
            (1e-3..1.0f64).prop_map(Some),
        ],
    ) {
        let (p, n): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) = contacts.into_iter().unzip();
        if let Ok(q) = da2_qualities(&p, &n) {
            prop_assert!(all_finite(&[q.l_a, q.l_b, q.force_closure, q.dexterity,
                q.torque_optimization]), "{q:?}");
        }
        // Keep to the wrench limit (beyond it is an error, checked below).
        let edges = edges.min(MAX_CONTACT_WRENCHES / p.len()).max(3);
        if let Ok(fc) = friction_cone_closure(&p, &n, mu, edges, rho) {
            prop_assert!(fc.epsilon.is_finite() && fc.rank <= 6, "{fc:?}");
        }
    }
}

#[test]
fn limits_beyond_the_force_closure_bounds_are_errors() {
    let p = [Vector3::new(0.1, 0.0, 0.0); 4];
    let n = [Vector3::x(); 4];
    assert!(friction_cone_closure(&p, &n, 0.4, MAX_CONE_EDGES + 1, None).is_err());
    assert!(friction_cone_closure(&p, &n, MAX_FRICTION * 1.01, 8, None).is_err());
    assert!(friction_cone_closure(&p, &n, 0.4, 8, Some(MIN_TORQUE_RADIUS / 2.0)).is_err());
    let many = vec![Vector3::new(0.1, 0.0, 0.0); MAX_CONTACT_WRENCHES / 8 + 1];
    let many_n = vec![Vector3::x(); many.len()];
    assert!(friction_cone_closure(&many, &many_n, 0.4, 8, None).is_err());
    assert!(friction_cone_closure(&p, &n, 0.4, 8, None).is_ok());
}

#[test]
fn meshes_of_tiny_triangles_are_refused_not_nan() {
    // Face normals of 1e-160-sized triangles underflow: every face is degenerate.
    let (v, f) = box_mesh([1e-160; 3]);
    assert!(Mesh::new(&v, &f).is_err());
}
