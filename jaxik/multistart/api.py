"""The IK entry points: :func:`solve` (traced runner), :func:`solve_batch` (host runner,
chunks) and :func:`multistart_solve`; all return the one :class:`~jaxik.IKResult`."""

from __future__ import annotations

import os
import sys
import time
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import Chain
from ..memo import count_trace
from ..solvers import lm
from ..solvers.collision_task import task_override
from ..solvers.config import SolverConfig
from ..solvers.inputs import check_int, clean_targets, is_concrete, prepare, run_dtype
from ..solvers.result import IKResult
from .engine import run_plan
from .entry import differentiable, on_device, pool_call, shape_result
from .pool_bank import cached_bank
from .host import HostRunner, empty_result
from .plan import DEFAULT_SEEDS, Plan, parse_plan
from .schedule import ENGINE_CHUNK, MIN_PIECE, POOL_CHUNK, even_split, pieces, run_pieces
from .starts import as_index
from .traced import TracedRunner
from .worlds import WORLD_PIECE, batched_world, solve_per_world

__all__ = ["solve", "solve_batch", "multistart_solve", "pieces", "even_split",
           "MIN_PIECE", "POOL_CHUNK", "ENGINE_CHUNK"]


def _scalar_arg(v, name, minimum, allow_none=False):
    """A concrete integer >= minimum, or a traced integer array (not checked)."""
    if v is None and allow_none:
        return -1
    if isinstance(v, jax.core.Tracer):
        if not jnp.issubdtype(v.dtype, jnp.integer) or v.shape != ():
            raise ValueError(f"{name} must be an integer scalar, got a traced {v.dtype} "
                             f"array of shape {v.shape}")
        return v
    if isinstance(v, (np.ndarray, jax.Array)) and np.ndim(v) == 0 and \
            np.issubdtype(np.asarray(v).dtype, np.integer):
        v = int(v)
    return check_int(v, name, minimum)


def _is_float32(T_target) -> bool:
    """Whether the solve of ``T_target`` runs in float32: the dtype jax computes it in (a
    float64 numpy array is float32 there when x64 is off), not the dtype it was given in."""
    return run_dtype(T_target) == np.float32


def _default_config(T_target, config, overrides):
    """``config=None`` is :data:`jaxik.DEFAULT_CONFIG` (at :data:`FLOAT32_TOLERANCES
    <jaxik.solvers.lm.FLOAT32_TOLERANCES>` where the solve runs in float32)."""
    if config is not None:
        return config, overrides
    if _is_float32(T_target) and not ({"pos_tol", "rot_tol"} & set(overrides)):
        p, r = lm.FLOAT32_TOLERANCES
        overrides = dict(overrides, pos_tol=p, rot_tol=r)
    return lm.DEFAULT_CONFIG, overrides


class _Call(NamedTuple):
    """An entry point's checked arguments."""
    plan: Plan
    T: object
    q: object            # starts (N, dof); None for the restart pool without a given q0
    cfg: SolverConfig
    lead: tuple
    index: object        # the kdtree stages' seed index
    rbank: object        # the restart stages' seed bank (None: q0 given, or built in-trace)
    seed: object
    ri: object
    ipt: object
    q_given: bool        # the caller gave q0 (a restart stage then starts trial 0 there)
    raw: bool = False    # T checked but not cleaned: the restart pool cleans it in its program


