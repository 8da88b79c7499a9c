"""Test 8 [DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60-MSPTx]: multiple starting point trials.

Mirrors thesis 6.2.5.3, settings Table 6.15, results Table 6.16. DLS(ADF) (initial damping 0.4,
gain 2.0) with VJM(TM) on RND1000, 10 mm / 1 degree, a total budget of 60 iterations split
into K serial trials of 60 / K iterations (K = 1, 2, 3, 4, 6); a target goes on to the next
trial only while unsolved, so ``iterations`` counts the iterations of all its trials.

Starting points (RND6, "selected from a list of 6 random configurations"): one list of six
uniform random in-limit configurations shared by all targets; trial k starts from entry k.
(Row ``...-MNI:60-PCL1`` is an extra: one trial from the reference start of Tests 1-7.)
Table 6.16 labels the six-trial row "MNI:10-MSPT5"; with 6 x 10 = 60 iterations it is the
MSPT6 of Table 6.15 and is joined to that row.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

import common

TEST = 8
TITLE = "[DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60-MSPTx] multiple starting point trials"
THESIS_TABLES = "Table 6.15 (settings), Table 6.16 (results)"

FULL = dict(robots=common.ALL_ROBOTS, mspt=[1, 2, 3, 4, 6], n_targets=1000)
QUICK = dict(robots=("PA10",), mspt=[1, 3], n_targets=64)
TOTAL_MNI = 60
CONFIG = "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60-DF0.4-G2"
#: seeds of the RND6 start list: entry 0 from START_SEED, entries 1..5 from START_SEED + 1
#: (jaxik's serial strategy draws its random starts as chain.random_q((K - 1,), seed), whose
#: rows do not depend on K, so every K uses a prefix of the same list)
START_SEED = 60


def start_list(robot: str) -> np.ndarray:
    ch = common.chain(robot)
    return np.concatenate([ch.random_q((1,), seed=START_SEED),
                           ch.random_q((5,), seed=START_SEED + 1)])


def settings(ctx):
    s = ctx.pick(FULL, QUICK)
    return dict(config=CONFIG, robots=" ".join(s["robots"]),
                mspt=", ".join(f"MSPT{k} ({TOTAL_MNI // k} each)" for k in s["mspt"]),
                strategy="jaxik.multistart_solve(strategy='serial:K')",
                starts=f"RND6 (seeds {START_SEED}, {START_SEED + 1}); extra row from PCL1",
                targets=f"RND{s['n_targets']}", tolerance="10 mm / 1 deg")


def run(ctx) -> pd.DataFrame:
    s = ctx.pick(FULL, QUICK)
    rows = []
    for robot in s["robots"]:
        starts = start_list(robot)
        for k in s["mspt"]:
            ctx.log(f"test 8: {robot} {CONFIG} serial:{k}")
            _, st = common.run_multistart(ctx, robot, CONFIG, s["n_targets"], f"serial:{k}",
                                          q0=starts[0], seed=START_SEED + 1,
                                          **common.THESIS_TOL)
            key = f"{robot}-DLS(ADF)-MNI:{TOTAL_MNI // k}-MSPT{k}"
            tkey = key.replace("MSPT6", "MSPT5")
            rows.append(common.row(TEST, key, robot, f"MSPT={k}, MNI per trial="
                                   f"{TOTAL_MNI // k}", st, thesis_key=tkey, mspt=k))
        ctx.log(f"test 8: {robot} {CONFIG} single trial from PCL1")
        _, st = common.run_multistart(ctx, robot, CONFIG, s["n_targets"], "serial:1",
                                      **common.THESIS_TOL)
        rows.append(common.row(TEST, f"{robot}-DLS(ADF)-MNI:60-PCL1", robot,
                               "MSPT=1 from PCL1 (extra)", st, thesis_key="", mspt=0))
    return pd.DataFrame(rows)


def figures(ctx, df):
    d = df[df.mspt > 0]
    return [common.curves(ctx, d, "mspt", [("success_pct", "success (%)"),
                                           ("it_mean", "mean iterations (all trials)")],
                          "test08_mspt.png",
                          "Test 8: serial trials from RND6 starts, 60 iterations in all",
                          xlabel="starting point trials K (60 / K iterations each)")]
