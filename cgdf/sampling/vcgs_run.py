"""One sampling run of the VCGS baseline: the conditional VAE draws many grasps per region, the
grasp evaluator keeps the best, and the rest is a CGDF run's (TG, collisions, arm sets, the run
log in the same layout).

A VCGS run has one step. Its "energies" are the evaluator's −log P(success) (e′; e″ is NaN, as
there is no part branch) and its threshold is log 2: a grasp is kept when the evaluator gives it
at least even odds, so TG, SE and the explorer's plots read it as they read a CGDF run.
"""

from __future__ import annotations

import math

import numpy as np

from cgdf.evaluator import GraspEvaluator, grasp_log_success, region_masks
from cgdf.model.vcgs import VcgsModel, sample_vcgs
from cgdf.runlog.records import StepRecord
from cgdf.sampling.run import RunOutput, conclude, start_run
from cgdf.sampling.sampler import SampleResult

KEEP_THRESHOLD = math.log(2.0)
"""−log P(success) below which a VCGS grasp counts as kept (P ≥ 0.5)."""


def run_vcgs(model: VcgsModel, cloud: np.ndarray, regions: list[np.ndarray], *,
             n_grasps: int, evaluator: GraspEvaluator, draws: int = 4, seed: int = 0, sink=None,
             mesh=None, reject_collisions: bool = False, region_names: list[str] | None = None,
             metadata: dict | None = None, max_sets: int = 10, rank_by: str = "evaluator",
             mesh_arrays: tuple[np.ndarray, np.ndarray] | None = None) -> RunOutput:
    """Samples ``draws × n_grasps`` grasps per region, keeps the ``n_grasps`` the evaluator
    scores best, and ranks arm sets by ``rank_by`` (by default the evaluator; ``energy`` sums
    the same −log P, ``force_closure`` needs ``mesh``). An evaluator with ``region_bit`` (VCGS's
    own) judges each region's draws with that region's flags on the cloud.

    Raises:
        ValueError: no regions (VCGS is a constrained sampler), ``draws < 1``, a gripper the
            evaluator does not judge, or ``reject_collisions`` without a mesh.
    """
    if not regions:
        raise ValueError("VCGS samples on target regions; it has no unconstrained mode")
    if draws < 1:
        raise ValueError(f"draws: expected at least 1 per kept grasp, got {draws}")
    if reject_collisions and mesh is None:
        raise ValueError("reject_collisions needs the object's mesh (a point cloud has none)")
    gripper = model.config.gripper
    if evaluator.config.gripper != gripper:
        raise ValueError(f"the evaluator judges the {evaluator.config.gripper!r} gripper, the "
                         f"VCGS model samples for {gripper!r}")
    cloud = np.asarray(cloud, dtype=np.float64)
    names = region_names or [f"region_{i}" for i in range(len(regions))]
    start_run(sink, {**(metadata or {}), "sampler": {"method": "vcgs", "n_grasps": n_grasps,
                                                     "draws": draws, "seed": seed},
                     "threshold": KEEP_THRESHOLD}, cloud, regions, names, gripper, mesh_arrays)
    masks = region_masks(len(cloud), regions)
    poses, cost = [], []
    for i, region in enumerate(regions):
        drawn = sample_vcgs(model, cloud, region, draws * n_grasps, seed=seed + i)
        drawn_cost = -grasp_log_success(evaluator, cloud, drawn, masks[i])
        best = np.argsort(drawn_cost, kind="stable")[:n_grasps]
        poses.append(drawn[best])
        cost.append(drawn_cost[best])
    result = SampleResult(np.stack(poses), np.stack(cost), np.full((len(regions), n_grasps),
                                                                   np.nan),
                          np.stack(cost) < KEEP_THRESHOLD, KEEP_THRESHOLD, 1)
    if sink is not None:
        shape = result.e_full.shape
        sink.step(StepRecord(step=0, k=0.0, sigma=0.0, step_size=0.0,
                             object_from_grasp=result.object_from_grasp, e_full=result.e_full,
                             e_part=result.e_part, active_part=np.zeros(shape, bool),
                             grad_norm=np.zeros(shape)))
    return conclude(result, cloud, regions, names, gripper, sink=sink, mesh=mesh,
                    reject_collisions=reject_collisions, max_sets=max_sets, rank_by=rank_by,
                    evaluator=evaluator, kept_rule="the evaluator's P(success) >= 0.5",
                    log_p=-result.e_full)
