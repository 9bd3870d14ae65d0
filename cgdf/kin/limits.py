"""The input limits of the geometry core (``rust/kin/src/limits.rs``), checked by the extension:
arguments beyond them raise ``ValueError`` naming the argument. Within them every function of
:mod:`cgdf.kin` returns finite results or raises ``ValueError``, in time bounded by its input.

- :data:`MAX_COORDINATE` (1e6): the largest absolute value of any float array entry: mesh
  vertices, query points, ray origins and directions, poses, contact points and normals, tangent
  vectors (m, or rad for rotation parts); also sweep distances, sign-audit bands and torque radii
  (m). Beyond about 1e154 squared distances overflow; ±1000 km leaves ample headroom.
- :data:`MAX_BATCH_ROWS` (2**24): rows of one batched call (the largest per-row result, a 6 x 6
  float64 matrix, keeps one call's result under 5 GB); split bigger batches.
- :data:`MAX_QUERY_POINTS` (1e6): ``Gripper.query_points(n)``; models use 16 to 30.
- :data:`MAX_CONE_EDGES` (32) and :data:`MAX_CONTACT_WRENCHES` (128, contacts x cone edges per
  set): the friction-cone test's 6-D hull costs about the cube of the wrench count (32 wrenches:
  ~2 ms a set; 128: ~0.1 s; 1024: over a minute).
- :data:`MAX_FRICTION` (10): Coulomb ``mu``; real values are below ~2.
- :data:`MIN_TORQUE_RADIUS` (1e-6 m): smallest ``torque_radius`` (the default's floor).
- :data:`MAX_AUDIT_PROBES` (100 000): ``Mesh.sign_audit(n_points)``; costs probes x faces.
"""

from cgdf import _kin

MAX_COORDINATE: float = _kin.MAX_COORDINATE
MAX_BATCH_ROWS: int = _kin.MAX_BATCH_ROWS
MAX_QUERY_POINTS: int = _kin.MAX_QUERY_POINTS
MAX_CONE_EDGES: int = _kin.MAX_CONE_EDGES
MAX_CONTACT_WRENCHES: int = _kin.MAX_CONTACT_WRENCHES
MAX_FRICTION: float = _kin.MAX_FRICTION
MIN_TORQUE_RADIUS: float = _kin.MIN_TORQUE_RADIUS
MAX_AUDIT_PROBES: int = _kin.MAX_AUDIT_PROBES

__all__ = [
    "MAX_AUDIT_PROBES",
    "MAX_BATCH_ROWS",
    "MAX_CONE_EDGES",
    "MAX_CONTACT_WRENCHES",
    "MAX_COORDINATE",
    "MAX_FRICTION",
    "MAX_QUERY_POINTS",
    "MIN_TORQUE_RADIUS",
]
