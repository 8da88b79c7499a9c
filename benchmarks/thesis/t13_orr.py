"""Test 13: optimal redundancy resolution of the PR2 arm (thesis chapter 4, 6.2.1, Table 6.5).

* Table 6.5: from phi0 = -59.78 deg the ORR iterates (phi, theta, g) side by side with the
  published table, with the [MAGIKS] joint limits (``pr2_right_arm_magiks``), the unclamped
  optimal step (4.72), k = 0.9 and the thesis's threshold 1e-4; the permission set against the
  published [-109.1, -12.4] deg; the redundancy Jacobian at -59.77 deg against the published
  vector; the singularity at -60.77 deg (theta2 = 0).
* Free base (6.2.1.2): the printed example is not consistent (see the spec); what is checked
  is the internal consistency of jaxik's free-base ORR from the thesis's start.
* Speed: closed-form IK on 10^5 PR2 targets (quick: 10^3) against ``jaxik.solve_batch`` with
  the default configuration on the same targets, every answer re-checked with FK; ORR against
  GPM (the solver's gradient projection of the mid-range objective) from the same starts.

Rows of the CSV: one per measured quantity (``section``, ``key``, ``jaxik``, ``published``).
"""

from __future__ import annotations


import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

import benchkit
import common
import jaxik
from jaxik.analytic import pr2
from jaxik.analytic.closed_form import ik_single, inv_transform, midrange_weights_from
from jaxik.analytic.free_base import free_base_jacobian
from jaxik.multistart.starts import analytic_starts

TEST = 13
TITLE = "[ORR] analytic PR2 IK, permission set and optimal redundancy resolution"
THESIS_TABLES = "Table 6.5 (fixed-base ORR), 6.2.1.2 (free-base example), 4.2.3 (permission set)"

FULL = dict(n_speed=100_000, n_orr=256)
QUICK = dict(n_speed=1_000, n_orr=32)
D = np.deg2rad
Q_TABLE = D([-28, 126, -45.6, 78, 36, 78, 36])
PUBLISHED = pd.DataFrame(dict(
    iteration=[0, 1, 2, 3], phi_deg=[-59.78, -31.52, -34.27, -33.93],
    theta_deg=["(-59.8, 110.0, -1.3, 81.0, -24.1, 73.0, 87.2)",
               "(-31.2, 122.5, -40.1, 78.6, 28.7, 74.5, 41.6)",
               "(-34.3, 120.1, -35.9, 79.0, 23.1, 72.5, 46.1)",
               "(-33.9, 120.4, -36.4, 79.0, 23.8, 72.7, 45.6)"],
    g=[0.11717, 0.04281, 0.04155, 0.04154]))
J_PUBLISHED = np.array([1.000, 0.027, -1.307, -0.006, 1.599, -0.604, -1.415])
POS_TOL, ROT_TOL = 1e-6, 1e-6


def settings(ctx):
    s = ctx.pick(FULL, QUICK)
    return dict(model="pr2_right_arm_magiks (Table 4.1 DH, MAGIKS limits)",
                orr="steepest descent, optimal step (4.72), k = 0.9, threshold 1e-4",
                speed_targets=f"RND{s['n_speed']} (PR2ARM, gripper poses)",
                orr_vs_gpm_targets=f"RND{s['n_orr']}",
                recheck=f"FK pose error <= {POS_TOL:g} m / {ROT_TOL:g} rad and joints in range")


def _fmt(q):
    return "(" + ", ".join(f"{v:.1f}" for v in np.rad2deg(q)) + ")"


def recheck(ch, q, T, claimed=None):
    """Per target: claimed (default: every target) and the FK of ``q`` within POS_TOL /
    ROT_TOL (position distance, rotation angle) with the joints within the limits (+- 1e-9)
    (:func:`benchkit.recheck`)."""
    return benchkit.recheck(ch, q, T, claimed, POS_TOL, ROT_TOL, range_tol=1e-9)["verified"]


