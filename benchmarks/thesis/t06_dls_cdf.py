"""Test 6 [DLS(CDF)-VJM(TM)-AxInPr(ijk)-MNI60-DFx]: constant damping factor.

Mirrors thesis 6.2.5.1, settings Table 6.13, results Figure 6.13 (no table). Damped least
squares with a constant damping factor lambda (eq. 3.27, ``J^T (J J^T + lambda^2 I)^-1``) and
VJM(TM) on RND1000 from the reference start, MNI 60, 10 mm / 1 degree, lambda swept over
0 (= JPI), 0.001, 0.002, ..., 0.01, 0.02, ..., 0.1 and 1.0 (the table's
"0.0, 0.001, ..., 0.01, ..., 0.1, 1.0"). lambda is an array field: one compiled solver per
robot.
"""

from __future__ import annotations

import pandas as pd

import common

TEST = 6
TITLE = "[DLS(CDF)-VJM(TM)-AxInPr(ijk)-MNI60-DFx] constant damping factor"
THESIS_TABLES = "Table 6.13 (settings), Figure 6.13 (results)"

DF_FULL = [0.0] + [round(0.001 * i, 3) for i in range(1, 11)] + \
    [round(0.01 * i, 2) for i in range(2, 11)] + [1.0]
FULL = dict(robots=common.ALL_ROBOTS, df=DF_FULL, n_targets=1000)
QUICK = dict(robots=("PA10",), df=[0.0, 0.002, 0.01, 0.1, 1.0], n_targets=64)
CONFIG = "DLS(CDF)-VJM(TM)-AxInPr(ijk)-MNI60-DF{df:g}"


def settings(ctx):
    s = ctx.pick(FULL, QUICK)
    return dict(config=CONFIG, robots=" ".join(s["robots"]), damping_factor=s["df"],
                targets=f"RND{s['n_targets']}", start="PCL1", tolerance="10 mm / 1 deg",
                mni=60)


def run(ctx) -> pd.DataFrame:
    s = ctx.pick(FULL, QUICK)
    rows = []
    for robot in s["robots"]:
        for df in s["df"]:
            cfg = CONFIG.format(df=df)
            ctx.log(f"test 6: {robot} {cfg}")
            _, st = common.run_config(ctx, robot, cfg, s["n_targets"], **common.THESIS_TOL)
            rows.append(common.row(TEST, f"{robot}-DLS(CDF)-DF{df:g}", robot, f"DF={df:g}",
                                   st, damping_factor=df))
    return pd.DataFrame(rows)


def figures(ctx, df):
    return [common.curves(ctx, df, "damping_factor",
                          [("success_pct", "success (%)"), ("it_mean", "mean iterations"),
                           ("amortised_ms_per_target", "ms per target (batch)")],
                          "test06_fig6_13_dls_cdf.png",
                          "Test 6 (Fig. 6.13): DLS(CDF), VJM(TM), MNI60 vs damping factor",
                          logx=True, xlabel="damping factor (symlog)")]
