"""jaxik.control with a collision model: ``track`` and ``generate`` keep the spheres the margin
clear of the world, re-checked in numpy from the link frames (the sphere centre placed by
hand, the plane distance written out), and follow the path exactly as without a model while
the spheres are clear of the rows' activation distance.

One small 3-joint arm (the position metric, a square Jacobian) over a floor: the path dips the
tip 25 cm and back, through the floor 15 cm below its start, and holds the start pose for
the last 60 samples."""

import numpy as np
import pytest

import jaxik
import jaxik.collision as col
from jaxik import control
from jaxik.control import TrajectoryStatus
from jaxik.solvers.collision_task import ACTIVATION

DT = 0.01
S = 101
DIP = 41
RADIUS = 0.03
MARGIN = 0.01
Q0 = np.array([0.3, 0.6, -1.2])


@pytest.fixture(scope="module")
def scene():
    rows = [dict(theta=0, alpha=90, a=0.0, d=0.3, lower=-170, upper=170),
            dict(theta=0, alpha=0, a=0.4, d=0.0, lower=-170, upper=170),
            dict(theta=0, alpha=0, a=0.3, d=0.0, lower=-170, upper=170)]
    arm = jaxik.Chain.from_dh(rows, convention="standard", angle_unit="deg", length_unit="m",
                              name="elbow3")
    T0 = np.asarray(jaxik.fk(arm, Q0))
    P = np.tile(T0, (S, 1, 1))
    P[:DIP, 2, 3] += -0.25 * np.sin(np.pi * np.linspace(0.0, 1.0, DIP))   # then held
    floor = T0[2, 3] - 0.15
    model = col.CollisionModel.from_links({"tip": ("link3", [[0.0, 0.0, 0.0, RADIUS]])})
    world = col.World(planes=([[0.0, 0.0, 1.0]], [floor]))
    cfg = control.ControlConfig(metric="DiCaCo", gain=1.0 / DT)
    return arm, P, floor, model, world, cfg


def _numpy_clearance(arm, q, floor):
    """The tip sphere's height over the floor minus its radius, from the link frames."""
    tip = np.asarray(jaxik.link_poses(arm, np.asarray(q)))[:, arm.link_names.index("link3")]
    return tip[:, 2, 3] - floor - RADIUS


@pytest.mark.parametrize("order", [1, 2])
def test_track_keeps_the_margin_and_follows_the_path_where_clear(scene, order):
    arm, P, floor, model, world, cfg = scene
    tr = control.track(arm, P, Q0, dt=DT, config=cfg, order=order, collision=model,
                       world=world, margin=MARGIN)
    d = _numpy_clearance(arm, tr.q, floor)
    np.testing.assert_allclose(np.asarray(tr.clearance), d, atol=1e-12)
    assert d.min() >= MARGIN - 1e-12
    # the dip cannot be followed: the arm holds above the floor and the path is out of
    # tolerance, not in collision
    assert not bool(tr.success) and int(tr.status) == TrajectoryStatus.OUT_OF_TOLERANCE
    assert np.asarray(tr.locked).any()
    # after the dip the arm catches up with the path
    assert float(np.asarray(tr.pos_err)[-1]) <= cfg.pos_tol
    assert "clearance" in tr.to_dataframe().columns
    if order == 2:
        return
    # the floor raised 1 cm past the start's sphere (new world values: no new program): the
    # arm climbs out, gaining clearance at every step until it is the margin clear
    t0 = float(d[0])
    up = col.World(planes=([[0.0, 0.0, 1.0]], [floor + t0 + 0.01]))
    tr_in = control.track(arm, P, Q0, dt=DT, config=cfg, collision=model, world=up,
                          margin=MARGIN)
    d_in = _numpy_clearance(arm, tr_in.q, floor + t0 + 0.01)
    assert d_in[0] == pytest.approx(-0.01, abs=1e-12)
    first_clear = int(np.argmax(d_in >= MARGIN))
    assert first_clear > 0 and np.all(np.diff(d_in[:first_clear + 1]) > 0)
    assert d_in[first_clear:].min() >= MARGIN - 1e-12
    assert int(tr_in.status) == TrajectoryStatus.IN_COLLISION and not bool(tr_in.success)
    plain = control.track(arm, P, Q0, dt=DT, config=cfg, order=order)
    assert np.isinf(np.asarray(plain.clearance)).all()
    assert "clearance" not in plain.to_dataframe().columns
    assert _numpy_clearance(arm, plain.q, floor).min() < -0.05   # through the floor
    # while the tip is clear of the activation distance the rows are zero: the same samples
    clear = np.cumprod(_numpy_clearance(arm, plain.q, floor) > MARGIN + ACTIVATION)
    k = int(clear.sum())
    assert k >= 5
    np.testing.assert_allclose(np.asarray(tr.q)[:k], np.asarray(plain.q)[:k], atol=1e-9)


def test_generate_towards_a_goal_under_the_floor_stays_above_it(scene):
    arm, P, floor, model, world, cfg = scene
    goal = P[DIP // 2]                                 # the bottom of the dip
    gcfg = control.ControlConfig(metric="DiCaCo", pos_tol=1e-4, rot_tol=1e-3)
    g = control.generate(arm, goal, Q0, dt=DT, qdot_max=2.0, qddot_max=50.0, n_samples=80,
                         config=gcfg, collision=model, world=world, margin=MARGIN)
    d = _numpy_clearance(arm, g.q, floor)
    assert d.min() >= MARGIN - 1e-12
    np.testing.assert_allclose(np.asarray(g.clearance), d, atol=1e-12)
    assert not bool(g.success) and int(g.status) == TrajectoryStatus.NOT_REACHED
    # the same goal 20 cm higher is above the floor: reached, every sample clear
    up = goal.copy()
    up[2, 3] += 0.2
    g2 = control.generate(arm, up, Q0, dt=DT, qdot_max=2.0, qddot_max=50.0, n_samples=80,
                          config=gcfg, collision=model, world=world, margin=MARGIN)
    assert bool(g2.success) and _numpy_clearance(arm, g2.q, floor).min() >= MARGIN - 1e-12


def test_collision_arguments_are_checked(scene):
    arm, P, floor, model, world, cfg = scene
    with pytest.raises(ValueError, match="world: a world needs a robot model"):
        control.track(arm, P, Q0, dt=DT, world=world)
    with pytest.raises(ValueError, match="margin must be"):
        control.track(arm, P, Q0, dt=DT, collision=model, margin=-1.0)
    with pytest.raises(ValueError, match="collision must be a jaxik.collision.CollisionModel"):
        control.generate(arm, P[0], Q0, dt=DT, qdot_max=1.0, qddot_max=1.0, collision="m")
