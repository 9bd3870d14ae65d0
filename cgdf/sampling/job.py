"""One ``cgdf sample`` job as a library call: an input and its regions, the model, the run with
its sinks (MCAP, rerun, progress bar), and the grasps h5 beside the run log.

:class:`SampleJob` holds every setting (the command line builds one); :func:`run_job` runs it on
a :class:`~cgdf.sampling.inputs.SampleInput`."""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import cgdf
from cgdf.checkpoints import DEFAULT_EVALUATOR, DEFAULT_MODEL, VCGS_EVALUATOR
from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.precision import PRECISIONS
from cgdf.precision import warning as precision_warning
from cgdf.outputs import check_outputs, require_suffix
from cgdf.progress import ProgressBar
from cgdf.runlog.records import RunEnd, RunInfo, RunSummary, StepRecord
from cgdf.runlog.sink import FanOut
from cgdf.sampling.inputs import SampleInput
from cgdf.sampling.part_names import match_part
from cgdf.sampling.regions import RegionSpec, random_regions, read_region_file, select
from cgdf.sampling.reseed import Reseeding

GRADIENTS = ("direct", "autograd")
"""How the sampler differentiates the energy: :func:`~cgdf.model.first_order.energy_and_gradient`
(``direct``: by hand, block by block, the steering context only) or autograd through
:meth:`~cgdf.model.GraspEnergyModel.energy_at` (the reference; the same values up to float
rounding)."""
RANKINGS = ("energy", "force_closure", "evaluator")
"""How arm sets are ranked: summed energy, the mesh's force closure, or the grasp evaluator."""


@dataclass(frozen=True)
class RegionRequest:
    """Which target regions a job samples on: ``count`` random ones of ``size`` cloud points
    (farthest-point seeds, nearest points), those of a region file, or none."""

    count: int = 2
    size: int = 100
    """Points per random region (of the 1000-point cloud)."""
    file: Path | None = None
    """Regions as JSON (``{"regions": [...]}``); replaces the random ones."""
    unconstrained: bool = False
    """No regions: sample on the whole object."""
    names: tuple[str, ...] = ()
    """Regions by part name (``legs``, ``"the chair's back"``), one per arm; replaces the
    random ones (see :mod:`cgdf.sampling.part_names`)."""

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ValueError(f"regions: the count must be >= 1, got {self.count}")
        if self.size < 1:
            raise ValueError(f"regions: the size must be >= 1, got {self.size}")


