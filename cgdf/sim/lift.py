"""The multi-gripper lift test behind GSR, as the paper describes it for two arms: K
free-floating grippers at an arm set's poses (K = 2: a pair) around a free-floating object, all
close until their fingers stall, gravity is switched on, all grippers lift together, and the set
succeeds if the object is still within its span of the grippers' mean grasp center at the end.

Grasps are given for the gripper the model was trained with (``source_gripper``, DA²'s) and are
moved along their approach axis so that the simulated gripper's grasp center lands on theirs.
Episodes are independent and deterministic (each starts from a reset state), so running them in
parallel gives the same numbers as running them in order.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Callable

import numpy as np

from cgdf import kin
from cgdf.progress import ProgressBar
from cgdf.sim.scene import FINGERS, LiftConfig, scene_xml

_STALL_SPEED = 1e-3  # m/s: fingers slower than this have stopped closing
_STALL_STEPS = 25
_MIN_CLOSE_TIME = 0.05


@dataclass
class LiftResult:
    """Per arm set ``(N,)``, of sets of :attr:`arms` grippers."""

    held: np.ndarray
    """The object ended within its span of the grippers' mean grasp center."""
    drift: np.ndarray
    """How far (m) the object moved relative to the grippers from the end of the settle phase
    (gravity on, grippers still) to the end of the episode."""
    start_collision: np.ndarray
    """Any simulated gripper of the set intersected the exact mesh at its start pose (simulated
    anyway, as the paper does: slight collisions often still lift)."""
    diverged: np.ndarray
    """The physics blew up (non-finite or huge state); counted as not held."""
    arms: int
    """Grippers per set (2: pairs)."""

    def shares(self) -> dict:
        """GSR and its companions; ``gsr_pairs`` counts the sets, ``gsr_arms`` their arms."""
        n = len(self.held)
        if n == 0:
            raise ValueError("GSR: no arm sets were simulated")
        held_drift = self.drift[self.held]
        return {"gsr_pairs": n, "gsr_arms": self.arms, "gsr": float(self.held.mean()),
                # Stricter: held, and no hand started inside or through the object.
                "gsr_collision_free": float((self.held & ~self.start_collision).mean()),
                "gsr_start_collision": float(self.start_collision.mean()),
                "gsr_diverged": int(self.diverged.sum()),
                "gsr_median_drift": float(np.median(held_drift)) if len(held_drift) else None}


def align_to_gripper(poses: np.ndarray, source: str, target: str) -> np.ndarray:
    """``poses`` of the ``source`` gripper moved along their approach axis (y) so that the
    ``target`` gripper's grasp center coincides with the source's."""
    shift = kin.Gripper.named(source).contact_depth - kin.Gripper.named(target).contact_depth
    out = np.array(poses, dtype=np.float64)
    out[..., :3, 3] += shift * out[..., :3, 1]
    return out


