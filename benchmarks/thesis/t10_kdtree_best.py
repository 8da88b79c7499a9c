"""Test 10 [DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI200-KDT]: the best pose-projection settings.

Mirrors thesis 6.2.5.5, settings Table 6.19, results Table 6.20. As Test 9 (DLS(ADF), VJM(TM),
RND10000 kd-tree bank, RND1000 targets, 10 mm / 1 degree) with the 10 nearest bank
configurations tried serially, 20 iterations each (MSPT10, 200 iterations in all).
"""

from __future__ import annotations

import pandas as pd

import common
import t09_kdtree

TEST = 10
TITLE = "[DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI200-KDT] kd-tree starting points (top 10)"
THESIS_TABLES = "Table 6.19 (settings), Table 6.20 (results)"

FULL = t09_kdtree.FULL
QUICK = t09_kdtree.QUICK
K = 10
CONFIG = "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI200-DF0.4-G2"


def settings(ctx):
    s = ctx.pick(FULL, QUICK)
    return dict(config=CONFIG, robots=" ".join(s["robots"]),
                strategy=f"jaxik.multistart_solve(strategy='kdtree:{K}') ({200 // K} "
                f"iterations per trial)", bank=f"RND{s['bank']} (seed {t09_kdtree.BANK_SEED})",
                targets=f"RND{s['n_targets']}", tolerance="10 mm / 1 deg")


def run(ctx) -> pd.DataFrame:
    return t09_kdtree.run_kdtree(ctx, TEST, CONFIG, K, ctx.pick(FULL, QUICK))


def figures(ctx, df):
    return [common.bars(ctx, df, "robot", [("success_pct", "success (%)"),
                                           ("it_mean", "mean iterations")],
                        "test10_kdtree_best.png",
                        "Test 10: kd-tree top-10 starts, MNI 200 in all", group="test")]
