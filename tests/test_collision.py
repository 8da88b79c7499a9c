"""jaxik.collision: the sphere-primitive distances against numpy re-derivations, the fit's
containment (mesh vertices and fresh surface samples, primitives filled exactly), gradients
against finite differences, the pairs, save / load, the World's checks and batching, and the
Panda of example-robot-data against its real meshes through Pinocchio / coal."""

import functools
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
import jaxik.collision as col
from jaxik.robots import example_robot_urdf

from test_tree_urdf import pin_q

import pinocchio as pin  # noqa: E402  (a test dependency, the independent mesh reference)

trimesh = pytest.importorskip("trimesh")

PANDA = example_robot_urdf("panda")
SRDF = PANDA.replace("urdf/panda.urdf", "srdf/panda.srdf")
TIPS = ("panda_leftfinger", "panda_rightfinger")


@functools.lru_cache(maxsize=None)
def panda_chain():
    return jaxik.Chain.from_urdf(PANDA, tip_link=TIPS)


@pytest.fixture(scope="module")
def panda():
    """The Panda's fitted model (small budget and samples: the suite's time)."""
    return col.from_urdf(PANDA, panda_chain(), srdf=SRDF, spheres_per_link=6,
                         pair_samples=300, samples=400, seed=0)


def _rotations(rng, n):
    Q, R = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    Q = Q * np.sign(np.diagonal(R, axis1=1, axis2=2))[:, None, :]
    Q[np.linalg.det(Q) < 0, :, 0] *= -1
    return Q


# ------------------------------------------------------------------ primitive distances
def test_sphere_primitive_distances_match_numpy(rng):
    n = 200
    c, r = rng.normal(size=(n, 3)), rng.uniform(0, 0.3, n)
    # boxes: closest point by clamping in the box frame; inside, the depth to the nearest face
    bc, h, R = rng.normal(size=(n, 3)) * 0.5, rng.uniform(0.05, 1.0, (n, 3)), _rotations(rng, n)
    want = []
    for k in range(n):
        p = R[k].T @ (c[k] - bc[k])
        if np.all(np.abs(p) <= h[k]):
            want.append(-np.min(h[k] - np.abs(p)) - r[k])
        else:
            want.append(np.linalg.norm(p - np.clip(p, -h[k], h[k])) - r[k])
    got = col.sphere_box(jnp.asarray(c), jnp.asarray(r), jnp.asarray(bc), jnp.asarray(h),
                         jnp.asarray(R))
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert np.sum(np.asarray(want) < -np.asarray(r)) > 5      # some centres inside a box
    # capsules: the nearest of 20001 points along the segment
    a, b, rc = rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.uniform(0, 0.2, n)
    t = np.linspace(0, 1, 20001)
    seg = a[:, None] + t[None, :, None] * (b - a)[:, None]
    want = np.min(np.linalg.norm(seg - c[:, None], axis=-1), axis=1) - rc - r
    got = col.sphere_capsule(jnp.asarray(c), jnp.asarray(r), jnp.asarray(a), jnp.asarray(b),
                             jnp.asarray(rc))
    np.testing.assert_allclose(got, want, atol=1e-4)
    # planes and spheres
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    off = rng.normal(size=n)
    np.testing.assert_allclose(col.sphere_plane(c, r, nrm, off),
                               np.einsum("nk,nk->n", c, nrm) - off - r, atol=1e-12)
    c2, r2 = rng.normal(size=(n, 3)), rng.uniform(0, 0.3, n)
    np.testing.assert_allclose(col.sphere_sphere(c, r, c2, r2),
                               np.linalg.norm(c - c2, axis=1) - r - r2, atol=1e-12)


def test_primitive_gradients_finite_at_coincident_points():
    g = jax.grad(lambda x: col.sphere_sphere(x, 0.1, jnp.zeros(3), 0.1))(jnp.zeros(3))
    assert np.all(np.isfinite(g))
    g = jax.grad(lambda x: col.sphere_capsule(x, 0.1, jnp.zeros(3), jnp.zeros(3), 0.1))(
        jnp.zeros(3))
    assert np.all(np.isfinite(g))


