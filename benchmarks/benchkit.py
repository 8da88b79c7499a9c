"""Helpers shared by the benchmark scripts (``benchmarks/*.py`` and ``benchmarks/thesis/*.py``).

* targets: :func:`random_targets` (FK of uniform random in-limit configurations of a seed);
* verification: :func:`recheck` (claimed successes re-judged from the returned ``q`` by jaxik's
  forward kinematics and the true pose error, never by the solver's own flag);
* timing: :func:`timed_call` and :func:`first_and_best` (first call, then the best of
  repeats; after ``block_until_ready``), :func:`count_compiles` (XLA compilations during a
  block);
* memory: :func:`peak_rss_mib`, :func:`rss_mib`, :func:`release_host_memory`;
* machine: :func:`load_average`, :func:`cpu_model`, :func:`machine_info`, :func:`machine_line`;
* tables: :func:`format_table` (aligned text) and :func:`format_markdown` of rows under
  ``(header, format spec)`` columns, :func:`markdown_table` / :func:`markdown_row` of cells,
  :func:`frame_markdown` (a pandas DataFrame), :func:`write_csv`.

The scripts run as ``python benchmarks/NAME.py`` find this module on ``sys.path[0]``; the
thesis scripts' ``common.py`` and the scripts the tests load by path put this folder there.
The package never imports it.

Only the standard library and numpy are imported here at import time. jax and jaxik are
imported inside the functions that use them, so that a script can choose the precision
(``jax_enable_x64``) and XLA's flags before jax starts, and so that ``thesis/make_results.py``,
which needs only pandas, can use the table helpers without jax.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime
import math
import os
import platform
import sys
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

#: the strict criterion of the benchmarks: 1e-6 m position distance, 1e-6 rad rotation angle
STRICT = (1e-6, 1e-6)


# ---------------------------------------------------------------------- targets
def random_targets(chain, n, seed: int, *, ee=0, return_q: bool = False):
    """``(n, 4, 4)`` reachable targets: ``jaxik.fk(chain, chain.random_q((n,), seed), ee)``
    (uniform random configurations within the chain's nominal limits), as a contiguous numpy
    array (float64 when x64 is enabled). With ``return_q``: ``(q, T)``."""
    import jaxik

    q = chain.random_q((int(n),), seed=seed)
    T = np.ascontiguousarray(np.asarray(jaxik.fk(chain, q, ee)))
    return (q, T) if return_q else T


# ---------------------------------------------------------------------- verification
def recheck(chain, q, T_target, claimed=None, pos_tol: float = STRICT[0],
            rot_tol: float = STRICT[1], *, criterion: str = "geodesic", metric=None, ee=0,
            require_in_range: bool = True, range_tol: float = 1e-12) -> dict:
    """Re-judge returned configurations ``q`` (..., dof) against ``T_target`` (..., 4, 4),
    independently of any solver's success flag: both cast to float64 (so the check runs in
    float64 where x64 is enabled, as in every script that re-checks), jaxik's forward
    kinematics of ``q`` at end-effector ``ee``, then jaxik's success criterion ``criterion``
    (``"geodesic"``: position distance and rotation angle of ``R_a R_d^T``; ``"thesis"``: per
    coordinate and per axis) at ``pos_tol`` (m) / ``rot_tol`` (rad) on what ``metric``
    (single-frame) constrains (None: the full pose); with ``require_in_range`` every limited
    joint must also lie within its limits (+- ``range_tol``). Rows of ``q`` with a non-finite
    value fail (they are not passed to FK, which refuses them).

    ``claimed`` (default: every row) are the successes some solver reported. Returns a dict of
    numpy arrays of the batch shape: ``claimed``, ``finite``, ``pos_err`` / ``rot_err`` (the
    true pose error: distance in m and rotation angle in rad, whatever the criterion; inf
    where ``q`` is not finite), ``pose_ok`` (the pose criterion alone), ``in_range``,
    ``passes`` (pose, and range where required), ``verified`` (claimed and passes); and the
    numbers ``false`` (claims that fail), ``false_range`` (of those, the ones whose pose
    passes: a limited joint out of range only) and ``range_excess`` (the largest distance of a
    claimed answer's limited joint outside its limits, 0 when none is)."""
    import jaxik
    from jaxik.metrics.success import pose_errors, success_criterion

    q = np.asarray(q, np.float64)
    T = np.asarray(T_target, np.float64)
    batch = q.shape[:-1]
    claimed = (np.ones(batch, bool) if claimed is None
               else np.broadcast_to(np.asarray(claimed, bool).reshape(batch), batch))
    finite = np.all(np.isfinite(q), axis=-1)
    q_safe = np.where(finite[..., None], q, np.asarray(chain.midrange(), np.float64))
    T_fk = np.asarray(jaxik.fk(chain, q_safe, ee))
    crit = success_criterion(criterion, T_fk, T, pos_tol, rot_tol, metric=metric)
    pose_ok = finite & np.asarray(crit.success, bool).reshape(batch)
    dist, angle = (np.asarray(x, np.float64) for x in pose_errors(T_fk, T))
    pos_err = np.where(finite, dist, np.inf)
    rot_err = np.where(finite, angle, np.inf)

    lim = np.asarray(chain.limited, bool)
    lo = np.asarray(chain.lower, np.float64)
    hi = np.asarray(chain.upper, np.float64)
    inside = (q >= lo - range_tol) & (q <= hi + range_tol)
    in_range = finite & np.all(inside | ~lim, axis=-1)
    passes = pose_ok & in_range if require_in_range else pose_ok
    out_by = np.where(lim & finite[..., None], np.maximum(np.maximum(lo - q, q - hi), 0.0), 0.0)
    excess = out_by.max(-1) if q.shape[-1] else np.zeros(batch)
    return dict(claimed=claimed, finite=finite, pos_err=pos_err, rot_err=rot_err,
                pose_ok=pose_ok, in_range=in_range, passes=passes, verified=claimed & passes,
                false=int(np.sum(claimed & ~passes)),
                false_range=int(np.sum(claimed & pose_ok & ~passes)),
                range_excess=float(excess[claimed].max()) if claimed.any() else 0.0)


# ---------------------------------------------------------------------- timing
def _block(out):
    import jax

    jax.block_until_ready(jax.tree_util.tree_leaves(out))
    return out


def timed_call(fn):
    """``(fn(), seconds)``: the wall time (``time.perf_counter``) of one call, until
    ``jax.block_until_ready`` of every leaf of its result returns."""
    t0 = time.perf_counter()
    out = _block(fn())
    return out, time.perf_counter() - t0


def first_and_best(fn, repeat: int = 1):
    """Call ``fn()`` once (the first call: compilation included), then ``repeat`` more times,
    each timed by :func:`timed_call`. Returns ``(result of the last call, first_s, best_s)``
    (``best_s`` is inf when ``repeat`` is 0)."""
    out, first = timed_call(fn)
    best = math.inf
    for _ in range(int(repeat)):
        out, t = timed_call(fn)
        best = min(best, t)
    return out, first, best


@dataclasses.dataclass
class CompileCount:
    """What :func:`count_compiles` saw: ``count`` XLA backend compilations and ``seconds``, the
    trace + lower-to-MLIR + backend-compile time of the compilations (filled in when the
    ``with`` block ends)."""

    count: int = 0
    seconds: float = 0.0


class _CompileTotals:
    """Process-wide totals from ``jax.monitoring``'s ``/jax/core/compile/*`` duration events
    (one listener, registered on first use)."""

    EVENTS = ("/jax/core/compile/jaxpr_trace_duration",
              "/jax/core/compile/jaxpr_to_mlir_module_duration",
              "/jax/core/compile/backend_compile_duration")

    def __init__(self):
        import jax.monitoring

        self.count = 0
        self.seconds = 0.0
        jax.monitoring.register_event_duration_secs_listener(self._listen)

    def _listen(self, event, duration, **kwargs):
        if event in self.EVENTS:
            self.seconds += duration
            self.count += event == self.EVENTS[-1]


_TOTALS: _CompileTotals | None = None


@contextlib.contextmanager
def count_compiles():
    """``with count_compiles() as c: ...``: afterwards ``c.count`` is the number of XLA
    compilations during the block (in any thread) and ``c.seconds`` their time
    (:class:`CompileCount`). A call that compiled nothing has ``c.count == 0``."""
    global _TOTALS
    if _TOTALS is None:
        _TOTALS = _CompileTotals()
    c = CompileCount()
    n0, s0 = _TOTALS.count, _TOTALS.seconds
    try:
        yield c
    finally:
        c.count = _TOTALS.count - n0
        c.seconds = _TOTALS.seconds - s0


# ---------------------------------------------------------------------- memory
def proc_status_mib(field: str) -> float:
    """A memory field of ``/proc/self/status`` (``VmRSS``, ``VmHWM``, ...) in MiB; nan where
    there is none (not Linux)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024.0  # kB
    except (OSError, ValueError, IndexError):
        pass
    return float("nan")


def rss_mib() -> float:
    """Current resident set size of this process (MiB, ``VmRSS``); nan where unknown."""
    return proc_status_mib("VmRSS")


def peak_rss_mib() -> float:
    """Peak resident set size of this process so far (MiB): ``VmHWM`` (Linux; reset by
    ``exec``), else ``ru_maxrss`` (KiB on Linux, bytes on macOS); nan where neither exists."""
    peak = proc_status_mib("VmHWM")
    if not math.isnan(peak):
        return peak
    try:
        import resource
    except ImportError:
        return float("nan")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0


def release_host_memory() -> None:
    """``gc.collect()``, then glibc's ``malloc_trim(0)``, so that freed heap goes back to the
    OS before a memory measurement (elsewhere the RSS may still include freed heap)."""
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc
        pass


# ---------------------------------------------------------------------- machine
def load_average() -> tuple:
    """The 1, 5 and 15 minute load averages (nan where the platform has none)."""
    try:
        return tuple(os.getloadavg())
    except (AttributeError, OSError):
        return (float("nan"),) * 3


def load1() -> float:
    """The 1-minute load average (nan where the platform has none)."""
    return load_average()[0]


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; else ``platform.processor()`` or the machine
    type)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.lower().startswith(("model name", "hardware", "cpu model")):
                    name = line.split(":", 1)[1].strip()
                    if name:
                        return name
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(package: str) -> str | None:
    try:
        import importlib.metadata

        return importlib.metadata.version(package)
    except Exception:  # not installed, or no metadata
        return None


def machine_info(*packages: str) -> dict:
    """What a benchmark result was measured on: date, platform, CPU model (``processor``),
    ``cpu_count``, ``load_avg`` (1/5/15 min), python, jax, jaxlib, numpy, jaxik, the versions of
    ``packages`` (None where not installed), jax's first ``device`` and device count, ``x64``
    (whether float64 is enabled) and this process's ``peak_rss_mb`` (MiB) so far."""
    import jax

    import jaxik

    devs = jax.devices()
    info = dict(date=datetime.datetime.now().isoformat(timespec="seconds"),
                platform=platform.platform(), processor=cpu_model(), cpu_count=os.cpu_count(),
                load_avg=[round(x, 2) for x in load_average()],
                python=platform.python_version(), jax=jax.__version__,
                jaxlib=_version("jaxlib"), numpy=np.__version__)
    info.update({p: _version(p) for p in packages})
    info.update(jaxik=jaxik.__version__,
                device=f"{devs[0].platform}:{getattr(devs[0], 'device_kind', '')}",
                n_devices=len(devs), x64=bool(jax.config.jax_enable_x64),
                peak_rss_mb=round(peak_rss_mib()))
    return info


def machine_line(info: dict | None = None) -> str:
    """One line for a benchmark's header: CPU model, cores, load average, python, jax (and its
    devices), numpy and jaxik versions, x64. ``info``: a :func:`machine_info` dict (default:
    measured now)."""
    m = machine_info() if info is None else info
    la = " ".join(f"{x:.2f}" for x in m["load_avg"])
    return (f"{m['processor']}, {m['cpu_count']} cores, load average {la}; python "
            f"{m['python']}, jax {m['jax']} ({m.get('n_devices', 1)} x {m['device']}), numpy "
            f"{m['numpy']}, jaxik {m['jaxik']}, x64 {'on' if m['x64'] else 'off'}")


# ---------------------------------------------------------------------- tables
def format_cell(v) -> str:
    """A compact table cell: empty for None and non-finite floats, integral floats without
    decimals, else 4 decimals below 1, 3 below 100 and 1 above; anything else ``str``."""
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if not math.isfinite(v):
            return ""
        if abs(v - round(v)) < 1e-9 and abs(v) < 1e9:
            return f"{int(round(v))}"
        a = abs(v)
        return f"{v:.4f}" if a < 1 else f"{v:.3f}" if a < 100 else f"{v:.1f}"
    return str(v)


def _cell(v, spec) -> str:
    if v is None:
        return ""
    if callable(spec):
        return spec(v)
    if isinstance(v, (float, np.floating)) and np.isnan(v):
        return "nan"
    return format(v, spec)


def _values(columns, row):
    if isinstance(row, Mapping):
        return [row.get(c[2] if len(c) > 2 else c[0]) for c in columns]
    return row


def format_rows(columns, rows) -> list:
    """The cells (strings) of ``rows`` for ``columns``, a list of ``(header, spec)`` or
    ``(header, spec, key)``: ``spec`` a format spec such as ``".2f"`` or ``",.0f"`` (``""`` for
    text) or a function of the value. A row is a sequence in column order or a dict (its
    ``key``, default the header; missing keys are None). None prints empty, a float nan as
    ``nan``."""
    return [[_cell(v, c[1]) for v, c in zip(_values(columns, row), columns)] for row in rows]


def format_table(columns, rows) -> str:
    """Aligned text: a header line, a rule of dashes, one line per row (:func:`format_rows`).
    Columns whose spec is ``""`` are left-aligned text, all others right-aligned."""
    cells = format_rows(columns, rows)
    widths = [max([len(c[0])] + [len(r[i]) for r in cells]) for i, c in enumerate(columns)]

    def line(vals):
        return " ".join(v.ljust(w) if c[1] == "" else v.rjust(w)
                        for v, w, c in zip(vals, widths, columns)).rstrip()

    hdr = line([c[0] for c in columns])
    return "\n".join([hdr, "-" * len(hdr)] + [line(r) for r in cells])


def markdown_row(cells) -> str:
    """One markdown table line: the cells made ``str``, ``|`` escaped."""
    return "| " + " | ".join(str(c).replace("|", "\\|") for c in cells) + " |"


def markdown_table(header, rows) -> str:
    """A GitHub markdown table (no trailing newline) of ``rows`` (sequences of cells,
    :func:`markdown_row`) under ``header``; with no rows, the header and its rule line (to
    print rows one by one as they come)."""
    return "\n".join([markdown_row(header), "|" + "|".join("---" for _ in header) + "|"]
                     + [markdown_row(r) for r in rows])


def format_markdown(columns, rows) -> str:
    """:func:`markdown_table` of ``rows`` formatted for ``columns`` as :func:`format_table`
    does (:func:`format_rows`), the headers from ``columns``."""
    return markdown_table([c[0] for c in columns], format_rows(columns, rows))


def frame_markdown(df, columns=None, cell=format_cell) -> str:
    """:func:`markdown_table` of a pandas DataFrame: ``columns`` (those of ``df`` in that order;
    default all), every value through ``cell`` (default :func:`format_cell`)."""
    cols = list(df.columns if columns is None else [c for c in columns if c in df.columns])
    return markdown_table(cols, [[cell(r[c]) for c in cols] for _, r in df.iterrows()])


def write_csv(path, header, rows) -> Path:
    """Write ``rows`` (sequences in ``header`` order, or dicts: their ``header`` keys) as CSV
    under the header line, creating the folder. Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            w.writerow([r[k] for k in header] if isinstance(r, Mapping) else r)
    return path
