"""jaxik's recommended pose-projection settings on seven robots (issue 6, item 4).

    python benchmarks/thesis/best_settings.py             # N = 1000 targets per robot
    python benchmarks/thesis/best_settings.py --quick     # N = 100
    python benchmarks/thesis/best_settings.py --n 5000 --robots puma,pa10 --criteria thesis

For each robot (puma, pa10, pr2_right_arm, exo, panda, ur5, iiwa14) and each success criterion

* ``THESIS``: the thesis's 6.1.10 (10 mm per position coordinate, 1 deg per axis), config key
  ``jaxik.RECOMMENDED_CONFIG + "-THESIS"``;
* ``STRICT``: 1e-6 m position distance and 1e-6 rad rotation angle (geodesic), config key
  ``jaxik.RECOMMENDED_CONFIG + "-STRICT"``;

two rows: jaxik's recommendation (``RECOMMENDED_CONFIG`` with ``seeds=RECOMMENDED_SEEDS``,
both read from the package at run time) and, for comparison, the thesis's Test 10 setting
(``DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI200`` with ``seeds="kdtree:10"``: the 10 nearest seed-bank
configurations tried one after the other with 200 // 10 = 20 iterations each, Table 6.19).
All go through ``jaxik.solve_batch(chain, T, config=..., seeds=...)``, float64.

Targets: FK of ``chain.random_q((N,), seed)`` (reachable, in-limit). Reported: success %,
in-range % (every limited joint within its limits), mean iterations per target (summed over
all trials of the target: the work spent), solves per second (N / wall time of a second,
compiled call on the same targets), the first call's wall time and ``compile_s`` = first -
second call (compilation and tracing; the kd-tree seed bank is loaded or built beforehand
and timed separately as ``bank_s``), and the largest position / rotation error among the
solved targets. Progress on stderr, the table on stdout, CSV and markdown to
``--out`` (default ``benchmarks/thesis/out``) as ``best_settings.{csv,md}``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:   # benchmarks/: benchkit, the shared helpers
    sys.path.insert(0, str(HERE.parent))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import benchkit  # noqa: E402
import jaxik  # noqa: E402
from jaxik.multistart import default_seed_index, parse_strategy  # noqa: E402
from jaxik.solvers.config import parse_config  # noqa: E402

DEFAULT_OUT = HERE / "out"
ROBOTS = ("puma", "pa10", "pr2_right_arm", "exo", "panda", "ur5", "iiwa14")
CRITERIA = ("thesis", "strict")
TEST10_CONFIG = "DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI200"
TEST10_SEEDS = "kdtree:10"
#: the criteria as parse_config should produce them (checked, see _config)
EXPECTED = {"thesis": dict(criterion="thesis", pos_tol=0.01, rot_tol=math.radians(1.0)),
            "strict": dict(criterion="geodesic", pos_tol=1e-6, rot_tol=1e-6)}
COLUMNS = ("robot", "setting", "config", "seeds", "criterion", "n", "success_pct",
           "in_range_pct", "mean_iters", "solves_per_s", "wall_s", "first_call_s", "compile_s",
           "bank_s", "max_pos_err_solved_m", "max_rot_err_solved_rad")


def log(msg: str) -> None:
    print(f"[best_settings {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def _config(base: str, criterion: str) -> str:
    """``base`` with the criterion token appended (``-THESIS``: 10 mm / 1 deg per axis,
    ``-STRICT``: 1e-6 m / 1e-6 rad); checks that parse_config gives the criterion's tolerances
    (a base key that sets its own tolerances conflicts with the token and raises)."""
    key = f"{base}-{criterion.upper()}"
    cfg = parse_config(key)
    for field, want in EXPECTED[criterion].items():
        got = getattr(cfg, field)
        ok = got == want if isinstance(want, str) else math.isclose(float(got), want)
        if not ok:
            raise ValueError(f"config {key!r}: {field} = {got!r}, expected {want!r} for the "
                             f"{criterion} criterion")
    return key


def _bank_seconds(chain, seeds: str) -> float:
    """Load (or build and cache) the kd-tree seed bank a kdtree strategy (or a cascade with a
    kdtree stage) uses, so that the first solve's time is compilation, not bank construction."""
    name, kw = parse_strategy(seeds)
    stages = kw["stages"] if name == "cascade" else [seeds]
    if not any(parse_strategy(st)[0] == "kdtree" for st in stages):
        return 0.0
    t0 = time.perf_counter()
    default_seed_index(chain)
    return time.perf_counter() - t0


def measure(chain, T, setting: str, base: str, seeds: str, criterion: str) -> dict:
    key = _config(base, criterion)
    bank = _bank_seconds(chain, seeds)
    r, first, wall = benchkit.first_and_best(lambda: jaxik.solve_batch(chain, T, config=key,
                                                                       seeds=seeds))
    ok = np.asarray(r.success, bool)
    n = len(ok)
    return dict(robot=chain.name, setting=setting, config=key, seeds=seeds, criterion=criterion,
                n=n, success_pct=100.0 * ok.mean(),
                in_range_pct=100.0 * np.asarray(r.in_range, bool).mean(),
                mean_iters=float(np.mean(r.iterations)), solves_per_s=n / wall, wall_s=wall,
                first_call_s=first, compile_s=max(first - wall, 0.0), bank_s=bank,
                max_pos_err_solved_m=float(np.max(r.pos_err[ok])) if ok.any() else math.nan,
                max_rot_err_solved_rad=float(np.max(r.rot_err[ok])) if ok.any() else math.nan)