# ------------------------------------------------------------------ fit of primitives
PRIMS = """<robot name="prims">
  <link name="base"/>
  <link name="arm">
    <collision><origin xyz="0.1 0 0.2" rpy="0.3 0.2 0.1"/><geometry><box size="0.3 0.1 0.05"/></geometry></collision>
    <collision><origin xyz="0 0.2 0" rpy="1.0 0 0"/><geometry><cylinder radius="0.04" length="0.25"/></geometry></collision>
    <collision><origin xyz="-0.2 0 0"/><geometry><sphere radius="0.07"/></geometry></collision>
    <collision><origin xyz="0 -0.2 0.1" rpy="0 1.2 0"/><geometry><capsule radius="0.03" length="0.2"/></geometry></collision>
  </link>
  <link name="tip"><collision><geometry><sphere radius="0.05"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3"/></joint>
  <joint name="j2" type="revolute"><origin xyz="0.6 0 0"/><parent link="arm"/><child link="tip"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3"/></joint>
</robot>"""


def _inside_union(P, S):
    return np.min(np.linalg.norm(P[:, None] - S[None, :, :3], axis=-1) - S[None, :, 3], axis=1)


def test_primitives_are_filled_exactly(rng, tmp_path):
    path = tmp_path / "prims.urdf"
    path.write_text(PRIMS)
    chain = jaxik.Chain.from_urdf(str(path), tip_link="tip")
    m = col.from_urdf(str(path), chain, spheres_per_link=13, pair_samples=0)
    S = m.spheres("arm")
    assert len(S) <= 13 and m.spheres("tip").tolist() == [[0, 0, 0, 0.05]]
    assert np.any(np.all(np.isclose(S, [-0.2, 0, 0, 0.07]), axis=1))   # the sphere is itself

    def pose(xyz, rpy):
        return jaxik.transforms.trans(*xyz) @ jaxik.transforms.rpy_matrix(*rpy)

    # uniform points of each solid (volume, not only surface), mapped into the link frame
    u = rng.uniform(-1, 1, (4000, 3))
    solids = []
    T = pose((0.1, 0, 0.2), (0.3, 0.2, 0.1))
    solids.append((u * [0.15, 0.05, 0.025], T))
    ang, rad = rng.uniform(0, 2 * np.pi, 4000), 0.04 * np.sqrt(rng.uniform(0, 1, 4000))
    cyl = np.c_[rad * np.cos(ang), rad * np.sin(ang), u[:, 2] * 0.125]
    solids.append((cyl, pose((0, 0.2, 0), (1.0, 0, 0))))
    ball = u[np.linalg.norm(u, axis=1) <= 1]
    cap = np.vstack([ball * 0.03 + [0, 0, z] for z in np.linspace(-0.1, 0.1, 9)])
    solids.append((cap, pose((0, -0.2, 0.1), (0, 1.2, 0))))
    for X, T in solids:
        P = X @ T[:3, :3].T + T[:3, 3]
        assert _inside_union(P, S).max() <= 1e-12
    rep = m.fit_report.set_index("link")
    assert rep.loc["arm", "containment_margin"] <= 1e-12
    assert 0 < rep.loc["arm", "max_overshoot"] < 0.06
    assert m.pairs == ()            # the two links are adjacent


# ------------------------------------------------------------------ the Panda
def _panda_meshes():
    out = {}
    for link in ["panda_link%d" % i for i in range(8)] + ["panda_hand"]:
        name = "hand" if link == "panda_hand" else link.replace("panda_", "")
        path = PANDA.replace("urdf/panda.urdf", f"meshes/collision/{name}.stl")
        out[link] = trimesh.load(path, force="mesh")
    return out


def test_panda_fit_contains_every_vertex_and_fresh_samples(panda):
    assert panda.n_links == 11 and panda.robot == "panda"
    for link, mesh in _panda_meshes().items():
        S = panda.spheres(link)
        assert 1 <= len(S) <= 6
        V = np.asarray(mesh.vertices)
        X, _ = trimesh.sample.sample_surface(mesh, 3000, seed=1)
        assert _inside_union(V, S).max() <= 1e-9, link
        assert _inside_union(np.asarray(X), S).max() <= 1e-9, link
    rep = panda.fit_report
    assert (rep.containment_margin <= 1e-9).all()
    assert (rep.max_overshoot > 0).all() and (rep.max_overshoot < 0.08).all()


def test_panda_pairs(panda):
    pr = panda.pair_report
    names = set(panda.pair_names)
    assert set(map(tuple, pr[pr.status == "checked"][["link1", "link2"]].values)) == names
    # adjacent across the fixed joints link7 -> link8 -> hand: the fingers hang on link7's body
    adj = set(map(tuple, pr[pr.status == "adjacent"][["link1", "link2"]].values))
    assert ("panda_link7", "panda_hand") in adj and ("panda_link7", "panda_leftfinger") in adj
    assert ("panda_link0", "panda_link1") in adj and ("panda_link1", "panda_link3") not in adj
    srdf = {("panda_link1", "panda_link3"), ("panda_link3", "panda_link5"),
            ("panda_leftfinger", "panda_rightfinger")}
    assert not names & srdf and ("panda_link0", "panda_link5") in names
    assert set(pr.status) <= {"checked", "adjacent", "srdf", "never", "always"}


