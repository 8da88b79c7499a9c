"""Test 2 [JPI-GPM-AxInPr(ijk)-MNIx]: influence of the maximum number of iterations (GPM).

Mirrors thesis 6.2.2.2, settings Table 6.8, results Figures 6.6-6.8 (no table). JPI with the
Gradient Projection of the mid-range cost on RND1000 from the reference start, precision 10 mm /
1 degree, MNI swept over 10, 20, ..., 100, 200, 500, 1000, with the two success definitions:

* ``GPM*``: joint limits NOT respected (the solver stops as soon as the pose is reached;
  Figures 6.6 and 6.7);
* ``GPM``: joint limits respected (the solver keeps iterating in the null space until the
  joints are also in range, and success requires it; Figure 6.8).

The MNI is an array field of the solver configuration, so the sweep reuses one compiled solver
per robot and scenario; every point is a separate solve.
"""

from __future__ import annotations

import pandas as pd

import common

TEST = 2
TITLE = "[JPI-GPM-AxInPr(ijk)-MNIx] influence of the maximum number of iterations"
THESIS_TABLES = "Table 6.8 (settings), Figures 6.6, 6.7, 6.8 (results)"

FULL = dict(robots=common.ALL_ROBOTS, mni=[10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 200, 500,
                                           1000], n_targets=1000)
QUICK = dict(robots=("PA10",), mni=[10, 30, 60, 100], n_targets=64)
SCENARIOS = ("GPM*", "GPM")
CONFIG = "JPI-{jl}-AxInPr(ijk)-MNI{mni}"


def settings(ctx):
    s = ctx.pick(FULL, QUICK)
    return dict(config=CONFIG, scenarios="GPM* (limits not in success), GPM (limits in "
                "success)", robots=" ".join(s["robots"]), mni=s["mni"],
                targets=f"RND{s['n_targets']}", start="PCL1", tolerance="10 mm / 1 deg")


def run(ctx) -> pd.DataFrame:
    s = ctx.pick(FULL, QUICK)
    rows = []
    for robot in s["robots"]:
        for jl in SCENARIOS:
            for mni in s["mni"]:
                cfg = CONFIG.format(jl=jl, mni=mni)
                ctx.log(f"test 2: {robot} {cfg}")
                _, st = common.run_config(ctx, robot, cfg, s["n_targets"], **common.THESIS_TOL)
                rows.append(common.row(TEST, f"{robot}-JPI-{jl}-MNI{mni}", robot,
                                       f"JLH={jl}, MNI={mni}", st, scenario=jl, mni=mni))
    return pd.DataFrame(rows)


def figures(ctx, df):
    star, plain = df[df.scenario == "GPM*"], df[df.scenario == "GPM"]
    return [
        common.curves(ctx, star, "mni", [("success_pct", "success (%)")],
                      "test02_fig6_6_success_gpm_star.png",
                      "Test 2 (Fig. 6.6): success vs MNI, GPM* (limits not in success)",
                      logx=True, xlabel="MNI"),
        common.curves(ctx, star, "mni", [("it_mean", "mean iterations"),
                                         ("amortised_ms_per_target", "ms per target (batch)")],
                      "test02_fig6_7_iterations_time_gpm_star.png",
                      "Test 2 (Fig. 6.7): mean iterations and time vs MNI, GPM*",
                      logx=True, xlabel="MNI"),
        common.curves(ctx, plain, "mni", [("success_pct", "success (%)")],
                      "test02_fig6_8_success_gpm.png",
                      "Test 2 (Fig. 6.8): success vs MNI, GPM (limits in success)",
                      logx=True, xlabel="MNI"),
    ]
