"""Benchmark: whole-body IK from one URDF (issue 23): Baxter's two wrists, the Unitree G1 with
a floating pelvis (both feet, both hands and the centre of mass over the ground), and a batched
motion-retargeting run of the G1.

    python benchmarks/bench_whole_body.py [--seed 20261218] [--baxter 512] [--g1 256]
        [--sequences 16] [--frames 60] [--repeat 3] [--out DIR]

1. **Baxter, both wrists** (``Chain.from_urdf(baxter, "torso", ("left_wrist",
   "right_wrist"))``, 14 joints): ``--baxter`` targets, the two wrists' poses of uniform random
   in-limit configurations; ``jaxik.solve_batch(chain, T)`` with the defaults (targets
   ``(N, 2, 4, 4)``).
2. **G1** (29 joints and a floating pelvis: 35 coordinates): ``--g1`` targets, both ankles'
   and both hands' poses and the centre of mass's x, y (``com=[x, y, nan]``) of random
   configurations (the base within +-1 m and any orientation, joints within their limits);
   ``jaxik.solve_batch(chain, T, com=c)`` with the defaults.
3. **Retargeting** (G1): ``--sequences`` motions of ``--frames`` frames, the feet fixed at the
   standing pose, the centre of mass's x, y held over them and the hands tracing circles of
   5-15 cm around their standing positions (random phase, radius, plane); frame ``t`` of all
   motions is one ``jaxik.solve`` call warm-started at frame ``t - 1``'s answers (``q0=``).

Every claimed success is re-checked here by **Pinocchio** (an independent FK: the frames'
placements and ``centerOfMass`` of the same URDF, the free-flyer model for the G1): every tip's
position within 1e-6 m and rotation angle within 1e-6 rad, the constrained centre-of-mass
components within 1e-6 m, and every limited joint within its limits. Solves per second are the
best of ``--repeat`` warm passes (a first call compiles; its time is printed apart). Results:
a table on stdout and ``bench_whole_body.json`` in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

import benchkit

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

TOL = 1e-6
BAXTER_TIPS = ("left_wrist", "right_wrist")
G1_TIPS = ("left_ankle_roll_link", "right_ankle_roll_link", "left_rubber_hand",
           "right_rubber_hand")


# ---------------------------------------------------------------------- Pinocchio re-check
def _rot(axis, a):
    c, s = np.cos(a), np.sin(a)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def pin_configuration(pin, model, chain, q):
    """Pinocchio's configuration for jaxik's ``q``: every moving joint by name (a mimic
    follower at ``multiplier * leader + offset``); a floating base's six coordinates as the
    free flyer's translation and quaternion of ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    out = pin.neutral(model)
    mult, off = np.asarray(chain.mimic_multiplier), np.asarray(chain.mimic_offset)
    start = 0
    if chain.floating_base:
        out[:3] = q[:3]
        R = _rot("z", q[3]) @ _rot("y", q[4]) @ _rot("x", q[5])
        out[3:7] = pin.Quaternion(R).coeffs()
        start = 6
    for i, (nm, kind) in enumerate(zip(chain.joint_names, chain.kinds)):
        if kind == "fixed" or i < start:
            continue
        v = mult[i] * q[chain.q_index[i]] + off[i]
        jid = model.getJointId(nm)
        i0 = model.joints[jid].idx_q
        if model.nqs[jid] == 2:   # continuous joint: (cos, sin)
            out[i0:i0 + 2] = np.cos(v), np.sin(v)
        else:
            out[i0] = v
    return out