def _common(chain, T_target, q0, config, seeds, bank, seed, round_iters, iters_per_trial,
            overrides, com=None, collision=None, world=None, margin=0.0) -> _Call:
    overrides = dict(overrides, **task_override(chain, collision, world, margin))
    # no SolverConfig given: a chain with several end-effectors solves all of them at once
    every_tip = config is None or isinstance(config, str)
    default_solver = config is None
    config, overrides = _default_config(T_target, config, overrides)
    plan = parse_plan(seeds)
    if q0 is not None and all(s.kind == "kdtree" for s in plan.stages):
        raise ValueError("q0: the kdtree strategy takes its starts from the seed bank; pass "
                         "q0=None")
    T, q, cfg, lead = prepare(chain, T_target, q0, config, overrides, com, every_tip,
                              default_solver, defer_clean=True)
    if T.ndim == 4 and (plan.uses_kdtree or plan.uses_analytic):
        raise ValueError(f"seeds={seeds!r}: the kdtree and analytic strategies start from one "
                         f"end-effector's pose; a whole-body task (several tips or com=) takes "
                         f"the restart strategy (the default) or random starts")
    if seeds is None and lm.differs_from_default(cfg) is None:
        plan = parse_plan(DEFAULT_SEEDS)
    # concrete single-frame targets: the restart pool cleans them inside its compiled program
    # (one small fused computation, where numpy on the host costs a hundred array calls)
    raw = plan.is_restart and T.ndim == 3 and isinstance(T, np.ndarray)
    if not raw and isinstance(T, np.ndarray) and T.ndim == 3:
        T = clean_targets(T)
    given = q0 is not None
    if plan.uses_restart:
        if bank is not None and not plan.uses_kdtree:
            raise ValueError("bank is only used by the kdtree strategy; the restart strategy "
                             "draws its own seed bank")
    seed = _scalar_arg(seed, "seed", 0)
    ri = _scalar_arg(round_iters, "round_iters", 1)
    if plan.is_restart:
        if iters_per_trial is not None:
            raise ValueError("iters_per_trial: the restart strategy's trials run up to "
                             "config.max_iters iterations each; pass max_iters= instead")
        return _Call(plan, T, q if given else None, cfg, lead, None, None, seed, None, None,
                     given, raw)
    ipt = _scalar_arg(iters_per_trial, "iters_per_trial", 1, allow_none=True)
    if plan.uses_kdtree:
        index = as_index(chain, bank, cfg.ee)
    else:
        if bank is not None:
            raise ValueError(f"bank is only used by the kdtree strategy, got seeds={seeds!r}")
        index = None
    rbank = cached_bank(chain, seed, T.dtype, cfg.ee) if plan.uses_restart and not given \
        else None
    return _Call(plan, T, q, cfg, lead, index, rbank, seed, ri, ipt, given)


@partial(jax.jit, static_argnames=("plan", "restart_q0"))
def _solve_core(chain, cfg, T, q0, index, rbank, seed, ri, ipt, *, plan: Plan,
                restart_q0: bool):
    count_trace("multistart.solve")
    return run_plan(TracedRunner(chain, ri, rbank), chain, cfg, T, q0, plan, index=index,
                    seed=seed, iters_per_trial=ipt, restart_q0=restart_q0)