@dataclass(frozen=True)
class SampleJob:
    """Everything one sampling run is told."""

    out: Path
    """The run log (``.mcap``); the grasps go beside it (``.h5``)."""
    model: Path = DEFAULT_MODEL
    n_grasps: int = 300
    """Grasps per region (or in all, when unconstrained)."""
    guidance: str = "part"
    """``part`` (max of both energies) or ``naive`` (the region only, then the filter)."""
    regions: RegionRequest = field(default_factory=RegionRequest)
    threshold: float | None = None
    """The energy threshold δ; ``None`` takes the checkpoint's calibrated value."""
    reject_collisions: bool = False
    """Drop grasps the exact mesh says collide before assembling arm sets."""
    rank: str = "energy"
    """Rank arm sets by summed energy, the force closure of their contacts (needs a mesh) or
    the grasp evaluator (the cloud alone)."""
    evaluator: Path | None = None
    """The grasp evaluator's checkpoint, for ``rank="evaluator"``, ``evaluator_weight`` and
    re-seeding by the evaluator, and what keeps a VCGS model's draws (``None``: the shipped one,
    VCGS's own for a VCGS model)."""
    evaluator_weight: float = 0.0
    """λ of the evaluator's guidance in the fit steps (0: none)."""
    schedule: LangevinSchedule = field(default_factory=LangevinSchedule)
    reseed: Reseeding = field(default_factory=Reseeding)
    """Re-seeding between steps (default: strays only, :class:`~cgdf.sampling.reseed.
    Reseeding`; ``cgdf sample`` passes ``at=None``, the evaluator's re-seeding at the schedule's
    default steps)."""
    start: str = "region"
    """Start in each region's box (``region``) or the object's (``object``, the paper's)."""
    marker_every: int = 1
    """Log gripper markers every N steps (the exact state is logged every step)."""
    precision: str = "auto"
    """The energy's arithmetic while sampling (:mod:`cgdf.precision`)."""
    gradient: str = "direct"
    """How the sampler differentiates the energy (:data:`GRADIENTS`)."""
    rerun: Path | None = None
    """Also save a rerun recording here."""
    spawn: bool = False
    """Also stream to a native rerun viewer."""
    seed: int = 0
    progress: bool = True
    input_path: Path | None = None
    """The input file (never to be written over); ``None`` for an object made in memory."""
    overwrite: bool = False
    """Replace existing outputs (else they are refused)."""
    scale: float = 1.0
    """What the input's coordinates were multiplied by (recorded; the grasps are for the scaled
    object)."""

    def __post_init__(self) -> None:
        require_suffix("--out", self.out, ".mcap")
        require_suffix("--rerun", self.rerun, ".rrd")
        if self.threshold is not None and not math.isfinite(self.threshold):
            raise ValueError(f"--threshold must be a finite energy, got {self.threshold}")
        if self.rank not in RANKINGS:
            raise ValueError(f"rank: expected one of {RANKINGS}, got {self.rank!r}")
        if self.marker_every < 1:
            raise ValueError(f"marker_every must be >= 1, got {self.marker_every}")
        if self.gradient not in GRADIENTS:
            raise ValueError(f"--gradient: expected one of {GRADIENTS}, got {self.gradient!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"--precision: expected one of {PRECISIONS}, got "
                             f"{self.precision!r}")
        if not (math.isfinite(self.evaluator_weight) and self.evaluator_weight >= 0):
            raise ValueError(f"--evaluator-guidance must be a finite number >= 0, got "
                             f"{self.evaluator_weight}")

    @property
    def reseeding(self) -> Reseeding:
        """``reseed`` with its default re-seeding and recall steps resolved for ``schedule``."""
        return self.reseed.for_schedule(self.schedule)

    @property
    def uses_evaluator(self) -> bool:
        return (self.rank == "evaluator" or self.evaluator_weight > 0
                or self.reseeding.needs_evaluator)

    @property
    def evaluator_path(self) -> Path | None:
        """The evaluator checkpoint the job reads with a CGDF or SE3Diff model, if it reads one
        (a named one always is); a VCGS model always reads one (``_vcgs_evaluator``)."""
        if self.evaluator is not None:
            return Path(self.evaluator)
        return DEFAULT_EVALUATOR if self.uses_evaluator else None

    @property
    def samples_path(self) -> Path:
        """The grasps h5 written beside the run log."""
        return Path(self.out).with_suffix(".h5")


def sampling_memory(config, n_grasps: int, regions: int) -> int:
    """Bytes the sampler needs for ``n_grasps`` per region over ``regions``: every grasp's query
    points with their plane features, MLP and energy activations, kept for the gradient (×3.5,
    measured: 217 kB per grasp for the small model, 500 and 4000 grasps on two regions)."""
    floats = config.n_points * (3 * config.c_dim + config.mlp_hidden * config.mlp_layers
                                + config.point_features + config.energy_hidden)
    return int(3.5 * 4 * floats * n_grasps * regions)


def check_memory(config, n_grasps: int, regions: int) -> None:
    """Refuses a run that would not fit in the memory this machine has available."""
    need = sampling_memory(config, n_grasps, regions)
    have = available_memory()
    if have is not None and need > 0.8 * have:
        raise ValueError(f"--n-grasps {n_grasps} would take about {need / 2**30:.3g} GB while "
                         f"sampling; this machine has {have / 2**30:.3g} GB available: use "
                         f"fewer grasps")


def available_memory() -> int | None:
    """``MemAvailable`` of ``/proc/meminfo`` in bytes (``None`` where there is none)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def choose_regions(request: RegionRequest, inp: SampleInput, seed: int
                   ) -> tuple[list[np.ndarray], list[str], list[dict]]:
    """The regions' cloud indices, names and specs (as logged) for ``request`` on ``inp``."""
    rng = np.random.default_rng(seed)
    if request.unconstrained:
        return [], [], []
    if request.names or request.file is not None:
        specs = ([RegionSpec("part", name=part, part=part)
                  for part in (match_part(n, inp.part_names) for n in request.names)]
                 if request.names else read_region_file(request.file))
        regions = [select(s, inp.cloud, point_parts=inp.point_parts, part_names=inp.part_names,
                          rng=rng) for s in specs]
        names = [s.name or f"region_{i}" for i, s in enumerate(specs)]
        return regions, names, [s.to_dict() for s in specs]
    regions = random_regions(inp.cloud, request.count, request.size, rng)
    specs = [RegionSpec("indices", name=f"region_{i}", indices=tuple(int(j) for j in r)).to_dict()
             for i, r in enumerate(regions)]
    return regions, [f"region_{i}" for i in range(request.count)], specs


