"""Training: the loss goes down, resuming is exact, a short fit ranks dataset grasps below random
poses, checkpoints are validated, and two gloo processes take the same steps as one."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from cgdf.model.checkpoint import (HASH_KEY, CheckpointError, content_hash, data_fingerprint,
                                   load_model, read_checkpoint)
from cgdf.model import GraspEnergyModel
from cgdf.runlog.json_log import read_json_log
from cgdf.cli import main
from cgdf.train import MiningConfig, TrainConfig, Trainer, lr_factor, rank_device
from cgdf.train.mining import NegativeMiner
from tests.model.conftest import TINY

QUICK = TrainConfig(steps=4, batch_objects=2, grasps_per_object=8, cloud_points=256,
                    sdf_points=128, lr=3e-3, warmup_steps=2, val_every=1000, val_batches=1,
                    checkpoint_every=1000, seed=5)


def _state(path: Path) -> dict:
    return read_checkpoint(path)["model"]


def test_a_few_steps_lower_the_validation_loss(tiny_data, tmp_path):
    trainer = Trainer(tiny_data, tmp_path, TINY, replace(QUICK, steps=40))
    before = trainer.validate()
    trainer.run(progress=False)
    after = trainer.validate()
    assert after["val_total"] < before["val_total"]
    assert after["val_sdf"] < before["val_sdf"]


def test_resume_takes_the_same_next_steps_as_an_uninterrupted_run(tiny_data, tmp_path):
    Trainer(tiny_data, tmp_path / "straight", TINY, QUICK).run(progress=False)
    stopped = Trainer(tiny_data, tmp_path / "stopped", TINY, QUICK)
    stopped.run(progress=False, until=2)
    stopped.close()
    resumed = Trainer(tiny_data, tmp_path / "stopped", TINY, QUICK, resume=True)
    assert resumed.step == 2
    resumed.run(progress=False)
    a, b = _state(tmp_path / "straight" / "model.pt"), _state(tmp_path / "stopped" / "model.pt")
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    first = Trainer(tiny_data, tmp_path / "other-seed", TINY, replace(QUICK, seed=6))
    first.run(progress=False)
    c = _state(tmp_path / "other-seed" / "model.pt")
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_run_directory_holds_logs_and_a_loadable_model(tiny_data, tmp_path):
    config = replace(QUICK, steps=3, val_every=3)
    result = Trainer(tiny_data, tmp_path, TINY, config).run(progress=False)
    assert result["step"] == 3
    log = read_json_log(tmp_path / "train.mcap")
    assert [r["step"] for r in log["/train"]] == [1, 2, 3]
    assert {"score", "sdf", "total", "grad_norm", "lr"} <= log["/train"][0].keys()
    assert [r["step"] for r in log["/val"]] == [3]
    model, meta = load_model(tmp_path / "model.pt")
    assert not model.training
    assert model.config == TINY
    assert meta["data_fingerprint"] == data_fingerprint(tiny_data, ["chair_000000", "stool_000001"])
    assert json.loads((tmp_path / "history.json").read_text())[0]["step"] == 3


def test_learning_rate_schedule_is_applied(tiny_data, tmp_path):
    config = replace(QUICK, steps=6, warmup_steps=2, min_lr_ratio=0.1)
    Trainer(tiny_data, tmp_path, TINY, config).run(progress=False)
    lrs = [r["lr"] for r in read_json_log(tmp_path / "train.mcap")["/train"]]
    expected = [config.lr * lr_factor(s, config) for s in range(1, 7)]
    assert lrs == pytest.approx(expected)
    assert lrs[1] == pytest.approx(config.lr) and lrs[-1] == pytest.approx(config.lr * 0.1)


def test_short_fit_ranks_dataset_grasps_below_random_poses(chair_only, fitted_chair):
    import numpy as np

    from cgdf.data.grasp_file import read_grasp_file
    from cgdf.objects.surface import sample_surface
    from cgdf.data.torch_dataset import good_single_grasps
    from cgdf.eval.model_quality import _auc_against_random

    f = read_grasp_file(chair_only / "grasps" / "chair_000000.h5")
    cloud, _ = sample_surface(f.mesh.vertices, f.mesh.faces, 256, np.random.default_rng(0))
    cloud = torch.as_tensor(cloud, dtype=torch.float32).unsqueeze(0)
    good = good_single_grasps(f, 0.5)
    torch.manual_seed(5)
    untrained = _auc_against_random(GraspEnergyModel.from_config(TINY).eval(), cloud, good, 200,
                                    seed=0)
    model, meta = load_model(fitted_chair)
    trained = _auc_against_random(model, cloud, good, 200, seed=0)
    assert trained > 0.65 and trained > untrained + 0.1, (untrained, trained)
    assert np.isfinite(meta["energy_threshold"])


def test_resume_on_other_data_is_refused(tiny_data, tmp_path):
    Trainer(tiny_data, tmp_path, TINY, replace(QUICK, steps=1)).run(progress=False)
    payload = read_checkpoint(tmp_path / "last.pt")
    payload["data_fingerprint"] = "0" * 16
    payload[HASH_KEY] = content_hash(payload)
    torch.save(payload, tmp_path / "last.pt")
    with pytest.raises(ValueError, match="trained on other data"):
        Trainer(tiny_data, tmp_path, TINY, QUICK, resume=True)


class _Foreign:
    """An arbitrary pickled object: what ``weights_only=True`` exists to refuse."""


def test_bad_checkpoints_are_rejected_clearly(tiny_data, tmp_path):
    Trainer(tiny_data, tmp_path, TINY, replace(QUICK, steps=1)).run(progress=False)
    good = tmp_path / "model.pt"
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_model(tmp_path / "missing.pt")
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match=r"not a readable checkpoint \(not a file torch"
                                              r".save wrote\)$"):
        load_model(garbage)  # one line, without torch's advice to load it unsafely
    text = tmp_path / "text.pt"
    text.write_text("a checkpoint, honestly\n")
    with pytest.raises(CheckpointError, match=r"\(not a file torch.save wrote\)$"):
        load_model(text)
    empty = tmp_path / "empty.pt"
    empty.write_bytes(b"")
    with pytest.raises(CheckpointError, match=r"\(an empty file\)$"):
        load_model(empty)
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match=r"not a readable checkpoint \(damaged: "):
        load_model(truncated)
    foreign = tmp_path / "tensor.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(CheckpointError, match="not a CGDF checkpoint"):
        load_model(foreign)
    mismatched = tmp_path / "mismatched.pt"
    payload = read_checkpoint(good)
    payload["model_config"] = {**payload["model_config"], "mlp_hidden": 48}
    payload[HASH_KEY] = content_hash(payload)  # a consistent file that describes another model
    torch.save(payload, mismatched)
    with pytest.raises(CheckpointError, match="does not match the model it describes"):
        load_model(mismatched)
    pickled = tmp_path / "pickled.pt"
    torch.save({"format": "cgdf-checkpoint-1", "obj": _Foreign()}, pickled)
    with pytest.raises(CheckpointError, match="holds a Python object of type .*_Foreign, "
                                              "which is not loaded"):
        load_model(pickled)  # weights_only refuses arbitrary objects
    nan = tmp_path / "nan.pt"
    payload = read_checkpoint(good)
    name = next(iter(payload["model"]))
    payload["model"][name] = torch.full_like(payload["model"][name], float("nan"))
    payload[HASH_KEY] = content_hash(payload)
    torch.save(payload, nan)
    with pytest.raises(CheckpointError, match=f"weight tensors are not finite \\({name}"):
        load_model(nan)
    payload = {**read_checkpoint(good), "energy_threshold": float("nan")}
    payload[HASH_KEY] = content_hash(payload)
    torch.save(payload, nan)
    with pytest.raises(CheckpointError, match="energy threshold is not finite"):
        load_model(nan)


def test_a_diverging_run_stops_and_keeps_its_last_finite_checkpoint(tiny_data, tmp_path, capsys):
    from cgdf.model.checkpoint import save_checkpoint
    from cgdf.train.trainer import NonFiniteTraining

    config = replace(QUICK, steps=6, checkpoint_every=1, lr=1e8, warmup_steps=1)
    trainer = Trainer(tiny_data, tmp_path / "run", TINY, config)
    with pytest.raises(NonFiniteTraining, match="training step [0-9]+: the loss or its gradient"):
        trainer.run(progress=False)
    assert 0 < trainer.step < 6
    model, meta = load_model(tmp_path / "run" / "model.pt")  # finite, or it would not load
    assert meta["step"] == trainer.step
    with torch.no_grad():
        next(trainer.model.parameters()).fill_(float("nan"))
    with pytest.raises(CheckpointError, match="not written, 1 of .* not finite"):
        save_checkpoint(tmp_path / "never.pt", trainer.model)
    assert not (tmp_path / "never.pt").exists()
    assert main(["train", "--data", str(tiny_data), "--out", str(tmp_path / "cli"), "--steps", "6",
                 "--lr", "1e8", "--batch-objects", "2", "--grasps-per-object", "4",
                 "--no-progress"]) == 2
    assert "the loss or its gradient is not finite" in capsys.readouterr().err


def test_bad_train_configs_are_rejected():
    with pytest.raises(ValueError, match="TrainConfig.batch_objects must be positive"):
        TrainConfig(batch_objects=0)
    with pytest.raises(ValueError, match="TrainConfig.lr must be positive"):
        TrainConfig(lr=float("nan"))
    with pytest.raises(ValueError, match="TrainConfig.noise_draw: expected one of"):
        TrainConfig(noise_draw="loguniform")
    with pytest.raises(ValueError, match="TrainConfig.score_weighting: expected one of"):
        TrainConfig(score_weighting="inverse")


GLOO_SCRIPT = textwrap.dedent("""
    import json
    import os
    import sys
    from pathlib import Path
    from dataclasses import replace
    from cgdf.train import Trainer
    from tests.model.conftest import TINY
    from tests.model import test_train
    config = replace(getattr(test_train, sys.argv[3]), steps=3)
    rank = int(os.environ["RANK"])
    if len(sys.argv) > 4:  # per-rank time limits in minutes, as if the ranks' clocks disagreed
        config = replace(config, max_minutes=json.loads(sys.argv[4])[rank])
    trainer = Trainer(sys.argv[1], sys.argv[2], TINY, config)
    mined = []  # the objects this rank samples on, per mining round
    if trainer.miner is not None:
        mine = trainer.miner.mine
        def recorded(model, items, step):
            mined.append([int(item.index) for item in items])
            return mine(model, items, step)
        trainer.miner.mine = recorded
    trainer.run(progress=False)
    out = Path(sys.argv[2]) / f"mined_by_rank_{rank}.json"
    out.write_text(json.dumps(mined))
