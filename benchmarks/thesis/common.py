"""Shared machinery of the thesis experiments (thesis chapter 6, section 6.2).

* :class:`Context`: the options of one ``run.py`` invocation (quick or full sizes, output
  directory, progress log);
* :func:`targets`: the RNDn target poses of a robot (end-effector poses of ``n`` uniform random
  in-limit configurations, one fixed seed for every test, 6.1.8);
* :func:`run_config` / :func:`run_multistart`: one configuration over a target set, timed after
  the compile (:func:`timed`), summarised in the thesis's columns (:func:`summarize`);
* :func:`verify`: every claimed success re-checked from the returned ``q`` with forward
  kinematics by :func:`benchkit.recheck` (jaxik's success criterion, on the parts the metric
  declares); a claim that fails the re-check is counted as a failure and reported
  (``recheck_failed`` column and a log line);
* :func:`write_table`: CSV + markdown under ``out/``; :func:`plt` and :func:`save_figure`:
  optional matplotlib figures.

The helpers every benchmark shares (targets, re-check, compile counting, memory, machine
line, tables) live in ``benchmarks/benchkit.py``; this module puts that folder on
``sys.path``.

Timing in a batched engine
--------------------------
The thesis times each target on its own (per-iteration time, total time per target). jaxik
solves the whole target set in one batch, so the wall time of the batch is what is measured:

* ``wall_s``: wall time of the batch, measured on a call that compiled nothing (the call is
  repeated until no XLA compilation happens inside it, see :func:`timed`); ``first_call_s`` is
  the first call, compile included;
* ``amortised_ms_per_target`` = ``wall_s / N``;
* ``avg_iter_time_ms`` = ``wall_s / (total iterations of all targets)``: the amortised cost of one
  lane-iteration in the batch (the thesis's "Average Iteration Time" is the sequential cost of
  one iteration of one target);
* ``time_mean_ms`` / ``time_median_ms`` / ``time_mse``: per-target *estimates*
  ``iterations_i * avg_iter_time_ms`` (so ``time_mean_ms == amortised_ms_per_target``); the
  batch does not give a per-target clock.

``it_sd`` is the sample standard deviation of the iteration counts and ``it_mse`` / ``time_mse``
the standard error of the mean (``sd / sqrt(N)``), which is what the thesis's tables call "MSE"
(e.g. Table 6.10: mean 34.7 iterations, "MSE" 0.69 over 1000 targets).
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import sys
import time
from typing import Any, Callable

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:   # benchmarks/: benchkit, the shared helpers
    sys.path.insert(0, str(HERE.parent))

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import benchkit  # noqa: E402
import jaxik  # noqa: E402
from jaxik import solve_batch  # noqa: E402
from jaxik.solvers import SolverConfig, make_config  # noqa: E402

DEFAULT_OUT = HERE / "out"

#: thesis manipulator names (6.1.4) -> jaxik robot names
ROBOTS = {"PUMA": "puma", "PA10": "pa10", "PR2ARM": "pr2_right_arm", "EXO": "exo"}
ALL_ROBOTS = tuple(ROBOTS)
#: seed of every RNDn target set: RND100 and RND200 are the first 100 / 200 targets of RND1000
#: (``Chain.random_q`` draws row by row)
TARGET_SEED = 6
#: the thesis's precision of Tests 2-10 (6.1.10): 10 mm per coordinate, 1 degree per axis
THESIS_TOL = dict(pos_tol=0.01, rot_tol=math.radians(1.0))

#: columns of every result table, in order (the published tables' names where they apply)
COLUMNS = ["test", "key", "thesis_key", "robot", "setting", "n_targets", "success_pct",
           "recheck_failed", "in_range_pct", "reached_pct", "avg_iter_time_ms", "it_min",
           "it_max", "it_mean",
           "it_median", "it_sd", "it_mse", "time_mean_ms", "time_median_ms", "time_mse",
           "amortised_ms_per_target", "wall_s", "first_call_s"]


# ---------------------------------------------------------------------- timing
def timed(fn: Callable[[], Any], max_calls: int = 4):
    """Call ``fn`` until a call compiles nothing (:func:`benchkit.count_compiles`); return
    ``(result, wall_s, first_call_s, warm)`` where ``wall_s`` is the time of the last call and
    ``warm`` says whether it compiled nothing (False only when ``max_calls`` calls all
    compiled)."""
    first = None
    for _ in range(max_calls):
        with benchkit.count_compiles() as compiled:
            res, wall = benchkit.timed_call(fn)
        if first is None:
            first = wall
        if compiled.count == 0:
            return res, wall, first, True
    return res, wall, first, False


# ---------------------------------------------------------------------- context
@dataclasses.dataclass
class Context:
    """Options of one run: ``quick`` (reduced sizes), ``out`` (directory), ``figures``."""

    out: pathlib.Path = DEFAULT_OUT
    quick: bool = False
    figures: bool = True
    t_start: float = dataclasses.field(default_factory=time.perf_counter)

    def log(self, msg: str) -> None:
        el = time.perf_counter() - self.t_start
        print(f"[{el:7.1f}s] {msg}", file=sys.stderr, flush=True)

    def pick(self, full, quick):
        """``quick`` in a quick run, ``full`` otherwise."""
        return quick if self.quick else full


# ---------------------------------------------------------------------- robots and targets
_CHAINS: dict = {}
_TARGETS: dict = {}


def chain(robot: str):
    """The jaxik chain of a thesis manipulator name (``"PUMA"``, ``"PA10"``, ``"PR2ARM"``,
    ``"EXO"``)."""
    if robot not in _CHAINS:
        _CHAINS[robot] = jaxik.load_robot(ROBOTS[robot])
    return _CHAINS[robot]


def targets(robot: str, n: int, seed: int = TARGET_SEED) -> np.ndarray:
    """RNDn (6.1.8): end-effector poses ``(n, 4, 4)`` of ``n`` uniform random in-limit
    configurations of ``robot``, drawn with ``seed`` (float64; :func:`benchkit.random_targets`,
    kept for reuse across tests)."""
    key = (robot, int(n), int(seed))
    if key not in _TARGETS:
        _TARGETS[key] = benchkit.random_targets(chain(robot), n, seed)
    return _TARGETS[key]


# ---------------------------------------------------------------------- statistics
def verify(ch, T, res, config, **overrides) -> np.ndarray:
    """Re-check every claimed success of ``res`` from its ``q``: :func:`benchkit.recheck`
    (forward kinematics and jaxik's success criterion) with the run's criterion, tolerances,
    metric, end-effector and joint-range requirement (``config`` and ``overrides`` as given to
    the solver). Returns the per-target booleans ``claimed & re-checked``."""
    cfg = make_config(config, **overrides)
    return benchkit.recheck(ch, res.q, T, np.asarray(res.success, bool).reshape(-1),
                            cfg.pos_tol, cfg.rot_tol, criterion=cfg.criterion,
                            metric=cfg.metric, ee=cfg.ee,
                            require_in_range=cfg.in_range_required)["verified"]


def summarize(res, wall: float, first: float, verified=None) -> dict:
    """The thesis's columns (module docstring) of one IK result over N targets. ``verified``
    (:func:`verify`): the claims that passed the FK re-check; ``success_pct`` counts only
    those and ``recheck_failed`` the claims that did not."""
    claimed = np.asarray(res.success, bool)
    success = claimed if verified is None else np.asarray(verified, bool).reshape(claimed.shape)
    reached = np.asarray(res.reached, bool)
    in_range = np.asarray(res.in_range, bool)
    it = np.asarray(res.iterations, np.float64)
    n = len(it)
    total = float(it.sum())
    per_it = wall / total if total > 0 else float("nan")
    t_ms = it * per_it * 1e3
    sd = float(it.std(ddof=1)) if n > 1 else float("nan")
    tsd = float(t_ms.std(ddof=1)) if n > 1 else float("nan")
    return dict(
        n_targets=n,
        success_pct=100.0 * success.mean(),
        recheck_failed=int(np.sum(claimed & ~success)),
        in_range_pct=100.0 * (reached & in_range).mean(),
        reached_pct=100.0 * reached.mean(),
        avg_iter_time_ms=per_it * 1e3,
        it_min=int(it.min()), it_max=int(it.max()), it_mean=float(it.mean()),
        it_median=float(np.median(it)), it_sd=sd, it_mse=sd / math.sqrt(n),
        time_mean_ms=float(t_ms.mean()), time_median_ms=float(np.median(t_ms)),
        time_mse=tsd / math.sqrt(n),
        amortised_ms_per_target=wall / n * 1e3, wall_s=wall, first_call_s=first,
    )


def row(test: int, key: str, robot: str, setting: str, stats: dict,
        thesis_key: str | None = None, **extra) -> dict:
    """One table row: identification columns + :func:`summarize` stats + extras."""
    r = dict(test=test, key=key, thesis_key=key if thesis_key is None else thesis_key,
             robot=robot, setting=setting)
    r.update(stats)
    r.update(extra)
    return r


#: targets per :func:`solve_batch` chunk: every target of a thesis set (RND1000, RND200,
#: RND100) in one chunk; the host runner compacts finished lanes on its fixed size ladder.
CHUNK = 1024


def schedule(config: str, **overrides) -> dict:
    """The :func:`solve_batch` schedule keywords for ``config`` (see :data:`CHUNK`)."""
    return dict(chunk_size=CHUNK)


def run_config(ctx: Context, robot: str, config: str, n: int, **overrides):
    """Solve RNDn of ``robot`` with ``config`` (a thesis key) from the thesis start
    ``q0 = q_l + 0.3 (q_h - q_l)`` (6.1.11, the solver default) with :func:`solve_batch`
    (working sets: :func:`schedule`); returns ``(IKResult, stats)``."""
    T = targets(robot, n)
    ch = chain(robot)
    kw = {**schedule(config, **overrides), **overrides}
    res, wall, first, _ = timed(lambda: solve_batch(ch, T, config=config, **kw))
    return res, _checked(ctx, robot, config, res, wall, first,
                         verify(ch, T, res, config, **overrides))


_CONFIG_FIELDS = frozenset(f.name for f in dataclasses.fields(SolverConfig))


def run_multistart(ctx: Context, robot: str, config: str, n: int, strategy: str, **kw):
    """Solve RNDn of ``robot`` with :func:`jaxik.multistart_solve` (``strategy`` such as
    ``"serial:3"`` or ``"kdtree:10"``); returns ``(IKResult, stats)``."""
    T = targets(robot, n)
    ch = chain(robot)
    res, wall, first, _ = timed(
        lambda: jaxik.multistart_solve(ch, T, strategy=strategy, config=config, **kw))
    # the re-check needs the configuration's fields only (not the start q0, the bank, ...)
    fields = {k: v for k, v in kw.items() if k in _CONFIG_FIELDS}
    return res, _checked(ctx, robot, f"{config}@{strategy}", res, wall, first,
                         verify(ch, T, res, config, **fields))


def _checked(ctx: Context, robot: str, label: str, res, wall, first, verified) -> dict:
    stats = summarize(res, wall, first, verified)
    if stats["recheck_failed"]:
        ctx.log(f"WARNING {robot} {label}: {stats['recheck_failed']} claimed successes fail "
                f"the forward-kinematics re-check and are counted as failures")
    return stats


#: compiled solvers are kept by jax for reuse across tests (Tests 2-5 and 7-10 share
#: configurations); at ~50 MB per compiled configuration a full run would hold several GB,
#: so the caches are dropped whenever the process grows beyond this
RSS_LIMIT_MB = 2500.0


def release_memory(ctx: Context, force: bool = False) -> None:
    """Drop jax's compiled-code caches when the process holds more than
    :data:`RSS_LIMIT_MB` (or ``force``)."""
    rss = benchkit.rss_mib()
    if force or rss > RSS_LIMIT_MB:
        jax.clear_caches()
        benchkit.release_host_memory()
        ctx.log(f"dropped jax caches at {rss:.0f} MB resident -> {benchkit.rss_mib():.0f} MB")


# ---------------------------------------------------------------------- machine / output
def machine_info() -> dict:
    """:func:`benchkit.machine_info` with the pandas version."""
    return benchkit.machine_info("pandas")


TIMING_NOTE = (
    "Timing: the whole target set is solved as one batch (jaxik.solve_batch / "
    "multistart_solve), timed on a call that compiled nothing. `amortised_ms_per_target` = "
    "batch wall time / N; `avg_iter_time_ms` = batch wall time / total iterations (amortised "
    "cost of one lane-iteration, not the sequential per-iteration time of the thesis); "
    "`time_mean_ms`, `time_median_ms`, `time_mse` are per-target estimates iterations_i x "
    "avg_iter_time_ms. `it_mse` / `time_mse` are standard errors of the mean (sd / sqrt(N)), "
    "the thesis's \"MSE\". `success_pct` counts only claims that pass a forward-kinematics "
    "re-check of the returned q (benchkit.recheck: jaxik's FK and success criterion); "
    "`recheck_failed`: claims that "
    "did not. `in_range_pct`: pose reached with every limited joint in range; "
    "`reached_pct`: pose reached (joint limits ignored); `success_pct`: the test's success "
    "definition. Working sets: all N targets at once; the tail is compacted to 256 lanes "
    "only for MNI > 100 (see common.schedule), so up to MNI 100 a batch lasts as long as its "
    "slowest target.")


def write_table(ctx: Context, module, df: pd.DataFrame, elapsed: float) -> pathlib.Path:
    """Write ``testNN.csv``, ``testNN.md`` and ``testNN.json`` (settings, machine, run time)
    under ``ctx.out``; returns the CSV path."""
    ctx.out.mkdir(parents=True, exist_ok=True)
    nn = f"test{module.TEST:02d}"
    cols = [c for c in COLUMNS if c in df.columns] + [c for c in df.columns if c not in COLUMNS]
    df = df[cols]
    csv = ctx.out / f"{nn}.csv"
    df.to_csv(csv, index=False)
    info = dict(test=module.TEST, title=module.TITLE, thesis=module.THESIS_TABLES,
                quick=ctx.quick, elapsed_s=round(elapsed, 2), settings=module.settings(ctx),
                machine=machine_info())
    (ctx.out / f"{nn}.json").write_text(json.dumps(info, indent=2, default=str) + "\n")
    show = [c for c in cols if c not in ("test", "thesis_key", "first_call_s")]
    md = [f"# Test {module.TEST}: {module.TITLE}", "",
          f"Mirrors thesis {module.THESIS_TABLES}. "
          f"{'QUICK run (reduced sizes). ' if ctx.quick else ''}"
          f"Run time of this test: {elapsed:.1f} s.", "",
          "Settings: " + "; ".join(f"{k}: {v}" for k, v in module.settings(ctx).items()), "",
          TIMING_NOTE, "",
          "Machine: " + ", ".join(f"{k}={v}" for k, v in info["machine"].items()), "",
          benchkit.frame_markdown(df, show) + "\n"]
    (ctx.out / f"{nn}.md").write_text("\n".join(md))
    return csv


def write_report(ctx: Context, name: str, lines) -> pathlib.Path:
    """A test's own report (markdown ``lines``) as ``ctx.out / name``; make_results.py merges
    ``testNN_report.md`` into its section."""
    ctx.out.mkdir(parents=True, exist_ok=True)
    path = ctx.out / name
    path.write_text("\n".join(lines) + "\n")
    return path


# ---------------------------------------------------------------------- figures
def plt():
    """``matplotlib.pyplot`` with the Agg backend, or None when matplotlib (the optional
    ``plot`` extra) is not installed."""
    try:
        import matplotlib
    except ImportError:
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as pyplot

    return pyplot


def save_figure(ctx: Context, fig, name: str) -> pathlib.Path:
    ctx.out.mkdir(parents=True, exist_ok=True)
    path = ctx.out / name
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    fig.clf()
    import matplotlib.pyplot as pyplot

    pyplot.close(fig)
    return path


def curves(ctx: Context, df: pd.DataFrame, x: str, panels, name: str, title: str,
           group: str = "robot", logx: bool = False, xlabel: str | None = None,
           linestyles=None):
    """Line figure: one panel per ``(column, label)`` of ``panels``, one line per ``group``
    value, ``x`` on the horizontal axis (``logx``: symmetric log, so 0 can be shown)."""
    pyplot = plt()
    if pyplot is None:
        return None
    fig, axes = pyplot.subplots(1, len(panels), figsize=(4.6 * len(panels), 3.8), squeeze=False)
    for ax, (col, label) in zip(axes[0], panels):
        cols = [col] if isinstance(col, str) else list(col)
        for gi, (g, sub) in enumerate(df.groupby(group, sort=False)):
            sub = sub.sort_values(x)
            for ci, c in enumerate(cols):
                ls = (linestyles or ["-", "--", ":"])[ci % 3]
                lab = str(g) if len(cols) == 1 else f"{g} {c}"
                ax.plot(sub[x], sub[c], ls, marker="o", ms=3, color=f"C{gi}", label=lab)
        if logx:
            xs = np.asarray(df[x], float)
            pos = xs[xs > 0]
            ax.set_xscale("symlog", linthresh=float(pos.min()) if len(pos) else 1.0)
        ax.set_xlabel(xlabel or x)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    return save_figure(ctx, fig, name)


def bars(ctx: Context, df: pd.DataFrame, category: str, panels, name: str, title: str,
         group: str = "robot"):
    """Grouped bar figure: one panel per ``(column, label)``, bars of ``category`` per
    ``group`` value."""
    pyplot = plt()
    if pyplot is None:
        return None
    cats = list(dict.fromkeys(df[category]))
    groups = list(dict.fromkeys(df[group]))
    fig, axes = pyplot.subplots(len(panels), 1, figsize=(max(6.0, 0.55 * len(cats) *
                                                            len(groups) ** 0.5 + 3), 3.2 *
                                                        len(panels)), squeeze=False)
    w = 0.8 / max(len(groups), 1)
    for ax, (col, label) in zip(axes[:, 0], panels):
        for gi, g in enumerate(groups):
            sub = df[df[group] == g].set_index(category)
            ys = [float(sub[col].get(c, np.nan)) for c in cats]
            ax.bar(np.arange(len(cats)) + (gi - (len(groups) - 1) / 2) * w, ys, w,
                   label=str(g), color=f"C{gi}")
        ax.set_xticks(np.arange(len(cats)))
        ax.set_xticklabels(cats, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    return save_figure(ctx, fig, name)
