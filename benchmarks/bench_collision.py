"""Benchmark: collision-aware IK (``jaxik.solve_batch(chain, T, collision=model, world=world)``)
against solve-then-check-and-retry, every claim re-checked on the robot's real meshes.

    python benchmarks/bench_collision.py --seed S [--sizes 100,1000,10000] [--scenes ...]

Scenes (the world in the robot's base frame, metres):

* ``panda``: the Panda of example-robot-data (7 arm joints, tip ``panda_hand``; the fingers,
  fitted on the chain that moves them, held at 2 cm opening with
  :func:`jaxik.collision.held_at`) over a table (its top 2 cm under the base's spheres),
  a pillar (a capsule) and a shelf (a thin box);
* ``ur5``: example-robot-data's UR5 (tip ``tool0``) in a cell: a floor just under the base's
  spheres, two walls and a ceiling;
* ``self``: the Panda with no world (self-collision alone).

Targets: forward kinematics of uniform random in-limit configurations drawn with ``--seed``
that the sphere model calls collision-free (so every target is reachable collision-free).
Mesh reference: Pinocchio's geometry model of the same URDF (coal, the URDF's collision
meshes, every pair the SRDF does not disable, plus the world's objects as coal shapes).

Columns per scene and size: ``ok %`` the collision-aware solve's successes (pose at 1e-6 m /
1e-6 rad re-checked from FK by ``benchkit.recheck``), ``false`` its claims that collide on the
meshes (must be 0), ``solves/s`` its warm rate (best of ``--repeat`` passes; ``ratio`` this
over the plain rate); ``plain /s`` jaxik's plain ``solve_batch`` alone (best of as many)
and ``plain coll %`` the share of its answers that collide on the meshes; ``retry ok %`` and
``retry /s`` solve-then-check-and-retry: the plain solve, every answer checked on the meshes,
the rejected ones solved again with the next seed (up to ``--retries`` rounds), the mesh
checks' time included; with ``--peer`` the same with roboticstoolbox's ``ik_LM`` (its first
answers' collision rate, retry ok %, retry solves/s; run it with the interpreter that has
roboticstoolbox, see ``bench_peers.py``). The sphere model's false-positive rate (configurations free on the
meshes that the spheres flag) is measured on ``--fp-samples`` random configurations.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import benchkit  # noqa: E402

CUROBO = ("cuRobo (published, GPU): batch 100 Franka problems, 100 % solved collision-free "
          "in 2.73 ms (~36,600 solves/s)")


def _panda(spheres, seed):
    import jaxik
    import jaxik.collision as col
    from jaxik.robots import example_robot_urdf
    urdf = example_robot_urdf("panda")
    srdf = urdf.replace("urdf/panda.urdf", "srdf/panda.srdf")
    full = jaxik.Chain.from_urdf(urdf, tip_link=("panda_leftfinger", "panda_rightfinger"))
    chain = jaxik.Chain.from_urdf(urdf, tip_link="panda_hand")
    m = col.from_urdf(urdf, full, srdf=srdf, spheres_per_link=spheres, seed=seed)
    extra = {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02}
    model = col.held_at(m, full, np.r_[np.zeros(7), 0.02], chain)
    return urdf, srdf, chain, model, extra


def _base_bottom(model):
    sph = model.spheres(model.link_names[0])
    return float(np.min(sph[:, 2] - sph[:, 3]))


def scene(name, spheres, seed):
    """``(urdf, srdf, chain, model, world, extra pinocchio joints)``."""
    import jaxik
    import jaxik.collision as col
    from jaxik.robots import example_robot_urdf
    if name in ("panda", "self"):
        urdf, srdf, chain, model, extra = _panda(spheres, seed)
        if name == "self":
            return urdf, srdf, chain, model, None, extra
        top = _base_bottom(model) - 0.02
        world = col.World(
            boxes=([[0.45, 0.0, top - 0.02], [0.45, -0.45, 0.45]],
                   [[0.45, 0.7, 0.02], [0.15, 0.1, 0.01]], [np.eye(3), np.eye(3)]),
            capsules=([[0.45, 0.45, top]], [[0.45, 0.45, top + 0.9]], [0.05]))
        return urdf, srdf, chain, model, world, extra
    urdf = example_robot_urdf("ur5")
    srdf = urdf.replace("urdf/ur5_robot.urdf", "srdf/ur5.srdf")
    chain = jaxik.Chain.from_urdf(urdf, tip_link="tool0")
    model = col.from_urdf(urdf, chain, srdf=srdf, spheres_per_link=spheres, seed=seed)
    floor = _base_bottom(model) - 0.02
    world = col.World(
        boxes=([[0.0, 0.95, 0.5], [0.95, 0.0, 0.5]], [[1.0, 0.02, 0.6], [0.02, 1.0, 0.6]],
               [np.eye(3), np.eye(3)]),
        planes=([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]], [floor, -1.1]))
    return urdf, srdf, chain, model, world, {}


class MeshCheck:
    """Collision of configurations on the URDF's meshes and the world (Pinocchio / coal)."""

    def __init__(self, urdf, srdf, chain, world, extra):
        import coal
        import pinocchio as pin
        self.pin = pin
        self.model = pin.buildModelFromUrdf(urdf)
        geom = pin.buildGeomFromUrdf(self.model, urdf, pin.GeometryType.COLLISION,
                                     package_dirs=[urdf.split("example-robot-data")[0]])
        geom.addAllCollisionPairs()
        pin.removeCollisionPairs(self.model, geom, srdf)
        robot = list(range(len(geom.geometryObjects)))
        obst = []
        if world is not None:
            def add(name, shape, R, p):
                o = pin.GeometryObject(name, 0, pin.SE3(np.asarray(R, float),
                                                        np.asarray(p, float)), shape)
                obst.append(geom.addGeometryObject(o))
            if world.boxes is not None:
                for k, (c, h, R) in enumerate(zip(*[np.asarray(a) for a in world.boxes])):
                    add(f"box{k}", coal.Box(*(2 * h)), R, c)
            if world.capsules is not None:
                for k, (a, b, r) in enumerate(zip(*[np.asarray(x) for x in world.capsules])):
                    axis = b - a
                    L = np.linalg.norm(axis)
                    z = axis / L
                    x = np.cross(z, [1.0, 0, 0]) if abs(z[0]) < 0.9 else np.cross(z, [0, 1.0, 0])
                    x /= np.linalg.norm(x)
                    add(f"capsule{k}", coal.Capsule(float(r), float(L)),
                        np.c_[x, np.cross(z, x), z], (a + b) / 2)
            if world.planes is not None:
                for k, (n, d) in enumerate(zip(*[np.asarray(x) for x in world.planes])):
                    add(f"plane{k}", coal.Halfspace(n, float(d)), np.eye(3), np.zeros(3))
            for i in robot:
                for j in obst:
                    geom.addCollisionPair(pin.CollisionPair(i, j))
        self.geom, self.data, self.gd = geom, self.model.createData(), pin.GeometryData(geom)
        self.names = chain.joint_names
        self.kinds, self.qi = chain.kinds, chain.q_index
        self.extra = extra

    def _q(self, q):
        pin = self.pin
        out = pin.neutral(self.model)
        vals = dict(self.extra)
        for nm, k, i in zip(self.names, self.kinds, self.qi):
            if k != "fixed" and i >= 0:
                vals[nm] = q[i]
        for nm, v in vals.items():
            jid = self.model.getJointId(nm)
            i0 = self.model.joints[jid].idx_q
            if self.model.nqs[jid] == 2:
                out[i0:i0 + 2] = np.cos(v), np.sin(v)
            else:
                out[i0] = v
        return out

    def collides(self, Q) -> np.ndarray:
        pin = self.pin
        out = np.zeros(len(Q), bool)
        for n, q in enumerate(np.asarray(Q, np.float64)):
            out[n] = pin.computeCollisions(self.model, self.data, self.geom, self.gd,
                                           self._q(q), True)
        return out