# ---------------------------------------------------------------------- Table 6.5
def _g(ch, q):
    w, mid = (np.asarray(a) for a in pr2.midrange_weights(ch))
    return float(np.sum(w * (np.asarray(q) - mid) ** 2))


def _table(ctx, rows, report):
    mg = jaxik.load_robot("pr2_right_arm_magiks")
    Tw = np.asarray(pr2.fk_wrist(Q_TABLE, chain=mg))
    res, wall, first, _ = common.timed(lambda: pr2.orr(Tw, D(-59.78), chain=mg))
    n = int(res.iterations)
    hist_q = np.asarray(res.history.q[:n + 1])
    lines = ["### Table 6.5: fixed-base ORR from phi0 = -59.78 deg", "",
             f"jaxik: `pr2.orr(T, -59.78 deg, chain=pr2_right_arm_magiks)`: {n} iterations, "
             f"status {int(res.status)} (0 = objective fell by less than 1e-4), "
             f"{wall * 1e3:.2f} ms warm ({first:.2f} s first call incl. compile).", "",
             "| iter | phi jaxik | phi published | theta jaxik (deg) | theta published (deg) "
             "| g jaxik | g published |", "|---|---|---|---|---|---|---|"]
    for i in range(max(n + 1, 4)):
        pj = np.rad2deg(float(res.history.phi[i])) if i <= n else float("nan")
        gj = float(res.history.g[i]) if i <= n else float("nan")
        tj = _fmt(hist_q[i]) if i <= n else "-"
        pub = PUBLISHED.iloc[i] if i < 4 else None
        lines.append(f"| {i} | {pj:.2f} | {pub.phi_deg if pub is not None else '-'} | {tj} | "
                     f"{pub.theta_deg if pub is not None else '-'} | {gj:.5f} | "
                     f"{pub.g if pub is not None else '-'} |")
        if pub is not None:
            rows.append(dict(section="table6.5", key=f"phi_deg[{i}]", jaxik=pj,
                             published=pub.phi_deg))
            rows.append(dict(section="table6.5", key=f"g[{i}]", jaxik=gj, published=pub.g))
    rows.append(dict(section="table6.5", key="iterations", jaxik=n, published=3))
    rows.append(dict(section="table6.5", key="orr_ms_warm", jaxik=wall * 1e3, published=np.nan))
    lines += ["", "Row 1's printed theta0 (-31.2) is a typo: theta0 = phi = -31.5. The target is "
              "the wrist pose of (-28, 126, -45.6, 78, 36, 78, 36) deg (FK; the printed matrix "
              "agrees to 1e-4).", ""]
    # permission set, Jacobian, singularity
    ps = pr2.permission_set(Tw, chain=mg)
    b = np.rad2deg(ps.to_numpy())
    phis = np.linspace(mg.lower[0], mg.upper[0], 17001)
    _, valid = pr2.ik(Tw, phis, chain=mg)
    f = np.rad2deg(phis[np.asarray(valid).any(-1)])
    ps41 = np.rad2deg(pr2.permission_set(Tw, chain=jaxik.load_robot("pr2_right_arm")).to_numpy())
    rows += [dict(section="permission", key="lower_deg", jaxik=b[0, 0], published=-109.1),
             dict(section="permission", key="upper_deg", jaxik=b[-1, 1], published=-12.4),
             dict(section="permission", key="feasible_scan_lower_deg", jaxik=f.min(),
                  published=np.nan),
             dict(section="permission", key="feasible_scan_upper_deg", jaxik=f.max(),
                  published=np.nan)]
    lines += ["### Permission set (4.2.3, Algorithm 1 with the spec's corrections)", "",
              "| | lower (deg) | upper (deg) |", "|---|---|---|",
              "| published | -109.1 | -12.4 |",
              f"| jaxik, MAGIKS limits | {b[0, 0]:.2f} | {b[-1, 1]:.2f} |",
              f"| jaxik, Table 4.1 limits | {ps41[0, 0]:.2f} | {ps41[-1, 1]:.2f} |",
              f"| exactly feasible (scan of 17001 phi, 0.01 deg) | {f.min():.2f} | "
              f"{f.max():.2f} |", "",
              "The permission set is a necessary condition: every phi with an in-range solution "
              "lies inside it; the exactly feasible set is a strict subset.", ""]
    qs, v = pr2.ik(Tw, D(-59.77), chain=mg)
    q59 = np.asarray(qs)[np.asarray(v)][0]
    J = np.asarray(pr2.redundancy_jacobian(Tw, q59, chain=mg))
    h = 1e-6
    fd = []
    for s in (1, -1):
        qq, vv = pr2.ik(Tw, D(-59.77) + s * h, chain=mg)
        fd.append(np.asarray(pr2.nearest_branch(qq, vv, q59, chain=mg)[0]))
    Jfd = (fd[0] - fd[1]) / (2 * h)
    for i in range(7):
        rows.append(dict(section="jacobian@-59.77", key=f"J[{i}]", jaxik=J[i],
                         published=J_PUBLISHED[i]))
    qs6, v6 = pr2.ik(Tw, D(-60.77), chain=mg)
    q60 = np.asarray(qs6)[np.asarray(v6)][0]
    J60 = np.asarray(pr2.redundancy_jacobian(Tw, q60, chain=mg))
    E = lambda q: jax.jacfwd(lambda th: pr2.constraint_residuals(  # noqa: E731
        q[0], th, jnp.asarray(Tw[:3, :3]), jnp.asarray(Tw[:3, 3]), 0.1, 0.4, 0.321))(q[1:])
    c59, c60 = np.linalg.cond(np.asarray(E(q59))), np.linalg.cond(np.asarray(E(q60)))
    qa, va = pr2.ik(Tw, D(-60.77) + np.array([h, -h]), chain=mg)
    qa = np.asarray(qa)[np.arange(2), np.argmax(np.asarray(va), -1)]
    J60fd = (qa[0] - qa[1]) / (2 * h)
    lines += ["### Redundancy Jacobian at phi = -59.77 deg and the singularity at -60.77 deg", "",
              f"theta(-59.77) = {_fmt(q59)} deg, g = "
              f"{_g(mg, q59):.5f} "
              "(published (-59.8, 110.0, -1.3, 81.0, -24.1, 73.0, 87.2), 0.11717).", "",
              "| | J0 | J1 | J2 | J3 | J4 | J5 | J6 |", "|---|---|---|---|---|---|---|---|",
              "| published | " + " | ".join(f"{x:.3f}" for x in J_PUBLISHED) + " |",
              "| jaxik, implicit (4.5) by autodiff | " + " | ".join(f"{x:.4f}" for x in J) + " |",
              "| central differences of the closed form | " + " | ".join(f"{x:.4f}" for x in Jfd)
              + " |", "",
              f"J4 = {J[4]:.4f}: the published 1.599 follows the misprinted e51 of (A.4) "
              "(the test suite's transcription of A.4-A.6 with the printed e51 gives 1.5993; "
              "corrected it equals the autodiff value to 1e-10).", "",
              f"theta(-60.77) = {_fmt(q60)} deg (published (-60.8, 110.0, 0.0, 81.0, -25.6, "
              f"73.6, 88.6)): theta2 = {np.rad2deg(q60[2]):.4f} deg. The condition number of "
              f"E = de/dtheta grows from {c59:.3g} at -59.77 deg to {c60:.3g} at -60.77 deg: "
              "the constraint e2 holds s2^2, so E is singular at theta2 = 0 and (4.5) is "
              "undefined there. The closed form itself is smooth through theta2 = 0 (its "
              f"central differences give J2 = {J60fd[2]:.4f}, the implicit value "
              f"{J60[2]:.4f}); the thesis steps phi by 1 deg there, and so does jaxik's ORR "
              "when J is not finite.", ""]
    report += lines