#: the printed and markdown table: (header, format spec, row key)
TABLE = [("robot", ""), ("setting", ""), ("criterion", ""),
         ("success %", ".1f", "success_pct"), ("in range %", ".1f", "in_range_pct"),
         ("mean it", ".1f", "mean_iters"), ("solves/s", ".0f", "solves_per_s"),
         ("1st call s", ".1f", "first_call_s"), ("compile s", ".1f", "compile_s"),
         ("max pos err", ".1e", "max_pos_err_solved_m"),
         ("max rot err", ".1e", "max_rot_err_solved_rad")]


def write_outputs(rows, out: Path, info: dict) -> None:
    benchkit.write_csv(out / "best_settings.csv", COLUMNS, rows)
    lines = [
        "# jaxik's recommended settings for pose projection",
        "",
        f"`recommended`: config `{info['rec_config']}` with seeds `{info['rec_seeds']}` "
        f"(`jaxik.RECOMMENDED_CONFIG` / `RECOMMENDED_SEEDS`). `test10`: the thesis's Test 10 "
        f"setting, config `{TEST10_CONFIG}` with seeds `{TEST10_SEEDS}`. Criterion `thesis`: "
        "10 mm per coordinate / 1 deg per axis (key suffix `-THESIS`); `strict`: 1e-6 m / "
        "1e-6 rad geodesic (`-STRICT`).",
        "",
        f"N = {info['n']} targets per robot (FK of `chain.random_q((N,), seed={info['seed']})`), "
        "float64, `jaxik.solve_batch(chain, T, config=..., seeds=...)`.",
        "",
        f"Machine at start: {info['machine_start']}.",
        f"Load at end: {info['load_end']}. The machine is shared: solves/s and compile times "
        "carry the noise of the other jobs that ran at the same time.",
        "",
        benchkit.format_markdown(TABLE, rows),
    ]
    lines += [
        "",
        "Columns: `mean it` iterations per target summed over its trials; `solves/s` N / wall "
        "time of the second call (same targets, compiled); `1st call s` the first call, "
        "`compile s` first minus second (the seed bank was loaded before the first call); "
        "`max pos err` (m) / `max rot err` (rad) the largest errors among the solved targets.",
        "",
    ]
    (out / "best_settings.md").write_text("\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1000, help="targets per robot")
    ap.add_argument("--quick", action="store_true", help="N = 100")
    ap.add_argument("--robots", default=",".join(ROBOTS))
    ap.add_argument("--criteria", default=",".join(CRITERIA), help="thesis,strict")
    ap.add_argument("--no-test10", action="store_true", help="skip the Test 10 rows")
    ap.add_argument("--seed", type=int, default=1, help="seed of the random targets")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    a = ap.parse_args(argv)
    n = 100 if a.quick else a.n
    if n < 1:
        ap.error("--n must be positive")
    robots = [r.strip() for r in a.robots.split(",") if r.strip()]
    for r in robots:
        if r not in jaxik.robot_names():
            ap.error(f"--robots: unknown robot {r!r}")
    criteria = [c.strip().lower() for c in a.criteria.split(",") if c.strip()]
    for c in criteria:
        if c not in CRITERIA:
            ap.error(f"--criteria: unknown criterion {c!r} (choose from {', '.join(CRITERIA)})")
    settings = [("recommended", jaxik.RECOMMENDED_CONFIG, jaxik.RECOMMENDED_SEEDS)]
    if not a.no_test10:
        settings.append(("test10", TEST10_CONFIG, TEST10_SEEDS))
    info = dict(rec_config=jaxik.RECOMMENDED_CONFIG, rec_seeds=jaxik.RECOMMENDED_SEEDS, n=n,
                seed=a.seed, machine_start=benchkit.machine_line())
    print(info["machine_start"])
    print(f"N={n}, recommended: {info['rec_config']} + seeds {info['rec_seeds']}; "
          f"test10: {TEST10_CONFIG} + seeds {TEST10_SEEDS}; float64")
    rows = []
    for name in robots:
        chain = jaxik.load_robot(name)
        T = benchkit.random_targets(chain, n, a.seed)
        for setting, base, seeds in settings:
            for crit in criteria:
                log(f"{name} {setting} {crit}: solving {n} targets")
                r = measure(chain, T, setting, base, seeds, crit)
                rows.append(r)
                log(f"{name} {setting} {crit}: {r['success_pct']:.1f} % solved, "
                    f"{r['solves_per_s']:.0f} solves/s, first call {r['first_call_s']:.1f} s")
    info["load_end"] = " ".join(f"{x:.2f}" for x in benchkit.load_average())
    print(benchkit.format_table(TABLE, rows))
    write_outputs(rows, a.out, info)
    log(f"wrote {a.out / 'best_settings.csv'}, {a.out / 'best_settings.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