def peer_retry(peer, chain, T, mesh, retries):
    """Solve-then-check-and-retry with roboticstoolbox's ``ETS.ik_LM`` (C++; one call per
    target in this process, the settings of ``bench_peers.py``): every answer re-checked by
    jaxik's FK at 1e-6 m / 1e-6 rad and in range, then on the meshes; the rejected targets
    solved again (new random restarts) up to ``retries`` rounds. Returns (the share of its
    verified first answers that collide on the meshes, %; retry ok %; retry solves/s, the
    mesh checks' time included)."""
    bench_peers, ets, joints = peer
    kw = dict(ilimit=30, slimit=100, tol=bench_peers.DEFAULT_TOL, joint_limits=True,
              method="chan", k=1.0)

    def solve(TT):
        qp, ok, _, _ = bench_peers.solve_each(ets.ik_LM, TT, **kw)
        q = np.zeros((len(TT), chain.dof))
        q[:, joints] = qp[:, :len(joints)]
        good = benchkit.recheck(chain, q, TT, ok, **bench_peers.STRICT_CHECK)["verified"]
        return q, good
    t = time.perf_counter()
    q, ok = solve(T)
    bad = mesh.collides(q)
    coll = float(np.mean(bad[ok])) if ok.any() else 0.0
    ok &= ~bad
    for _ in range(retries):
        todo = np.flatnonzero(~ok)
        if not len(todo):
            break
        qq, good = solve(T[todo])
        ok[todo[good & ~mesh.collides(qq)]] = True
    return 100 * coll, 100 * ok.mean(), len(T) / (time.perf_counter() - t)