# ---------------------------------------------------------------------- free base
def _free(ctx, rows, report):
    arm = jaxik.load_robot("pr2_right_arm")
    fbc = jaxik.load_robot("pr2_right_arm_free_base")
    Rd = np.array([[0.3683, 0.9151, 0.1634], [0.9208, -0.3833, 0.0709],
                   [0.1276, 0.1243, -0.9839]])
    u, _, vt = np.linalg.svd(Rd)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = u @ vt, [9.0869, 8.6609, 0.5734]
    q_star = D([-32.5, 122.5, -68.4, 65.8, -145.8, 67.5, -151.4])
    phi0 = pr2.free_base_start(T, q_star, D(-45.0), chain=arm)
    res, wall, first, _ = common.timed(lambda: pr2.orr(T, phi0, chain=arm, mode="free"))
    n = int(res.iterations)
    hq = np.asarray(res.history.q[:n + 1])
    g = np.asarray(res.history.g[:n + 1])
    Tf = np.asarray(jaxik.fk(fbc, hq))
    perr = np.abs(Tf - T).max()
    P = pr2.arm_params(arm)
    Tw = T @ np.linalg.inv(np.asarray(arm.tools[0]))
    J = np.asarray(free_base_jacobian(jnp.asarray(res.phi), jnp.asarray(res.q),
                                      jnp.asarray(Tw[:3, :3]), jnp.asarray(Tw[:3, 3]), P,
                                      pr2.FreeBase()))
    rows += [dict(section="free_base", key="iterations", jaxik=n, published=5),
             dict(section="free_base", key="g_final", jaxik=float(res.g), published=0.01449),
             dict(section="free_base", key="g_start", jaxik=float(g[0]), published=np.nan),
             dict(section="free_base", key="max_pose_error_all_iterates", jaxik=perr,
                  published=np.nan)]
    qf = np.asarray(res.q)
    report += ["### Free base (6.2.1.2)", "",
               "Start (4.2.5 steps 2-7): arm at the printed theta*, base rotation -45 deg, the "
               "base placed so that the gripper is at the printed target (orthonormalised: the "
               "printed R_d is orthonormal to 1e-4), spine height from the arm's wrist height. "
               f"jaxik's free-base ORR (4.74, k = 0.9, threshold 1e-4): {n} iterations, g "
               f"{g[0]:.5f} -> {float(res.g):.5f} (decreasing at every step: "
               f"{bool(np.all(np.diff(g) < 0))}), largest pose error of all iterates (FK of the "
               f"bundled pr2_right_arm_free_base chain) {perr:.1e}, {wall * 1e3:.1f} ms warm.",
               "", f"Final: arm {_fmt(qf[4:])} deg, spine {qf[3]:.3f} m, base "
               f"({qf[0]:.3f}, {qf[1]:.3f}) m, rotation {np.rad2deg(qf[2]):.1f} deg. Published: "
               "arm (-32.5, 122.5, -68.4, 65.8, -145.8, 67.5, -151.4) deg, 0.97 m, (8.43, 8.68) "
               "m, -46.0 deg, g = 0.01449 after five iterations.", "",
               "Why it differs: the printed R_d is not the orientation of the printed final "
               "configuration under any reading of (A.1)/(A.2) (their signs and n/s/a names are "
               "inconsistent), and the weights of the base coordinates are not stated, so "
               "the printed iterates cannot be reproduced; what reproduces is the method: the "
               f"pose is kept exactly, g falls monotonically, the 11 x 5 Jacobian (implicit "
               f"differentiation of A.9; finite: {bool(np.all(np.isfinite(J)))}) agrees with "
               "finite differences of the closed form (test suite, 1e-5).", ""]


