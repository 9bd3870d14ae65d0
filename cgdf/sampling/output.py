"""Sampled grasps as an h5 in the dataset layout, so they can be evaluated and reused: the ranked
arm sets are ``grasps/transforms (S, K, 4, 4)`` (for two arms, DA²'s pair layout), every sample
with its energies and masks under ``cgdf/samples``."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from cgdf.sampling.run import RunOutput


def write_samples(path: str | os.PathLike, out: RunOutput, *, object_file: str,
                  regions: list[np.ndarray], cloud: np.ndarray, metadata: dict,
                  mesh: tuple[np.ndarray, np.ndarray] | None = None, scale: float = 1.0) -> Path:
    """Writes atomically (a temporary file renamed into place). ``scale``: what the object
    file's coordinates were multiplied by for sampling (DA²'s ``object/scale``)."""
    import h5py

    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    r = out.result
    k = r.object_from_grasp.shape[0]
    sets = np.array([s.object_from_grasp for s in out.sets]).reshape(-1, k, 4, 4)
    with h5py.File(tmp, "w") as f:
        f["grasps/transforms"] = sets
        f["grasps/energy"] = np.array([s.energy for s in out.sets], dtype=np.float64)
        f["object/file"] = object_file
        f["object/scale"] = float(scale)
        s = f.create_group("cgdf/samples")
        s["poses"], s["e_full"] = r.object_from_grasp, r.e_full
        s["e_part"], s["kept"] = r.e_part, r.kept
        if out.collision_free is not None:
            s["collision_free"] = out.collision_free
        if out.on_target is not None:
            s["on_target"] = out.on_target
        f["cgdf/cloud"] = cloud
        if mesh is not None:
            f["cgdf/mesh/vertices"], f["cgdf/mesh/faces"] = mesh[0], np.asarray(mesh[1], np.int64)
        if regions:
            f["cgdf/regions/indices"] = np.concatenate(regions).astype(np.int64)
            f["cgdf/regions/sizes"] = np.array([len(x) for x in regions], dtype=np.int64)
        f["cgdf/set_grasps"] = np.array([s.grasps for s in out.sets], dtype=np.int64).reshape(-1, k)
        f["cgdf"].attrs["summary"] = json.dumps(out.summary.to_dict())
        f["cgdf"].attrs["metadata"] = json.dumps(metadata)
        f["cgdf"].attrs["threshold"] = r.threshold
    os.replace(tmp, path)
    return path
