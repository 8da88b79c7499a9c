"""Test 11 [TPS-OFF-ALG]: trajectory projection of the S-figure (thesis 6.3, Figs. 6.17-6.19).

PR2 left arm from the 'writing' posture (6.3), the S-figure of eq. 6.2 with a = b = 5 cm,
839 samples over 8 pi / 3 s (about 10 ms apart), constant orientation, projected relatively
(the path is ``S(t) - S(0)`` added to the start position in base axes: the thesis's S(0) is
not zero). One first-order control step per sample (k = 1/dt), joint speed limit 1 rad/s
(the feasibility interval). Configurations: JPI (plain), JPI + VJM(TM) + GPM(Zghal) (the
thesis's setting) and DLS(ADF); an extra row reads the S in the gripper frame instead of the
base's y-z plane (the other reading of the unspecified board frame).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

import benchkit
import common
import jaxik
from jaxik import control
from jaxik.robots import posture

TEST = 11
TITLE = "[TPS-OFF-ALG] trajectory projection: S-figure on a board (PR2 left arm)"
THESIS_TABLES = "section 6.3, Figs. 6.17-6.19 (qualitative: smooth joint profiles, no gaps)"

QDOT_MAX = 1.0
RUNS = {
    "JPI": dict(config=dict(inverse="JPI"), relative="base"),
    "JPI+VJM(TM)+GPM(Zghal)": dict(config=dict(inverse="JPI", joint_map="VJM(TM)",
                                               objective="zghal", objective_gain=0.01),
                                   relative="base"),
    "DLS(ADF)": dict(config=dict(inverse="DLS(ADF)"), relative="base"),
    "JPI, S in gripper frame": dict(config=dict(inverse="JPI"), relative="tool"),
}
QUICK_RUNS = ("JPI", "JPI+VJM(TM)+GPM(Zghal)")
_TRAJ: dict = {}


def settings(ctx):
    return dict(robot="pr2_left_arm", start="writing (thesis 6.3, Table 4.1 convention)",
                path="S-figure eq. 6.2, a=b=0.05 m, 839 samples, 8pi/3 s",
                board="base y-z plane (x=0), figure drawn facing the robot; extra row: gripper frame",
                law="first order, k=1/dt, feed-forward J_t ydot", qdot_max=f"{QDOT_MAX} rad/s",
                metric="DiCaCo+AxInPr(ijk)",
                runs=", ".join(QUICK_RUNS if ctx.quick else RUNS))


def _stats(name, tr, dt, arm, wall, first):
    q = np.asarray(tr.q)
    pe, re = np.asarray(tr.pos_err), np.asarray(tr.rot_err)
    step_speed = np.abs(np.diff(q, axis=0)).max() / dt
    step_acc = np.abs(np.diff(q, 2, axis=0)).max() / dt ** 2
    lo, hi = np.degrees(q.min(0)), np.degrees(q.max(0))
    lim = np.asarray(arm.limited)
    in_lim = bool(np.all(~lim | ((q >= np.asarray(arm.lower)) & (q <= np.asarray(arm.upper)))))
    return dict(test=TEST, key=name, robot="PR2L", setting=name, samples=len(q),
                pos_err_max_m=pe.max(), pos_err_mean_m=pe.mean(),
                rot_err_max_deg=math.degrees(re.max()), rot_err_mean_deg=math.degrees(re.mean()),
                thesis_ok_pct=100 * np.mean((pe <= 0.01) & (re <= math.radians(1))),
                strict_1e6_pct=100 * np.mean((pe <= 1e-6) & (re <= 1e-6)),
                pos_1e6_pct=100 * np.mean(pe <= 1e-6),
                in_limits=in_lim, locked=int(np.asarray(tr.locked).sum()),
                max_step_speed=step_speed, max_step_acc=step_acc,
                spline_max_speed=float(np.asarray(tr.max_speed).max()),
                spline_max_acc=float(np.asarray(tr.max_acceleration).max()),
                joint_ranges_deg=" ".join(f"{a:.1f}..{b:.1f}" for a, b in zip(lo, hi)),
                wall_s=wall, first_call_s=first)


def run(ctx) -> pd.DataFrame:
    arm = jaxik.load_robot("pr2_left_arm")
    q0 = posture(arm, "writing")
    P, dt = control.s_figure_path(839)
    rows = []
    for name, spec in RUNS.items():
        if ctx.quick and name not in QUICK_RUNS:
            continue
        cfg = control.ControlConfig(**spec["config"])
        call = lambda: control.track(arm, P, q0, dt=dt, relative=spec["relative"],  # noqa: E731
                                     qdot_max=QDOT_MAX, config=cfg)
        tr, first, wall = benchkit.first_and_best(call)
        _TRAJ[name] = (tr, dt)
        rows.append(_stats(name, tr, dt, arm, wall, first))
        ctx.log(f"test 11: {name}: max pos err {rows[-1]['pos_err_max_m']:.3g} m, "
                f"max rot err {rows[-1]['rot_err_max_deg']:.3g} deg")
    df = pd.DataFrame(rows)
    _report(ctx, df)
    return df


def _pct(v):
    return f"{v:.1f}%"


#: the report's table: (header, format spec, column)
REPORT = [("run", "", "key"), ("max pos err (m)", ".2e", "pos_err_max_m"),
          ("mean pos err (m)", ".2e", "pos_err_mean_m"),
          ("max rot err (deg)", ".3g", "rot_err_max_deg"),
          ("samples in 10 mm/1 deg", _pct, "thesis_ok_pct"),
          ("samples in 1e-6 m and 1e-6 rad", _pct, "strict_1e6_pct"),
          ("samples in 1e-6 m", _pct, "pos_1e6_pct"),
          ("max joint speed (rad/s)", ".3f", "max_step_speed"),
          ("max joint acc (rad/s^2)", ".1f", "max_step_acc"), ("locked", "", "locked"),
          ("joint ranges (deg)", "", "joint_ranges_deg")]


def _report(ctx, df):
    lines = ["## Test 11: trajectory projection (S-figure, thesis 6.3)", "",
             "Thesis (6.3, Figs. 6.17-6.19): PR2 left arm, JPI + VJM(TM) + GPM(Zghal), off-line; "
             "result only qualitative: \"the joint profiles are smooth and have no gaps or "
             "excessive jumps\". Board frame and numbers not given.", "",
             benchkit.format_markdown(REPORT, df.to_dict("records"))]
    lines += ["", "Joint speed and acceleration: finite differences of the 839 samples "
              "(the steps are limited to qdot_max dt = 0.01 rad)."]
    common.write_report(ctx, "test11_report.md", lines)


def figures(ctx, df):
    plt = common.plt()
    if plt is None or not _TRAJ:
        return []
    arm = jaxik.load_robot("pr2_left_arm")
    name = "JPI+VJM(TM)+GPM(Zghal)" if "JPI+VJM(TM)+GPM(Zghal)" in _TRAJ else next(iter(_TRAJ))
    paths = []
    fig, ax = plt.subplots(1, 1, figsize=(4.5, 6))
    P, _ = control.s_figure_path(839)
    for key, (tr, dt) in _TRAJ.items():
        T = np.asarray(jaxik.fk(arm, np.asarray(tr.q)))
        p = T[:, :3, 3] - T[0, :3, 3]
        ax.plot(p[:, 1] * 100, p[:, 2] * 100, label=key, lw=1)
    ax.plot(P[:, 1, 3] * 100, P[:, 2, 3] * 100, "k:", label="target S(t) - S(0)")
    ax.set_xlabel("y (cm)")
    ax.set_ylabel("z (cm)")
    ax.set_aspect("equal")
    ax.legend(fontsize=6)
    ax.set_title("Test 11 (Fig. 6.17): end-effector path")
    paths.append(common.save_figure(ctx, fig, "test11_fig6_17_path.png"))
    tr, dt = _TRAJ[name]
    fig = plt.figure(figsize=(9, 8))
    tr.plot(fig=fig)
    fig.suptitle(f"Test 11 (Figs. 6.18-6.19): {name}: joints, speeds, pose errors", fontsize=9)
    paths.append(common.save_figure(ctx, fig, "test11_fig6_18_19_joints.png"))
    return paths
