"""Typed façade over the Rust geometry core ``cgdf._kin``.

Only this package imports the extension. Inputs may be numpy arrays, nested lists or torch
tensors; everything crosses into Rust as contiguous float64 and comes back as numpy.

Every function refuses input it cannot handle with ``ValueError`` (``TypeError`` for the wrong
kind of object) naming the argument: wrong shapes, NaN or infinity, values or sizes beyond the
limits of :mod:`cgdf.kin.limits` (coordinates beyond ±1e6 m, more than 2**24 rows, ...). Within
them the results are finite and the time is bounded by the input; the core never panics.
"""

from cgdf.kin.force_closure import (
    DA2_RANK_EPSILON,
    FRICTION_MU,
    Da2Quality,
    FrictionClosure,
    da2_qualities,
    friction_cone_closure,
)
from cgdf.kin.gripper import GRIPPERS, Contacts, Gripper, Part
from cgdf.kin.lie import (
    ORTHONORMAL_TOLERANCE,
    se3_adjoint,
    se3_compose,
    se3_exp,
    se3_inv,
    se3_left_jacobian,
    se3_log,
    so3_exp,
    so3_left_jacobian,
    so3_log,
)
from cgdf.kin.limits import (
    MAX_AUDIT_PROBES,
    MAX_BATCH_ROWS,
    MAX_CONE_EDGES,
    MAX_CONTACT_WRENCHES,
    MAX_COORDINATE,
    MAX_FRICTION,
    MAX_QUERY_POINTS,
    MIN_TORQUE_RADIUS,
)
from cgdf.kin.mesh import Mesh, SignAudit

__all__ = [
    "DA2_RANK_EPSILON",
    "FRICTION_MU",
    "GRIPPERS",
    "MAX_AUDIT_PROBES",
    "MAX_BATCH_ROWS",
    "MAX_CONE_EDGES",
    "MAX_CONTACT_WRENCHES",
    "MAX_COORDINATE",
    "MAX_FRICTION",
    "MAX_QUERY_POINTS",
    "MIN_TORQUE_RADIUS",
    "ORTHONORMAL_TOLERANCE",
    "Contacts",
    "Da2Quality",
    "FrictionClosure",
    "Gripper",
    "Mesh",
    "Part",
    "SignAudit",
    "da2_qualities",
    "friction_cone_closure",
    "se3_adjoint",
    "se3_compose",
    "se3_exp",
    "se3_inv",
    "se3_left_jacobian",
    "se3_log",
    "so3_exp",
    "so3_left_jacobian",
    "so3_log",
]