# ---------------------------------------------------------------------- speed
@jax.jit
def _closed_form_given_phi(T, phi, P):
    """All branches at the given phi, the in-range one with the smallest mid-range cost."""
    Tw = T @ inv_transform(P.tool)
    q, _, ok = jax.vmap(lambda R, p, f: ik_single(R, p, f, P))(
        Tw[:, :3, :3], Tw[:, :3, 3], phi)
    w, mid = midrange_weights_from(P)
    cost = jnp.where(ok, jnp.sum(w * (q - mid) ** 2, -1), jnp.inf)
    i = jnp.argmin(cost, -1)
    return q[jnp.arange(q.shape[0]), i], jnp.any(ok, -1)


def _speed(ctx, rows, report):
    s = ctx.pick(FULL, QUICK)
    N = s["n_speed"]
    ch = common.chain("PR2ARM")
    q_true, T = benchkit.random_targets(ch, N, common.TARGET_SEED, return_q=True)
    P = pr2.arm_params(ch)
    Tj, phij = jnp.asarray(T), jnp.asarray(q_true[:, 0])
    (qa, found), w1, f1, _ = common.timed(lambda: _closed_form_given_phi(Tj, phij, P))
    ok1 = recheck(ch, qa, T, found)
    def grid():   # pieces of 8192 targets (256 candidates each), padded: one compiled shape
        out = []
        for a in range(0, N, 8192):
            Tp = T[a:a + 8192]
            m = len(Tp)
            if m < 8192:
                Tp = np.concatenate([Tp, np.broadcast_to(Tp[:1], (8192 - m, 4, 4))])
            out.append(np.asarray(analytic_starts(ch, jnp.asarray(Tp), 1, jnp.float64))[:m])
        return np.concatenate(out)
    starts, w2, f2, _ = common.timed(grid)
    q2 = starts[:, 0]
    ok2 = recheck(ch, q2, T)
    res, w3, f3, _ = common.timed(lambda: jaxik.solve_batch(ch, T), max_calls=2)
    ok3 = recheck(ch, res.q, T, res.success)
    table = [("closed form, phi given (8 branches)", w1, f1, ok1),
             ("closed form, grid of 32 phi (analytic seeding)", w2, f2, ok2),
             ("jaxik.solve_batch, default config", w3, f3, ok3)]
    lines = [f"### Speed: {N} PR2 targets (gripper poses of random in-limit configurations)", "",
             "| method | solutions/s (warm) | wall (s) | first call (s) | success re-checked "
             "(%) |", "|---|---|---|---|---|"]
    for name, w, f, ok in table:
        lines.append(f"| {name} | {N / w:,.0f} | {w:.3f} | {f:.2f} | {100 * ok.mean():.2f} |")
        rows += [dict(section="speed", key=f"{name}: solutions_per_s", jaxik=N / w,
                      published=np.nan),
                 dict(section="speed", key=f"{name}: success_pct", jaxik=100 * ok.mean(),
                      published=np.nan)]
    lines += ["", f"Success: FK pose error <= {POS_TOL:g} m and {ROT_TOL:g} rad and every joint "
              "in range, checked for every answer. The grid form misses targets whose feasible "
              "phi set is narrower than the grid spacing (5.3 deg); the default solver "
              "solves those numerically.", ""]
    report += lines


