"""Regions by part name: prompts normalised and matched through synonyms to an object's parts,
the regions hold exactly the labelled points, the names reach the run log, and a prompt that
names no part (or an object without parts) is an error listing what there is."""

from __future__ import annotations

import numpy as np
import pytest

from cgdf.objects import make_procedural
from cgdf.sampling.inputs import from_object
from cgdf.sampling.job import RegionRequest, choose_regions
from cgdf.sampling.part_names import PartNameError, match_part, normalise

CHAIR = ("seat", "legs", "back", "arms")


@pytest.mark.parametrize(("prompt", "parts", "part"), [
    ("legs", CHAIR, "legs"), ("Legs", CHAIR, "legs"), ("the chair's legs", CHAIR, "legs"),
    ("chair-leg", CHAIR, "legs"), ("feet", CHAIR, "legs"), ("Backrest", CHAIR, "back"),
    ("arm_rest", CHAIR, "arms"), ("legz", CHAIR, "legs"),
    ("foot", ("screen", "neck", "foot"), "foot"),  # its own part before a synonym
    ("seat", ("frame", "fork", "saddle", "handlebar"), "saddle"),
    ("shelf", ("sides", "shelves", "back"), "shelves"), ("the steps", ("rails", "rungs"), "rungs"),
    ("lamp shade", ("base", "shade", "pole"), "shade"),
    ("part 3", ("part_0", "part_3"), "part_3"), ("Leg.002", ("Leg.001", "Leg.002"), "Leg.002"),
])
def test_prompts_name_parts(prompt, parts, part):
    assert match_part(prompt, parts) == part


def test_normalisation():
    assert normalise("The Chair's Back-Rests") == ("chair", "back", "rest")
    assert normalise("the chair's legs", drop_objects=True) == ("leg",)
    assert normalise("shelves") == ("shelf",) and normalise("glass") == ("glass",)


def test_unknown_ambiguous_and_unlabelled():
    with pytest.raises(PartNameError, match=r"no such part; the object has \['seat', 'legs'"):
        match_part("wheels", CHAIR)
    with pytest.raises(PartNameError, match="could be any of"):
        match_part("leg", ("legs", "Leg"))  # two parts, one meaning
    with pytest.raises(PartNameError, match="no part labels"):
        match_part("legs", ())


def test_named_regions_hold_exactly_the_labelled_points():
    chair = from_object(make_procedural("chair", 0))
    regions, names, specs = choose_regions(RegionRequest(names=("legs", "the backrest")), chair, 0)
    assert names == ["legs", "back"] and [s["part"] for s in specs] == ["legs", "back"]
    for region, part in zip(regions, ("legs", "back")):
        expected = np.flatnonzero(chair.point_parts == chair.part_names.index(part))
        assert np.array_equal(region, expected) and len(region) > 0


def test_the_command_line_names_regions(fitted_chair, chair_only, tmp_path, capsys):
    from cgdf.cli import main
    from cgdf.runlog.mcap_log import read_run

    h5 = chair_only / "grasps" / "chair_000000.h5"
    assert main(["parts", str(h5)]) == 0
    listing = capsys.readouterr().out
    assert "seat" in listing and "legs" in listing
    out = tmp_path / "named.mcap"
    assert main(["sample", str(h5), "--model", str(fitted_chair), "--out", str(out),
                 "--region", "chair legs", "--region", "seat", "--n-grasps", "4", "--steps",
                 "3", "--fit-steps", "1", "--no-progress"]) == 0
    log = read_run(out)
    assert log.region_names == ["legs", "seat"] and len(log.regions) == 2
    assert main(["sample", str(h5), "--model", str(fitted_chair), "--out",
                 str(tmp_path / "x.mcap"), "--region", "wheels"]) == 2
    assert "region 'wheels': no such part; the object has" in capsys.readouterr().err
