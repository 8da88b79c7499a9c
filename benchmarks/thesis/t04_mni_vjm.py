"""Test 4 [JPI-VJM(TM)-AxInPr(ijk)-MNIx]: influence of the MNI with VJM(TM).

Mirrors thesis 6.2.3.2 (settings as Table 6.8 with the joint-limit handling changed to
VJM(TM)), results Figures 6.9-6.11 (no table). JPI on RND1000 from the reference start,
10 mm / 1 degree, MNI 10, 20, ..., 100, 200, 500, 1000. VJM keeps every iterate in range, so
success always includes the joint limits.
"""

from __future__ import annotations

import pandas as pd

import common

TEST = 4
TITLE = "[JPI-VJM(TM)-AxInPr(ijk)-MNIx] influence of the MNI with VJM(TM)"
THESIS_TABLES = "Table 6.8 with VJM(TM) (settings), Figures 6.9, 6.10, 6.11 (results)"

FULL = dict(robots=common.ALL_ROBOTS, mni=[10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 200, 500,
                                           1000], n_targets=1000)
QUICK = dict(robots=("PA10",), mni=[10, 30, 60, 100], n_targets=64)
CONFIG = "JPI-VJM(TM)-AxInPr(ijk)-MNI{mni}"


def settings(ctx):
    s = ctx.pick(FULL, QUICK)
    return dict(config=CONFIG, robots=" ".join(s["robots"]), mni=s["mni"],
                targets=f"RND{s['n_targets']}", start="PCL1", tolerance="10 mm / 1 deg")


def run(ctx) -> pd.DataFrame:
    s = ctx.pick(FULL, QUICK)
    rows = []
    for robot in s["robots"]:
        for mni in s["mni"]:
            cfg = CONFIG.format(mni=mni)
            ctx.log(f"test 4: {robot} {cfg}")
            _, st = common.run_config(ctx, robot, cfg, s["n_targets"], **common.THESIS_TOL)
            rows.append(common.row(TEST, f"{robot}-JPI-VJM(TM)-MNI{mni}", robot, f"MNI={mni}",
                                   st, mni=mni))
    return pd.DataFrame(rows)


def figures(ctx, df):
    return [
        common.curves(ctx, df, "mni", [("in_range_pct", "in-range success (%)")],
                      "test04_fig6_9_success_vjm.png",
                      "Test 4 (Fig. 6.9): in-range success vs MNI, VJM(TM)", logx=True,
                      xlabel="MNI"),
        common.curves(ctx, df, "mni", [("it_mean", "mean iterations")],
                      "test04_fig6_10_iterations_vjm.png",
                      "Test 4 (Fig. 6.10): mean iterations vs MNI, VJM(TM)", logx=True,
                      xlabel="MNI"),
        common.curves(ctx, df, "mni", [(("time_mean_ms", "time_median_ms"),
                                        "ms per target (mean -, median --)")],
                      "test04_fig6_11_time_vjm.png",
                      "Test 4 (Fig. 6.11): mean / median time vs MNI, VJM(TM)", logx=True,
                      xlabel="MNI"),
    ]
