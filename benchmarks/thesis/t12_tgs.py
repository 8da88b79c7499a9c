"""Test 12 [TGS-OFF-ALG]: trajectory generation, PR2 left arm 'praying' -> 'writing' pose
(thesis 6.4.1-6.4.3, Figs. 6.20-6.24).

First-order law with a constant target (eq. 3.55), k = 1/dt, dt = 10 ms, joint speed limit
1 rad/s and acceleration limit 100 rad/s^2 (6.4, verbatim). Every step is scaled into the
joint limits and the speed limit; the samples are joined by a clamped cubic spline whose speed
and acceleration are checked exactly at and between the samples (the time axis is stretched
when they exceed the limits). The goal is reached when the pose is within 0.1 mm / 1 mrad.
6.4.1 JPI and 6.4.2 DLS(ADF) with DiCaCo + AxInPr(ijk); 6.4.3 eight pose metrics with JPI
(the thesis does not list its eight: we take the orientation metrics of Test 5 whose zero set
is the full target orientation).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pandas as pd

import benchkit
import common
import jaxik
from jaxik import control
from jaxik.robots import posture

TEST = 12
TITLE = "[TGS-OFF-ALG] trajectory generation: PR2 left arm praying -> writing"
THESIS_TABLES = "section 6.4, Figs. 6.20-6.24 (durations shown in figures only)"

DT, QDOT_MAX, QDDOT_MAX, N_SAMPLES = 0.01, 1.0, 100.0, 601
ALGS = ("JPI", "DLS(ADF)")
METRICS = ("AxInPr(ijk)", "AxInPr(ik)", "DiNoQu", "ReUnQu", "DiOrVe(IDTY)", "ReOrVe(IDTY)",
           "ReOrVe(EXP)", "ReRoMa")
QUICK_METRICS = ("AxInPr(ijk)", "DiNoQu", "ReOrVe(IDTY)")
WRIST_ROLL_BOUND = 2.467   # s: max |q_writing - q_praying| / qdot_max
_TRAJ: dict = {}


def settings(ctx):
    return dict(robot="pr2_left_arm", start="praying", goal="FK of the writing posture",
                dt=f"{DT} s", qdot_max=f"{QDOT_MAX} rad/s", qddot_max=f"{QDDOT_MAX} rad/s^2",
                law="first order (3.55), k=1/dt", arrival="0.1 mm / 1 mrad",
                spline="clamped cubic, checked at and between samples, time stretched if needed",
                algorithms=", ".join(ALGS),
                metrics="DiCaCo + " + ", ".join(QUICK_METRICS if ctx.quick else METRICS))


def _one(ctx, arm, T_goal, q0, alg, metric):
    cfg = control.GENERATE_CONFIG.replace(inverse=alg, metric=f"DiCaCo+{metric}")
    call = lambda: control.generate(arm, T_goal, q0, dt=DT, qdot_max=QDOT_MAX,  # noqa: E731
                                    qddot_max=QDDOT_MAX, config=cfg, n_samples=N_SAMPLES)
    g, first, wall = benchkit.first_and_best(call)
    k = int(g.steps)
    q = np.asarray(g.q)
    q_write = posture(arm, "writing")
    t = np.asarray(g.t)
    mid = np.sort(np.concatenate([t, 0.5 * (t[1:] + t[:-1])]))
    _, qd, qdd = (np.asarray(x) for x in g.sample(mid))
    return g, dict(
        test=TEST, key=f"{alg}-{metric}", robot="PR2L", setting=f"{alg}, DiCaCo+{metric}",
        reached=bool(g.success), steps=k, duration_s=float(g.duration),
        time_stretch=float(g.dt) / DT, final_pos_err_m=float(g.pos_err[k]),
        final_rot_err_deg=math.degrees(float(g.rot_err[k])),
        max_speed=float(np.abs(qd).max()), max_acc=float(np.abs(qdd).max()),
        displacement_bound_s=float(np.abs(q[k] - q[0]).max() / QDOT_MAX),
        ends_at_printed_writing=bool(np.abs(q[k] - q_write).max() < 1e-3),
        end_q_deg=" ".join(f"{v:.1f}" for v in np.degrees(q[k])),
        locked=int(np.asarray(g.locked).sum()), wall_s=wall, first_call_s=first)


def run(ctx) -> pd.DataFrame:
    arm = jaxik.load_robot("pr2_left_arm")
    q0 = posture(arm, "praying")
    T_goal = np.asarray(jaxik.fk(arm, posture(arm, "writing")))
    rows = []
    for alg in ALGS:
        g, r = _one(ctx, arm, T_goal, q0, alg, "AxInPr(ijk)")
        _TRAJ[alg] = g
        rows.append(r)
        ctx.log(f"test 12: {alg}: {r['steps']} steps, {r['duration_s']:.3f} s")
    for metric in (QUICK_METRICS if ctx.quick else METRICS):
        if metric == "AxInPr(ijk)":
            continue
        g, r = _one(ctx, arm, T_goal, q0, "JPI", metric)
        _TRAJ[f"JPI-{metric}"] = g
        rows.append(r)
        ctx.log(f"test 12: JPI DiCaCo+{metric}: {r['steps']} steps, {r['duration_s']:.3f} s, "
                f"reached {r['reached']}")
    df = pd.DataFrame(rows)
    _report(ctx, df)
    return df


#: the report's table: (header, format spec, column)
REPORT = [("run", "", "setting"), ("reached", "", "reached"), ("steps", "", "steps"),
          ("duration (s)", ".3f", "duration_s"), ("time stretch", ".3f", "time_stretch"),
          ("final pos err (m)", ".1e", "final_pos_err_m"),
          ("final rot err (deg)", ".2e", "final_rot_err_deg"),
          ("max speed (rad/s)", ".3f", "max_speed"), ("max acc (rad/s^2)", ".1f", "max_acc"),
          ("displacement bound (s)", ".3f", "displacement_bound_s"),
          ("ends at printed writing q", "", "ends_at_printed_writing"),
          ("end q (deg)", "", "end_q_deg")]


def _report(ctx, df):
    lines = ["## Test 12: trajectory generation (praying -> writing, thesis 6.4)", "",
             "Thesis: PR2 left arm, qdot_max 1 rad/s, qddot_max 100 rad/s^2; 6.4.1 JPI, 6.4.2 "
             "DLS(ADF) \"able to generate the trajectory in shorter time\" (no numbers); 6.4.3 "
             "eight metrics, \"DiNoQu gives the shortest time\" (Fig. 6.24, metrics not listed). "
             f"Any trajectory ending at the printed writing q needs >= {WRIST_ROLL_BOUND} s "
             "(wrist roll).", "",
             benchkit.format_markdown(REPORT, df.to_dict("records"))]
    lines += ["", "max speed / acc: the spline evaluated at every sample and every midpoint "
              "(the exact maxima over the whole spline are in testNN.csv via the Trajectory)."]
    common.write_report(ctx, "test12_report.md", lines)


def figures(ctx, df):
    plt = common.plt()
    if plt is None or not _TRAJ:
        return []
    paths = []
    for alg in ALGS:
        g = _TRAJ[alg]
        k = int(g.steps)
        tr = dataclasses.replace(g, **{f: getattr(g, f)[: k + 1] for f in (
            "t", "q", "qdot", "qddot", "pos_err", "rot_err", "locked")})
        fig = plt.figure(figsize=(9, 8))
        tr.plot(fig=fig)
        fig.suptitle(f"Test 12 ({'Figs. 6.20-6.21' if alg == 'JPI' else 'Figs. 6.22-6.23'}): "
                     f"{alg}, praying -> writing", fontsize=9)
        paths.append(common.save_figure(ctx, fig, f"test12_{alg.replace('(', '_').replace(')', '')}.png"))
    fig, ax = plt.subplots(1, 1, figsize=(7, 3.5))
    ax.bar(df.setting.str.replace(", DiCaCo+", "\n"), df.duration_s,
           color=["C0" if r else "C3" for r in df.reached])
    ax.axhline(WRIST_ROLL_BOUND, color="k", ls=":", lw=1, label="2.467 s (printed writing q)")
    ax.set_ylabel("duration (s)")
    ax.tick_params(axis="x", labelsize=6)
    ax.legend(fontsize=7)
    ax.set_title("Test 12 (Fig. 6.24): duration per algorithm / metric (red: not reached)",
                 fontsize=9)
    paths.append(common.save_figure(ctx, fig, "test12_fig6_24_metrics.png"))
    return paths
