"""Test 3 [JPI-JLHx-AxInPr(ijk)-MNI60]: joint-limit handling, GPM vs VJM.

Mirrors thesis 6.2.3.1, settings Table 6.9, results Table 6.10. JPI on RND1000 from the
reference start, MNI 60, 10 mm / 1 degree, with four ways to handle the joint limits:

* ``GPM*``: gradient projection of a joint-limit cost, stop as soon as the pose is reached
  (success ignores the limits; ``in_range_pct`` shows how many solutions are in range);
* ``GPM``: gradient projection, keep iterating until the joints are in range as well (success
  requires it);
* ``VJM(LM)`` / ``VJM(TM)``: virtual joint-space mapping, linear / trigonometric (3.3.3): every
  iterate is in range by construction.

The thesis's gradient projection in this test minimises Zghal's cost (eq. 3.37), so the GPM rows
joined with Table 6.10 use ``jaxik.solvers.redundancy.ZghalCost`` as the objective (with
jaxik's built-in mid-range term switched off, ``gpm_gain=0``). The thesis gives no gain for the
projected gradient; :data:`ZGHAL_GAIN` = 0.01 is the largest of 1, 0.1, 0.01 at which the GPM*
success rate (pose only) is not reduced by the self-motion (measured on 256 PA10 and EXO
targets: 95 / 100 % at 0.01, 90 / 98 % at 0.1, 57 / 66 % at 1). The extra rows
``...-GPM*(MIDRANGE)`` / ``...-GPM(MIDRANGE)`` are jaxik's default GPM (Liegeois' mid-range
cost, eq. 3.36, gain 1), the GPM of Tests 1 and 2.

Table 6.10 appears to label the two GPM scenarios the other way round from the text (its
un-starred rows stop at the first hit: EXO 100 % success, 0.6 % in range, 12.9 iterations; see
published/README.md), so our ``GPM*`` row is joined to the thesis's ``GPM`` row and vice versa
(column ``thesis_key``).
"""

from __future__ import annotations

import pandas as pd

import common
from jaxik.solvers.redundancy import ZghalCost

TEST = 3
TITLE = "[JPI-JLHx-AxInPr(ijk)-MNI60] joint-limit handling: GPM vs VJM"
THESIS_TABLES = "Table 6.9 (settings), Table 6.10 (results)"

#: (joint-limit token, GPM cost): "zghal" (eq. 3.37, as the thesis), "midrange" (jaxik's
#: default GPM, eq. 3.36) or None (VJM)
FULL = dict(robots=common.ALL_ROBOTS,
            jlh=(("GPM*", "zghal"), ("GPM", "zghal"), ("VJM(LM)", None), ("VJM(TM)", None),
                 ("GPM*", "midrange"), ("GPM", "midrange")),
            n_targets=1000)
QUICK = dict(robots=("PA10",), jlh=(("GPM*", "zghal"), ("VJM(TM)", None),
                                    ("GPM*", "midrange")), n_targets=64)
CONFIG = "JPI-{jl}-AxInPr(ijk)-MNI60"
ZGHAL_GAIN = 0.01
#: Table 6.10's row that matches each of our scenarios (module docstring)
SWAPPED = {"GPM*": "GPM", "GPM": "GPM*"}


def _name(jl, cost):
    return jl if cost != "midrange" else f"{jl}(MIDRANGE)"


def settings(ctx):
    s = ctx.pick(FULL, QUICK)
    return dict(config=CONFIG, jlh=" ".join(_name(j, c) for j, c in s["jlh"]),
                gpm_cost=f"Zghal eq. 3.37, gain {ZGHAL_GAIN} (MIDRANGE rows: eq. 3.36, gain 1)",
                robots=" ".join(s["robots"]), targets=f"RND{s['n_targets']}", start="PCL1",
                tolerance="10 mm / 1 deg", mni=60)


def run(ctx) -> pd.DataFrame:
    s = ctx.pick(FULL, QUICK)
    rows = []
    for robot in s["robots"]:
        for jl, cost in s["jlh"]:
            cfg = CONFIG.format(jl=jl)
            kw = dict(common.THESIS_TOL)
            if cost == "zghal":
                kw.update(gpm_gain=0.0, objectives=(ZghalCost(gain=ZGHAL_GAIN),))
            name = _name(jl, cost)
            ctx.log(f"test 3: {robot} {cfg} ({cost or 'mapping'})")
            _, st = common.run_config(ctx, robot, cfg, s["n_targets"], **kw)
            tkey = "" if cost == "midrange" else f"{robot}-JPI-{SWAPPED.get(jl, jl)}"
            rows.append(common.row(TEST, f"{robot}-JPI-{name}", robot, f"JLH={name}", st,
                                   thesis_key=tkey, jlh=name))
    return pd.DataFrame(rows)


def figures(ctx, df):
    return [common.bars(ctx, df, "jlh", [("success_pct", "success (%)"),
                                         ("in_range_pct", "in-range success (%)"),
                                         ("it_mean", "mean iterations")],
                        "test03_joint_limits.png",
                        "Test 3: joint-limit handling, JPI, AxInPr(ijk), MNI60")]
