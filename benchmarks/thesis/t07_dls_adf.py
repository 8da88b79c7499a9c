"""Test 7 [DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNIx-DFx]: initial damping factor x MNI.

Mirrors thesis 6.2.5.2, settings Table 6.14, results Figures 6.14-6.16 (no table). Damped least
squares with the adaptive damping factor (3.2.1.1, gain 2.0: lambda is divided by the gain after
a step that reduced the error and multiplied by it after one that did not) and VJM(TM) on
RND200 from the reference start, 10 mm / 1 degree, on the grid MNI in {10, 15, 20, 25, 30, 40,
50, 100} x initial damping factor in {0.001, 0.01, 0.1, 0.2, 0.3, 0.4, 0.5, 1.0}.
"""

from __future__ import annotations

import pandas as pd

import common

TEST = 7
TITLE = "[DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNIx-DFx] initial damping factor x MNI"
THESIS_TABLES = "Table 6.14 (settings), Figures 6.14, 6.15, 6.16 (results)"

FULL = dict(robots=common.ALL_ROBOTS, mni=[10, 15, 20, 25, 30, 40, 50, 100],
            idf=[0.001, 0.01, 0.1, 0.2, 0.3, 0.4, 0.5, 1.0], n_targets=200)
QUICK = dict(robots=("PA10",), mni=[10, 20, 50], idf=[0.01, 0.3, 1.0], n_targets=64)
GAIN = 2.0
CONFIG = "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI{mni}-DF{idf:g}-G{gain:g}"


def settings(ctx):
    s = ctx.pick(FULL, QUICK)
    return dict(config=CONFIG, robots=" ".join(s["robots"]), mni=s["mni"],
                initial_damping=s["idf"], damping_gain=GAIN, targets=f"RND{s['n_targets']}",
                start="PCL1", tolerance="10 mm / 1 deg")


def run(ctx) -> pd.DataFrame:
    s = ctx.pick(FULL, QUICK)
    rows = []
    for robot in s["robots"]:
        ctx.log(f"test 7: {robot} {len(s['mni'])} x {len(s['idf'])} grid")
        for mni in s["mni"]:
            for idf in s["idf"]:
                cfg = CONFIG.format(mni=mni, idf=idf, gain=GAIN)
                _, st = common.run_config(ctx, robot, cfg, s["n_targets"],
                                          **common.THESIS_TOL)
                rows.append(common.row(TEST, f"{robot}-DLS(ADF)-MNI{mni}-IDF{idf:g}", robot,
                                       f"MNI={mni}, IDF={idf:g}", st, mni=mni,
                                       initial_damping=idf))
    return pd.DataFrame(rows)


def figures(ctx, df):
    pyplot = common.plt()
    if pyplot is None:
        return []
    robots = list(dict.fromkeys(df.robot))
    fig, axes = pyplot.subplots(1, len(robots), figsize=(4.6 * len(robots), 3.8),
                                squeeze=False)
    for ax, robot in zip(axes[0], robots):
        sub = df[df.robot == robot]
        for i, (mni, g) in enumerate(sub.groupby("mni")):
            g = g.sort_values("initial_damping")
            ax.plot(g.initial_damping, g.success_pct, "-o", ms=3, color=f"C{i}",
                    label=f"MNI {mni}")
        ax.set_xscale("log")
        ax.set_title(robot)
        ax.set_xlabel("initial damping factor")
        ax.set_ylabel("success (%)")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle("Test 7 (Figs. 6.14-6.16): DLS(ADF), VJM(TM), gain 2.0: success vs initial "
                 "damping factor and MNI", fontsize=10)
    return [common.save_figure(ctx, fig, "test07_fig6_14-16_dls_adf.png")]
