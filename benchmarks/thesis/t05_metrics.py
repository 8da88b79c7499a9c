"""Test 5 [JPI-VJM(TM)-PMx-MNI60]: eleven orientation metrics.

Mirrors thesis 6.2.4.1, settings Table 6.11, results Table 6.12 and Figure 6.12. JPI with
VJM(TM) on RND1000 from the reference start, MNI 60, 10 mm / 1 degree, position metric
DiCaCo(xyz) and the eleven orientation metrics of Table 6.12. (The settings Table 6.11 lists
AxInPr(ij) and omits ReRoMaTr; the results table has AxInPr(ik) and ReRoMaTr: the results
table's eleven are run.) Success is judged by the true pose error for every metric.
"""

from __future__ import annotations

import pandas as pd

import common

TEST = 5
TITLE = "[JPI-VJM(TM)-PMx-MNI60] orientation metrics"
THESIS_TABLES = "Table 6.11 (settings), Table 6.12 and Figure 6.12 (results)"

METRICS = ("AxInPr(ijk)", "AxInPr(ik)", "DiNoQu", "DiOrVe(IDTY)", "ReOrVe(IDTY)",
           "DiOrVe(EXP)", "ReOrVe(EXP)", "DiOrVe(BaTr)", "ReOrVe(BaTr)", "ReRoAn", "ReRoMaTr")
FULL = dict(robots=common.ALL_ROBOTS, metrics=METRICS, n_targets=1000)
QUICK = dict(robots=("PA10",), metrics=("AxInPr(ijk)", "AxInPr(ik)"), n_targets=64)
CONFIG = "JPI-VJM(TM)-{metric}-MNI60"


def settings(ctx):
    s = ctx.pick(FULL, QUICK)
    return dict(config=CONFIG, position_metric="DiCaCo(xyz)", metrics=" ".join(s["metrics"]),
                robots=" ".join(s["robots"]), targets=f"RND{s['n_targets']}", start="PCL1",
                tolerance="10 mm / 1 deg", mni=60)


def run(ctx) -> pd.DataFrame:
    s = ctx.pick(FULL, QUICK)
    rows = []
    for robot in s["robots"]:
        for metric in s["metrics"]:
            cfg = CONFIG.format(metric=metric)
            ctx.log(f"test 5: {robot} {cfg}")
            _, st = common.run_config(ctx, robot, cfg, s["n_targets"], **common.THESIS_TOL)
            rows.append(common.row(TEST, f"{robot}-JPI-{metric}", robot, f"metric={metric}",
                                   st, metric=metric))
        common.release_memory(ctx)
    return pd.DataFrame(rows)


def figures(ctx, df):
    return [common.bars(ctx, df, "metric", [("success_pct", "success (%)"),
                                            ("it_mean", "mean iterations"),
                                            ("avg_iter_time_ms", "ms per lane-iteration")],
                        "test05_fig6_12_metrics.png",
                        "Test 5 (Fig. 6.12): orientation metrics, JPI, VJM(TM), MNI60")]
