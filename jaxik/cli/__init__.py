"""The ``jaxik`` command line: ``jaxik robots``, ``jaxik fk``, ``jaxik solve``, ``jaxik track``,
``jaxik generate``, ``jaxik reach``, ``jaxik place``.

``main`` is the console-script entry point (``jaxik = "jaxik.cli:main"``); ``python -m
jaxik.cli`` runs it too. The subcommands live in :mod:`jaxik.cli.solve` (batch IK),
:mod:`jaxik.cli.control` (trajectories), :mod:`jaxik.cli.reach` (maps, base placement),
:mod:`jaxik.cli.targets` (target file layouts) and :mod:`jaxik.cli.model` (``--robot`` /
``--urdf``).

The command line runs in float64 and keeps its compiled programs in jax's persistent
compilation cache (:func:`jaxik.enable_compilation_cache`; ``--no-compile-cache`` turns it
off): it is an application, so it may choose; the library itself never changes jax's global
configuration.

A refused input is a usage error that names its flag (``jaxik track: error: argument --dt:
must be > 0, got '0'``, exit status 2; :mod:`jaxik.cli.usage`); rows of target and path
files are counted from 0, as the ``target`` column of the results.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

from ..cache import enable_compilation_cache
from .model import add_model_args, load_model
from .solve import add_solve_parser
from .control import add_control_parsers
from .reach import add_reach_parsers
from .usage import Parser, flag_message

__all__ = ["main", "build_parser"]

#: the commands that compile solver programs (and so use the persistent compilation cache)
_COMPILING = ("solve", "track", "generate", "reach", "place")


def _cmd_robots(args) -> int:
    from ..robots import robot_info, robot_names

    rows = [robot_info(n) for n in robot_names()]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    w = max(len(r["name"]) for r in rows)
    print(f"{'name':<{w}}  dof  rows  end-effectors              title")
    for r in rows:
        ees = ",".join(r["end_effectors"])
        print(f"{r['name']:<{w}}  {r['dof']:>3}  {r['rows']:>4}  {ees:<26} {r['title']}")
    return 0


def _parse_q(text: str, dof: int, deg: bool, chain) -> np.ndarray:
    try:
        vals = [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise ValueError(f"--q must be {dof} numbers separated by spaces or commas, got "
                         f"{text!r}") from None
    if len(vals) != dof:
        raise ValueError(f"--q has {len(vals)} values but robot {chain.name!r} has {dof} joints "
                         f"({', '.join(chain.active_joint_names)})")
    q = np.asarray(vals, dtype=np.float64)
    if not np.all(np.isfinite(q)):
        raise ValueError(f"--q values must be finite, got {text!r}")
    if deg:
        scale = np.array([np.pi / 180 if k == "revolute" else 1.0 for k in chain.active_kinds])
        q = q * scale
    return q


def _cmd_fk(args) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    from ..kinematics import fk
    chain = load_model(args)
    if args.q is None:
        q = chain.midrange()
    else:
        q = _parse_q(args.q, chain.dof, args.deg, chain)
    try:
        ee = chain.ee_index(args.ee)
    except ValueError as exc:
        raise ValueError(f"--ee: {exc}") from None
    T = np.asarray(fk(chain, q, ee=ee))
    if args.json:
        print(json.dumps(dict(robot=chain.name, q=q.tolist(), pose=T.tolist())))
        return 0
    np.set_printoptions(precision=6, suppress=True)
    print(f"robot {chain.name} ({chain.dof} dof), end-effector {chain.ee_names[ee]!r}")
    print("q [rad|m]:", q)
    print("pose (4x4, base frame, metres):")
    print(T)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="jaxik", description="Batched inverse kinematics in JAX.")
    p.add_argument("--no-compile-cache", action="store_true",
                   help="do not keep compiled programs between runs (by default solve, track "
                        "and generate use jax's persistent compilation cache in "
                        "$JAXIK_CACHE_DIR or ~/.cache/jaxik/xla, so a second run starts "
                        "without compiling; JAXIK_NO_COMPILE_CACHE=1 turns it off too)")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("robots", help="list the bundled robots")
    r.add_argument("--json", action="store_true", help="machine-readable output")
    r.set_defaults(func=_cmd_robots, parser=r, flags={})
    f = sub.add_parser("fk", help="forward kinematics of a bundled robot or a URDF chain")
    add_model_args(f)
    f.add_argument("--q", help="joint values, space or comma separated (default: mid-range)")
    f.add_argument("--deg", action="store_true", help="revolute values in --q are degrees")
    f.add_argument("--ee", default=0, help="end-effector index or name (trees)")
    f.add_argument("--json", action="store_true", help="machine-readable output")
    f.set_defaults(func=_cmd_fk, parser=f, flags={"q": "--q", "ee": "--ee"})
    add_solve_parser(sub)
    add_control_parsers(sub)
    add_reach_parsers(sub)
    return p


def main(argv=None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status. A
    refused input raises ``SystemExit(2)`` after printing the usage and a message naming the
    flag (``str()`` of the exception is that message)."""
    args = build_parser().parse_args(argv)
    if args.command in _COMPILING and not args.no_compile_cache and \
            os.environ.get("JAXIK_NO_COMPILE_CACHE", "") in ("", "0"):
        enable_compilation_cache()
    if isinstance(getattr(args, "ee", 0), str) and args.ee.isdigit():
        args.ee = int(args.ee)
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        args.parser.error(flag_message(exc, getattr(args, "flags", {})))


if __name__ == "__main__":
    sys.exit(main())
