"""The MuJoCo scene of the lift test: a free object made of convex parts and K free-floating
parallel grippers (one per arm), each a mocap target welded to a free base that carries two
force-driven slide fingers. Gripper geometry comes from the kinematics core's boxes
(:attr:`cgdf.kin.Gripper.parts`), the one definition behind collision checks, contact rays and
markers.

World frame = the object's mesh frame; gravity is along −z and starts switched off.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cgdf import kin
from cgdf.config_checks import check_numbers

FINGERS = ("left_finger", "right_finger")
# Gripper geoms collide with the object only: contype/conaffinity bits 1 (gripper) and 2 (object).
_GRIPPER_BITS = 'contype="1" conaffinity="2"'
_OBJECT_BITS = 'contype="2" conaffinity="1"'


@dataclass(frozen=True)
class LiftConfig:
    """The physical set-up and the phases of one lift episode (SI units)."""

    gripper: str = "franka_long"
    """Simulated gripper (the paper: a Franka Panda hand with 6 cm longer fingers)."""
    friction: float = 1.0
    """Sliding friction of object and fingers (MuJoCo takes the larger of the two)."""
    density: float = 400.0
    """Object density (kg/m³), applied to the convex parts' volume."""
    finger_force: float = 70.0
    """Closing force per finger (N); a Franka hand's continuous force is 70 N."""
    finger_damping: float = 200.0
    """Slide-joint damping (N·s/m): free fingers close at force / damping m/s."""
    timestep: float = 0.002
    close_time: float = 0.6
    """Longest closing phase (s); it ends earlier once all fingers stall."""
    settle_time: float = 0.2
    """Gravity on, grippers still (s)."""
    lift_height: float = 0.3
    lift_time: float = 1.0
    hold_time: float = 0.5

    def __post_init__(self) -> None:
        kin.Gripper.named(self.gripper)  # raises on an unknown name
        check_numbers(self, "lift settings: ", skip=("gripper",), positive="a positive number")


def _floats(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in np.ravel(values))


def _gripper_xml(i: int, gripper: kin.Gripper, s: LiftConfig) -> tuple[str, str, str]:
    """(bodies, equality, actuators) of gripper ``i``."""
    fixed, fingers = [], []
    for part in gripper.parts:
        box = (f'<geom type="box" pos="{_floats(part.center)}" size="{_floats(part.half_extents)}" '
               f'{_GRIPPER_BITS} friction="{s.friction} 0.005 0.0001"/>')
        (fingers if part.name in FINGERS else fixed).append((part.name, box))
    if sorted(n for n, _ in fingers) != sorted(FINGERS):
        raise ValueError(f"gripper {gripper.name}: expected parts {FINGERS}")
    travel = 0.5 * gripper.max_opening
    finger_bodies = []
    for name, box in fingers:
        axis = "1 0 0" if name == "left_finger" else "-1 0 0"  # both slide toward the center
        finger_bodies.append(
            f'<body name="g{i}_{name}" gravcomp="1">'
            f'<joint name="g{i}_{name}" type="slide" axis="{axis}" limited="true" '
            f'range="0 {travel:.9g}" damping="{s.finger_damping}"/>{box}</body>')
    bodies = (f'<body name="g{i}_target" mocap="true"/>'
              f'<body name="g{i}" gravcomp="1"><freejoint name="g{i}_free"/>'
              + "".join(b for _, b in fixed) + "".join(finger_bodies) + "</body>")
    equality = f'<weld body1="g{i}_target" body2="g{i}" relpose="0 0 0 1 0 0 0" solref="0.01 1"/>'
    actuators = "".join(
        f'<motor name="g{i}_{name}" joint="g{i}_{name}" ctrllimited="true" '
        f'ctrlrange="0 {s.finger_force}"/>' for name in FINGERS)
    return bodies, equality, actuators


def scene_xml(parts: list[np.ndarray], settings: LiftConfig, arms: int) -> str:
    """MJCF of the object (convex ``parts``, each ``(n, 3)`` vertices in metres) and ``arms``
    grippers, named ``g0`` … ``g{arms - 1}``."""
    if not parts:
        raise ValueError("parts: the object needs at least one convex part")
    if arms < 1:
        raise ValueError(f"arms: expected at least one gripper, got {arms}")
    gripper = kin.Gripper.named(settings.gripper)
    assets = "".join(f'<mesh name="part{j}" vertex="{_floats(p)}"/>' for j, p in enumerate(parts))
    geoms = "".join(
        f'<geom type="mesh" mesh="part{j}" density="{settings.density}" {_OBJECT_BITS} '
        f'friction="{settings.friction} 0.005 0.0001"/>' for j in range(len(parts)))
    pieces = [_gripper_xml(i, gripper, settings) for i in range(arms)]
    return (
        '<mujoco model="cgdf_lift">'
        f'<option timestep="{settings.timestep}" gravity="0 0 0" integrator="implicitfast" '
        # No silent reset on divergence: a blown-up episode must read as a failure.
        'cone="elliptic" impratio="10"><flag autoreset="disable"/></option>'
        # Contact stiffness time constant: 4 ms, and never under two steps (MuJoCo's limit).
        f'<default><geom condim="4" solref="{max(0.004, 2 * settings.timestep):.9g} 1"/></default>'
        f"<asset>{assets}</asset>"
        f'<worldbody><body name="object"><freejoint name="object_free"/>{geoms}</body>'
        + "".join(p[0] for p in pieces) + "</worldbody>"
        "<equality>" + "".join(p[1] for p in pieces) + "</equality>"
        "<actuator>" + "".join(p[2] for p in pieces) + "</actuator>"
        "</mujoco>")