class LiftEpisode:
    """One compiled scene of ``arms`` grippers; :meth:`run` simulates an arm set from a reset
    state."""

    def __init__(self, parts: list[np.ndarray], settings: LiftConfig, arms: int) -> None:
        import mujoco

        self._mj = mujoco
        self.settings = settings
        self.arms = arms
        self.model = mujoco.MjModel.from_xml_string(scene_xml(parts, settings, arms))
        self.data = mujoco.MjData(self.model)
        name = lambda kind, n: mujoco.mj_name2id(self.model, kind, n)  # noqa: E731
        body, joint = mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT
        self.object = name(body, "object")
        arm_ids = range(arms)
        self.grippers = [name(body, f"g{i}") for i in arm_ids]
        self.mocap = [self.model.body_mocapid[name(body, f"g{i}_target")] for i in arm_ids]
        self.free_qpos = [self.model.jnt_qposadr[name(joint, f"g{i}_free")] for i in arm_ids]
        self.finger_dofs = np.array([self.model.jnt_dofadr[name(joint, f"g{i}_{f}")]
                                     for i in arm_ids for f in FINGERS])
        points = np.concatenate(parts)
        self.span = float(np.linalg.norm(points.max(0) - points.min(0)))
        self.grasp_center = kin.Gripper.named(settings.gripper).grasp_center

    def _steps(self, seconds: float) -> int:
        return max(1, int(round(seconds / self.settings.timestep)))

    def _place(self, arm_set: np.ndarray) -> None:
        m, d = self.model, self.data
        self._mj.mj_resetData(m, d)
        m.opt.gravity[:] = 0.0
        for i in range(self.arms):
            quat = np.empty(4)
            self._mj.mju_mat2Quat(quat, np.ascontiguousarray(arm_set[i, :3, :3]).ravel())
            d.mocap_pos[self.mocap[i]] = arm_set[i, :3, 3]
            d.mocap_quat[self.mocap[i]] = quat
            a = self.free_qpos[i]
            d.qpos[a:a + 3] = arm_set[i, :3, 3]
            d.qpos[a + 3:a + 7] = quat
        self._mj.mj_forward(m, d)

    def _grasp_midpoint(self) -> np.ndarray:
        """The mean of the grippers' grasp centers (world frame)."""
        d = self.data
        centers = [d.xpos[g] + d.xmat[g].reshape(3, 3) @ self.grasp_center for g in self.grippers]
        return sum(centers) / self.arms

    def diverged(self) -> bool:
        """Whether MuJoCo flagged a non-finite or huge position, velocity or acceleration."""
        w = self._mj.mjtWarning
        return any(self.data.warning[int(k)].number > 0
                   for k in (w.mjWARN_BADQPOS, w.mjWARN_BADQVEL, w.mjWARN_BADQACC))

    def run(self, arm_set: np.ndarray,
            on_step: Callable[[float, "LiftEpisode"], None] | None = None) -> tuple[bool, float]:
        """Simulates ``arm_set`` ``(arms, 4, 4)`` (simulated-gripper poses, object frame).

        Returns ``(held, drift)``; a diverged episode returns ``(False, inf)`` (see
        :meth:`diverged`). ``on_step(time, self)`` is called after every physics step.
        """
        m, d, s, mj = self.model, self.data, self.settings, self._mj
        if arm_set.shape != (self.arms, 4, 4):
            raise ValueError(f"arm set: expected ({self.arms}, 4, 4) poses, got {arm_set.shape}")
        self._place(arm_set)

        def step() -> None:
            mj.mj_step(m, d)
            if on_step is not None:
                on_step(float(d.time), self)

        d.ctrl[:] = s.finger_force
        still = 0
        for n in range(self._steps(s.close_time)):
            step()
            moving = np.abs(d.qvel[self.finger_dofs]).max() > _STALL_SPEED
            still = 0 if moving else still + 1
            if still >= _STALL_STEPS and n * s.timestep >= _MIN_CLOSE_TIME:
                break
        m.opt.gravity[:] = (0.0, 0.0, -9.81)
        for _ in range(self._steps(s.settle_time)):
            step()
        offset0 = d.xpos[self.object] - self._grasp_midpoint()
        z0 = np.array([d.mocap_pos[i, 2] for i in self.mocap])
        n_lift = self._steps(s.lift_time)
        for n in range(1, n_lift + 1):
            u = n / n_lift
            for i, z in zip(self.mocap, z0):
                d.mocap_pos[i, 2] = z + s.lift_height * u * u * (3.0 - 2.0 * u)  # smoothstep
            step()
        for _ in range(self._steps(s.hold_time)):
            step()
        offset = d.xpos[self.object] - self._grasp_midpoint()
        if self.diverged() or not np.all(np.isfinite(offset)):
            return False, float("inf")
        return bool(np.linalg.norm(offset) < self.span), float(np.linalg.norm(offset - offset0))


def check_pairs(pairs: np.ndarray) -> np.ndarray:
    """``pairs`` as exact rigid ``(N, 2, 4, 4)`` float64 poses (:func:`check_sets` with K = 2).

    Raises:
        ValueError: wrong shape, no pairs, non-finite values or a pose that is not rigid.
    """
    pairs = np.asarray(pairs)
    if pairs.ndim != 4 or pairs.shape[1:] != (2, 4, 4):
        raise ValueError(f"pairs: expected (N, 2, 4, 4) poses, got {pairs.shape}")
    return _rigid(pairs, "pairs", "arm pairs")


def check_sets(sets: np.ndarray) -> np.ndarray:
    """``sets`` as exact rigid ``(N, K, 4, 4)`` float64 poses, K ≥ 1 grippers per set.

    Raises:
        ValueError: wrong shape, no sets, non-finite values or a pose that is not rigid.
    """
    sets = np.asarray(sets)
    if sets.ndim != 4 or sets.shape[2:] != (4, 4) or sets.shape[1] < 1:
        raise ValueError(f"sets: expected (N, K, 4, 4) poses with K >= 1, got {sets.shape}")
    return _rigid(sets, "sets", "arm sets")


