"""Collision-free starts for the strategies other than the restart pool: random starts and
kd-tree starts are drawn ``FREE_DRAW`` times over and ranked collision-free first
(:func:`jaxik.multistart.starts.free_first`), checked against :func:`jaxik.collision.distance`;
a kd-tree solve with a model claims only answers the margin clear of the floor, re-checked in
numpy from the link frames."""

import numpy as np
import pytest

import jaxik
import jaxik.collision as col
from jaxik.multistart.starts import FREE_DRAW, free_first
from jaxik.solvers.collision_task import CollisionTask
from jaxik.solvers.lm import DEFAULT_CONFIG

MARGIN = 0.01
SPHERES = (("link3", (0.0, 0.0, 0.0, 0.08)), ("link6", (0.0, 0.0, 0.05, 0.05)))


@pytest.fixture(scope="module")
def scene():
    puma = jaxik.load_robot("puma")
    model = col.CollisionModel.from_links({f"s{i}": (link, [list(s)])
                                           for i, (link, s) in enumerate(SPHERES)})
    world = col.World(planes=([[0.0, 0.0, 1.0]], [-0.2]))      # the floor 0.2 m below
    return puma, model, world


def _numpy_clearance(puma, q):
    L = np.asarray(jaxik.link_poses(puma, np.asarray(q)))
    d = []
    for link, (x, y, z, r) in SPHERES:
        F = L[:, puma.link_names.index(link)]
        c = F[:, :3, :3] @ np.array([x, y, z]) + F[:, :3, 3]
        d.append(c[:, 2] + 0.2 - r)
    return np.min(d, axis=0)


def test_free_first_ranks_each_row_collision_free_first_and_stable(scene):
    puma, model, world = scene
    cfg = DEFAULT_CONFIG.replace(collision=CollisionTask(model, world, MARGIN))
    cand = puma.random_q((3, 12), seed=7)
    k = 5
    got = np.asarray(free_first(puma, cfg, cand, k))
    d = _numpy_clearance(puma, cand.reshape(-1, puma.dof)).reshape(3, 12)
    assert (d < MARGIN).any() and (d >= MARGIN).any()          # both kinds in the sample
    for row in range(3):
        order = sorted(range(12), key=lambda j: (d[row, j] < MARGIN, j))[:k]
        np.testing.assert_array_equal(got[row], cand[row, order])
    # no constraint: the first k as given
    np.testing.assert_array_equal(np.asarray(free_first(puma, DEFAULT_CONFIG, cand, k)),
                                  cand[:, :k])


def test_a_kdtree_solve_with_a_model_claims_only_clear_answers(scene):
    puma, model, world = scene
    assert FREE_DRAW >= 2
    T = np.asarray(jaxik.fk(puma, puma.random_q(16, seed=4)))
    res = jaxik.solve(puma, T, seeds="kdtree:2", collision=model, world=world,
                      margin=MARGIN)
    ok = np.asarray(res.success)
    assert ok.sum() >= 8
    assert np.all(_numpy_clearance(puma, res.q)[ok] >= MARGIN - 1e-12)
    pos = np.linalg.norm(np.asarray(jaxik.fk(puma, res.q))[:, :3, 3] - T[:, :3, 3], axis=1)
    assert np.all(pos[ok] <= 1e-6)