@functools.lru_cache(maxsize=None)
def _pin_geometry():
    model = pin.buildModelFromUrdf(PANDA)
    geom = pin.buildGeomFromUrdf(model, PANDA, pin.COLLISION,
                                 package_dirs=[PANDA.split("example-robot-data")[0]])
    geom.addAllCollisionPairs()
    pin.removeCollisionPairs(model, geom, SRDF)
    return model, geom


def test_panda_spheres_never_exceed_the_mesh_distance(panda):
    """Per checked pair and random configuration: sphere distance <= mesh distance (coal,
    through Pinocchio), and a configuration the spheres call free is free on the meshes."""
    chain = panda_chain()
    model, geom = _pin_geometry()
    data, gd = model.createData(), pin.GeometryData(geom)
    link = [model.frames[o.parentFrame].name for o in geom.geometryObjects]
    index = {p: k for k, p in enumerate(panda.pair_names)}
    q = chain.random_q(300, 7)       # the fit's pair-sampling shape: compiled once
    q[:20] = q[:20] * 0.2 + q[20:40] * 0.8          # some configurations folded towards others
    D = col.distances(chain, panda, q)
    checked = 0
    for n in range(40):
        qp = pin_q(model, chain, q[n])
        pin.computeDistances(model, data, geom, gd, qp)
        pin.computeCollisions(model, data, geom, gd, qp, False)
        mesh_free = True
        for k, cp in enumerate(geom.collisionPairs):
            hit = gd.collisionResults[k].isCollision()
            mesh_free &= not hit
            d = min(gd.distanceResults[k].min_distance, 0.0) if hit else \
                gd.distanceResults[k].min_distance
            key = (link[cp.first], link[cp.second])
            key = key if key in index else key[::-1]
            if key in index:
                assert float(D.self[n, index[key]]) <= d + 1e-6, (n, key)
                checked += 1
        if float(D.minimum[n]) > 0:
            assert mesh_free, n
    assert checked >= 40 * len(index) * 0.9


def test_panda_gradient_matches_finite_differences(panda):
    chain = panda_chain()
    q = chain.random_q(4, 11)
    g = jax.grad(lambda x: jnp.sum(col.distance(chain, panda, x)))(jnp.asarray(q))
    eps = 1e-6
    fd = np.zeros_like(q)
    for k in range(q.shape[1]):
        dq = np.zeros_like(q)
        dq[:, k] = eps
        fd[:, k] = (np.asarray(col.distance(chain, panda, q + dq))
                    - np.asarray(col.distance(chain, panda, q - dq))) / (2 * eps)
    np.testing.assert_allclose(g, fd, atol=1e-6)
    assert np.abs(g).max() > 0.1


def test_row_jacobian_closed_form_matches_autodiff_and_finite_differences(panda):
    """The solver's collision rows: the closed-form Jacobian (the closest spheres' point
    Jacobians, the fingers' prismatic and mimic joints included) equals forward-mode
    autodiff of the row distances and their central differences, with a world of every
    kind of object."""
    chain = panda_chain()
    w = col.World(spheres=([[0.5, 0.0, 0.5]], [0.1]),
                  boxes=([[0.4, 0.3, 0.3]], [[0.1, 0.2, 0.05]], [np.eye(3)]),
                  capsules=([[0.0, 0.5, 0.0]], [[0.0, 0.5, 1.0]], [0.05]),
                  planes=([[0.0, 0.0, 1.0]], [-0.3]))
    q = np.asarray(chain.random_q(3, 17))
    rows = jax.jit(jax.vmap(lambda x: col.row_distances_lane(chain, panda, x, w)))
    closed = jax.jit(jax.vmap(lambda x: col.row_distances_jacobian_lane(chain, panda, x, w)))
    ad = jax.jit(jax.vmap(jax.jacfwd(lambda x: col.row_distances_lane(chain, panda, x, w))))
    d, J = (np.asarray(a) for a in closed(jnp.asarray(q)))
    np.testing.assert_array_equal(d, np.asarray(rows(jnp.asarray(q))))
    fin = np.isfinite(d)
    assert d.shape[1] == len(panda.pairs) + panda.n_links * w.n_objects and fin.any()
    np.testing.assert_allclose(np.where(fin[..., None], J, 0),
                               np.where(fin[..., None], np.asarray(ad(jnp.asarray(q))), 0),
                               atol=1e-12)
    eps = 1e-6
    for k in range(q.shape[1]):
        dq = np.zeros_like(q)
        dq[:, k] = eps
        fd = (np.asarray(rows(jnp.asarray(q + dq))) - np.asarray(rows(jnp.asarray(q - dq))))
        fd = fd / (2 * eps)
        ok = fin & np.isfinite(fd) & (np.abs(fd) < 1e3)   # the closest pair did not switch
        np.testing.assert_allclose(J[..., k][ok], fd[ok], atol=1e-6)
    assert np.abs(J).max() > 0.1 and np.all(J[~fin] == 0)