def _rigid(poses: np.ndarray, what: str, items: str) -> np.ndarray:
    """``(N, K, 4, 4)`` ``poses`` as float64 with exact rotations; ``what`` and ``items`` name
    them in errors."""
    out = np.asarray(poses, dtype=np.float64)
    if len(out) == 0:
        raise ValueError(f"{what}: no {items} to simulate")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{what}: non-finite values")
    rot = out[..., :3, :3]
    # The kinematics core's rule (see kin.ORTHONORMAL_TOLERANCE): Frobenius norm of RᵀR − I.
    err = np.linalg.norm(np.swapaxes(rot, -1, -2) @ rot - np.eye(3), axis=(-1, -2))
    bottom = np.abs(out[..., 3, :] - [0, 0, 0, 1]).max(axis=-1)
    bad = (err > kin.ORTHONORMAL_TOLERANCE) | (bottom > 1e-9) | (np.linalg.det(rot) < 0)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{what}: pose {index} is not a rigid transform")
    u, _, vt = np.linalg.svd(rot)  # remove float32 round-off: MuJoCo wants exact rotations
    out[..., :3, :3] = u @ vt
    return out


_WORKER: LiftEpisode | None = None


def _init_worker(parts: list[np.ndarray], settings: LiftConfig, arms: int) -> None:
    global _WORKER
    _WORKER = LiftEpisode(parts, settings, arms)


def _run_chunk(sets: np.ndarray) -> list[tuple[bool, float]]:
    assert _WORKER is not None
    return [_WORKER.run(p) for p in sets]


def simulate_sets(parts: list[np.ndarray], mesh: kin.Mesh, sets: np.ndarray, *,
                  source_gripper: str = "da2", settings: LiftConfig | None = None,
                  workers: int = 1, progress: bool = False) -> LiftResult:
    """Runs the lift test for each arm set ``(N, K, 4, 4)`` (``source_gripper`` poses in the
    object frame; K grippers close and lift together) on the object's convex ``parts`` (from
    :func:`cgdf.sim.convex_parts`); the exact ``mesh`` only reports start collisions.

    Raises:
        ValueError: malformed or empty sets, or bad settings.
    """
    return _simulate(parts, mesh, check_sets(sets), source_gripper, settings, workers, progress)


def simulate_pairs(parts: list[np.ndarray], mesh: kin.Mesh, pairs: np.ndarray, *,
                   source_gripper: str = "da2", settings: LiftConfig | None = None,
                   workers: int = 1, progress: bool = False) -> LiftResult:
    """:func:`simulate_sets` for arm pairs ``(N, 2, 4, 4)``.

    Raises:
        ValueError: malformed or empty pairs, or bad settings.
    """
    return _simulate(parts, mesh, check_pairs(pairs), source_gripper, settings, workers, progress)


def _simulate(parts: list[np.ndarray], mesh: kin.Mesh, sets: np.ndarray, source_gripper: str,
              settings: LiftConfig | None, workers: int, progress: bool) -> LiftResult:
    """The episodes of checked ``sets`` ``(N, K, 4, 4)``, in order or over ``workers``
    processes."""
    settings = settings or LiftConfig()
    if workers < 1:
        raise ValueError(f"workers: expected at least 1, got {workers}")
    arms = sets.shape[1]
    sets = align_to_gripper(sets, source_gripper, settings.gripper)
    start_collision = kin.Gripper.named(settings.gripper).in_collision(
        mesh, sets.reshape(-1, 4, 4)).reshape(-1, arms).any(axis=1)
    chunks = np.array_split(sets, max(1, -(-len(sets) // 8)))
    results: list[tuple[bool, float]] = []
    with ProgressBar("lift test", len(sets), enabled=progress) as bar:
        if workers <= 1:
            episode = LiftEpisode(parts, settings, arms)
            outputs = ([episode.run(p) for p in chunk] for chunk in chunks)
            for out in outputs:
                results += out
                bar.update(advance=len(out))
        else:
            with ProcessPoolExecutor(workers, mp_context=get_context("spawn"),
                                     initializer=_init_worker,
                                     initargs=(parts, settings, arms)) as pool:
                for out in pool.map(_run_chunk, chunks):
                    results += out
                    bar.update(advance=len(out))
    held = np.array([r[0] for r in results], dtype=bool)
    drift = np.array([r[1] for r in results])
    return LiftResult(held, drift, start_collision, ~np.isfinite(drift), arms)
