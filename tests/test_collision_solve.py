"""Collision-aware IK (jaxik.solve(chain, T, collision=model, world=world, margin=m)): every
claimed success re-checked on the sphere model and on the Panda's real meshes and the world
with coal through Pinocchio (its own forward kinematics too), the plain solve of the same
targets colliding where this one does not, Status.IN_COLLISION for a pose only reachable
inside an obstacle, the implicit derivative where the constraint is inactive, bad input."""

import functools

import coal
import jax
import numpy as np
import pinocchio as pin
import pytest

import jaxik
import jaxik.collision as col
from jaxik.robots import example_robot_urdf
from jaxik.solvers.collision_task import ACTIVATION

pytest.importorskip("trimesh")

PANDA = example_robot_urdf("panda")
SRDF = PANDA.replace("urdf/panda.urdf", "srdf/panda.srdf")
OPEN = 0.02                      # the fingers' opening, held fixed in the hand's frame
MARGIN = 0.002


@functools.lru_cache(maxsize=None)
def setup():
    full = jaxik.Chain.from_urdf(PANDA, tip_link=("panda_leftfinger", "panda_rightfinger"))
    chain = jaxik.Chain.from_urdf(PANDA, tip_link="panda_hand")
    fitted = col.from_urdf(PANDA, full, srdf=SRDF, spheres_per_link=6, pair_samples=300,
                           samples=400, seed=0)
    model = col.held_at(fitted, full, np.r_[np.zeros(7), OPEN], chain)
    base = model.spheres("panda_link0")
    top = float(np.min(base[:, 2] - base[:, 3])) - 0.02
    world = col.World(boxes=([[0.45, 0.0, top - 0.02], [0.55, -0.3, 0.35]],
                             [[0.45, 0.7, 0.02], [0.08, 0.08, 0.08]], [np.eye(3)] * 2))
    return full, chain, model, world


def _mesh_reference(world):
    """Pinocchio's model and geometry of the Panda (collision meshes, SRDF pairs removed) plus
    the world's boxes, each robot body paired with each box."""
    model = pin.buildModelFromUrdf(PANDA)
    geom = pin.buildGeomFromUrdf(model, PANDA, pin.COLLISION,
                                 package_dirs=[PANDA.split("example-robot-data")[0]])
    geom.addAllCollisionPairs()
    pin.removeCollisionPairs(model, geom, SRDF)
    robot = list(range(len(geom.geometryObjects)))
    for k, (c, h, R) in enumerate(zip(*[np.asarray(a) for a in world.boxes])):
        j = geom.addGeometryObject(pin.GeometryObject(f"box{k}", 0, pin.SE3(R, c),
                                                      coal.Box(*(2 * h))))
        for i in robot:
            geom.addCollisionPair(pin.CollisionPair(i, j))
    return model, geom


def _pin_q(model, chain, q):
    out = pin.neutral(model)
    vals = {"panda_finger_joint1": OPEN, "panda_finger_joint2": OPEN}
    vals.update({nm: q[i] for nm, i in zip(chain.joint_names, chain.q_index) if i >= 0})
    for nm, v in vals.items():
        out[model.joints[model.getJointId(nm)].idx_q] = v
    return out


def _mesh_check(world, chain, Q):
    """Per configuration: (collides on the meshes, the hand's pose by Pinocchio's FK)."""
    model, geom = _mesh_reference(world)
    data, gd = model.createData(), pin.GeometryData(geom)
    hand = model.getFrameId("panda_hand")
    hits, poses = [], []
    for q in np.asarray(Q):
        qp = _pin_q(model, chain, q)
        hits.append(pin.computeCollisions(model, data, geom, gd, qp, False))
        pin.framesForwardKinematics(model, data, qp)
        poses.append(data.oMf[hand].homogeneous.copy())
    return np.asarray(hits), np.asarray(poses)


def _pose_errors(A, B):
    pos = np.linalg.norm(A[:, :3, 3] - B[:, :3, 3], axis=1)
    c = (np.einsum("nij,nij->n", A[:, :3, :3], B[:, :3, :3]) - 1) / 2
    return pos, np.arccos(np.clip(c, -1, 1))


