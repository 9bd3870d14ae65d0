"""One sampling run end to end: regions → guided sampling (every step to the sink) → optional
collision rejection on the exact mesh → on-target share → ranked arm sets → closing summary."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from cgdf import kin
from cgdf.evaluator import GraspEvaluator, region_masks, regions_log_success, set_log_success
from cgdf.grasp import ArmSet, assemble, target_grasps
from cgdf.model import GraspEnergyModel
from cgdf import precision as precisions
from cgdf.runlog.records import RunEnd, RunInfo, RunSummary
from cgdf.sampling.job import RANKINGS
from cgdf.sampling.sampler import SampleResult, SamplerConfig, sample


UNCONSTRAINED_REGION_BIT = ("this evaluator reads target regions (a VCGS evaluator); an "
                            "unconstrained run has none: rank it with one that does not")


@dataclass
class RunOutput:
    result: SampleResult
    collision_free: np.ndarray | None
    on_target: np.ndarray | None
    """``(R, G)``: center within 6 cm of the grasp's region (TG)."""
    sets: list[ArmSet]
    summary: RunSummary


def run(model: GraspEnergyModel, cloud: np.ndarray, regions: list[np.ndarray],
        config: SamplerConfig, *, threshold: float, sink=None, mesh: kin.Mesh | None = None,
        reject_collisions: bool = False, region_names: list[str] | None = None,
        metadata: dict | None = None, max_sets: int = 10, rank_by: str = "energy",
        mesh_arrays: tuple[np.ndarray, np.ndarray] | None = None,
        evaluator: GraspEvaluator | None = None) -> RunOutput:
    """Samples, checks and assembles; ``sink`` (a :class:`~cgdf.runlog.sink.StepSink`) sees it
    all. ``reject_collisions`` needs ``mesh``: colliding grasps then take no part in arm sets
    (the summary reports the numbers with and without). ``rank_by="force_closure"`` (needs
    ``mesh``) ranks arm sets by the friction-cone closure of their jaw contacts;
    ``rank_by="evaluator"`` (needs ``evaluator``) picks each region's candidates by the
    evaluator's success probability and ranks the sets by it, from the cloud alone. The
    evaluator also guides the fit steps when ``config.evaluator_weight > 0``."""
    if reject_collisions and mesh is None:
        raise ValueError("reject_collisions needs the object's mesh (a point cloud has none)")
    if rank_by not in RANKINGS:
        raise ValueError(f"rank_by: expected one of {RANKINGS}, got {rank_by!r}")
    if rank_by == "force_closure" and mesh is None:
        raise ValueError("ranking by force closure needs the object's mesh (a point cloud has "
                         "none)")
    if rank_by == "evaluator" and evaluator is None:
        raise ValueError("ranking by the evaluator needs an evaluator")
    if rank_by == "evaluator" and evaluator.config.region_bit and not regions:
        raise ValueError(UNCONSTRAINED_REGION_BIT)
    gripper = model.config.gripper
    cloud = np.asarray(cloud, dtype=np.float64)
    names = region_names or [f"region_{i}" for i in range(len(regions))]
    precision = precisions.resolve(config.precision, model.query_offsets.device.type)
    start_run(sink, {**(metadata or {}), "sampler": _config_dict(config), "threshold": threshold,
                     "precision": precision}, cloud, regions, names, gripper, mesh_arrays)
    result = sample(model, cloud, regions, config, threshold=threshold, sink=sink,
                    evaluator=evaluator)
    return conclude(result, cloud, regions, names, gripper, sink=sink, mesh=mesh,
                    reject_collisions=reject_collisions, max_sets=max_sets, rank_by=rank_by,
                    evaluator=evaluator)


def start_run(sink, metadata: dict, cloud: np.ndarray, regions: list[np.ndarray],
              names: list[str], gripper: str,
              mesh_arrays: tuple[np.ndarray, np.ndarray] | None) -> None:
    """Hands the run's static content to ``sink`` (if any)."""
    if sink is not None:
        sink.start(RunInfo(
            metadata=metadata, cloud=cloud, regions=list(regions), region_names=names,
            mesh_vertices=None if mesh_arrays is None else mesh_arrays[0],
            mesh_faces=None if mesh_arrays is None else mesh_arrays[1],
            gripper_segments=kin.Gripper.named(gripper).marker_segments()))