class _ProgressSink:
    """The progress bar as a step sink: one tick per diffusion step."""

    def __init__(self, total: int, enabled: bool) -> None:
        self._bar = ProgressBar("sampling", total, enabled=enabled, show_remaining=False)
        self._bar.__enter__()

    def start(self, info: RunInfo) -> None:
        pass

    def step(self, record: StepRecord) -> None:
        e = record.e_full[np.isfinite(record.e_full)]
        self._bar.update(advance=1, status=f"k {record.k:.3f}  mean e' {e.mean():.2f}"
                         if len(e) else "")

    def finish(self, end: RunEnd) -> None:
        pass

    def close(self) -> None:
        self._bar.__exit__(None, None, None)


def run_job(job: SampleJob, inp: SampleInput) -> RunSummary:
    """Runs one sampling job on ``inp`` and writes ``job.out`` and ``job.samples_path``."""
    from cgdf.model.checkpoint import checkpoint_arch, load_model, read_checkpoint
    from cgdf.runlog.mcap_log import McapRunLog
    from cgdf.runlog.rerun_log import RerunRunLog
    from cgdf.sampling.output import write_samples
    from cgdf.sampling.run import run
    from cgdf.sampling.sampler import SamplerConfig, check_evaluator

    vcgs = checkpoint_arch(read_checkpoint(job.model)) == "vcgs"
    check_outputs({"--out": job.out, "the grasps file": job.samples_path, "--rerun": job.rerun},
                  {"the sampled file": job.input_path, "--model": job.model,
                   "--region-file": job.regions.file,
                   "--evaluator": _vcgs_evaluator(job) if vcgs else job.evaluator_path},
                  overwrite=job.overwrite)
    if vcgs:
        return _run_vcgs_job(job, inp)
    model, meta = load_model(job.model)
    evaluator = None
    if job.evaluator_path is not None:
        from cgdf.evaluator import load_evaluator

        evaluator, _ = load_evaluator(job.evaluator_path)
    threshold = job.threshold if job.threshold is not None else meta.get("energy_threshold")
    if threshold is None:
        raise ValueError(f"{job.model}: no calibrated energy threshold; pass --threshold")
    regions, names, specs = choose_regions(job.regions, inp, job.seed)
    check_memory(model.config, job.n_grasps, max(1, len(regions)))
    guidance = "none" if not regions else job.guidance
    config = SamplerConfig(n_grasps=job.n_grasps, guidance=guidance, schedule=job.schedule,
                           seed=job.seed, start=job.start,
                           evaluator_weight=job.evaluator_weight, precision=job.precision,
                           gradient=job.gradient, reseed=job.reseed)
    check_evaluator(model, evaluator, config)  # before the log opens: nothing left behind
    note = precision_warning(job.precision, model.query_offsets.device.type)
    if note:
        print(f"cgdf sample: warning: {note}", file=sys.stderr)
    if job.reject_collisions and not inp.has_mesh:
        raise ValueError(f"--reject-collisions needs a mesh; {inp.name} is a point cloud")
    metadata = _metadata(job, inp, model.config.gripper, model.config.arch, guidance, specs,
                         job.evaluator_path)
    log = McapRunLog(job.out, marker_every=job.marker_every, overwrite=job.overwrite)
    rerun = job.rerun is not None or job.spawn
    sink = FanOut(log, RerunRunLog(job.rerun, spawn=job.spawn, marker_every=job.marker_every,
                                   overwrite=job.overwrite) if rerun else None,
                  _ProgressSink(len(job.schedule.phases()), job.progress))
    try:
        result = run(model, inp.cloud, regions, config, threshold=threshold, sink=sink,
                     mesh=inp.mesh(), reject_collisions=job.reject_collisions, region_names=names,
                     metadata=metadata, rank_by=job.rank,
                     mesh_arrays=(inp.vertices, inp.faces) if inp.has_mesh else None,
                     evaluator=evaluator)
    finally:
        sink.close()
        if log.written != Path(job.out):  # stopped early: say where its steps are
            print(f"the run stopped; its log so far: {log.written}", file=sys.stderr)
    write_samples(job.samples_path, result, object_file=inp.name, regions=regions,
                  cloud=inp.cloud, metadata=metadata, scale=job.scale,
                  mesh=(inp.vertices, inp.faces) if inp.has_mesh else None)
    return result.summary


