"""Arm-set assembly: candidates by cost, re-ranking by a scorer or by the mesh, whose candidates
are the grasps that pass the exact check, then those whose jaws touch without colliding."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from cgdf import kin
from cgdf.grasp import assemble, check_grasps
from tests.evaluator.conftest import SLAB, edge_grasps


@pytest.fixture(scope="module")
def slab_regions():
    """Two regions' grasps on the slab's long edges: 6 good ones and 6 colliding ones each, the
    colliding ones given the lower energies."""
    rng = np.random.default_rng(0)
    mesh = kin.Mesh.from_trimesh(trimesh.creation.box(extents=SLAB))
    poses = np.stack([np.concatenate([edge_grasps(rng, 6, edges=(side,)),
                                      edge_grasps(rng, 6, depth=(0.075, 0.1), edges=(side,))])
                      for side in (0, 1)])  # one region on each long edge
    energy = np.tile(np.r_[np.linspace(-5, -4, 6), np.linspace(-9, -8, 6)], (2, 1))
    return mesh, poses, energy


def test_with_a_mesh_the_candidates_are_the_grasps_that_pass(slab_regions):
    mesh, poses, energy = slab_regions
    passed = check_grasps(mesh, poses.reshape(-1, 4, 4)).success.reshape(2, 12)
    assert passed[:, :6].all() and not passed[:, 6:].any()
    by_energy = assemble(poses, energy, max_sets=5)
    assert by_energy and all(g >= 6 for s in by_energy for g in s.grasps)  # low energy, colliding
    by_mesh = assemble(poses, energy, max_sets=5, mesh=mesh)
    assert by_mesh and all(g < 6 for g in by_mesh[0].grasps) and by_mesh[0].fc_closed
    for s in by_mesh:  # a set with a colliding arm is never closed
        assert s.fc_closed == (all(g < 6 for g in s.grasps) and s.fc_epsilon > 0)


def test_a_cost_picks_the_candidates_and_a_scorer_orders_the_sets(slab_regions):
    _, poses, energy = slab_regions
    cost = -energy  # the highest energies first
    sets = assemble(poses, energy, max_sets=5, cost=cost)
    assert all(g < 6 for s in sets for g in s.grasps)

    def spread(s: np.ndarray) -> np.ndarray:  # arms farther apart score higher
        return np.linalg.norm(s[:, 0, :3, 3] - s[:, 1, :3, 3], axis=1)

    ranked = assemble(poses, energy, max_sets=8, score_sets=spread)
    scores = [s.score for s in ranked]
    assert scores == sorted(scores, reverse=True)
    assert scores[0] == pytest.approx(spread(ranked[0].object_from_grasp[None])[0])
    with pytest.raises(ValueError, match="not both"):
        assemble(poses, energy, mesh=kin.Mesh.from_trimesh(trimesh.creation.box()),
                 score_sets=spread)
    with pytest.raises(ValueError, match=r"cost: expected shape \(2, 12\)"):
        assemble(poses, energy, cost=np.zeros(3))
    with pytest.raises(ValueError, match=r"score_sets: expected \d+ scores, got shape \(2,\)"):
        assemble(poses, energy, max_sets=8, score_sets=lambda s: np.zeros(2))


def test_with_a_mesh_grasps_that_touch_come_before_those_that_collide(slab_regions):
    """A region without an antipodal grasp: its candidates are the ones whose jaws touch without
    colliding (a set's other arm may still close it), not the colliding ones of lower energy."""
    mesh, poses, energy = slab_regions
    rng = np.random.default_rng(1)
    slipping = edge_grasps(rng, 6, tilt=0.6, edges=(1,))  # jaws touch, normals outside the cone
    region_1 = np.concatenate([slipping, poses[1, 6:]])  # then the colliding ones
    check = check_grasps(mesh, region_1)
    assert (check.contacts & ~check.collision & ~check.antipodal)[:6].all()
    assert check.collision[6:].all()
    two = np.stack([poses[0], region_1])
    sets = assemble(two, energy, max_sets=3, candidates=6, mesh=mesh)
    assert sets and all(s.grasps[0] < 6 and s.grasps[1] < 6 for s in sets)
    assert sets[0].fc_closed


def test_ranking_by_force_closure_takes_grasps_the_threshold_did_not_keep(slab_regions):
    from cgdf.eval.table import TableConfig, pipeline_metrics
    from cgdf.sampling.run import conclude
    from cgdf.sampling.sampler import SampleResult

    mesh, poses, energy = slab_regions
    result = SampleResult(poses, energy, energy, np.zeros((2, 12), bool), -100.0, 1)
    cloud = poses[:, :, :3, 3].reshape(-1, 3)  # the regions' own grasp positions
    regions = [np.arange(12), np.arange(12, 24)]
    by_energy = conclude(result, cloud, regions, ["a", "b"], "da2", mesh=mesh)
    assert by_energy.sets == []  # nothing kept, nothing to combine
    by_checks = conclude(result, cloud, regions, ["a", "b"], "da2", mesh=mesh,
                         rank_by="force_closure")
    assert by_checks.sets and by_checks.sets[0].fc_closed
    assert all(g < 6 for g in by_checks.sets[0].grasps)
    rows = pipeline_metrics(result, cloud, regions, mesh, "da2", None, TableConfig())
    assert rows["pipeline_energy"] == {"fc_cone": 0.0, "sets": 0}  # the table's rows agree
    assert rows["pipeline_exact"]["sets"] > 0 and rows["pipeline_exact"]["fc_cone"] > 0


def test_near_copies_of_a_set_are_one_set(slab_regions):
    """Re-seeding leaves jittered copies of a region's best grasps: ten sets built from copies of
    one grasp per arm are one option, so the others come from other grasps."""
    from cgdf.grasp import same_grasps

    mesh, poses, energy = slab_regions
    jitter = np.eye(4)
    jitter[:3, 3] = [0.0, 0.0, 0.004]  # 4 mm along the pad: the same grasp
    copies = np.stack([np.concatenate([np.stack([poses[r, 0] @ jitter] * 6), poses[r, :6]])
                       for r in range(2)])  # six copies of each region's grasp 0 first
    low = np.tile(np.r_[np.full(6, -9.0), np.linspace(-5, -4, 6)], (2, 1))
    assert same_grasps(copies[0, :6], copies[0, :6]).all()
    for how in ({}, {"mesh": mesh}):
        sets = assemble(copies, low, max_sets=5, **how)
        assert len(sets) == 5
        for i, a in enumerate(sets):  # no two sets alike in every arm
            for b in sets[:i]:
                assert not all(same_grasps(a.object_from_grasp[k], b.object_from_grasp[k])[0, 0]
                               for k in range(2))
        # The copies' set is the best by energy; after it, sets of other grasps.
        assert sum(all(g < 7 for g in s.grasps) for s in sets) == 1