def conclude(result: SampleResult, cloud: np.ndarray, regions: list[np.ndarray],
             names: list[str], gripper: str, *, sink=None, mesh: kin.Mesh | None = None,
             reject_collisions: bool = False, max_sets: int = 10, rank_by: str = "energy",
             evaluator: GraspEvaluator | None = None, kept_rule: str | None = None,
             log_p: np.ndarray | None = None) -> RunOutput:
    """What follows the sampling, whichever sampler it was: collisions on the mesh, TG, the
    ranked arm sets, the summary (``kept_rule``: what "kept" means when not ``e < δ``), and the
    run's end handed to ``sink``. ``log_p (R, G)``: ``evaluator``'s log P(success) of every
    final grasp, where the sampler has it already (otherwise it is computed here)."""
    free = None
    if mesh is not None:
        flat = result.object_from_grasp.reshape(-1, 4, 4)
        free = ~kin.Gripper.named(gripper).in_collision(mesh, flat).reshape(result.kept.shape)
    target = None
    if regions:
        target = np.stack([target_grasps(result.object_from_grasp[i], cloud[r], gripper=gripper)
                           for i, r in enumerate(regions)])
    usable = ranking_candidates(result.kept, rank_by)
    if reject_collisions:
        usable &= free
    if log_p is None and evaluator is not None and regions:
        log_p = regions_log_success(evaluator, cloud, result.object_from_grasp, regions)
    sets = assemble(result.object_from_grasp, result.e_full, usable, gripper=gripper,
                    max_sets=max_sets, mesh=mesh if rank_by == "force_closure" else None,
                    **(evaluator_ranking(evaluator, cloud, result.object_from_grasp, regions,
                                         log_p=log_p) if rank_by == "evaluator" else {}))
    summary = _summary(result, free, target, sets, reject_collisions, names)
    summary.kept_rule = kept_rule
    if log_p is not None:
        summary.best_success_per_region = {n: float(np.exp(row.max()))
                                           for n, row in zip(names, log_p)}
    if sink is not None:
        k = result.object_from_grasp.shape[0]
        sink.finish(RunEnd(
            object_from_grasp=result.object_from_grasp, e_full=result.e_full,
            e_part=result.e_part, kept=result.kept, collision_free=free,
            set_grasps=np.array([s.grasps for s in sets], dtype=np.int64).reshape(-1, k),
            set_energy=np.array([s.energy for s in sets]), summary=summary))
    return RunOutput(result, free, target, sets, summary)


def ranking_candidates(kept: np.ndarray, rank_by: str) -> np.ndarray:
    """Which grasps (``kept``'s shape) a ranking combines into arm sets: every one when the
    mesh's exact checks rank them (they judge each grasp themselves), else the kept ones."""
    return np.ones_like(kept, dtype=bool) if rank_by == "force_closure" else kept.copy()


def evaluator_ranking(evaluator: GraspEvaluator, cloud: np.ndarray, poses: np.ndarray,
                      regions: list[np.ndarray], *, log_p: np.ndarray | None = None) -> dict:
    """``assemble``'s arguments for ranking by the evaluator: each grasp's cost is its
    −log P(success) (``log_p``, when already computed), each shortlisted set's score its
    log P(success) as a set. An evaluator that reads target regions reads grasp row ``r`` and
    arm ``r`` of a set with region ``r``.

    Raises:
        ValueError: the evaluator reads regions and there are none (unconstrained sampling).
    """
    masks = None
    if evaluator.config.region_bit:
        if not regions:
            raise ValueError(UNCONSTRAINED_REGION_BIT)
        masks = region_masks(len(cloud), regions)
    if log_p is None:
        log_p = regions_log_success(evaluator, cloud, poses, regions)
    return {"cost": -log_p,
            "score_sets": lambda sets: set_log_success(evaluator, cloud, sets, masks)}


def _summary(result: SampleResult, free, target, sets, reject: bool,
             names: list[str]) -> RunSummary:
    s = RunSummary(grasps=int(result.kept.size), threshold=result.threshold,
                   kept=float(result.kept.mean()), steps=result.steps, sets=len(sets))
    if free is not None:
        s.collision_free = float(free.mean())
        s.kept_and_collision_free = float((result.kept & free).mean())
        s.collisions_rejected = reject
    if target is not None:
        s.on_target = float(target.mean())
        s.on_target_per_region = {n: float(t.mean()) for n, t in zip(names, target)}
        s.on_target_kept = float(target[result.kept].mean()) if result.kept.any() else 0.0
    if sets:
        s.best_set_energy = sets[0].energy
        s.best_set = list(sets[0].grasps)
        if sets[0].fc_closed is not None:
            s.sets_force_closed = float(np.mean([x.fc_closed for x in sets]))
        if sets[0].score is not None:
            s.best_set_success = float(np.exp(sets[0].score))
    return s


def _config_dict(config: SamplerConfig) -> dict:
    d = asdict(config)
    d["schedule"] = asdict(config.schedule)
    d["reseed"] = asdict(config.reseeding)  # the recall steps the run used
    return d