def _vcgs_evaluator(job: SampleJob) -> Path:
    """The evaluator that keeps a VCGS model's draws: ``job.evaluator``, else VCGS's own."""
    return Path(job.evaluator) if job.evaluator is not None else VCGS_EVALUATOR


def _run_vcgs_job(job: SampleJob, inp: SampleInput) -> RunSummary:
    """The job with a VCGS checkpoint: its grasps kept and ranked by an evaluator (VCGS's own
    unless ``job.evaluator`` names another)."""
    from cgdf.evaluator import load_evaluator
    from cgdf.model.vcgs import load_vcgs
    from cgdf.runlog.mcap_log import McapRunLog
    from cgdf.runlog.rerun_log import RerunRunLog
    from cgdf.sampling.output import write_samples
    from cgdf.sampling.vcgs_run import run_vcgs

    shaped = (job.reseed.keep, job.reseed.by) != (Reseeding().keep, Reseeding().by)
    if job.evaluator_weight > 0 or job.reseed.at or job.reseed.strays or shaped:
        raise ValueError("--evaluator-guidance, --reseed (and its --reseed-keep, --reseed-by) "
                         "and --recall-strays act between a diffusion's steps; a VCGS model "
                         "draws its grasps in one step")
    if job.regions.unconstrained:
        raise ValueError("VCGS samples on target regions; --unconstrained needs a CGDF model")
    if job.reject_collisions and not inp.has_mesh:
        raise ValueError(f"--reject-collisions needs a mesh; {inp.name} is a point cloud")
    model, _ = load_vcgs(job.model)
    evaluator_path = _vcgs_evaluator(job)
    evaluator, _ = load_evaluator(evaluator_path)
    regions, names, specs = choose_regions(job.regions, inp, job.seed)
    metadata = _metadata(job, inp, model.config.gripper, "vcgs", None, specs, evaluator_path)
    log = McapRunLog(job.out, marker_every=job.marker_every, overwrite=job.overwrite)
    rerun = job.rerun is not None or job.spawn
    sink = FanOut(log, RerunRunLog(job.rerun, spawn=job.spawn, marker_every=job.marker_every,
                                   overwrite=job.overwrite) if rerun else None)
    arrays = (inp.vertices, inp.faces) if inp.has_mesh else None
    try:
        result = run_vcgs(model, inp.cloud, regions, n_grasps=job.n_grasps, evaluator=evaluator,
                          seed=job.seed, sink=sink, mesh=inp.mesh(),
                          reject_collisions=job.reject_collisions, region_names=names,
                          metadata=metadata, rank_by=job.rank, mesh_arrays=arrays)
    finally:
        sink.close()
    write_samples(job.samples_path, result, object_file=inp.name, regions=regions,
                  cloud=inp.cloud, metadata=metadata, scale=job.scale, mesh=arrays)
    return result.summary


def _metadata(job: SampleJob, inp: SampleInput, gripper: str, arch: str, guidance: str | None,
              specs: list[dict], evaluator: Path | None) -> dict:
    """The run's metadata as the run log and the grasps file record it."""
    from cgdf.model.checkpoint import model_hash

    metadata = {"input": inp.name, "model": str(job.model), "model_hash": model_hash(job.model),
                "gripper": gripper, "arch": arch, "seed": job.seed, "guidance": guidance,
                "regions": specs, "cgdf_version": cgdf.__version__,
                "reject_collisions": job.reject_collisions, "has_mesh": inp.has_mesh,
                "scale": job.scale, "rank": job.rank}
    if evaluator is not None:
        metadata.update(evaluator=str(evaluator), evaluator_hash=model_hash(evaluator))
    return metadata