def run_scene(name, args):
    import jax
    import jaxik
    import jaxik.collision as col
    t0 = time.perf_counter()
    urdf, srdf, chain, model, world, extra = scene(name, args.spheres, args.fit_seed)
    fit_s = time.perf_counter() - t0
    mesh = MeshCheck(urdf, srdf, chain, world, extra)
    rng_seed = args.seed + {"panda": 0, "ur5": 1, "self": 2}[name]
    # the sphere model's false positives on random configurations
    qf = chain.random_q(args.fp_samples, rng_seed + 500)
    d = np.asarray(col.distance(chain, model, qf, world))
    hit = mesh.collides(qf)
    fp = float(np.mean(d[~hit] < 0)) if np.any(~hit) else float("nan")
    rep = model.fit_report
    over = float(rep.max_overshoot.max()) if len(rep) else float("nan")
    print(f"\n## {name}: {model!r}, world {world!r}; fit {fit_s:.0f} s, largest overshoot "
          f"{over * 1000:.0f} mm; sphere false positives {100 * fp:.1f} % of "
          f"{int(np.sum(~hit))} mesh-free configurations "
          f"(mesh-colliding {100 * np.mean(hit):.0f} % of {args.fp_samples})")
    need = max(args.sizes)
    pool, k = [], 0
    while sum(len(p) for p in pool) < need:
        q = chain.random_q(4 * need, rng_seed + 1000 * k)
        pool.append(q[np.asarray(col.distance(chain, model, q, world)) > args.margin])
        k += 1
    Q = np.concatenate(pool)[:need]
    T_all = np.asarray(jaxik.fk(chain, Q))
    kw = dict(collision=model, world=world, margin=args.margin)
    cols = [("n", "d"), ("ok %", ".2f"), ("false", "d"), ("solves/s", ",.0f"),
            ("compile s", ".1f"), ("plain /s", ",.0f"), ("plain coll %", ".1f"),
            ("retry ok %", ".2f"), ("retry /s", ",.0f"), ("ratio", ".2f")]
    peer = None
    if args.peer:
        import bench_peers
        rtb = bench_peers.ensure_peer(install=False)
        if rtb is None:
            raise SystemExit("--peer needs roboticstoolbox-python (see benchmarks/bench_peers.py)")
        ets, robot, joints = bench_peers.build_peer(rtb, chain)
        bench_peers.check_peer_fk(chain, ets, robot, joints)
        peer = (bench_peers, ets, joints)
        cols += [("ik_LM coll %", ".1f"), ("ik_LM retry ok %", ".2f"), ("ik_LM retry /s", ",.0f")]
    rows = []
    for n in args.sizes:
        T = T_all[:n]
        warm = T_all[-n:][::-1].copy()       # another set of the same size: compile + warm
        t = time.perf_counter()
        jax.block_until_ready(jaxik.solve_batch(chain, warm, **kw).q)
        comp = time.perf_counter() - t
        dt = float("inf")
        for _ in range(args.repeat):        # best of the passes (a shared, noisy machine)
            t = time.perf_counter()
            r = jaxik.solve_batch(chain, T, **kw)
            jax.block_until_ready(r.q)
            dt = min(dt, time.perf_counter() - t)
        claim = np.asarray(r.success)
        pose = benchkit.recheck(chain, r.q, T, claim)
        qc = np.asarray(r.q)
        sph = np.asarray(col.distance(chain, model, qc, world))
        good = pose["verified"] & (sph >= args.margin) if "verified" in pose else claim
        false = int(np.sum(claim & (mesh.collides(qc) | ~good)))
        # plain solve, then check on the meshes and retry
        jax.block_until_ready(jaxik.solve_batch(chain, warm).q)
        dp = float("inf")
        for _ in range(args.repeat):
            t = time.perf_counter()
            p = jaxik.solve_batch(chain, T)
            jax.block_until_ready(p.q)
            dp = min(dp, time.perf_counter() - t)
        t = time.perf_counter()
        ok = np.asarray(p.success).copy()
        bad = mesh.collides(np.asarray(p.q))
        coll = float(np.mean(bad[ok])) if ok.any() else 0.0
        ok &= ~bad
        for k in range(args.retries):
            todo = np.flatnonzero(~ok)
            if not len(todo):
                break
            rr = jaxik.solve_batch(chain, T[todo], seed=k + 1)
            qq = np.asarray(rr.q)
            good2 = np.asarray(rr.success) & ~mesh.collides(qq)
            ok[todo[good2]] = True
        dr = dp + time.perf_counter() - t
        row = (n, 100 * claim.mean(), false, n / dt, comp, n / dp, 100 * coll,
               100 * ok.mean(), n / dr, (n / dt) / (n / dp))
        if peer is not None:
            row += peer_retry(peer, chain, T, mesh, args.retries)
        rows.append(row)
        print(benchkit.format_table(cols, rows[-1:]).splitlines()[-1] if rows[1:] else
              benchkit.format_table(cols, rows), flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=24)
    ap.add_argument("--fit-seed", type=int, default=0)
    ap.add_argument("--sizes", default="100,1000,10000")
    ap.add_argument("--scenes", default="panda,ur5,self")
    ap.add_argument("--spheres", type=int, default=8)
    ap.add_argument("--margin", type=float, default=0.0)
    ap.add_argument("--retries", type=int, default=4)
    ap.add_argument("--fp-samples", type=int, default=2000)
    ap.add_argument("--peer", action="store_true",
                    help="add solve-then-check-and-retry with roboticstoolbox's ik_LM")
    ap.add_argument("--repeat", type=int, default=3,
                    help="timed passes of each solve (the best is reported)")
    args = ap.parse_args(argv)
    args.sizes = [int(s) for s in args.sizes.split(",")]
    import jax
    jax.config.update("jax_enable_x64", True)
    print(benchkit.machine_line(benchkit.machine_info("jax", "coal", "pin")))
    print(f"seed {args.seed}, margin {args.margin} m, {args.spheres} spheres per link, "
          f"tolerance 1e-6 m / 1e-6 rad")
    for s in args.scenes.split(","):
        run_scene(s, args)
    print("\n" + CUROBO)


if __name__ == "__main__":
    main()