def test_batch_shapes_jit_vmap_and_no_recompile(panda):
    chain = panda_chain()
    q = chain.random_q((3, 2), 3)
    d = np.asarray(col.distance(chain, panda, q))
    assert d.shape == (3, 2)
    np.testing.assert_allclose(col.distance(chain, panda, q[0, 0]), d[0, 0], atol=1e-12)
    f = jax.jit(jax.vmap(lambda x: col.distance(chain, panda, x)))
    np.testing.assert_allclose(f(q.reshape(6, -1)), d.reshape(-1), atol=1e-12)
    col.distance(chain, panda, q)
    dmod = sys.modules["jaxik.collision.signed_distance"]
    before = dmod._distances_core._cache_size()
    bigger = col.CollisionModel(panda.centres, np.asarray(panda.radii) + 0.01,
                                panda.link_names, panda.frames, panda.sphere_link, panda.pairs)
    d2 = np.asarray(col.distance(chain, bigger, q))
    assert dmod._distances_core._cache_size() == before       # new radii: no recompile
    assert np.all(d2 < d)


def test_save_load_round_trip_and_hand_edit(panda, tmp_path):
    chain = panda_chain()
    path = tmp_path / "panda.json"
    panda.save(path)
    m = col.load(path)
    assert m.link_names == panda.link_names and m.pairs == panda.pairs
    q = chain.random_q(4, 2)
    np.testing.assert_array_equal(col.distance(chain, m, q), col.distance(chain, panda, q))
    assert list(m.fit_report.link) == list(panda.link_names)
    data = json.loads(path.read_text())
    for sph in data["links"][-1]["spheres"]:      # fat spheres on a finger, edited by hand
        sph[3] = 0.5
    path.write_text(json.dumps(data))
    fat = col.load(path)
    assert np.all(fat.spheres("panda_rightfinger")[:, 3] == 0.5)
    assert np.all(np.asarray(col.distance(chain, fat, q)) < 0)
    data["links"][0]["spheres"][0][3] = -1.0
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="panda_link0.*radii"):
        col.load(path)
    path.write_text("{}")
    with pytest.raises(ValueError, match="format"):
        col.load(path)


# ------------------------------------------------------------------ the world
def test_world_distances_and_per_target_worlds(panda, rng):
    chain = panda_chain()
    q = chain.random_q(4, 5)
    X = np.asarray(col.sphere_centres(chain, panda, q))
    r = np.asarray(panda.radii)
    boxes = (rng.normal(size=(2, 3)) * 0.3 + [0.4, 0, 0.4], rng.uniform(0.02, 0.1, (2, 3)),
             _rotations(rng, 2))
    w = col.World(spheres=([[0.5, 0.0, 0.5]], [0.1]), boxes=boxes,
                  capsules=([[0.3, 0.3, 0.0]], [[0.3, 0.3, 1.0]], [0.05]), planes=([[0, 0, 2.0]], [-0.01]))
    assert w.counts() == dict(spheres=1, boxes=2, capsules=1, planes=1) and w.batch_shape == ()
    D = col.distances(chain, panda, q, w)
    assert D.world.shape == (4, panda.n_links, 5)
    # per link, the numpy minimum over its spheres (plane normal normalised by World)
    own = np.asarray(panda.sphere_link)
    plane = X[..., 2] + 0.01 - r
    for li in range(panda.n_links):
        np.testing.assert_allclose(D.world[:, li, 4], plane[:, own == li].min(axis=1), atol=1e-12)
        sph = np.linalg.norm(X[:, own == li] - [0.5, 0, 0.5], axis=-1) - r[own == li] - 0.1
        np.testing.assert_allclose(D.world[:, li, 0], sph.min(axis=1), atol=1e-12)
    np.testing.assert_allclose(D.minimum, np.minimum(D.self.min(axis=1),
                                                     D.world.min(axis=(1, 2))), atol=0)
    # one world per target: a table at a different height for each configuration
    heights = np.array([-0.5, 0.0, 0.3, 1.0])
    per = col.World(planes=(np.tile([[0, 0, 1.0]], (4, 1, 1)), heights[:, None]))
    assert per.batch_shape == (4,)
    Dp = col.distances(chain, panda, q, per)
    for li in range(panda.n_links):
        want = (X[..., 2] - heights[:, None] - r)[:, own == li].min(axis=1)
        np.testing.assert_allclose(Dp.world[:, li, 0], want, atol=1e-12)
    # the sphere centres move with the links: a base sphere stays put
    base = [s for s, l in enumerate(panda.sphere_link) if panda.frames[l] == "base"]
    np.testing.assert_allclose(X[:, base], np.broadcast_to(np.asarray(panda.centres)[base],
                                                           X[:, base].shape), atol=1e-12)
    # gradient with respect to the world's arrays
    g = jax.grad(lambda h: jnp.sum(col.distance(chain, panda, q, col.World(
        planes=(jnp.array([[0, 0, 1.0]]), h)))))(jnp.array([0.3]))
    assert np.all(np.isfinite(g)) and g[0] < 0