def solve(chain: Chain, T_target, q0=None, config: SolverConfig | str | None = None, *,
          seeds: str | None = None, bank=None, seed=0, round_iters=5, iters_per_trial=None,
          com=None, collision=None, world=None, margin=0.0, **overrides) -> IKResult:
    """Solve inverse kinematics for target poses ``T_target`` of shape ``(..., 4, 4)``.

    Whole-body tasks (:mod:`jaxik.solvers.frames`, docs/whole-body.md): a chain with several
    end-effectors solves all of them unless ``ee=`` (a name, an index, or a tuple of them) or
    a :class:`SolverConfig` says otherwise, with ``T_target`` of shape ``(..., n_tips, 4, 4)``
    (one pose per tip); ``com`` ``(3,)`` or ``(..., 3)`` also constrains the centre of mass
    (:func:`jaxik.center_of_mass`), NaN components free (``[x, y, nan]``: its ground
    projection). Success then needs every tip and the constrained CoM components within the
    tolerances; ``pos_err``/``rot_err`` are the largest over them.

    Collision-aware IK (docs/collision.md): ``collision`` a
    :class:`jaxik.collision.CollisionModel` of this chain, ``world`` a
    :class:`jaxik.collision.World` (one for all targets; with a leading batch shape ``B``,
    one per leading index of ``T_target``, :mod:`jaxik.multistart.worlds`) or None,
    ``margin`` metres >= 0:
    success also needs every checked pair of the robot's spheres and every sphere-obstacle
    pair ``margin`` apart, judged again at the returned configuration; the restart pool's
    first starts are collision-free; a target whose pose is reached only in collision
    returns ``success=False``, ``status == Status.IN_COLLISION`` and that configuration.

    ``q0``: start configuration(s), ``(dof,)`` or ``(..., dof)`` broadcasting to the targets
    (default the thesis's ``q_l + 0.3 (q_h - q_l)``, 6.1.11). ``config``: a
    :class:`SolverConfig`, a thesis key such as ``"DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60"`` or
    None (the defaults); ``overrides`` replace config fields (``max_iters=100``, ``metric=``).

    ``seeds``: a multi-start strategy (:mod:`jaxik.multistart.plan`: ``"serial:K"``,
    ``"kdtree:K"``, ``"kdtree:K:parallel"``, ``"parallel:K"``, ``"race:KEY1|KEY2"``,
    ``"stepwise:D"``, cascades ``"A,B"``; None: one start). ``bank``: the seed index of the
    kdtree strategy (default the RND10000 bank of the chain, built on first use and cached;
    pass one when the chain itself is a traced argument). ``seed``: random starts;
    ``round_iters``: iterations between the checks that stop a solved target's other trials;
    ``iters_per_trial``: iterations of each trial (default the full MNI for parallel trials,
    ``MNI // K`` for serial ones). ``seed``, ``round_iters``, ``iters_per_trial`` and every
    numeric config value are array arguments: new values never recompile; the strategy's
    structure (its string) is the one compile-time choice.

    Returns an :class:`IKResult` of jax arrays with the targets' leading shape, the same
    answer as :func:`solve_batch` with the same arguments (identical success, status,
    iterations, trial and stage; ``q`` and the errors up to the last-bit rounding of separately
    compiled programs, which iterations can carry to the solve tolerance). Works under ``jit`` and
    ``vmap``; one target computes one lane. Not converging is data (``success=False``, finite
    ``q``, ``status``). Bad input raises a ValueError naming the argument when concrete; under
    a caller's ``jit`` an invalid target (non-finite, or not a rigid transform within
    :data:`jaxik.solvers.inputs.ORTHONORMAL_TOL`) yields ``success=False`` and
    ``status == Status.INVALID_TARGET``.

    Differentiable (every strategy): ``jax.grad``, ``jax.vjp`` and ``jax.jacrev`` of ``q``
    w.r.t. ``T_target`` and the chain's array leaves (base, tools, joint transforms) follow
    the implicit function theorem at the returned solution, ``dq = -J_e^+ (J_t dT + J_c
    dchain)`` for the residual of ``config`` (:mod:`jaxik.solvers.implicit`): the exact
    derivative of a non-redundant chain's solution, the minimum-norm (least-squares step)
    tangent of a redundant one. The iterations are never differentiated (one linear solve per
    target in the backward pass). Targets with ``success=False`` get zero gradients, never
    NaN; ``q0``, ``seed`` and the config get none. Forward mode (``jax.jvp``) is not defined:
    use :func:`jaxik.solvers.implicit.solution_jacobian` for the whole derivative.
    """
    if batched_world(world):    # one world per target: jaxik.multistart.worlds
        return solve_per_world(solve, chain, T_target, q0, config, seeds=seeds, bank=bank,
                               seed=_scalar_arg(seed, "seed", 0),
                               round_iters=_scalar_arg(round_iters, "round_iters", 1),
                               iters_per_trial=iters_per_trial, com=com, collision=collision,
                               world=world, margin=margin, overrides=overrides)
    c = _common(chain, T_target, q0, config, seeds, bank, seed, round_iters, iters_per_trial,
                overrides, com, collision, world, margin)
    T, lead = c.T, c.lead
    if T.shape[0] == 0:
        return shape_result(jax.tree_util.tree_map(jnp.asarray,
                                             empty_result((0,), chain.dof, T.dtype)), lead)
    if c.plan.is_restart:
        return pool_call(chain, c.cfg, T, c.q, c.seed, c.plan.stages[0].k, tuple(lead),
                         clean=c.raw)
    args = (c.cfg, c.q, c.index, c.rbank, jnp.asarray(c.seed, jnp.int32),
            jnp.asarray(c.ri, jnp.int32), jnp.asarray(c.ipt, jnp.int32))
    plan, rq0 = c.plan, c.q_given
    if is_concrete(chain, T, args):
        return shape_result(_solve_core(chain, args[0], T, *args[1:], plan=plan,
                                        restart_q0=rq0), lead)

    def forward(ch, TT, aux):
        return _solve_core(ch, aux[0], TT, *aux[1:], plan=plan, restart_q0=rq0)
    return shape_result(differentiable(forward, chain, T, args, c.cfg), lead)


