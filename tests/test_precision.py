"""The sampler's precision policy: the decision on capability flags, the detection on this
machine, bf16 agreeing with fp32 on the shipped model, and both precisions (and both gradients)
through the sampler and the command line (recorded in the run log)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from cgdf import precision
from cgdf.checkpoints import DEFAULT_MODEL
from cgdf.diffusion.schedule import LangevinSchedule
from cgdf.model.checkpoint import load_model
from cgdf.model.first_order import energy_and_gradient
from cgdf.objects import make_procedural
from cgdf.precision import Capabilities, choose
from cgdf.runlog.mcap_log import read_run
from cgdf.sampling.inputs import from_object
from cgdf.sampling.run import run
from cgdf.sampling.sampler import SamplerConfig
from tests.model.test_first_order import _contexts, _grasps, _reference

ENERGY_TOLERANCE = 0.05
"""bf16 against fp32: ``|Δe| ≤ 0.05 (1 + |e|)`` (measured on these poses: ``|Δe|`` at most
0.014, 1.1 % of ``1 + |e|``)."""
GRADIENT_TOLERANCE = {"direct": 0.05, "autograd": 0.15}
"""bf16 against fp32: each grasp's ``|Δ∇E|`` within this share of the poses' RMS gradient norm
(measured: 0.7 % on these poses both ways; on 36 other poses of the same object at most 2.3 %
by hand and 9.8 % through autograd, whose backward runs more of its arithmetic in bf16)."""


def test_auto_picks_bf16_only_where_the_hardware_computes_it():
    plain = Capabilities("cpu")
    assert choose("auto", plain) == "fp32"
    assert choose("auto", Capabilities("cpu", amx=True)) == "bf16"
    assert choose("auto", Capabilities("cpu", avx512_bf16=True)) == "bf16"
    assert choose("auto", Capabilities("cuda", cuda_bf16=True)) == "bf16"
    assert choose("auto", Capabilities("cuda", amx=True)) == "fp32"  # a GPU run: the GPU counts
    assert choose("fp32", Capabilities("cpu", amx=True)) == "fp32"
    assert choose("bf16", plain) == "bf16"  # forcing is allowed
    with pytest.raises(ValueError, match="precision: expected one of"):
        choose("fp16", plain)
    with pytest.raises(ValueError, match="precision: expected one of"):
        SamplerConfig(precision="half")


def test_detection_reads_this_machine():
    caps = precision.detect("cpu")
    assert caps.amx == torch.cpu._is_amx_tile_supported()
    assert caps.avx512_bf16 == torch.cpu._is_avx512_bf16_supported()
    native = caps.amx or caps.avx512_bf16
    assert precision.resolve("auto") == ("bf16" if native else "fp32")
    assert precision.resolve("fp32") == "fp32" and precision.resolve("bf16") == "bf16"
    note = precision.warning("bf16")
    assert (note is not None and "emulated" in note) == (not native)
    assert precision.warning("auto") is None and precision.warning("fp32") is None
    with pytest.raises(ValueError, match="unknown device type"):
        precision.detect("tpu")


def test_bf16_agrees_with_fp32_on_the_shipped_model():
    model, _ = load_model(DEFAULT_MODEL)
    inp = from_object(make_procedural("chair", 0), seed=0)
    cloud = torch.as_tensor(inp.cloud, dtype=torch.float32).unsqueeze(0)
    rng = np.random.default_rng(0)
    latent = _contexts(model, cloud, [torch.as_tensor(rng.choice(1000, 100, replace=False))
                                      for _ in range(2)])
    c, r, k = _grasps(cloud, 2, 3, seed=0)  # 6 poses, each read in both contexts
    unit = model.config.translation_unit
    for steer in (0, 1):  # a fixed branch: near a tie bf16 may steer by the other one
        e32, _, g_c, g_w = energy_and_gradient(model, latent, c, r, k, steer)
        g32 = torch.cat([unit * g_c, g_w], dim=-1)
        with precision.autocast("bf16"):
            e16, _, g_c, g_w = energy_and_gradient(model, latent, c, r, k, steer)
            ref_e16, ref_g16 = _reference(model, latent, c, r, k, steer)
        rms = g32.norm(dim=-1).pow(2).mean().sqrt()
        for e, g, path in ((e16, torch.cat([unit * g_c, g_w], dim=-1), "direct"),
                           (ref_e16.float(), ref_g16, "autograd")):
            assert e.dtype == torch.float32 and g.dtype == torch.float32
            assert ((e - e32).abs() <= ENERGY_TOLERANCE * (1 + e32.abs())).all(), path
            assert not torch.equal(e, e32)  # the arithmetic did change
            assert ((g - g32).norm(dim=-1) <= GRADIENT_TOLERANCE[path] * rms).all(), path


class _Keep:
    def start(self, info):
        self.info = info

    def step(self, record):
        pass

    def finish(self, end):
        pass

    def close(self):
        pass


@pytest.mark.parametrize("gradient", ["direct", "autograd"])
def test_both_precisions_run_through_the_sampler(gradient):
    model, meta = load_model(DEFAULT_MODEL)
    inp = from_object(make_procedural("chair", 0), seed=0)
    regions = [np.arange(0, 60), np.arange(500, 560)]
    out = {}
    for p in ("fp32", "bf16"):
        sink = _Keep()
        config = SamplerConfig(n_grasps=3, schedule=LangevinSchedule(steps=3, fit_steps=1),
                               precision=p, gradient=gradient)
        result = run(model, inp.cloud, regions, config, threshold=meta["energy_threshold"],
                     sink=sink).result
        assert sink.info.metadata["precision"] == p
        assert sink.info.metadata["sampler"]["precision"] == p
        assert np.isfinite(result.object_from_grasp).all() and np.isfinite(result.e_full).all()
        out[p] = result.e_full
    assert not np.array_equal(out["fp32"], out["bf16"])


def test_sample_command_records_its_precision_and_gradient(tmp_path, capsys):
    from cgdf.cli import main

    obj = make_procedural("stool", 3)
    mesh = tmp_path / "stool.obj"
    trimesh.Trimesh(obj.vertices, obj.faces).export(mesh)
    args = ["sample", str(mesh), "--out", str(tmp_path / "run.mcap"), "--n-grasps", "2",
            "--steps", "2", "--fit-steps", "1", "--no-progress", "--overwrite"]
    assert main(args + ["--precision", "bf16"]) == 0
    err = capsys.readouterr().err
    assert ("emulated" in err) == (not precision.detect("cpu").native_bf16)
    back = read_run(tmp_path / "run.mcap")
    assert back.metadata["precision"] == "bf16" and back.metadata["sampler"]["precision"] == "bf16"
    assert back.metadata["sampler"]["gradient"] == "direct"
    assert main(args + ["--gradient", "autograd"]) == 0
    assert "emulated" not in capsys.readouterr().err
    back = read_run(tmp_path / "run.mcap")
    assert back.metadata["precision"] == precision.resolve("auto")
    assert back.metadata["sampler"]["gradient"] == "autograd"
    for flag, value in (("--precision", "fp16"), ("--gradient", "numeric")):
        with pytest.raises(SystemExit):
            main(args + [flag, value])
        assert f"invalid choice: '{value}'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="gradient: expected one of"):
        SamplerConfig(gradient="numeric")