def pin_recheck(pin, model, chain, q, T, com=None, base_link=None):
    """Per target: whether Pinocchio confirms the answer ``q`` (module docstring), and the
    largest tip position error, rotation angle and centre-of-mass error."""
    data = model.createData()
    lo, hi = np.asarray(chain.lower), np.asarray(chain.upper)
    lim = np.asarray(chain.limited, bool)
    fids = [model.getFrameId(t, pin.BODY) for t in chain.ee_names]
    ok = np.zeros(len(q), bool)
    worst = np.zeros((len(q), 3))
    for n, x in enumerate(np.asarray(q, np.float64)):
        qp = pin_configuration(pin, model, chain, x)
        pin.framesForwardKinematics(model, data, qp)
        Tb = np.eye(4) if base_link is None else \
            data.oMf[model.getFrameId(base_link, pin.BODY)].homogeneous
        Tbi = np.linalg.inv(Tb)
        pe, re = 0.0, 0.0
        for k, f in enumerate(fids):
            A = Tbi @ data.oMf[f].homogeneous
            pe = max(pe, float(np.linalg.norm(A[:3, 3] - T[n, k, :3, 3])))
            M = A[:3, :3] @ T[n, k, :3, :3].T
            re = max(re, float(np.arccos(np.clip((np.trace(M) - 1) / 2, -1, 1))))
        ce = 0.0
        if com is not None:
            c = pin.centerOfMass(model, data, qp)
            free = ~np.isfinite(com[n])
            ce = float(np.linalg.norm(np.where(free, 0.0, c - np.where(free, 0.0, com[n]))))
        inr = bool(np.all(((x >= lo) & (x <= hi)) | ~lim))
        worst[n] = pe, re, ce
        ok[n] = pe <= TOL and re <= TOL and ce <= TOL and inr
    return ok, worst


# ---------------------------------------------------------------------- cases
def solve_case(name, chain, T, com, repeat, pin, model, base_link=None):
    import jaxik

    kw = {} if com is None else dict(com=com)
    res, first, best = benchkit.first_and_best(lambda: jaxik.solve_batch(chain, T, **kw),
                                               repeat)
    claimed = np.asarray(res.success)
    ok, worst = pin_recheck(pin, model, chain, np.asarray(res.q), T, com, base_link)
    n = len(T)
    row = dict(case=name, dof=chain.dof, tips=chain.n_ee, targets=n,
               success=100.0 * float(np.mean(claimed & ok)), claimed=int(claimed.sum()),
               false_claims=int(np.sum(claimed & ~ok)), first_s=first, best_s=best,
               solves_per_s=n / best,
               mean_trials=float(np.mean(np.asarray(res.n_trials))),
               worst_pos=float(worst[claimed, 0].max()) if claimed.any() else 0.0,
               worst_com=float(worst[claimed, 2].max()) if claimed.any() else 0.0)
    return row


