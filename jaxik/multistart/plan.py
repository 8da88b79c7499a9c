"""Multi-start strategies as data: a strategy string parses into a :class:`Plan` of stages.

Strategy language (``jaxik.solve(..., seeds=...)``):

``"restart:K"`` (jaxik's default, :mod:`jaxik.multistart.pool`)
    up to ``K`` trials per target of at most MNI iterations each, ended early when they
    stall; trial 0 from the nearest configuration of a small seed bank (or ``q0`` when given),
    later trials from random in-limit configurations, all scheduled on one compiled pool of
    lanes. Needs the configuration :data:`jaxik.DEFAULT_CONFIG` computes in closed form. A
    stage like any other: ``"restart:16,kdtree:10"`` gives the targets 16 restarts leave
    unsolved the ten nearest seed-bank starts.
``"single"``
    one start (``q0``, default the thesis's ``q_l + 0.3 (q_h - q_l)``).
``"serial:K"`` (thesis Test 8, MSPT-K)
    up to ``K`` trials of ``MNI // K`` iterations, trial 0 from ``q0``, trials ``1 .. K-1``
    from random in-limit configurations; only the targets still unsolved go on.
``"kdtree:K"`` / ``"kdtree:K:parallel"`` (Tests 9-10)
    the ``K`` seed-bank configurations whose poses are nearest the target, nearest first,
    tried serially (``MNI // K`` each) or all at once (full MNI each).
``"parallel:K"``
    ``q0`` and ``K - 1`` random starts iterated at once, full MNI each.
``"race:KEY1|KEY2|..."``
    one lane per target and setting (thesis keys), run side by side; the first to succeed
    stops the others. A key without ``MNI..`` / ``STRICT`` / ``THESIS`` takes the iteration
    limit and success criterion of the base config.
``"stepwise:D"`` (6.5, binary stepwise approach)
    on failure aim at the pose halfway between the start pose and the target, solve that
    (recursively), then resume towards the target, up to depth ``D`` (``D <= 8``).
``"analytic"`` / ``"analytic:K"`` (PR2 arms, :mod:`jaxik.analytic.pr2`)
    ``K`` (default 1) exact closed-form solutions as starts, iterated at once: the in-range
    solutions at a grid of shoulder-pan angles across the joint's range, the ``K`` with the
    smallest weighted mid-range distance (4.67) first; a target with fewer in-range solutions
    fills the rest with ``q0``. A start that is a solution needs no iteration. Only for PR2
    arm chains (a ValueError names ``chain`` otherwise).
``"A,B,..."`` (cascade)
    stage B runs only on the targets stage A left unsolved, and so on.

A :class:`Plan` is hashable and holds only structure (counts, kinds, keys), so it is the one
compile-time argument of the traced runner; seeds, iteration counts and tolerances are arrays.
"""

from __future__ import annotations

import functools

import difflib
import re
from dataclasses import dataclass

__all__ = ["Stage", "Plan", "parse_plan", "parse_strategy", "STRATEGIES", "DEFAULT_SEEDS",
           "MAX_ANALYTIC_STARTS", "RECOMMENDED_CONFIG", "RECOMMENDED_SEEDS"]

STRATEGIES = ("single", "serial", "kdtree", "parallel", "race", "stepwise", "restart", "analytic")

#: the most starts ``"analytic:K"`` takes (its grid has 32 shoulder-pan angles, 8 branches each)
MAX_ANALYTIC_STARTS = 64

#: the default multi-start strategy of :data:`jaxik.DEFAULT_CONFIG` (``seeds=None``)
DEFAULT_SEEDS = "restart:128"

#: jaxik's recommended settings for pose projection (position and orientation of one
#: end-effector). The rotation-vector residual ReOrVe(IDTY) (log of the relative rotation)
#: is linear in the angle, so the iterations converge quadratically to any tolerance, where
#: AxInPr(ijk) (the thesis's choice, quadratic in the angle) only halves the angle per step.
RECOMMENDED_CONFIG = "DLS(ADF)-VJM(TM)-ReOrVe(IDTY)-MNI60"
#: the multi-start strategy that goes with :data:`RECOMMENDED_CONFIG`: a cascade. Each target
#: first starts from the nearest configuration of the RND10000 seed bank (most converge in a
#: few iterations from there); the few left unsolved get eight parallel starts (the thesis's
#: q0 and seven random ones), those still left the ten nearest bank entries at once, and the
#: last few (near wrist singularities) 32 parallel starts.
RECOMMENDED_SEEDS = "kdtree:1,parallel:8,kdtree:10:parallel,parallel:32"


@dataclass(frozen=True)
class Stage:
    """One stage of a plan. ``kind`` is one of :data:`STRATEGIES`; ``k`` the number of
    trials (``serial``, ``kdtree``, ``parallel``; ``race``: the number of configs);
    ``parallel`` whether the trials run at once (``kdtree:K:parallel``, ``parallel``,
    ``race``, ``single``) or one after the other (``serial``, ``kdtree:K``); ``depth`` for
    ``stepwise``; ``configs`` the keys of a ``race``."""

    kind: str
    k: int = 1
    parallel: bool = True
    depth: int = 0
    configs: tuple = ()

    @property
    def uses_q0(self) -> bool:
        return self.kind not in ("kdtree", "analytic")

    @property
    def random_starts(self) -> int:
        """Random starts this stage draws (trials after the first of serial / parallel)."""
        return self.k - 1 if self.kind in ("serial", "parallel") else 0

    def __str__(self) -> str:
        if self.kind == "single":
            return "single"
        if self.kind == "race":
            return "race:" + "|".join(self.configs)
        if self.kind == "stepwise":
            return f"stepwise:{self.depth}"
        if self.kind == "kdtree":
            return f"kdtree:{self.k}" + (":parallel" if self.parallel else "")
        if self.kind == "analytic" and self.k == 1:
            return "analytic"
        return f"{self.kind}:{self.k}"


