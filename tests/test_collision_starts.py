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


def _numpy_clearance(puma, q, floor=-0.2):
    L = np.asarray(jaxik.link_poses(puma, np.asarray(q)))
    d = []
    for link, (x, y, z, r) in SPHERES:
        F = L[:, puma.link_names.index(link)]
        c = F[:, :3, :3] @ np.array([x, y, z]) + F[:, :3, 3]
        d.append(c[:, 2] - floor - r)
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


def test_one_world_per_target_equals_each_world_alone(scene):
    """A world with a batch axis: each target is solved with its own world (floors at six
    heights), the answer of that target and world alone; solve_batch in pieces of three
    worlds gives the same; every success is its own world's margin clear."""
    puma, model, _ = scene
    heights = np.array([-0.2, -0.05, 0.0, -0.1, -0.3, 0.05])
    W = col.World(planes=(np.tile([[0.0, 0.0, 1.0]], (6, 1, 1)), heights[:, None]))
    T = np.asarray(jaxik.fk(puma, puma.random_q(6, seed=11)))
    W3 = col.World(planes=(np.tile([[0.0, 0.0, 1.0]], (3, 1, 1)), heights[:3, None]))
    first = jaxik.solve(puma, T[:3], collision=model, world=W3, margin=MARGIN)
    told = []
    batch = jaxik.solve_batch(puma, T, collision=model, world=W, margin=MARGIN, chunk_size=3,
                              progress=told.append)
    # one report per piece of worlds, the solved count running over the pieces
    assert [(d["done"], d["total"]) for d in told] == [(3, 6), (6, 6)]
    assert told[0]["solved"] == int(np.sum(np.asarray(batch.success)[:3]))
    assert told[-1]["solved"] == int(np.sum(np.asarray(batch.success)))
    for i, h in enumerate(heights):
        own = col.World(planes=([[0.0, 0.0, 1.0]], [h]))
        alone = jaxik.solve(puma, T[i], collision=model, world=own, margin=MARGIN)
        for r in ((batch, i),) + (((first, i),) if i < 3 else ()):
            res, j = r
            for f in ("success", "status", "trial", "iterations", "n_trials"):
                assert int(np.asarray(getattr(res, f))[j]) == int(np.asarray(getattr(alone, f)))
            np.testing.assert_allclose(np.asarray(res.q)[j], np.asarray(alone.q), atol=1e-9)
        if bool(alone.success):
            d = _numpy_clearance(puma, np.asarray(alone.q)[None], h)
            assert d[0] >= MARGIN - 1e-12
    ok = np.asarray(batch.success)
    assert ok.sum() >= 3
    with pytest.raises(ValueError, match=r"world: a world of batch shape \(6,\)"):
        jaxik.solve(puma, T[:4], collision=model, world=W)
    with pytest.raises(ValueError, match="q0: with a world of batch shape"):
        jaxik.solve(puma, T, np.zeros((4, puma.dof)), collision=model, world=W)
    for kw, match in ((dict(round_iters=0), "round_iters"), (dict(seed=-1), "seed"),
                      (dict(margin=-0.1), "margin")):
        with pytest.raises(ValueError, match=match):
            jaxik.solve_batch(puma, T, **dict(dict(collision=model, world=W), **kw))
    with pytest.raises(ValueError, match="world: a world needs a robot model"):
        jaxik.solve(puma, T, world=W)
