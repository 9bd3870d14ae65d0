"""Why constrained grasps fail: each grasp of a part-guided run sorted into one class, checked
against the exact mesh, and the step of the run at which its final class set in.

Classes, first match wins:

- ``off_target``: the grasp center is farther than 6 cm from its region (the TG test fails);
- ``floating``: on target, but the center is in the air, farther than 2 cm from the object's
  surface (a center inside the object is not: a thick part between the jaws puts it there);
- ``colliding``: near the surface, but the gripper intersects or lies inside the object;
- ``no_contact``: collision-free, but the jaws close without touching a surface on each pad;
- ``slipping``: both pads touch, but a contact normal lies outside the friction cone of the
  closing axis (the grasp would slide when squeezed);
- ``fine``: on target, collision-free and antipodal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cgdf import kin
from cgdf.grasp.centers import grasp_centers
from cgdf.grasp.checks import check_grasps
from cgdf.grasp.targets import TARGET_DISTANCE, target_grasps

CLASSES = ("off_target", "floating", "colliding", "no_contact", "slipping", "fine")
SURFACE_DISTANCE = 0.02
"""How near (m) a grasp center outside the object must be to its surface not to count as
``floating``."""


def classify(mesh: kin.Mesh, object_from_grasp: np.ndarray, region_points: np.ndarray, *,
             gripper: str = "da2", mu: float = kin.FRICTION_MU,
             target_distance: float = TARGET_DISTANCE,
             surface_distance: float = SURFACE_DISTANCE) -> np.ndarray:
    """The class index into :data:`CLASSES` of each grasp ``(…, 4, 4)`` aimed at the region
    ``region_points (M, 3)``, in the mesh's frame."""
    poses = np.asarray(object_from_grasp, dtype=np.float64)
    shape = poses.shape[:-2]
    flat = poses.reshape(-1, 4, 4)
    on_target = target_grasps(flat, region_points, gripper=gripper, distance=target_distance)
    centers = grasp_centers(flat, gripper)
    _, distance, _ = mesh.closest_point(centers)
    in_air = (distance > surface_distance) & ~mesh.contains(centers)
    check = check_grasps(mesh, flat, gripper=gripper, mu=mu)
    failures = (~on_target, in_air, check.collision, ~check.contacts, ~check.antipodal)
    label = np.full(len(flat), CLASSES.index("fine"))
    for index in reversed(range(len(failures))):  # the first failure that holds wins
        label[failures[index]] = index
    return label.reshape(shape)


@dataclass
class Taxonomy:
    """Final classes of one region's grasps and where each set in."""

    final: np.ndarray
    """(G,) class index of each grasp at the run's end."""
    onset: np.ndarray
    """(G,) the first step from which the grasp stayed in its final class to the end."""

    def shares(self) -> dict[str, float]:
        """The share of grasps in each class."""
        return {name: float(np.mean(self.final == i)) for i, name in enumerate(CLASSES)}

    def median_onset(self) -> dict[str, float | None]:
        """Per class, the median step at which its grasps settled in it (``None``: no grasp)."""
        return {name: float(np.median(self.onset[self.final == i])) if (self.final == i).any()
                else None for i, name in enumerate(CLASSES)}


def trajectory_taxonomy(mesh: kin.Mesh, steps: np.ndarray, final: np.ndarray,
                        region_points: np.ndarray, **kwargs) -> Taxonomy:
    """Classifies one region's grasps at every logged step ``steps (S, G, 4, 4)`` and at the
    end ``final (G, 4, 4)``; the onset of a grasp is the first step of the unbroken run of its
    final class that reaches the end."""
    per_step = classify(mesh, np.concatenate([steps, final[None]]), region_points, **kwargs)
    last = per_step[-1]
    same = per_step == last[None]
    # Index of the last step that differs from the final class (-1: none), plus one.
    differs = ~same
    last_differ = np.where(differs.any(axis=0),
                           len(per_step) - 1 - np.argmax(differs[::-1], axis=0), -1)
    return Taxonomy(last, np.minimum(last_differ + 1, len(steps)))