@dataclass(frozen=True)
class Plan:
    """A multi-start strategy: stages run one after the other on the targets the earlier
    stages left unsolved (one stage for a plain strategy)."""

    stages: tuple

    @property
    def uses_kdtree(self) -> bool:
        return any(s.kind == "kdtree" for s in self.stages)

    @property
    def uses_analytic(self) -> bool:
        return any(s.kind == "analytic" for s in self.stages)

    @property
    def is_restart(self) -> bool:
        """The plan is the restart pool alone (``"restart:K"``): the default solver's path."""
        return len(self.stages) == 1 and self.stages[0].kind == "restart"

    @property
    def uses_restart(self) -> bool:
        """Some stage is a restart pool (alone or in a cascade)."""
        return any(s.kind == "restart" for s in self.stages)

    @property
    def is_single(self) -> bool:
        return len(self.stages) == 1 and self.stages[0].kind == "single"

    def __str__(self) -> str:
        return ",".join(str(s) for s in self.stages)


def _stage(text: str, whole: str) -> Stage:
    s = text.strip()
    name, _, rest = s.partition(":")
    name = name.strip().lower()
    if name not in STRATEGIES:
        near = difflib.get_close_matches(name, STRATEGIES, n=3, cutoff=0.4)
        hint = f" (did you mean {', '.join(repr(n) for n in near)}?)" if near else ""
        raise ValueError(f"seeds: a strategy must start with one of {list(STRATEGIES)}, got "
                         f"{text!r} in {whole!r}{hint}")
    if name == "race":
        keys = tuple(t.strip() for t in rest.split("|"))
        if not rest.strip() or any(not t for t in keys):
            raise ValueError(f"seeds: strategy 'race' needs configs, 'race:KEY1|KEY2', got "
                             f"{text!r}")
        return Stage("race", k=len(keys), parallel=True, configs=keys)
    parts = [p.strip().lower() for p in rest.split(":")] if rest else []
    if name == "single":
        if parts:
            raise ValueError(f"seeds: strategy 'single' takes no count, got {text!r}")
        return Stage("single")
    if name == "analytic" and not parts:
        return Stage("analytic", k=1, parallel=True)
    if name == "analytic" and parts and re.fullmatch(r"\d+", parts[0]) and \
            int(parts[0]) > MAX_ANALYTIC_STARTS:
        raise ValueError(f"seeds: 'analytic:K' takes at most {MAX_ANALYTIC_STARTS} starts, "
                         f"got {text!r}")
    if not parts or not re.fullmatch(r"\d+", parts[0]):
        raise ValueError(f"seeds: strategy {name!r} needs a whole count, e.g. '{name}:4', got "
                         f"{text!r}")
    n = int(parts[0])
    extra = parts[1:]
    if name == "stepwise":
        if extra or n > 8:
            raise ValueError(f"seeds: must be 'stepwise:D' with 0 <= D <= 8, got {text!r}")
        return Stage("stepwise", depth=n)
    if n < 1:
        raise ValueError(f"seeds: a strategy count must be >= 1, got {text!r}")
    if name == "kdtree":
        if extra not in ([], ["serial"], ["parallel"]):
            raise ValueError(f"seeds: must be 'kdtree:K', 'kdtree:K:serial' or "
                             f"'kdtree:K:parallel', got {text!r}")
        return Stage("kdtree", k=n, parallel=extra == ["parallel"])
    if extra:
        raise ValueError(f"seeds: strategy {name!r} takes one count, got {text!r}")
    return Stage(name, k=n, parallel=name in ("parallel", "analytic"))


def parse_plan(strategy) -> Plan:
    """A strategy string (or a :class:`Plan`) -> :class:`Plan`; ValueError naming ``seeds``
    for anything else."""
    if isinstance(strategy, Plan):
        return strategy
    if strategy is None:
        return Plan((Stage("single"),))
    if not isinstance(strategy, str):
        raise ValueError(f"seeds must be a strategy string such as 'kdtree:10', got "
                         f"{type(strategy).__name__}")
    return _parse_text(strategy)


@functools.lru_cache(maxsize=256)
def _parse_text(strategy: str) -> Plan:
    """:func:`parse_plan` of a string, remembered (plans are immutable; errors are raised
    every time)."""
    texts = [t.strip() for t in strategy.split(",")]
    if any(not t for t in texts):
        raise ValueError(f"seeds: a cascade is 'A,B' with non-empty stages, got {strategy!r}")
    return Plan(tuple(_stage(t, strategy) for t in texts))


def parse_strategy(strategy: str):
    """Legacy tuple form: ``"serial:6"`` -> ``("serial", {"k": 6})``, a cascade ->
    ``("cascade", {"stages": [...]})``."""
    plan = parse_plan(strategy)
    if len(plan.stages) > 1:
        return "cascade", {"stages": [str(s) for s in plan.stages]}
    s = plan.stages[0]
    if s.kind == "single":
        return "single", {}
    if s.kind == "race":
        return "race", {"configs": list(s.configs)}
    if s.kind == "stepwise":
        return "stepwise", {"depth": s.depth}
    if s.kind == "kdtree":
        return "kdtree", {"k": s.k, "parallel": s.parallel}
    return s.kind, {"k": s.k}