def retargeting(chain, S, F, seed, repeat, pin, model):
    """The retargeting run (module docstring, point 3)."""
    import jax
    import jaxik

    rng = np.random.default_rng(seed)
    q_stand = np.zeros(chain.dof)
    T0 = np.asarray(jaxik.ee_poses(chain, q_stand))          # (4, 4, 4) feet, hands
    c0 = np.asarray(jaxik.center_of_mass(chain, q_stand))
    t = np.linspace(0.0, 2 * np.pi, F, endpoint=False)
    phase = rng.uniform(0, 2 * np.pi, (S, 2))
    radius = rng.uniform(0.05, 0.15, (S, 2))
    plane = rng.normal(size=(S, 2, 2, 3))
    plane /= np.linalg.norm(plane, axis=-1, keepdims=True)
    T = np.broadcast_to(T0, (F, S) + T0.shape).copy()
    for h in range(2):                                      # tips 2, 3: the hands
        u, v = plane[:, h, 0], plane[:, h, 1] - np.sum(plane[:, h, 0] * plane[:, h, 1], -1,
                                                        keepdims=True) * plane[:, h, 0]
        v /= np.linalg.norm(v, axis=-1, keepdims=True)
        ang = t[:, None] + phase[None, :, h]                # (F, S)
        off = radius[None, :, h, None] * (np.cos(ang)[..., None] * u[None] +
                                          np.sin(ang)[..., None] * v[None])
        T[:, :, 2 + h, :3, 3] += off - radius[None, :, h, None] * u[None]  # starts at rest
    com = np.broadcast_to(np.array([c0[0], c0[1], np.nan]), (F, S, 3))

    def run():
        q = np.broadcast_to(q_stand, (S, chain.dof))
        qs, succ = [], []
        for f in range(F):
            r = jaxik.solve(chain, T[f], q0=q, com=com[f])
            q = np.asarray(r.q)
            qs.append(q)
            succ.append(np.asarray(r.success))
        return np.stack(qs), np.stack(succ)

    jax.block_until_ready(jaxik.solve(chain, T[0], q0=np.broadcast_to(q_stand, (S, chain.dof)),
                                      com=com[0]).q)       # compile
    best, out = np.inf, None
    for _ in range(max(int(repeat), 1)):
        t0 = time.perf_counter()
        out = run()
        best = min(best, time.perf_counter() - t0)
    qs, succ = out
    ok, worst = pin_recheck(pin, model, chain, qs.reshape(F * S, -1),
                            T.reshape((F * S,) + T.shape[2:]), com.reshape(F * S, 3))
    ok = ok.reshape(F, S)
    step = np.abs(np.diff(qs, axis=0)).max() if F > 1 else 0.0
    return dict(case=f"G1 retargeting ({S} motions x {F} frames)", dof=chain.dof, tips=4,
                targets=F * S, success=100.0 * float(np.mean(succ & ok)),
                claimed=int(succ.sum()), false_claims=int(np.sum(succ & ~ok)), first_s=np.nan,
                best_s=best, solves_per_s=F * S / best, frames_per_s=F / best,
                max_joint_step=float(step), mean_trials=np.nan,
                worst_pos=float(worst[succ.reshape(-1), 0].max()) if succ.any() else 0.0,
                worst_com=float(worst[succ.reshape(-1), 2].max()) if succ.any() else 0.0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=20261218)
    ap.add_argument("--baxter", type=int, default=512)
    ap.add_argument("--g1", type=int, default=256)
    ap.add_argument("--sequences", type=int, default=16)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(ROOT, "benchmarks", "out"))
    a = ap.parse_args(argv)

    import jax
    jax.config.update("jax_enable_x64", True)
    import jaxik
    import pinocchio as pin
    from jaxik.robots import example_robot_urdf

    print(benchkit.machine_line(benchkit.machine_info("jax", "jaxik", "pin")))
    print(f"seed {a.seed}; load average before: {benchkit.load_average()}")
    rows = []
    bpath = example_robot_urdf("baxter")
    baxter = jaxik.Chain.from_urdf(bpath, base_link="torso", tip_link=BAXTER_TIPS)
    q = baxter.random_q((a.baxter,), seed=a.seed)
    T = np.asarray(jaxik.ee_poses(baxter, q))
    rows.append(solve_case("Baxter both wrists", baxter, T, None, a.repeat, pin,
                           pin.buildModelFromUrdf(bpath), base_link="torso"))
    print(benchkit.format_table(COLUMNS, rows[-1:]), flush=True)

    gpath = example_robot_urdf("g1")
    g1 = jaxik.Chain.from_urdf(gpath, base_link="pelvis", tip_link=G1_TIPS,
                               floating_base=True)
    gmodel = pin.buildModelFromUrdf(gpath, pin.JointModelFreeFlyer())
    q = g1.random_q((a.g1,), seed=a.seed + 1)
    T = np.asarray(jaxik.ee_poses(g1, q))
    com = np.array(jaxik.center_of_mass(g1, q))
    com[:, 2] = np.nan
    rows.append(solve_case("G1 feet + hands + CoM xy (floating)", g1, T, com, a.repeat, pin,
                           gmodel))
    print(benchkit.format_table(COLUMNS, rows[-1:]), flush=True)
    if a.sequences and a.frames:
        rows.append(retargeting(g1, a.sequences, a.frames, a.seed + 2, a.repeat, pin, gmodel))
        print(benchkit.format_table(COLUMNS, rows[-1:]), flush=True)
    print(f"load average after: {benchkit.load_average()}")
    print()
    print(benchkit.format_table(COLUMNS, rows))
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "bench_whole_body.json"), "w") as f:
        json.dump(dict(seed=a.seed, rows=rows), f, indent=1, default=float)
    return rows


COLUMNS = [("case", "s"), ("dof", "d"), ("targets", "d"), ("success", ".2f"),
           ("false_claims", "d"), ("first_s", ".1f"), ("best_s", ".3f"),
           ("solves_per_s", ",.0f"), ("mean_trials", ".2f"), ("worst_pos", ".1e"),
           ("worst_com", ".1e")]


if __name__ == "__main__":
    main()
