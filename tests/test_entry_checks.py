"""End-effector names at every entry point that takes ``ee``: ``jaxik.solve``,
``jaxik.solve_batch`` and ``jaxik.control.track`` resolve a name with the lookup ``jaxik.fk``
uses, and an unknown name is a ValueError naming ``ee`` and listing the known names.

One small tree-free arm with two end-effectors (the tip and the elbow frame) keeps the compiled
programs few: one default-solver program (solve and solve_batch share it) and one track program.
"""

import numpy as np
import pytest

import jaxik
from jaxik import control
from jaxik.solvers.inputs import prepare


@pytest.fixture(scope="module")
def arm():
    """A 3-joint spatial elbow arm whose end-effectors are its tip (index 0) and its elbow
    frame (index 1, moved by the first two joints only)."""
    rows = [dict(theta=0, alpha=90, a=0.0, d=0.3, lower=-170, upper=170),
            dict(theta=0, alpha=0, a=0.4, d=0.0, lower=-170, upper=170),
            dict(theta=0, alpha=0, a=0.3, d=0.0, lower=-170, upper=170)]
    chain = jaxik.Chain.from_dh(rows, convention="standard", angle_unit="deg",
                                length_unit="m", name="elbow3")
    return chain.with_end_effectors([("tip", 2, None), ("elbow", 1, None)])


def _pose_error(T, Y):
    dp = np.linalg.norm(T[..., :3, 3] - Y[..., :3, 3], axis=-1)
    R = np.einsum("...ji,...jk->...ik", T[..., :3, :3], Y[..., :3, :3])
    ang = np.arccos(np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1, 1))
    return dp, ang


def test_prepare_maps_names_to_indices(arm):
    T = np.asarray(jaxik.fk(arm, np.zeros(3), ee=1))[None]
    for ee, want in (("elbow", 1), ("tip", 0), (1, 1)):
        _, _, cfg, _ = prepare(arm, T, None, None, {"ee": ee})
        assert cfg.ee == want
    _, _, cfg, _ = prepare(arm, T, None, "JPI-MNI30", {"ee": "elbow"})   # a key, overridden
    assert cfg.ee == 1 and cfg.method == "jpi"
    # a config alone cannot resolve a name: it says where names are taken
    with pytest.raises(ValueError, match=r"config: ee must be an end-effector index.*"
                                         r"jaxik.solve\(chain, T, ee='elbow'\)"):
        jaxik.SolverConfig(ee="elbow")


def test_solve_and_solve_batch_accept_names(arm):
    q = arm.random_q(4, seed=2)
    T = np.asarray(jaxik.fk(arm, q, ee="elbow"))
    by_name = jaxik.solve(arm, T, ee="elbow")
    by_index = jaxik.solve(arm, T, ee=1)
    assert np.all(np.asarray(by_name.success))
    np.testing.assert_array_equal(np.asarray(by_name.q), np.asarray(by_index.q))
    # independent check: FK of the answers at the elbow frame reaches the targets (1e-6 m/rad)
    dp, ang = _pose_error(np.asarray(jaxik.fk(arm, np.asarray(by_name.q), ee=1)), T)
    assert dp.max() <= 1e-6 and ang.max() <= 1e-6
    batch = jaxik.solve_batch(arm, T, ee="elbow")
    np.testing.assert_array_equal(np.asarray(batch.q), np.asarray(by_name.q))


@pytest.mark.parametrize("call", ["solve", "solve_batch", "track"])
def test_unknown_name_lists_the_known_ones(arm, call):
    T = np.asarray(jaxik.fk(arm, np.zeros(3)))
    with pytest.raises(ValueError, match=r"ee: unknown end-effector 'hand'.*\['tip', 'elbow'\]"):
        if call == "track":
            control.track(arm, np.stack([T, T]), np.zeros(3), dt=0.01, ee="hand")
        else:
            getattr(jaxik, call)(arm, T[None], ee="hand")


def test_track_follows_the_named_end_effector(arm):
    """The elbow frame follows a path it can reach (FK of a joint motion, absolute poses); the
    reported errors are those of that frame (FK at ee=1), and the tip goes elsewhere."""
    n, dt = 60, 0.05
    q0 = np.array([0.3, 0.6, -1.2])
    ref = q0 + np.linspace(0.0, 1.0, n)[:, None] * np.array([0.2, -0.3, 0.0])
    Y = np.asarray(jaxik.fk(arm, ref, ee=1))
    cfg = control.ControlConfig(metric="DiCaCo", gain=1.0 / dt)
    tr = control.track(arm, Y, q0, dt=dt, config=cfg, ee="elbow")
    same = control.track(arm, Y, q0, dt=dt, config=cfg, ee=1)
    np.testing.assert_array_equal(np.asarray(tr.q), np.asarray(same.q))
    assert bool(tr.success) and np.asarray(tr.pos_err).max() < 1e-3
    T = np.asarray(jaxik.fk(arm, np.asarray(tr.q), ee="elbow"))
    np.testing.assert_allclose(np.linalg.norm(T[:, :3, 3] - Y[:, :3, 3], axis=-1),
                               np.asarray(tr.pos_err), atol=1e-12)
    tip = np.asarray(jaxik.fk(arm, np.asarray(tr.q), ee="tip"))
    assert np.linalg.norm(tip[:, :3, 3] - Y[:, :3, 3], axis=-1).min() > 0.1
