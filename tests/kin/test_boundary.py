"""The Rust core never panics across the boundary (issue 27, item 4).

Random arrays (empty batches, wrong dimensions, NaN, infinity, values beyond the limits, huge
counts) go into every public function and method of :mod:`cgdf.kin`: each call returns a valid,
finite result or raises ``ValueError``/``TypeError``. A pyo3 ``PanicException`` derives from
``BaseException``, so it would slip past ``except Exception``: it is caught and failed on
explicitly. Sizes stay small so nothing can hang; the limits on sizes are tested with explicit
huge arguments, which must be refused before any work is done.

Then one regression test per reproduction in issue 27.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from cgdf import kin

# Fast per-test settings: the whole file runs in well under 20 s.
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Within the limits (ordinary, anywhere up to them, at them, tiny) and beyond (huge, NaN, inf).
GOOD = st.one_of(
    st.floats(-1.0, 1.0),
    st.floats(-1e6, 1e6),
    st.sampled_from([0.0, -0.0, 1e6, -1e6, 5e-324, 1e-300, 1e-150]),
)
BAD = st.sampled_from([1.0000001e6, 1e155, -1e300, 1.7e308, np.nan, np.inf, -np.inf])
VALUES = st.one_of(GOOD, GOOD, BAD)
# Per array: every value within the limits, or a mixture (mostly beyond somewhere).
ELEMENTS = st.sampled_from([GOOD, GOOD, VALUES])
COUNTS = st.one_of(
    st.integers(-3, 40),
    st.sampled_from([10**6 + 1, 10**7, 10**12, 2**63, 2**64, 10**30, -(10**30)]),
)


def call(f, *args, **kwargs):
    """``(result, None)`` or ``(None, error)`` for ``ValueError``/``TypeError``; any other
    exception, above all a ``PanicException``, fails the test."""
    try:
        out = f(*args, **kwargs)
    except (ValueError, TypeError) as exc:
        event(f"{type(exc).__name__}: {str(exc).split(':')[0]}")
        return None, exc
    except BaseException as exc:  # noqa: BLE001 - PanicException derives from BaseException
        if type(exc).__name__ == "PanicException":
            raise AssertionError(f"Rust panicked: {exc}") from exc
        raise
    event("result")
    return out, None


def finite(*arrays) -> bool:
    return all(np.isfinite(np.asarray(a, dtype=np.float64)).all() for a in arrays)


def batches(inner: tuple[int, ...]):
    """Float arrays of shape ``(N, *inner)`` for N in 0..3, of ``inner`` alone, or of a wrong
    shape (other trailing dimensions, too few or too many axes)."""
    good = st.integers(0, 3).map(lambda n: (n, *inner))
    wrong = hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=4)
    shape = st.one_of(good, good, st.just(inner), wrong)
    return st.tuples(shape, ELEMENTS).flatmap(
        lambda s: hnp.arrays(np.float64, s[0], elements=s[1]))


@st.composite
def rigid(draw, n: int | None = None):
    """A batch of proper rigid transforms (translations anywhere up to the limit and a little
    beyond), or a random array of the right shape (mostly not rigid)."""
    rows = draw(st.integers(0, 3)) if n is None else n
    if draw(st.sampled_from([True, True, True, False])):
        w = draw(hnp.arrays(np.float64, (rows, 3), elements=st.floats(-4, 4)))
        t = draw(hnp.arrays(np.float64, (rows, 3), elements=draw(ELEMENTS)))
        h = np.tile(np.eye(4), (rows, 1, 1))
        h[:, :3, :3] = kin.so3_exp(w) if rows else np.zeros((0, 3, 3))
        h[:, :3, 3] = t
        return h
    return draw(hnp.arrays(np.float64, (rows, 4, 4), elements=VALUES))


@pytest.fixture(scope="module")
def box():
    return kin.Mesh.from_trimesh(trimesh.creation.box(extents=(0.4, 0.2, 0.1)))


# --- Lie groups -----------------------------------------------------------------------------

LIE = [
    (kin.so3_exp, (3,)),
    (kin.so3_log, (3, 3)),
    (kin.se3_exp, (6,)),
    (kin.se3_log, (4, 4)),
    (kin.se3_inv, (4, 4)),
    (kin.se3_adjoint, (4, 4)),
    (kin.so3_left_jacobian, (3,)),
    (lambda w: kin.so3_left_jacobian(w, inverse=True), (3,)),
    (kin.se3_left_jacobian, (6,)),
    (lambda xi: kin.se3_left_jacobian(xi, inverse=True), (6,)),
]


@FAST
@given(data=st.data(), which=st.integers(0, len(LIE) - 1))
def test_lie_maps_return_finite_results_or_value_errors(data, which):
    f, inner = LIE[which]
    x = data.draw(rigid() if inner == (4, 4) and data.draw(st.booleans()) else batches(inner))
    out, err = call(f, x)
    if err is None:
        assert finite(out)
        within = np.all(np.abs(x) <= kin.MAX_COORDINATE)
        assert within, "values beyond the limit were accepted"
    else:
        assert isinstance(err, ValueError), err


@FAST
@given(a=st.one_of(rigid(), batches((4, 4))), b=st.one_of(rigid(), rigid(1), batches((4, 4))))
def test_se3_compose_broadcasts_or_refuses(a, b):
    out, err = call(kin.se3_compose, a, b)
    if err is None:
        assert finite(out)
        assert out.shape[-2:] == (4, 4)


# --- Meshes ---------------------------------------------------------------------------------


@st.composite
def shaped_meshes(draw):
    """A closed box or icosphere, scaled and moved anywhere within the limits (or beyond), and
    random faces over its vertices (repeated, degenerate, out of range)."""
    tm = draw(st.sampled_from([trimesh.creation.box(extents=(0.4, 0.2, 0.1)),
                               trimesh.creation.icosphere(subdivisions=1)]))
    scale = draw(st.sampled_from([1.0, 1e-3, 1e3, 4e5, 1e-150, 1e-160, 1e7]))
    offset = draw(hnp.arrays(np.float64, 3, elements=draw(ELEMENTS)))
    vertices = tm.vertices * scale + offset
    faces = tm.faces
    if draw(st.booleans()):
        n = len(vertices)
        faces = draw(hnp.arrays(np.int64, st.tuples(st.integers(1, 8), st.just(3)),
                                elements=st.integers(-1, n)))
    return vertices, faces


@FAST
@given(shaped_meshes(), batches((3,)))
def test_shaped_meshes_answer_every_query(mesh_input, points):
    mesh, err = call(kin.Mesh, *mesh_input)
    if err is not None:
        return
    for which in MESH_QUERIES:
        out, err = call(getattr(mesh, which), points)
        if err is None:
            assert finite(*(out if isinstance(out, tuple) else (out,)))
    audit, err = call(mesh.sign_audit, 5, 0, 0.0)
    assert err is None and finite(audit.worst_distance, audit.max_winding_error)
    g = kin.Gripper.named("da2")
    contacts, err = call(g.contacts, mesh, np.eye(4))
    assert err is None and finite(contacts.points, contacts.normals)


@FAST
@given(
    vertices=batches((3,)),
    faces=st.one_of(
        hnp.arrays(np.int64, st.tuples(st.integers(0, 6), st.just(3)),
                   elements=st.integers(-2, 6)),
        hnp.arrays(np.int64, hnp.array_shapes(max_dims=3, max_side=4),
                   elements=st.integers(-(2**62), 2**62)),
        hnp.arrays(np.float64, st.tuples(st.integers(0, 4), st.just(3)), elements=VALUES),
    ),
)
def test_mesh_construction_gives_a_mesh_or_a_value_error(vertices, faces):
    mesh, err = call(kin.Mesh, vertices, faces)
    if err is None:
        assert mesh.n_faces >= 1 and finite(mesh.bounds)
        d, err = call(mesh.signed_distance, np.zeros(3))
        assert err is None and finite(d)


MESH_QUERIES = ["closest_point", "signed_distance", "contains", "winding_number",
                "fast_winding_number"]


@FAST
@given(points=batches((3,)), which=st.sampled_from(MESH_QUERIES))
def test_mesh_queries_return_finite_results_or_value_errors(box, points, which):
    out, err = call(getattr(box, which), points)
    if err is None:
        assert finite(*(out if isinstance(out, tuple) else (out,)))
    else:
        assert isinstance(err, ValueError), err


@FAST
@given(origins=batches((3,)), dirs=batches((3,)),
       max_dist=st.one_of(VALUES, st.just(np.inf), st.just(10**400)))
def test_ray_casts_return_hits_or_value_errors(box, origins, dirs, max_dist):
    out, err = call(box.ray_cast, origins, dirs, max_dist)
    if err is None:
        hit, t, normal, face = out
        assert finite(np.where(hit, t, 0.0), normal)
        assert np.all(np.where(hit, face >= 0, face == -1))


@FAST
@given(n=COUNTS, seed=COUNTS, band=st.one_of(VALUES, st.just(10**400)))
def test_sign_audit_takes_bounded_counts(box, n, seed, band):
    # Keep the valid runs tiny; counts beyond the limit must be refused before any work.
    if 40 < n <= kin.MAX_AUDIT_PROBES:
        n = 40
    out, err = call(box.sign_audit, n, seed, band)
    if err is None:
        assert out.drawn == n and finite(out.worst_distance, out.max_winding_error)


# --- Grippers -------------------------------------------------------------------------------


@FAST
@given(name=st.one_of(st.sampled_from(kin.GRIPPERS), st.text(max_size=8)),
       distance=st.one_of(VALUES, st.just(10**400)), n=COUNTS)
def test_gripper_construction_and_queries(name, distance, n):
    g, err = call(kin.Gripper.named, name)
    if err is not None:
        assert name not in kin.GRIPPERS
        return
    swept, err = call(g.swept_back, distance)
    if err is None:
        assert finite(*(p.half_extents for p in swept.parts))
    points, err = call(g.query_points, n)
    if err is None:
        assert points.shape == (n, 3) and finite(points)
    else:
        assert not 1 <= n <= kin.MAX_QUERY_POINTS
    assert finite(g.marker_segments())


@FAST
@given(a=st.one_of(rigid(), batches((4, 4))), b=st.one_of(rigid(), batches((4, 4))),
       which=st.sampled_from(kin.GRIPPERS))
def test_gripper_pose_queries_return_finite_results_or_value_errors(box, a, b, which):
    g = kin.Gripper.named(which)
    out, _ = call(g.in_collision, box, a)
    out, _ = call(g.overlaps, a, b)
    out, err = call(g.contacts, box, a)
    if err is None:
        assert finite(out.points, out.normals)
    _, err = call(g.in_collision, "not a mesh", a)
    assert isinstance(err, ValueError)


# --- Force closure --------------------------------------------------------------------------


def contact_sets():
    k = st.integers(0, 4)
    shape = st.one_of(
        st.tuples(st.integers(0, 3), k, st.just(3)),
        st.tuples(k, st.just(3)),
        hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=4),
    )
    return st.tuples(shape, ELEMENTS).flatmap(
        lambda s: hnp.arrays(np.float64, s[0], elements=s[1]))


@st.composite
def contacts_and_normals(draw):
    """Points and normals: mostly of one shape (normals toward the origin, or random), or any
    two arrays."""
    points = draw(contact_sets())
    normals = draw(st.one_of(
        st.just(-points),
        hnp.arrays(np.float64, points.shape, elements=draw(ELEMENTS)),
        contact_sets(),
    ))
    return points, normals


@FAST
@given(contacts=contacts_and_normals())
def test_da2_qualities_return_finite_scores_or_value_errors(contacts):
    points, normals = contacts
    out, err = call(kin.da2_qualities, points, normals)
    if err is None:
        assert finite(out.force_closure, out.dexterity, out.torque_optimization, out.l_a, out.l_b)


@settings(FAST, max_examples=120)
@given(
    data=st.data(),
    mu=st.one_of(st.floats(0.0, 10.0), st.floats(0.0, 10.0), VALUES, st.just(10**400)),
    # Few edges for the valid runs (the hull's cost grows fast), huge ones for the refusals.
    cone_edges=st.one_of(st.integers(-3, 12), st.sampled_from([33, 10**7, 10**30, -(10**30)])),
    torque_radius=st.one_of(st.none(), st.none(), st.floats(1e-6, 1e6), VALUES),
)
def test_friction_cone_closure_is_bounded_and_finite(data, mu, cone_edges, torque_radius):
    points, normals = data.draw(contacts_and_normals())
    start = time.perf_counter()
    out, err = call(kin.friction_cone_closure, points, normals, mu=mu, cone_edges=cone_edges,
                    torque_radius=torque_radius)
    assert time.perf_counter() - start < 5.0
    if err is None:
        assert finite(out.epsilon)
        assert 3 <= cone_edges <= kin.MAX_CONE_EDGES and 0 <= mu <= kin.MAX_FRICTION


@FAST
@given(
    contacts=contacts_and_normals(),
    mu=st.floats(0.0, 10.0),
    cone_edges=st.integers(3, 12),
    torque_radius=st.one_of(st.none(), st.floats(1e-6, 1e6)),
)
def test_friction_cone_closure_within_the_limits_is_finite(contacts, mu, cone_edges,
                                                          torque_radius):
    points, normals = contacts
    out, err = call(kin.friction_cone_closure, points, normals, mu=mu, cone_edges=cone_edges,
                    torque_radius=torque_radius)
    if err is None:
        assert finite(out.epsilon) and np.all(out.rank <= 6)
    else:
        assert str(err).startswith(("points", "normals")), err


# --- Regressions: the reproductions of issue 27 ---------------------------------------------


@pytest.mark.parametrize("x", [1e155, 1e200, -1e300, 1.0000001e6])
def test_queries_beyond_the_coordinate_limit_are_refused(box, x):
    for query in (box.signed_distance, box.closest_point, box.contains):
        with pytest.raises(ValueError, match=r"points: coordinates beyond ±1e6 m"):
            query([[x, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"vertices: coordinates beyond ±1e6 m"):
        kin.Mesh([[0, 0, 0], [x, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    # At the limit itself all is well.
    assert finite(box.signed_distance([[1e6, -1e6, 1e6]]))


def test_se3_compose_of_an_empty_batch_is_empty():
    assert kin.se3_compose(np.zeros((0, 4, 4)), np.eye(4)).shape == (0, 4, 4)
    assert kin.se3_compose(np.eye(4), np.zeros((0, 4, 4))).shape == (0, 4, 4)
    assert kin.se3_compose(np.zeros((0, 4, 4)), np.zeros((0, 4, 4))).shape == (0, 4, 4)
    with pytest.raises(ValueError, match="B: batch of 0 does not broadcast"):
        kin.se3_compose(np.tile(np.eye(4), (2, 1, 1)), np.zeros((0, 4, 4)))


@pytest.mark.parametrize("n", [10**12, 2**64, 10**30, kin.MAX_QUERY_POINTS + 1, 0, -1])
def test_query_point_counts_beyond_the_limit_are_refused(n):
    with pytest.raises(ValueError, match=r"n: must be >= 1 and <= 1000000"):
        kin.Gripper.named("da2").query_points(n)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="n: expected an integer"):
            kin.Gripper.named("da2").query_points(bad)


def test_cone_edge_counts_beyond_the_limit_are_refused_at_once():
    p = np.array([[[-0.2, -0.02, 0], [-0.2, 0.02, 0], [0.2, -0.02, 0], [0.2, 0.02, 0]]])
    n = np.zeros_like(p)
    n[..., 1] = -np.sign(p[..., 1])
    start = time.perf_counter()
    for edges in (10**7, 10**30, kin.MAX_CONE_EDGES + 1):
        with pytest.raises(ValueError, match=r"cone_edges: must be >= 3 and <= 32"):
            kin.friction_cone_closure(p, n, cone_edges=edges)
    # 40 contacts × 4 edges = 160 wrenches > MAX_CONTACT_WRENCHES.
    many = np.tile(p, (1, 10, 1))
    with pytest.raises(ValueError, match="cone_edges: 40 contacts × 4 cone edges exceed"):
        kin.friction_cone_closure(many, np.tile(n, (1, 10, 1)), cone_edges=4)
    assert time.perf_counter() - start < 1.0
    assert kin.friction_cone_closure(p, n, cone_edges=kin.MAX_CONE_EDGES).force_closure[0]


@pytest.mark.parametrize("scale", [1e300, 1e7, -2e6])
def test_se3_exp_of_a_huge_twist_is_refused_not_nan(scale):
    with pytest.raises(ValueError, match=r"xi: values beyond ±1e6"):
        kin.se3_exp(np.full(6, scale))
    with pytest.raises(ValueError, match=r"w: values beyond ±1e6"):
        kin.so3_exp(np.full(3, scale))
    # The largest twist accepted still gives a finite rigid transform.
    h = kin.se3_exp(np.full(6, 1e6))
    assert finite(h) and np.allclose(h[:3, :3] @ h[:3, :3].T, np.eye(3), atol=1e-6)


def test_batches_beyond_the_row_limit_are_refused_before_copying(box):
    from cgdf import _kin

    # A zero-stride view: 2**24 + 1 rows without the memory; refused before it is copied.
    huge = np.broadcast_to(np.zeros(3), (kin.MAX_BATCH_ROWS + 1, 3))
    with pytest.raises(ValueError, match="points: 16777217 rows exceed MAX_BATCH_ROWS"):
        box._inner.signed_distance(huge)
    with pytest.raises(ValueError, match="w: 16777217 rows exceed MAX_BATCH_ROWS"):
        _kin.so3_exp(huge)


def test_counts_and_floats_too_large_for_python_conversions_are_value_errors(box):
    with pytest.raises(ValueError, match="n_points: must be >= 1 and <= 100000"):
        box.sign_audit(n_points=10**12)
    with pytest.raises(ValueError, match="seed: must be >= 0 and <= 18446744073709551615"):
        box.sign_audit(n_points=10, seed=2**64)
    with pytest.raises(ValueError, match="band: beyond the float range"):
        box.sign_audit(n_points=10, band=10**400)
    with pytest.raises(ValueError, match="points: expected an array of numbers"):
        box.signed_distance([[10**400, 0, 0]])
    with pytest.raises(ValueError, match="mu: must be a finite value >= 0 and <= MAX_FRICTION"):
        kin.friction_cone_closure(np.zeros((1, 4, 3)), np.ones((1, 4, 3)), mu=11.0)
    with pytest.raises(ValueError, match="torque_radius: must be in"):
        kin.friction_cone_closure(np.zeros((1, 4, 3)), np.ones((1, 4, 3)), torque_radius=1e-9)
    with pytest.raises(ValueError, match="distance: must be finite and >= 0"):
        kin.Gripper.named("da2").swept_back(1e7)