""")


def _run_gloo(data: Path, out: Path, config_name: str, port: int, *limits: float) -> Path:
    """Runs the module-level config ``config_name`` for 3 steps as 2 gloo processes (with
    per-rank ``limits`` on the minutes, when given); returns the run directory."""
    script = out / "train_tiny.py"
    script.write_text(GLOO_SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2]),
           "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
           "--master_port", str(port), str(script), str(data), str(out / "gloo"), config_name]
    cmd += [json.dumps(list(limits))] if limits else []
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return out / "gloo"


def _gloo_and_single(data: Path, out: Path, config_name: str, port: int) -> tuple[Path, Path]:
    """The same 3 steps as 2 gloo processes and as one; returns the two run directories."""
    gloo = _run_gloo(data, out, config_name, port)
    config = replace(globals()[config_name], steps=3)
    Trainer(data, out / "single", TINY, config).run(progress=False)
    return gloo, out / "single"


def _assert_same_steps(gloo: Path, single: Path) -> None:
    a, b = _state(gloo / "model.pt"), _state(single / "model.pt")
    # The energy is defined up to a constant, so the head's output bias gets only roundoff
    # gradients (~1e-10), which Adam turns into steps of a few percent of lr, of either sign.
    offset = f"head.{len(GraspEnergyModel.from_config(TINY).head) - 1}.bias"
    assert offset in a
    assert all(torch.allclose(a[k], b[k], atol=1e-5, rtol=1e-4) for k in a if k != offset)
    losses_gloo = read_json_log(gloo / "train.mcap")["/train"]
    losses_single = read_json_log(single / "train.mcap")["/train"]
    assert [r.keys() for r in losses_gloo] == [r.keys() for r in losses_single]
    for key in ("total", "negative", "mined_success", "mined_colliding"):
        values = [r[key] for r in losses_single if key in r]
        assert [r[key] for r in losses_gloo if key in r] == pytest.approx(values, rel=1e-4), key


def test_two_gloo_processes_take_the_same_steps_as_one(tiny_data, tmp_path):
    _assert_same_steps(*_gloo_and_single(tiny_data, tmp_path, "QUICK", 29517))


def test_two_gloo_processes_share_the_mining_and_hold_the_same_pools_as_one(tiny_data, tmp_path):
    import numpy as np

    config = "MINING_RANDOM"  # each rank mines one of the step's two objects
    gloo, single = _gloo_and_single(tiny_data, tmp_path, config, 29518)
    _assert_same_steps(gloo, single)
    by_rank = [json.loads((gloo / f"mined_by_rank_{r}.json").read_text()) for r in (0, 1)]
    assert [len(rounds) for rounds in by_rank] == [2, 2]  # steps 0 and 2
    for a, b in zip(*by_rank):
        assert len(a) == len(b) == 1 and sorted(a + b) == [0, 1]  # half the sampling each
    pools_gloo = read_checkpoint(gloo / "last.pt")["mined"]
    pools_single = read_checkpoint(single / "last.pt")["mined"]
    assert len(pools_single["poses"]) == 2  # both objects were mined and have failures
    assert pools_gloo["poses"].keys() == pools_single["poses"].keys()
    for i, poses in pools_single["poses"].items():
        assert np.allclose(pools_gloo["poses"][i].numpy(), poses.numpy(), atol=1e-4)
        assert torch.equal(pools_gloo["colliding"][i], pools_single["colliding"][i])


def test_gloo_processes_stop_together_when_one_runs_out_of_time(tiny_data, tmp_path):
    # Rank 0's limit is over after the first step, rank 1's never: both must stop there (a rank
    # that went on alone would fail or wait in the next all-reduce).
    gloo = _run_gloo(tiny_data, tmp_path, "QUICK", 29519, 1e-9, 1e9)
    assert read_checkpoint(gloo / "model.pt")["step"] == 1


def test_a_bare_cuda_device_means_each_ranks_own_gpu():
    assert rank_device(torch.device("cuda"), 3) == torch.device("cuda", 3)
    assert rank_device(torch.device("cuda:1"), 3) == torch.device("cuda", 1)  # explicit: kept
    assert rank_device(torch.device("cpu"), 3) == torch.device("cpu")


def test_train_and_model_quality_commands(tiny_data, tmp_path, capsys):
    from rerun.chunk import RrdReader

    from cgdf.cli import main

    out, rrd = tmp_path / "run", tmp_path / "losses.rrd"
    assert main(["train", "--data", str(tiny_data), "--out", str(out), "--steps", "2",
                 "--batch-objects", "2", "--grasps-per-object", "4", "--device", "cpu",
                 "--energy-scaling", "sigma", "--noise-draw", "log_sigma",
                 "--score-weighting", "sigma", "--rerun", str(rrd), "--no-progress"]) == 0
    assert "cgdf model-quality" in capsys.readouterr().out
    payload = read_checkpoint(out / "last.pt")
    assert payload["model_config"]["energy_scaling"] == "sigma"
    assert (payload["train_config"]["noise_draw"], payload["train_config"]["score_weighting"]) == (
        "log_sigma", "sigma")
    rows: dict[str, int] = {}
    for chunk in RrdReader(str(rrd)).stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows["/train/score"] == 2 and rows["/train/sdf"] == 2
    report = tmp_path / "quality.json"
    assert main(["model-quality", str(out / "model.pt"), "--data", str(tiny_data),
                 "--split", "test", "--n-grasps", "6", "--fit-step", "3e-4",
                 "--noise-scale", "0.3", "0.1", "--json", str(report)]) == 0
    result = json.loads(report.read_text())
    assert result["summary"]["objects"] == 1
    assert 0.0 <= result["summary"]["success"] <= 1.0
    assert 0.0 <= result["summary"]["coverage"] <= 1.0
    assert result["objects"][0]["name"] == "stool_000001"
    assert "success" in capsys.readouterr().out


def test_train_command_reports_bad_input(tmp_path, capsys):
    from cgdf.cli import main

    assert main(["train", "--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "r")]) == 2
    assert "no split file" in capsys.readouterr().err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00" * 10)
    assert main(["model-quality", str(bad), "--data", str(tmp_path)]) == 2
    assert "not a readable checkpoint" in capsys.readouterr().err


MINING = replace(QUICK, negatives_per_object=6,
                 mining=MiningConfig(per_object=4, every=2, grasps=6, steps=3, fit_steps=2))
MINING_RANDOM = replace(MINING, random_negatives=1)


def test_mining_resumes_exactly_and_logs_the_sample_success(tiny_data, tmp_path):
    import numpy as np

    straight = Trainer(tiny_data, tmp_path / "straight", TINY, MINING)
    straight.run(progress=False)
    assert straight.miner.pools  # a random tiny model's samples fail
    stopped = Trainer(tiny_data, tmp_path / "stopped", TINY, MINING)
    stopped.run(progress=False, until=3)
    stopped.close()
    resumed = Trainer(tiny_data, tmp_path / "stopped", TINY, MINING, resume=True)
    assert resumed.miner.pools.keys() == stopped.miner.pools.keys()
    assert all(np.array_equal(resumed.miner.colliding[i], stopped.miner.colliding[i])
               for i in stopped.miner.pools)
    resumed.run(progress=False)
    a, b = _state(tmp_path / "straight" / "model.pt"), _state(tmp_path / "stopped" / "model.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)
    logged = read_json_log(tmp_path / "straight" / "train.mcap")["/train"]
    rounds = [r for r in logged if "mined_success" in r]
    assert len(rounds) == 2  # steps 0 and 2
    assert all(0.0 <= r["mined_success"] <= 1.0 - r["mined_colliding"] for r in rounds)


def test_mined_pools_hold_failures_in_the_object_frame(tiny_data, tmp_path):
    """The pool is checked here another way: sampling again on the rotated cloud and checking
    against the rotated mesh must find exactly the pooled failures, turned back."""
    import numpy as np

    from cgdf import kin
    from cgdf.data.grasp_file import read_grasp_file
    from cgdf.data.torch_dataset import rotation_lift
    from cgdf.diffusion.schedule import LangevinSchedule
    from cgdf.grasp import check_grasps
    from cgdf.sampling.sampler import sample

    trainer = Trainer(tiny_data, tmp_path, TINY, MINING)
    trainer.close()  # only its model, data and miner are used
    miner = trainer.miner
    item = trainer.train_set[0]
    rotation = item.rotation.double().numpy()
    assert not np.allclose(rotation, np.eye(3))  # augmentation is on
    # Mining keeps the noise every recipe was trained with, whatever the sampler's default.
    mining = miner.round_config(7, 0).schedule
    assert (mining.noise_start, mining.noise_end) == (0.5, 0.5)
    assert LangevinSchedule().noise_end == 0.2
    other = Trainer(tiny_data, tmp_path / "other", TINY,
                    replace(MINING, mining=replace(MINING.mining, noise_scale=0.3)))
    other.close()
    assert {x[2] for x in other.miner.round_config(7, 0).schedule.phases()} == {0.3, 0.0}
    # A ramp falls from noise_scale to the sampler's default last noise.
    ramp = NegativeMiner(trainer.train_set, replace(miner.config, noise="ramp"), 0,
                         "da2").round_config(7, 0).schedule
    assert (ramp.noise_start, ramp.noise_end) == (0.5, LangevinSchedule().noise_end)
    shares = miner.mine(trainer.model, [item], step=7)
    result = sample(trainer.model, item.points.numpy(), None, miner.round_config(7, 0),
                    threshold=0.0)
    mesh = read_grasp_file(tiny_data / "grasps" / f"{trainer.train_set.names[0]}.h5").mesh
    turned = kin.Mesh(mesh.vertices @ rotation.T, mesh.faces)
    check = check_grasps(turned, result.object_from_grasp[0])
    ok = check.success
    assert shares == {"mined_success": ok.mean(), "mined_colliding": check.collision.mean()}
    lift = rotation_lift(rotation)
    assert np.allclose(miner.pools[0], lift.T @ result.object_from_grasp[0][~ok], atol=1e-5)

    # fill: the first mined_negatives of the item's negatives become pool draws, in its frame.
    before = item.negatives.clone()
    miner.fill([item], step=7)
    filled = item.negatives.double().numpy()
    n = MINING.mining.per_object
    back = lift.T @ filled[:n]
    assert all(np.abs(miner.pools[0] - b).max(axis=(1, 2)).min() < 1e-5 for b in back)
    assert torch.equal(item.negatives[n:], before[n:])

    # colliding_share = 1: every mined draw is one of the pool's colliding failures.
    colliding = miner.pools[0][miner.colliding[0]]
    assert np.array_equal(miner.colliding[0], check.collision[~ok])
    assert 0 < len(colliding) < len(miner.pools[0])  # both kinds of failure, so the draw matters
    miner.config = replace(miner.config, colliding_share=1.0)
    miner.fill([item], step=8)
    back = lift.T @ item.negatives.double().numpy()[:n]
    assert all(np.abs(colliding - b).max(axis=(1, 2)).min() < 1e-5 for b in back)
    miner.colliding[0][:] = False  # none collide: draws come from the whole pool
    miner.fill([item], step=9)
    back = lift.T @ item.negatives.double().numpy()[:n]
    assert all(np.abs(miner.pools[0] - b).max(axis=(1, 2)).min() < 1e-5 for b in back)


@pytest.mark.parametrize("start", ["object", "region"])
def test_guided_mining_pools_the_failures_of_part_guided_samples(chair_only, fitted_chair,
                                                                  tmp_path, start):
    """With ``guided_share = 0.5`` a round's last half is sampled part-guided onto a random tenth
    of the cloud, starting in the object's box or the region's: re-sampling the same way and
    checking gives exactly the pooled failures. (The fitted model, so that the guidance
    steers.)"""
    import numpy as np

    from cgdf.data.torch_dataset import rotation_lift
    from cgdf.grasp import check_grasps
    from cgdf.sampling.regions import random_regions
    from cgdf.sampling.sampler import sample

    trainer = Trainer(chair_only, tmp_path, TINY, replace(MINING, mining=replace(
        MINING.mining, guided_share=0.5, steps=10, fit_steps=5, start=start)), init=fitted_chair)
    trainer.close()
    miner, item = trainer.miner, trainer.train_set[0]
    miner.mine(trainer.model, [item], step=5)
    cloud = item.points.numpy()
    half = MINING.mining.grasps // 2
    guided_config = miner.round_config(5, 0, half, "part")
    region = random_regions(cloud, 1, len(cloud) // 10, np.random.default_rng(guided_config.seed))
    assert guided_config.start == start
    guided = sample(trainer.model, cloud, region, guided_config, threshold=0.0).object_from_grasp[0]
    other = "object" if start == "region" else "region"
    elsewhere = sample(trainer.model, cloud, region, replace(guided_config, start=other),
                       threshold=0.0).object_from_grasp[0]
    assert not np.allclose(guided, elsewhere, atol=1e-3)  # the start setting is the one used
    unguided = sample(trainer.model, cloud, None, replace(guided_config, guidance="none"),
                      threshold=0.0).object_from_grasp[0]
    assert not np.allclose(guided, unguided, atol=1e-3)  # the same starts, steered elsewhere
    free_config = miner.round_config(5, 0, half)
    assert free_config.seed != guided_config.seed  # the two parts start from different grasps
    free = sample(trainer.model, cloud, None, free_config, threshold=0.0)
    lift = rotation_lift(item.rotation.double().numpy())
    poses = lift.T @ np.concatenate([free.object_from_grasp[0], guided])
    mesh = miner._mesh(0)
    ok = check_grasps(mesh, poses).success
    assert not ok.all()
    assert np.allclose(miner.pools[0], poses[~ok], atol=1e-5)


def test_init_starts_from_a_checkpoints_weights(tiny_data, tmp_path, capsys):
    from cgdf.cli import main

    Trainer(tiny_data, tmp_path / "base", TINY, replace(QUICK, steps=2)).run(progress=False)
    tuned = Trainer(tiny_data, tmp_path / "tuned", replace(TINY, mlp_hidden=8),
                    replace(QUICK, steps=1), init=tmp_path / "base" / "model.pt")
    assert tuned.model.config == TINY  # the checkpoint's config, not the one passed
    base = _state(tmp_path / "base" / "model.pt")
    assert all(torch.equal(base[k], v) for k, v in tuned.model.state_dict().items())
    tuned.run(progress=False)
    lineage = read_checkpoint(tmp_path / "tuned" / "model.pt")["initialised_from"]
    assert lineage["step"] == 2 and "initialised_from" not in lineage  # base was trained fresh
    Trainer(tiny_data, tmp_path / "tuned2", TINY, replace(QUICK, steps=1),
            init=tmp_path / "tuned" / "model.pt").run(progress=False)
    lineage = read_checkpoint(tmp_path / "tuned2" / "model.pt")["initialised_from"]
    assert lineage["path"] == str(tmp_path / "tuned" / "model.pt") and lineage["step"] == 1
    assert lineage["initialised_from"]["path"] == str(tmp_path / "base" / "model.pt")
    assert main(["train", "--data", str(tiny_data), "--out", str(tmp_path / "cli"), "--steps", "1",
                 "--batch-objects", "2", "--grasps-per-object", "4", "--no-progress",
                 "--init", str(tmp_path / "base" / "model.pt"), "--negatives", "5",
                 "--mined-negatives", "3", "--mine-every", "7", "--mined-colliding", "0.5",
                 "--mined-guided", "0.25", "--random-negatives", "1",
                 "--mine-noise-scale", "0.3", "--mine-noise", "ramp",
                 "--mine-start", "region"]) == 0
    cli = read_checkpoint(tmp_path / "cli" / "last.pt")
    c = TrainConfig.from_dict(cli["train_config"])
    assert (c.negatives_per_object, c.mining.per_object, c.mining.every,
            c.mining.colliding_share, c.mining.guided_share, c.random_negatives,
            c.mining.noise_scale, c.mining.noise, c.mining.start) == (
                5, 3, 7, 0.5, 0.25, 1, 0.3, "ramp", "region")
    assert cli["initialised_from"]["step"] == 2 and cli["mined"]  # step 0 mined
    capsys.readouterr()
    assert main(["train", "--data", str(tiny_data), "--out", str(tmp_path / "x"),
                 "--init", str(tmp_path / "base" / "model.pt"), "--arch", "se3diff"]) == 2
    assert "drop --arch" in capsys.readouterr().err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert main(["train", "--data", str(tiny_data), "--out", str(tmp_path / "y"),
                 "--init", str(bad)]) == 2
    assert "not a readable checkpoint" in capsys.readouterr().err


def test_init_at_another_plane_resolution_reads_the_same_weights(tiny_data, tmp_path, capsys):
    base = tmp_path / "base" / "model.pt"
    Trainer(tiny_data, base.parent, TINY, replace(QUICK, steps=1)).run(progress=False)
    finer = Trainer(tiny_data, tmp_path / "finer", TINY, replace(QUICK, steps=1), init=base,
                    plane_resolution=32)
    assert finer.model.config == replace(TINY, plane_resolution=32)
    start = _state(base)
    assert all(torch.equal(start[k], v) for k, v in finer.model.state_dict().items())
    cloud = torch.rand(1, 200, 3) - 0.5
    with torch.no_grad():
        assert finer.model.encode(cloud).features.shape[-2:] == (32, 32)
    finer.run(progress=False)
    assert main(["train", "--data", str(tiny_data), "--out", str(tmp_path / "cli"), "--steps", "1",
                 "--batch-objects", "2", "--grasps-per-object", "4", "--no-progress",
                 "--init", str(base), "--plane-resolution", "24"]) == 0
    model, meta = load_model(tmp_path / "cli" / "model.pt")
    assert model.config.plane_resolution == 24 and meta["initialised_from"]["path"] == str(base)
    with pytest.raises(ValueError, match="the run being resumed has 24 cells per side, not 32"):
        Trainer(tiny_data, tmp_path / "cli", TINY, replace(QUICK, steps=2), resume=True,
                plane_resolution=32)
    with pytest.raises(ValueError, match="a se3diff model has no tri-planes"):
        Trainer(tiny_data, tmp_path / "g", replace(TINY, arch="se3diff"), QUICK,
                plane_resolution=32)
    with pytest.raises(ValueError, match="plane_resolution must be a multiple of 2"):
        Trainer(tiny_data, tmp_path / "odd", TINY, QUICK, init=base, plane_resolution=25)
    capsys.readouterr()
    assert main(["train", "--data", str(tiny_data), "--out", str(tmp_path / "odd"),
                 "--plane-resolution", "30", "--config", "paper"]) == 2
    assert "plane_resolution must be a multiple of 16" in capsys.readouterr().err


def test_bad_mining_configs_are_rejected():
    with pytest.raises(ValueError, match="cannot exceed negatives_per_object"):
        TrainConfig(negatives_per_object=4, mining=MiningConfig(per_object=5))
    with pytest.raises(ValueError, match="needs negative_weight > 0"):
        TrainConfig(mining=MiningConfig(per_object=4), negative_weight=0.0)
    with pytest.raises(ValueError, match="MiningConfig.every must be positive"):
        MiningConfig(per_object=4, every=0)
    with pytest.raises(ValueError, match="colliding_share is a share"):
        MiningConfig(per_object=4, colliding_share=1.5)
    with pytest.raises(ValueError, match="guided_share is a share"):
        MiningConfig(per_object=4, guided_share=2.0)
    with pytest.raises(ValueError, match="guided_share must be"):
        MiningConfig(per_object=4, guided_share=-0.5)
    with pytest.raises(ValueError, match="noise_scale must be >= 0"):
        MiningConfig(per_object=4, noise_scale=float("nan"))
    with pytest.raises(ValueError, match="noise: expected one of"):
        MiningConfig(per_object=4, noise="falling")
    with pytest.raises(ValueError, match="start: expected one of"):
        MiningConfig(per_object=4, start="cloud")
    for name in ("colliding_share", "guided_share"):
        with pytest.raises(ValueError, match=f"{name} needs per_object > 0"):
            MiningConfig(**{name: 0.5})


def test_checkpoints_with_flat_mining_fields_still_read():
    # Checkpoints written before MiningConfig stored its fields flat in train_config.
    flat = {"steps": 9, "negatives_per_object": 6, "mined_negatives": 4, "mine_every": 2,
            "mine_grasps": 6, "mine_steps": 3, "mine_fit_steps": 2, "mined_colliding": 0.75,
            "mined_guided": 0.25, "mine_noise_scale": 0.3, "retired_field": 1}
    c = TrainConfig.from_dict(flat)
    assert c.steps == 9 and c.mining == MiningConfig(per_object=4, every=2, grasps=6, steps=3,
                                                     fit_steps=2, colliding_share=0.75,
                                                     guided_share=0.25, noise_scale=0.3)
    # They mined as every recipe before the two settings existed: constant noise, object starts.
    assert (c.mining.noise, c.mining.start) == ("constant", "object")
    assert TrainConfig.from_dict(c.to_dict()) == c


def test_random_negatives_take_the_last_places_around_the_cloud(tiny_data, tmp_path):
    from cgdf.model import pose_to_center_rotation
    from cgdf.train import fill_random_negatives

    config = replace(QUICK, steps=1, negatives_per_object=6, random_negatives=2)
    trainer = Trainer(tiny_data, tmp_path, TINY, config)
    items = [trainer.train_set[i] for i in trainer.batch_indices(0)]
    before = [it.negatives.clone() for it in items]
    fill_random_negatives(items, 2, torch.Generator().manual_seed(3), trainer.model.grasp_center)
    for item, old in zip(items, before):
        assert torch.equal(item.negatives[:4], old[:4])  # the near misses stay
        assert not torch.allclose(item.negatives[4:], old[4:])
        centers, rotations = pose_to_center_rotation(item.negatives[4:],
                                                     trainer.model.grasp_center)
        lo, hi = item.points.amin(dim=0) - 0.05, item.points.amax(dim=0) + 0.05
        assert ((centers >= lo) & (centers <= hi)).all()
        eye = torch.eye(3).expand(2, 3, 3)
        assert torch.allclose(rotations @ rotations.transpose(-1, -2), eye, atol=1e-5)
    # The trainer draws them on every step, so the contrast term sees other poses than without.
    plain = Trainer(tiny_data, tmp_path / "plain", TINY, replace(config, random_negatives=0))
    assert trainer.train_step()["negative"] != plain.train_step()["negative"]
    trainer.close()
    plain.close()
    with pytest.raises(ValueError, match="mined negatives \\+ TrainConfig.random_negatives"):
        TrainConfig(negatives_per_object=4, mining=MiningConfig(per_object=2), random_negatives=3)
    with pytest.raises(ValueError, match="random_negatives needs negative_weight > 0"):
        TrainConfig(random_negatives=2, negative_weight=0.0)


def test_bad_mined_pools_are_rejected(tiny_data, tmp_path):
    trainer = Trainer(tiny_data, tmp_path, TINY, MINING)
    trainer.close()
    with pytest.raises(ValueError, match="expected 'poses' and 'colliding'"):
        trainer.miner.load_state_dict({"0": torch.zeros(1, 4, 4)})  # no collision flags
    with pytest.raises(ValueError, match="name different objects"):
        trainer.miner.load_state_dict({"poses": {"0": torch.zeros(1, 4, 4)}, "colliding": {}})


def test_a_training_log_reads_back_while_still_open(tmp_path):
    from cgdf.runlog.json_log import JsonMcapLog

    log = JsonMcapLog(tmp_path / "train.mcap", metadata={"note": "open"})
    for step in range(200):
        log.log("/train", step, {"total": 1.0 / (step + 1), "lr": 1e-3})
    problems: list[str] = []
    records = read_json_log(tmp_path / "train.mcap", problems)["/train"]
    assert len(records) >= 150  # all but the chunk still being filled
    assert [r["step"] for r in records] == list(range(len(records)))
    assert problems and "no index" in problems[0]
    log.close()
    assert len(read_json_log(tmp_path / "train.mcap")["/train"]) == 200


def test_a_checkpoint_whose_contents_changed_is_refused(tmp_path):
    """A hash of the contents is stored beside them and checked on every read."""
    from cgdf.model.checkpoint import HASH_KEY, CheckpointError, load_model, save_checkpoint
    from cgdf.model.energy import GraspEnergyModel
    from tests.model.conftest import TINY

    model = GraspEnergyModel.from_config(TINY)
    path = save_checkpoint(tmp_path / "m.pt", model, extra={"energy_threshold": -1.0})
    load_model(path)  # sound
    payload = torch.load(path, weights_only=True)
    assert len(payload[HASH_KEY]) == 64
    name = next(iter(payload["model"]))
    payload["model"][name] = payload["model"][name] + 1e-3  # one weight tensor nudged
    torch.save(payload, tmp_path / "nudged.pt")
    with pytest.raises(CheckpointError, match="damaged"):
        load_model(tmp_path / "nudged.pt")
    payload = torch.load(path, weights_only=True)
    payload["energy_threshold"] = 5.0
    torch.save(payload, tmp_path / "threshold.pt")
    with pytest.raises(CheckpointError, match="damaged"):
        load_model(tmp_path / "threshold.pt")
    del payload[HASH_KEY]  # written before hashes existed: read as it is
    torch.save(payload, tmp_path / "old.pt")
    load_model(tmp_path / "old.pt")


def test_a_new_run_into_a_directory_with_one_is_refused(tiny_data, tmp_path, capsys):
    from cgdf.cli import main

    args = ["train", "--data", str(tiny_data), "--out", str(tmp_path / "run"), "--steps", "1",
            "--batch-objects", "2", "--grasps-per-object", "4", "--no-progress"]
    assert main(args) == 0
    first = (tmp_path / "run" / "model.pt").read_bytes()
    capsys.readouterr()
    assert main(args) == 2
    assert "holds a training run (model.pt, last.pt, train.mcap)" in capsys.readouterr().err
    assert (tmp_path / "run" / "model.pt").read_bytes() == first
    assert main([*args, "--overwrite", "--seed", "3"]) == 0
    assert (tmp_path / "run" / "model.pt").read_bytes() != first