@functools.lru_cache(maxsize=None)
def solved():
    """16 targets FK of configurations the spheres call free (so reachable collision-free),
    one target inside the small box; the plain and the collision-aware solves."""
    full, chain, model, world = setup()
    q = chain.random_q(400, 31)
    q = q[np.asarray(col.distance(chain, model, q, world)) > MARGIN + 0.01]
    T = np.asarray(jaxik.fk(chain, q))[:127]
    Tin = T[:1].copy()
    Tin[0, :3, 3] = [0.55, -0.3, 0.35]          # the small box's centre
    T = np.concatenate([T, Tin])
    # a target's answer does not depend on its batch: the plain answers of 128 targets
    plain = jax.tree_util.tree_map(np.asarray, jaxik.solve(chain, T))
    d = np.asarray(col.distance(chain, model, plain.q, world))
    # targets whose plain answer collides first, then others; the box's target last
    pick = np.r_[np.flatnonzero(d[:127] < 0)[:8], np.flatnonzero(d[:127] >= 0)][:16]
    pick = np.r_[pick, 127]
    T, plain = T[pick], jax.tree_util.tree_map(lambda a: a[pick], plain)
    res = jaxik.solve(chain, T, collision=model, world=world, margin=MARGIN)
    return T, plain, jax.tree_util.tree_map(np.asarray, res)


def test_claims_are_collision_free_on_spheres_and_meshes():
    full, chain, model, world = setup()
    T, plain, res = solved()
    ok = res.success[:16]
    assert ok.sum() >= 15                                     # reachable collision-free
    d = np.asarray(col.distance(chain, model, res.q, world))
    assert np.all(d[res.success] >= MARGIN)                   # judged again on the spheres
    hits, poses = _mesh_check(world, chain, res.q)
    assert not np.any(hits[res.success])                      # and on the real meshes
    pos, rot = _pose_errors(poses, T)                         # Pinocchio's own FK
    assert pos[res.success].max() < 1.5e-6 and rot[res.success].max() < 1.5e-6
    # the plain solve of the same targets collides (spheres and meshes) where this does not
    dp = np.asarray(col.distance(chain, model, plain.q, world))
    hp, _ = _mesh_check(world, chain, plain.q[:16])
    both = plain.success[:16] & hp & ok
    assert both.sum() >= 2 and np.all(dp[:16][hp] < 0)
    # a claimed success is the pose task's precision, and (inactive rows) its residual
    assert np.all(res.pos_err[res.success] <= 1e-6) and np.all(res.rot_err[res.success] <= 1e-6)
    free = res.success & (d > MARGIN + ACTIVATION)
    np.testing.assert_allclose(res.residual_norm[free],
                               np.hypot(res.pos_err[free], res.rot_err[free]), atol=1e-9)


def test_pose_reachable_only_in_collision():
    full, chain, model, world = setup()
    T, plain, res = solved()
    assert plain.success[16]                                 # reachable, ignoring the box
    assert not res.success[16] and res.status[16] == jaxik.Status.IN_COLLISION
    assert jaxik.Status.names[jaxik.Status.IN_COLLISION] == "in_collision"
    assert res.pos_err[16] <= 1e-6 and res.rot_err[16] <= 1e-6   # the pose, in collision
    assert float(col.distance(chain, model, res.q[16], world)) < 0
    hits, _ = _mesh_check(world, chain, res.q[16:])
    assert hits[0]


def test_implicit_derivative_where_inactive():
    """Where every hinge row is zero the solve's derivative is the pose task's: moving the
    target by a twist moves the hand by it (Pinocchio's FK, finite differences)."""
    full, chain, model, world = setup()
    T, _, res = solved()
    d = np.asarray(col.distance(chain, model, res.q, world))
    k = int(np.flatnonzero(res.success & (d > MARGIN + ACTIVATION))[0])
    D, det = jaxik.solvers.implicit.solution_jacobian(chain, jax.tree_util.tree_map(
        lambda a: a[k:k + 1], res), T[k:k + 1])
    assert bool(det[0])
    mp = pin.buildModelFromUrdf(PANDA)
    data = mp.createData()
    hand = mp.getFrameId("panda_hand")

    def pose(q):
        pin.framesForwardKinematics(mp, data, _pin_q(mp, chain, q))
        return data.oMf[hand].copy()
    eps = 1e-6
    for j in range(6):
        v = np.zeros(6)
        v[j] = 1.0
        dq = np.asarray(D[0]) @ v
        Mp, Mm = pose(res.q[k] + eps * dq), pose(res.q[k] - eps * dq)
        lin = (Mp.translation - Mm.translation) / (2 * eps)
        ang = pin.log3(Mp.rotation @ Mm.rotation.T) / (2 * eps)
        np.testing.assert_allclose(np.r_[lin, ang], v, atol=1e-5)


