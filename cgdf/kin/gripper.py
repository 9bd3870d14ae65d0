"""Parallel-jaw gripper models: collision, jaw-closing contacts, markers and query points.

Gripper frame (DA² / Robotiq-85 marker): x = closing axis, y = approach (palm to tips), origin at
the palm; the grasp center is ``(0, contact_depth, 0)``. One box model per gripper (see
:attr:`Gripper.parts`) drives collision, contact rays, drawn markers and model query points.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from cgdf import _kin
from cgdf.kin._arrays import as_batch, as_float, as_int, unbatch
from cgdf.kin.mesh import Mesh

GRIPPERS: tuple[str, ...] = tuple(_kin.GRIPPERS)


class Part(NamedTuple):
    """An axis-aligned box of the gripper, in the gripper frame (m)."""

    name: str
    center: np.ndarray
    half_extents: np.ndarray


class Contacts(NamedTuple):
    """Jaw-closing result for N poses."""

    ok: np.ndarray
    """(N,) both pads touch a surface facing them within the opening."""
    points: np.ndarray
    """(N, 2, 3) contact points of the left (-x) and right (+x) pad."""
    normals: np.ndarray
    """(N, 2, 3) unit normals pointing into the object."""


class Gripper:
    """A gripper by name: ``Gripper.named("da2")`` or ``Gripper.named("franka_long")``."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner

    @classmethod
    def named(cls, name: str) -> "Gripper":
        """The gripper registered as ``name`` (one of :data:`GRIPPERS`)."""
        return cls(_kin.Gripper.named(name))

    name = property(lambda self: self._inner.name)
    max_opening = property(lambda self: self._inner.max_opening, doc="Pad distance when open (m).")
    contact_depth = property(
        lambda self: self._inner.contact_depth, doc="y of the contact rays (m)."
    )

    @property
    def grasp_center(self) -> np.ndarray:
        """Grasp center in the gripper frame, ``(0, contact_depth, 0)``."""
        return np.array([0.0, self.contact_depth, 0.0])

    @property
    def parts(self) -> list[Part]:
        """The boxes the gripper is made of."""
        return [Part(n, np.array(c), np.array(h)) for n, c, h in self._inner.parts]

    def swept_back(self, distance: float) -> "Gripper":
        """The volume swept while backing out ``distance`` (m) along the approach: each part
        stretched toward -y. Testing it for collision checks the whole approach path at once.
        ``distance`` must be in ``[0, MAX_COORDINATE]`` (see :mod:`cgdf.kin.limits`)."""
        return Gripper(self._inner.swept_back(as_float(distance, "distance")))

    def marker_segments(self) -> np.ndarray:
        """``(S, 2, 3)`` line segments (gripper frame) for drawing."""
        return self._inner.marker_segments()

    def query_points(self, n: int) -> np.ndarray:
        """``(n, 3)`` points spread evenly along the gripper (gripper frame), deterministic;
        ``1 <= n <= MAX_QUERY_POINTS`` (1e6, see :mod:`cgdf.kin.limits`)."""
        return self._inner.query_points(as_int(n, "n"))

    def in_collision(self, mesh: Mesh, poses: Any) -> np.ndarray:
        """Whether the gripper at each pose ``(N, 4, 4)`` (mesh frame) touches the surface or
        lies inside the object. Pose entries within ±``MAX_COORDINATE`` (m)."""
        p, single = as_batch(poses, (4, 4), "poses")
        return unbatch(self._inner.in_collision(_inner(mesh), p), single)

    def overlaps(self, poses_a: Any, poses_b: Any) -> np.ndarray:
        """Whether two copies of this gripper at ``poses_a[i]`` and ``poses_b[i]`` ``(N, 4, 4)``
        (one frame) intersect: a dual-arm pair must not put one hand through the other."""
        a, single = as_batch(poses_a, (4, 4), "poses_a")
        b, _ = as_batch(poses_b, (4, 4), "poses_b")
        return unbatch(self._inner.overlaps(a, b), single)

    def contacts(self, mesh: Mesh, poses: Any) -> Contacts:
        """Closes the jaws at each pose ``(N, 4, 4)`` by casting a ray from each pad toward the
        center along the closing axis."""
        p, single = as_batch(poses, (4, 4), "poses")
        ok, points, normals = self._inner.contacts(_inner(mesh), p)
        return Contacts(unbatch(ok, single), unbatch(points, single), unbatch(normals, single))

    def __repr__(self) -> str:
        return f'Gripper.named("{self.name}")'


def _inner(mesh: Any) -> Any:
    if not isinstance(mesh, Mesh):
        raise ValueError(f"mesh: expected cgdf.kin.Mesh, got {type(mesh).__name__}")
    return mesh._inner
