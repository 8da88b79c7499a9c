"""Test 1 [ALGx-GPM-AxInPr(ijk)-MNI1000]: the Jacobian-based update rules JT, JI, JPI.

Mirrors thesis 6.2.2.1, settings Table 6.6, results Table 6.7. Pose projection of RND100
targets from the reference start (PCL1), Gradient Projection of the mid-range cost with joint
limits NOT respected in the success definition (GPM*), DiCaCo(xyz) + AxInPr(ijk), MNI 1000,
precision 100 mm per coordinate and 10 degrees per axis. JI needs a square Jacobian, so it runs
on PUMA (6 DOF) only. Table 6.6 lists EXO among the manipulators but Table 6.7 has no EXO rows;
EXO is run here as an extra.
"""

from __future__ import annotations

import math

import pandas as pd

import common

TEST = 1
TITLE = "[ALGx-GPM-AxInPr(ijk)-MNI1000] Jacobian-based solution algorithms"
THESIS_TABLES = "Table 6.6 (settings), Table 6.7 (results)"

FULL = dict(
    runs=[("PUMA", "JT"), ("PUMA", "JI"), ("PUMA", "JPI"), ("PA10", "JT"), ("PA10", "JPI"),
          ("EXO", "JT"), ("EXO", "JPI")],
    n_targets=100,                       # RND100
)
QUICK = dict(runs=[("PA10", "JT"), ("PA10", "JPI")], n_targets=64)
CONFIG = "{alg}-GPM*-AxInPr(ijk)-MNI1000"
TOL = dict(pos_tol=0.100, rot_tol=math.radians(10.0))   # 100 mm / 10 deg (Table 6.6)


def settings(ctx):
    s = ctx.pick(FULL, QUICK)
    return dict(config=CONFIG, runs=" ".join(f"{r}-{a}" for r, a in s["runs"]),
                targets=f"RND{s['n_targets']}", start="PCL1 (q_l + 0.3 (q_h - q_l))",
                pos_tol="100 mm per coordinate", rot_tol="10 deg per axis",
                success="pose only (GPM*: joint limits not required)")


def run(ctx) -> pd.DataFrame:
    s = ctx.pick(FULL, QUICK)
    rows = []
    for robot, alg in s["runs"]:
        cfg = CONFIG.format(alg=alg)
        ctx.log(f"test 1: {robot} {cfg} on RND{s['n_targets']}")
        _, st = common.run_config(ctx, robot, cfg, s["n_targets"], **TOL)
        rows.append(common.row(TEST, f"{robot}-{alg}", robot, f"ALG={alg}", st))
    return pd.DataFrame(rows)


def figures(ctx, df):
    return [common.bars(ctx, df.assign(alg=df.key.str.split("-").str[1]), "alg",
                        [("success_pct", "success (%)"), ("it_mean", "mean iterations")],
                        "test01_algorithms.png",
                        "Test 1: JT / JI / JPI, GPM*, AxInPr(ijk), MNI1000, 100 mm / 10 deg")]