def test_bad_input_names_the_argument():
    full, chain, model, world = setup()
    T = np.asarray(jaxik.fk(chain, chain.random_q(2, 3)))
    with pytest.raises(ValueError, match="collision must be"):
        jaxik.solve(chain, T, collision="panda")
    with pytest.raises(ValueError, match="collision: the model was not built for this chain"):
        jaxik.solve(chain, T, collision=col.CollisionModel.from_links(
            {"wrist": ("wrist_3_link", [[0, 0, 0, 0.05]])}))
    many = col.World(spheres=(np.zeros((3, 1, 3)), np.ones((3, 1))))     # 3 worlds, 2 targets
    with pytest.raises(ValueError, match=r"world: a world of batch shape \(3,\) gives each"):
        jaxik.solve_batch(chain, T, collision=model, world=many)
    with pytest.raises(ValueError, match="world must be"):
        jaxik.solve(chain, T, collision=model, world=[1, 2])
    for bad in (-0.01, float("nan"), "1cm"):
        with pytest.raises(ValueError, match="margin"):
            jaxik.solve(chain, T, collision=model, margin=bad)
    with pytest.raises(ValueError, match="world: a world needs a robot model"):
        jaxik.solve(chain, T, world=world)


def test_screening_then_constrained_trials_one_answer_per_target():
    """The default pool's two stages (jaxik.multistart.pool_screen): the box's target runs
    every trial (screening, then the constrained ones) and is told IN_COLLISION; a permuted
    batch (other lane and chunk mates, the same compiled program) gives each target the same
    answer."""
    full, chain, model, world = setup()
    T, _, res = solved()
    assert res.n_trials[16] == 128 and res.trial[16] == -1
    won = res.success
    assert np.all(res.n_trials[won] == res.trial[won] + 1)
    perm = np.random.default_rng(0).permutation(len(T))
    inv = np.argsort(perm)
    rp = jax.tree_util.tree_map(np.asarray, jaxik.solve(chain, T[perm], collision=model,
                                                        world=world, margin=MARGIN))
    for f in ("success", "status", "trial", "n_trials", "iterations"):
        np.testing.assert_array_equal(getattr(rp, f)[inv], getattr(res, f), err_msg=f)
    np.testing.assert_allclose(rp.q[inv], res.q, atol=1e-9)


def test_a_screening_pool_judges_the_trials_that_ended_on_the_spheres():
    """jaxik.multistart.pool_lanes.judge_ends: of the lanes that ended with the pose reached,
    the first ``capacity`` are judged on the spheres (numpy-independent distances from
    jaxik.collision.distance); a judged one below the margin fails with IN_COLLISION, the
    others wait unchanged; the judged distances come back (the winners' final check)."""
    import jax.numpy as jnp

    from jaxik.multistart.pool_lanes import empty_lanes, judge_ends
    from jaxik.multistart.pool_screen import sparse_clearance
    from jaxik.solvers.collision_task import CollisionTask, screening
    full, chain, model, world = setup()
    q = chain.random_q(200, 7)
    d = np.asarray(col.distance(chain, model, q, world))
    pick = np.r_[np.flatnonzero(d < MARGIN)[:4], np.flatnonzero(d >= MARGIN)[:4]]
    q = q[pick[[0, 4, 1, 5, 2, 6, 3, 7]]]          # in collision and free, alternating
    d = np.asarray(col.distance(chain, model, q, world))
    cfg = jaxik.solvers.make_config().replace(
        collision=screening(CollisionTask(model, world, MARGIN)))
    lanes = empty_lanes(chain, cfg, 8, q.dtype)._replace(
        q=jnp.asarray(q), ok=jnp.ones(8, bool), status=jnp.zeros(8, jnp.int32))
    want = np.array([1, 1, 0, 1, 1, 0, 1, 1], bool)
    out, judged, dist = jax.jit(lambda L, w: judge_ends(chain, cfg, L, w, 4))(
        lanes, jnp.asarray(want))
    expect = np.zeros(8, bool)
    expect[np.flatnonzero(want)[:4]] = True
    np.testing.assert_array_equal(np.asarray(judged), expect)
    np.testing.assert_allclose(np.asarray(dist), np.where(expect, d, np.inf), rtol=1e-12)
    hit = expect & (d < MARGIN)
    assert hit.sum() >= 1 and (expect & ~hit).sum() >= 1
    np.testing.assert_array_equal(np.asarray(out.ok), ~hit)
    np.testing.assert_array_equal(np.asarray(out.status),
                                  np.where(hit, jaxik.Status.IN_COLLISION, 0))
    # the distances of a pool's other answers: gathered when few, else every row
    need = np.array([1, 0, 1, 0, 0, 0, 1, 0], bool)
    for cap in (3, 2):
        got = jax.jit(lambda x, m, c=cap: sparse_clearance(chain, cfg, x, m, c))(
            jnp.asarray(q), jnp.asarray(need))
        np.testing.assert_allclose(np.asarray(got), np.where(need, d, np.inf), rtol=1e-12)
