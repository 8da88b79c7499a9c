"""Test 9 [DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60-KDT]: kd-tree starting points.

Mirrors thesis 6.2.5.4, settings Table 6.17, results Table 6.18. DLS(ADF) (initial damping 0.4,
gain 2.0) with VJM(TM) on RND1000, 10 mm / 1 degree. Starting points: the 3 configurations of
an RND10000 bank (10,000 uniform random in-limit configurations and their end-effector poses)
whose poses are nearest the target in a kd-tree (jaxik.kdtree, exact k-NN on pose features),
nearest first, tried serially with 20 iterations each (MSPT3, 60 in all). The kd-tree lookup of
the whole target set is inside the timed call; building the bank and the tree is not (it is
reported as ``bank_build_s`` and cached on disk under ``$JAXIK_CACHE``).
"""

from __future__ import annotations

import time

import pandas as pd

import common
import jaxik

TEST = 9
TITLE = "[DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60-KDT] kd-tree starting points (top 3)"
THESIS_TABLES = "Table 6.17 (settings), Table 6.18 (results)"

FULL = dict(robots=common.ALL_ROBOTS, n_targets=1000, bank=10_000)
QUICK = dict(robots=("PA10",), n_targets=64, bank=10_000)
K = 3
CONFIG = "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60-DF0.4-G2"
BANK_SEED = 0


def bank_index(robot: str, n: int):
    """The RNDn seed bank's kd-tree index and the seconds it took to get it."""
    t0 = time.perf_counter()
    index = jaxik.multistart.default_seed_index(common.chain(robot), n=n, seed=BANK_SEED)
    return index, time.perf_counter() - t0


def settings(ctx):
    s = ctx.pick(FULL, QUICK)
    return dict(config=CONFIG, robots=" ".join(s["robots"]),
                strategy=f"jaxik.multistart_solve(strategy='kdtree:{K}') ({60 // K} "
                f"iterations per trial)", bank=f"RND{s['bank']} (seed {BANK_SEED})",
                targets=f"RND{s['n_targets']}", tolerance="10 mm / 1 deg")


def run_kdtree(ctx, test, config, k, s):
    rows = []
    for robot in s["robots"]:
        index, t_bank = bank_index(robot, s["bank"])
        ctx.log(f"test {test}: {robot} {config} kdtree:{k} (bank {s['bank']} in "
                f"{t_bank:.1f} s)")
        _, st = common.run_multistart(ctx, robot, config, s["n_targets"], f"kdtree:{k}",
                                      bank=index, **common.THESIS_TOL)
        rows.append(common.row(test, f"{robot}-DLS(ADF)-KDT", robot,
                               f"kdtree top {k}, bank RND{s['bank']}", st,
                               bank_build_s=t_bank))
    return pd.DataFrame(rows)


def run(ctx) -> pd.DataFrame:
    return run_kdtree(ctx, TEST, CONFIG, K, ctx.pick(FULL, QUICK))


def figures(ctx, df):
    return [common.bars(ctx, df, "robot", [("success_pct", "success (%)"),
                                           ("it_mean", "mean iterations")],
                        "test09_kdtree.png", "Test 9: kd-tree top-3 starts, MNI 60 in all",
                        group="test")]
