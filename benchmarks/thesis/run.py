"""Run the thesis's experiments (chapter 6): pose projection (6.2, Tests 1-10), trajectory
projection (6.3, Test 11), trajectory generation (6.4, Test 12) and the analytic PR2 arm's
optimal redundancy resolution (6.2.1, Table 6.5, Test 13).

    python benchmarks/thesis/run.py --test all            # full sizes (RND1000 ...)
    python benchmarks/thesis/run.py --quick --test 1 --test 5
    python benchmarks/thesis/run.py --test 3 --out /tmp/thesis_out

Each test writes ``testNN.csv``, ``testNN.md`` and ``testNN.json`` (+ PNG figures when
matplotlib is installed) into ``--out`` (default ``benchmarks/thesis/out``). Progress lines go to
stderr. A quick run writes to ``out/quick`` unless told otherwise (git-ignored).
``--xla-cache DIR`` turns on jax's persistent compilation cache (compile time is never
part of the reported timings, it only shortens the run). Then ``python
benchmarks/thesis/make_results.py`` writes RESULTS.md.
"""

from __future__ import annotations

import argparse
import importlib
import json
import pathlib
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)  # a benchmark script may choose the precision

MODULES = {
    1: "t01_algorithms", 2: "t02_mni_gpm", 3: "t03_joint_limits", 4: "t04_mni_vjm",
    5: "t05_metrics", 6: "t06_dls_cdf", 7: "t07_dls_adf", 8: "t08_mspt", 9: "t09_kdtree",
    10: "t10_kdtree_best", 11: "t11_tps", 12: "t12_tgs", 13: "t13_orr",
}


def parse_tests(values) -> list[int]:
    out = []
    for v in values or ["all"]:
        for tok in str(v).split(","):
            tok = tok.strip().lower()
            if tok == "all":
                out.extend(MODULES)
            elif tok.isdigit() and int(tok) in MODULES:
                out.append(int(tok))
            else:
                raise SystemExit(f"--test: expected 1..{max(MODULES)} or 'all', got {tok!r}")
    return list(dict.fromkeys(out))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--test", action="append", help="test number 1..13, a comma list or "
                    "'all' (repeatable; default all)")
    ap.add_argument("--quick", action="store_true", help="reduced sizes (fewer targets, "
                    "robots and sweep points)")
    ap.add_argument("--out", type=pathlib.Path, default=None,
                    help="output directory (default benchmarks/thesis/out, or out/quick with "
                    "--quick, so a quick run never overwrites the full results)")
    ap.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    ap.add_argument("--xla-cache", type=pathlib.Path, default=None,
                    help="directory for jax's persistent compilation cache")
    args = ap.parse_args(argv)
    tests = parse_tests(args.test)
    if args.out is None:
        args.out = HERE / "out" / "quick" if args.quick else HERE / "out"
    if args.xla_cache is not None:
        jax.config.update("jax_compilation_cache_dir", str(args.xla_cache))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

    import common

    ctx = common.Context(out=args.out, quick=args.quick, figures=not args.no_figures)
    if ctx.figures and common.plt() is None:
        ctx.log("matplotlib is not installed (the 'plot' extra): skipping figures")
        ctx.figures = False
    summary = {}
    t_all = time.perf_counter()
    for n in tests:
        mod = importlib.import_module(MODULES[n])
        ctx.log(f"=== test {n}: {mod.TITLE}")
        t0 = time.perf_counter()
        df = mod.run(ctx)
        elapsed = time.perf_counter() - t0
        csv = common.write_table(ctx, mod, df, elapsed)
        figs = []
        if ctx.figures:
            figs = [p.name for p in mod.figures(ctx, df) if p is not None]
        summary[n] = dict(elapsed_s=round(elapsed, 2), csv=csv.name, figures=figs)
        ctx.log(f"=== test {n} done in {elapsed:.1f} s -> {csv}")
        common.release_memory(ctx)
    total = time.perf_counter() - t_all
    args.out.mkdir(parents=True, exist_ok=True)
    # run_info(.quick).json: per-test entries of every run into this directory (a rerun of one
    # test replaces that test's entry) and the invocations that wrote them
    path = args.out / ("run_info_quick.json" if args.quick else "run_info.json")
    info = json.loads(path.read_text()) if path.exists() and set(tests) != set(MODULES) \
        else {}
    tests_info = {str(k): v for k, v in info.get("tests", {}).items()}
    machine = common.machine_info()
    for n, v in summary.items():
        tests_info[str(n)] = dict(v, finished=machine["date"])
    if "argv" in info and "runs" not in info:  # a file written before "runs" existed
        info["runs"] = [dict(argv=info["argv"], tests=list(info.get("tests", {})),
                             total_s=info.get("total_s"), machine=info.get("machine", {}))]
    runs = info.get("runs", []) + [dict(argv=sys.argv[1:] if argv is None else list(argv),
                                        tests=list(summary), total_s=round(total, 2),
                                        cpu_s=round(time.process_time(), 1),
                                        machine=machine)]
    info = dict(quick=args.quick, tests=dict(sorted(tests_info.items(), key=lambda kv:
                                                    int(kv[0]))),
                total_s=round(sum(v["elapsed_s"] for v in tests_info.values()), 2),
                runs=runs, machine=machine)
    path.write_text(json.dumps(info, indent=2, default=str) + "\n")
    ctx.log(f"all done in {total:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