def test_world_input_checks():
    eye = np.eye(3)[None]
    with pytest.raises(ValueError, match="spheres radii must be >= 0"):
        col.World(spheres=([[0, 0, 0.0]], [-0.1]))
    with pytest.raises(ValueError, match="spheres centres contains NaN"):
        col.World(spheres=([[0, np.nan, 0.0]], [0.1]))
    with pytest.raises(ValueError, match="boxes rotations must be orthonormal"):
        col.World(boxes=([[0, 0, 0.0]], [[0.1, 0.1, 0.1]], 2 * eye))
    with pytest.raises(ValueError, match="boxes rotations must be orthonormal"):
        col.World(boxes=([[0, 0, 0.0]], [[0.1, 0.1, 0.1]], -eye))
    with pytest.raises(ValueError, match=r"boxes half_extents must have shape \(\.\.\., n, 3\)"):
        col.World(boxes=([[0, 0, 0.0]], [0.1, 0.1], eye))
    with pytest.raises(ValueError, match="capsules: a, b, radii must agree"):
        col.World(capsules=([[0, 0, 0.0]], [[0, 0, 1.0], [0, 0, 2.0]], [0.1]))
    with pytest.raises(ValueError, match="planes normals must be non-zero"):
        col.World(planes=([[0, 0, 0.0]], [0.0]))
    with pytest.raises(ValueError, match="planes must be a tuple"):
        col.World(planes=np.zeros(3))
    with pytest.raises(ValueError, match="one leading batch shape"):
        col.World(spheres=(np.zeros((2, 1, 3)), np.ones((2, 1))), planes=([[0, 0, 1.0]], [0.0]))


def test_entry_checks(panda, tmp_path, monkeypatch):
    chain = panda_chain()
    w = col.World(planes=(np.tile([[0, 0, 1.0]], (3, 1, 1)), np.zeros((3, 1))))
    with pytest.raises(ValueError, match="world: its batch shape"):
        col.distance(chain, panda, chain.random_q(2), w)
    with pytest.raises(ValueError, match="q must have shape"):
        col.distance(chain, panda, np.zeros(3))
    with pytest.raises(ValueError, match="model must be"):
        col.distance(chain, "panda", np.zeros(8))
    arm = jaxik.Chain.from_urdf(PANDA, tip_link="panda_link7")
    with pytest.raises(ValueError, match="not a link of chain"):
        col.distance(arm, panda, np.zeros(7))
    with pytest.raises(ValueError, match="spheres_per_link"):
        col.from_urdf(PANDA, chain, spheres_per_link=0)
    with pytest.raises(ValueError, match="pair_samples"):
        col.from_urdf(PANDA, chain, pair_samples=-1)
    with pytest.raises(ValueError, match="package 'nowhere' not found"):
        col.from_urdf(PRIMS.replace('<sphere radius="0.05"/>',
                                    '<mesh filename="package://nowhere/x.stl"/>'),
                      jaxik.Chain.from_urdf(PRIMS, tip_link="tip"))
    monkeypatch.setitem(sys.modules, "trimesh", None)           # as if not installed
    with pytest.raises(ImportError, match=r"jaxik\[collision\]"):
        col.from_urdf(PANDA, chain, pair_samples=0)