def solve_batch(chain: Chain, T_target, q0=None, config=None, *, seeds: str | None = None,
                bank=None, seed: int = 0, round_iters: int = 5,
                iters_per_trial: int | None = None, chunk_size: int | None = None,
                progress=False, workers: int | None = None,
                devices=None, com=None, collision=None, world=None, margin=0.0,
                **overrides) -> IKResult:
    """Solve many targets (10^4 - 10^6) with host scheduling: the same arguments as
    :func:`solve` (see there).

    The targets are solved in pieces of at most ``chunk_size`` targets (memory stays bounded;
    default :data:`POOL_CHUNK` for the default solver, :data:`ENGINE_CHUNK` otherwise).
    With the default solver the pieces run on ``workers`` threads at once (default: one per
    CPU core; one compiled call runs on about one core), and a batch of up to ``chunk_size``
    is split into one piece per worker when each keeps :data:`MIN_PIECE` targets
    (:func:`pieces`). A target's answer does not depend on the split: every piece is the
    answer :func:`solve` gives for it, and a target's answer from the restart pool does not
    depend on the other targets of its piece (the lowest-numbered successful trial of its
    own fixed sequence of trials, :mod:`jaxik.multistart.pool`), so ``workers``,
    ``chunk_size`` and the order of the targets change no success, status, trial,
    iterations or n_trials, and ``q`` at most in the last bits where pieces of other sizes
    run other compiled programs. With a
    generic-engine strategy (any other config or ``seeds``) only the lanes of unsolved targets
    are scheduled and finished lanes are compacted away, and the answer is :func:`solve`'s
    (identical discrete fields, ``q`` up to last-bit rounding).

    ``progress``: True prints a status line on stderr, a callable receives a dict
    (``done``, ``total``, ``solved``, ``elapsed``, ``running`` lanes) after each piece and
    at most twice a second in between. Must be called outside ``jit``.

    A ``world`` with a batch axis (one world per target, :mod:`jaxik.multistart.worlds`)
    runs pieces of ``chunk_size`` worlds (default :data:`~jaxik.multistart.worlds.WORLD_PIECE`)
    one after another on this thread; ``workers`` and ``devices`` are not used there.

    ``devices``: a sequence of ``jax.Device`` (e.g. ``jax.devices()``; on a CPU host the
    ``--xla_force_host_platform_device_count`` XLA flag makes several): the pieces run on them
    at once, one thread per device instead of ``workers`` threads, with the same answer.
    """
    if chunk_size is not None and (isinstance(chunk_size, bool) or not isinstance(
            chunk_size, (int, np.integer)) or int(chunk_size) < 1):
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    slots = _slots(workers, devices)
    if not (progress is False or progress is None or progress is True or callable(progress)):
        raise ValueError(f"progress must be True, False or a callable, got {progress!r}")
    if batched_world(world):    # one world per target, in pieces of worlds
        def told(info):
            if progress is True:
                print(f"\rsolve_batch: {info['done']}/{info['total']} worlds done, "
                      f"{info['solved']} solved   ", end="", file=sys.stderr)
            elif progress:
                progress(info)
        return solve_per_world(solve, chain, T_target, q0, config, seeds=seeds, bank=bank,
                               seed=_scalar_arg(seed, "seed", 0),
                               round_iters=_scalar_arg(round_iters, "round_iters", 1),
                               iters_per_trial=iters_per_trial, com=com, collision=collision,
                               world=world, margin=margin, overrides=overrides,
                               piece=int(chunk_size or WORLD_PIECE),
                               progress=told if progress else None)
    c = _common(chain, T_target, q0, config, seeds, bank, seed, round_iters, iters_per_trial,
                overrides, com, collision, world, margin)
    plan, T, q, cfg, lead, seed = c.plan, c.T, c.q, c.cfg, c.lead, c.seed
    if not is_concrete(T, q, cfg, seed, c.ri, c.ipt):
        raise ValueError("solve_batch schedules work on the host and cannot run under jit; "
                         "use jaxik.solve inside jitted code")
    N = T.shape[0]
    if N == 0:
        return shape_result(jax.tree_util.tree_map(jnp.asarray,
                                             empty_result((0,), chain.dof, T.dtype)), lead)
    t0 = time.perf_counter()
    state = {"done": 0, "solved": 0, "last": t0, "running": 0}

    def report(running=None, force=False):
        if not progress:
            return
        now = time.perf_counter()
        if not force and now - state["last"] < 0.5:
            return
        state["last"] = now
        info = dict(done=state["done"], total=N, solved=state["solved"], elapsed=now - t0,
                    running=state["running"] if running is None else running)
        if callable(progress) and progress is not True:
            progress(info)
        else:
            rate = info["done"] / max(info["elapsed"], 1e-9)
            print(f"\rsolve_batch: {info['done']}/{N} done, {info['solved']} solved, "
                  f"{rate:,.0f} targets/s, {info['running']} lanes running   ", end="",
                  file=sys.stderr)

    def finished(r, a, b):
        if not progress:    # the count reads the piece's success flags back to the host
            return
        state["done"] += b - a
        state["solved"] += int(np.sum(r.success))
        report(force=True)

    step = int(chunk_size or (POOL_CHUNK if plan.is_restart else ENGINE_CHUNK))
    if plan.is_restart:
        if q is None:  # built once here, not by the worker threads at the same time
            cached_bank(chain, seed, T.dtype, cfg.ee)
        on_device(chain)
        k = plan.stages[0].k

        bounds = pieces(N, step, len(slots))
        # one piece on the default device: its result is the answer as it is (on the device)
        whole = len(bounds) == 1 and devices is None

        def piece(a, b):
            # a whole batch comes back shaped to the targets' leading shape by its program
            r = pool_call(chain, cfg, T[a:b], None if q is None else q[a:b], seed, k,
                          tuple(lead) if whole else None, clean=c.raw)
            return r if whole else jax.tree_util.tree_map(np.asarray, r)  # waits for it

        state["running"] = min(N, step * len(slots))
    else:
        whole = False

        def piece(a, b):
            runner = HostRunner(chain, c.ri, on_round=lambda d: report(d["running"]))
            r = run_plan(runner, chain, cfg, T[a:b], q[a:b], plan, index=c.index, seed=seed,
                         iters_per_trial=c.ipt, restart_q0=c.q_given)
            return jax.tree_util.tree_map(np.asarray, r)

        bounds = [(a, min(a + step, N)) for a in range(0, N, step)]
        if devices is None:   # the generic engine runs its chunks one after the other
            slots = slots[:1]
    report(force=True)
    parts = run_pieces(bounds, piece, slots, finished)
    if progress is True:
        print(file=sys.stderr)
    if whole:   # shaped to lead by its program
        return parts[0]
    # device_put, not jnp.asarray: in this jax, jnp.asarray of a host array compiles a small
    # copy program per new shape and dtype (four for one result, ~60 ms on a first call); and
    # of the whole result at once (one call measured half the time of one per field)
    out = jax.device_put(jax.tree_util.tree_map(lambda *a: np.concatenate(a), *parts))
    return shape_result(out, lead)


def _slots(workers, devices) -> list:
    """The threads of a :func:`solve_batch` call: one per device, or ``workers`` (default one
    per CPU core) on the default device."""
    if devices is not None:
        devices = list(devices)
        if not devices or not all(isinstance(d, jax.Device) for d in devices):
            raise ValueError(f"devices must be a non-empty sequence of jax devices (e.g. "
                             f"jax.devices()), got {devices!r}")
        if len(set(devices)) != len(devices):
            raise ValueError("devices: each device may appear only once")
        if workers is not None:
            raise ValueError("workers: with devices, solve_batch runs one thread per device; "
                             "pass devices only")
        return devices
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    return [None] * int(workers)


def multistart_solve(chain: Chain, T_target, strategy: str = "kdtree:10", q0=None,
                     config=None, **kwargs) -> IKResult:
    """:func:`solve_batch` with ``seeds=strategy`` (default ``"kdtree:10"``, thesis Tests
    9-10)."""
    return solve_batch(chain, T_target, q0, config, seeds=strategy, **kwargs)


