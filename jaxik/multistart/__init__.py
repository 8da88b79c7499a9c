"""Multi-start strategies and the IK entry points (thesis Tests 8-10 and the ideas of 6.5).

* :mod:`~jaxik.multistart.plan`: a strategy string parses into a :class:`Plan` of stages;
* :mod:`~jaxik.multistart.starts`: random, seed-bank and half-way-pose starts;
* :mod:`~jaxik.multistart.pick`: scoring, picking a target's winning trial, merging stages;
* :mod:`~jaxik.multistart.engine`: the one engine that runs a plan over masks of targets;
* :mod:`~jaxik.multistart.traced` / :mod:`~jaxik.multistart.host`: its two runners (fixed
  shapes under ``jit``; host scheduling with compaction);
* :mod:`~jaxik.multistart.pool`: the restart pool, jaxik's default multi-start;
* :mod:`~jaxik.multistart.api`: :func:`solve`, :func:`solve_batch`, :func:`multistart_solve`.
"""

from .api import multistart_solve, solve, solve_batch
from .plan import (DEFAULT_SEEDS, RECOMMENDED_CONFIG, RECOMMENDED_SEEDS, STRATEGIES, Plan, Stage,
                   parse_plan, parse_strategy)
from .starts import default_seed_index, midpose, random_starts

__all__ = ["solve", "solve_batch", "multistart_solve", "Plan", "Stage", "parse_plan",
           "parse_strategy", "STRATEGIES", "DEFAULT_SEEDS", "RECOMMENDED_CONFIG",
           "RECOMMENDED_SEEDS",
           "default_seed_index", "midpose", "random_starts"]