def _orr_vs_gpm(ctx, rows, report):
    s = ctx.pick(FULL, QUICK)
    n = s["n_orr"]
    mg = jaxik.load_robot("pr2_right_arm_magiks")
    q, Tg = benchkit.random_targets(mg, n, common.TARGET_SEED + 13, return_q=True)
    Tw = np.asarray(pr2.fk_wrist(q, chain=mg))
    q0 = np.broadcast_to(mg.lower + 0.3 * (mg.upper - mg.lower), q.shape)
    w, mid = (np.asarray(a) for a in pr2.midrange_weights(mg))
    g = lambda qq: np.sum(w * (qq - mid) ** 2, -1)  # noqa: E731
    # ORR from the start's shoulder pan (the branch nearest the start); where that phi has no
    # in-range solution, from the target configuration's own phi
    res, wo, fo, _ = common.timed(lambda: pr2.orr(Tw, q0[:, 0], chain=mg, q0=q0))
    bad = np.asarray(res.status) == pr2.ORRStatus.INVALID_START
    if bad.any():
        res2 = pr2.orr(Tw, q[:, 0], chain=mg, q0=q0)
        res = jax.tree_util.tree_map(
            lambda a, b: np.where(bad.reshape(bad.shape + (1,) * (np.ndim(a) - 1)), b, a),
            res, res2)
    cfg = "JPI-GPM-ReOrVe(IDTY)-MNI200"
    gres, wg, fg, _ = common.timed(lambda: jaxik.solve_batch(mg, Tg, q0=q0, config=cfg,
                                                            pos_tol=POS_TOL, rot_tol=ROT_TOL))
    ok_o = recheck(mg, res.q, Tg)
    ok_g = recheck(mg, gres.q, Tg, gres.success)
    go, gg = g(np.asarray(res.q)), g(np.asarray(gres.q))
    both = ok_o & ok_g
    rows += [dict(section="orr_vs_gpm", key="g_orr_mean", jaxik=go[ok_o].mean(),
                  published=np.nan),
             dict(section="orr_vs_gpm", key="g_gpm_mean", jaxik=gg[ok_g].mean(),
                  published=np.nan),
             dict(section="orr_vs_gpm", key="orr_success_pct", jaxik=100 * ok_o.mean(),
                  published=np.nan),
             dict(section="orr_vs_gpm", key="gpm_success_pct", jaxik=100 * ok_g.mean(),
                  published=np.nan),
             dict(section="orr_vs_gpm", key="orr_ms_per_target", jaxik=wo / n * 1e3,
                  published=np.nan),
             dict(section="orr_vs_gpm", key="gpm_ms_per_target", jaxik=wg / n * 1e3,
                  published=np.nan)]
    report += [f"### ORR against GPM, same objective (4.67), {n} targets", "",
               "Both start from the thesis's reference configuration q0 = q_l + 0.3 (q_h - q_l) "
               "(MAGIKS limits). GPM (`" + cfg + "`, 1e-6 m / 1e-6 rad) iterates to the pose with "
               "the gradient of the mid-range objective projected into the null space and "
               "stops once the pose is reached with the joints in range. ORR starts at the "
               "closed-form solution at q0's shoulder pan (branch nearest q0; "
               f"{int(bad.sum())} targets have none there and start at their own phi) and "
               "descends (4.72) to a minimum along the self-motion.", "",
               "| | success, re-checked (%) | mean g (successes) | median g | ms/target (warm) "
               "| first call (s) |", "|---|---|---|---|---|---|",
               f"| ORR (fixed base) | {100 * ok_o.mean():.1f} | {go[ok_o].mean():.5f} | "
               f"{np.median(go[ok_o]):.5f} | {wo / n * 1e3:.3f} | {fo:.2f} |",
               f"| GPM | {100 * ok_g.mean():.1f} | {gg[ok_g].mean():.5f} | "
               f"{np.median(gg[ok_g]):.5f} | {wg / n * 1e3:.3f} | {fg:.2f} |",
               "", f"On the {int(both.sum())} targets both solve, ORR's objective is lower on "
               f"{100 * np.mean(go[both] < gg[both] - 1e-9):.1f} % (mean {go[both].mean():.5f} "
               f"against {gg[both].mean():.5f}).", ""]


def run(ctx) -> pd.DataFrame:
    rows, report = [], [f"## Test 13: {TITLE}", ""]
    for part in (_table, _free, _speed, _orr_vs_gpm):
        ctx.log(f"test 13: {part.__name__.strip('_')}")
        part(ctx, rows, report)
    common.write_report(ctx, "test13_report.md", report)
    df = pd.DataFrame(rows)
    df.insert(0, "test", TEST)
    return df


def figures(ctx, df):
    return []
