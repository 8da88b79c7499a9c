"""The host runner: only the lanes of active targets are scheduled, in working sets of at
most :data:`BLOCK_LANES` lanes; after each round the host stops the lanes of solved targets
and compacts the running ones into a smaller working set.

Working-set sizes come from the fixed ladder :data:`LADDER` whatever the data, so the jitted
lane cores compile for a handful of shapes only; a lane's state is carried across rounds and
its sums run in a fixed order, so the answer equals the traced runner's (discrete fields
exactly, ``q`` up to last-bit rounding; tested).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..memo import count_trace
from ..solvers.driver import finalize_lane, init_lane, run_lane
from ..solvers.result import IKResult
from ..solvers.inputs import bucket_size
from .entry import pool_call
from .starts import kdtree_starts
from .traced import group_trials

__all__ = ["HostRunner", "LADDER", "BLOCK_LANES", "ladder_fit"]

#: working-set sizes (lanes): the sizes of the one padding rule
#: (:func:`jaxik.solvers.inputs.bucket_size`) from 8 to the block size, the largest
LADDER = tuple(bucket_size(8 * 4 ** i) for i in range(5))
BLOCK_LANES = LADDER[-1]


def ladder_fit(n: int) -> int:
    """The smallest ladder size holding ``n`` lanes (``n <= BLOCK_LANES``): the padding
    rule's size, at least :data:`LADDER`'s first."""
    return min(max(bucket_size(n), LADDER[0]), BLOCK_LANES)


@jax.jit
def _init_core(chain, cfg, T, q0):
    count_trace("multistart.host.init")
    return jax.vmap(lambda t, q: init_lane(chain, cfg, t, q))(T, q0)


@jax.jit
def _run_core(chain, cfg, T, state, n_iters):
    count_trace("multistart.host.run")
    return jax.vmap(lambda t, s: run_lane(chain, cfg, t, s, n_iters))(T, state)


@jax.jit
def _final_core(chain, cfg, T, state):
    count_trace("multistart.host.final")
    return jax.vmap(lambda t, s: finalize_lane(chain, cfg, t, s))(T, state)


@jax.jit
def _gather(idx, tree):
    return jax.tree_util.tree_map(lambda a: a[idx], tree)


@jax.jit
def _stop(mask, state):
    return state._replace(done=state.done | mask)


def empty_result(shape, dof, dtype) -> IKResult:
    """An all-zero (numpy) result of ``shape`` (not-started lanes, empty batches)."""
    f = lambda dt, extra=(): np.zeros(tuple(shape) + extra, dt)  # noqa: E731
    return IKResult(q=f(dtype, (dof,)), success=f(bool), reached=f(bool), in_range=f(bool),
                    iterations=f(np.int32), pos_err=f(dtype), rot_err=f(dtype),
                    residual_norm=f(dtype), status=f(np.int32), trial=f(np.int32),
                    n_trials=f(np.int32), stage=f(np.int32))


class _Lanes:
    """One working set: lanes sharing a config (one compiled core per ladder size)."""

    def __init__(self, chain, cfg, T, q0, target, trial):
        self.chain, self.cfg = chain, cfg
        self.L = len(target)
        self.target, self.trial = target, trial
        C = ladder_fit(self.L)
        self.slot = np.full(C, -1, np.int64)
        self.slot[:self.L] = np.arange(self.L)
        Tp = np.repeat(T[:1], C, axis=0)
        qp = np.repeat(q0[:1], C, axis=0)
        Tp[:self.L], qp[:self.L] = T, q0
        self.T = jnp.asarray(Tp)
        self.state = _stop(jnp.asarray(self.slot < 0),
                           _init_core(chain, cfg, self.T, jnp.asarray(qp)))
        self.out = None
        self.active = True

    def _harvest(self, mask):
        if not mask.any():
            return
        res = _final_core(self.chain, self.cfg, self.T, self.state)
        idx = self.slot[mask]
        for k, v in res._asdict().items():
            v = np.asarray(v)
            if self.out is None:
                self.out = {}
            if k not in self.out:
                self.out[k] = np.zeros((self.L,) + v.shape[1:], v.dtype)
            self.out[k][idx] = v[mask]

    def run(self, ri):
        self.state = _run_core(self.chain, self.cfg, self.T, self.state, ri)

    def solved_targets(self):
        ok = np.asarray(self.state.ok) & (self.slot >= 0)
        return self.target[self.slot[ok]]

    def running(self) -> int:
        return int((~np.asarray(self.state.done) & (self.slot >= 0)).sum())

    def stop_and_compact(self, solved):
        done = np.asarray(self.state.done)
        live = self.slot >= 0
        if solved is not None:
            kill = live & ~done & solved[self.target[np.where(live, self.slot, 0)]]
            if kill.any():
                self.state = _stop(jnp.asarray(kill), self.state)
                done = done | kill
        running = live & ~done
        C = len(self.slot)
        if not running.any():
            self._harvest(live)
            self.active = False
            return
        newC = ladder_fit(int(running.sum()))
        if newC < C:
            self._harvest(live & done)
            keep = np.flatnonzero(running)
            gidx = np.concatenate([keep, np.full(newC - len(keep), keep[0])]).astype(np.int32)
            gj = jnp.asarray(gidx)
            self.state = _gather(gj, self.state)
            self.T = self.T[gj]
            self.slot = np.concatenate([self.slot[keep], np.full(newC - len(keep), -1)])
            self.state = _stop(jnp.asarray(self.slot < 0), self.state)


class HostRunner:
    """``run_trials`` with host scheduling (see :mod:`jaxik.multistart.engine`); outside
    ``jit`` only. ``on_round``: optional callable receiving ``{"running": lanes}`` after
    each round."""

    def __init__(self, chain, round_iters, on_round=None):
        self.chain = chain
        self.ri = jnp.asarray(round_iters, jnp.int32)
        self.on_round = on_round

    def kdtree_starts(self, index, T, k, active):
        T_np = np.asarray(T)
        N = T_np.shape[0]
        idx = np.flatnonzero(np.asarray(active))
        out = np.zeros((N, k, self.chain.dof), T_np.dtype)
        for a in range(0, len(idx), BLOCK_LANES):
            sel = idx[a:a + BLOCK_LANES]
            C = ladder_fit(len(sel))
            pad = np.concatenate([sel, np.full(C - len(sel), sel[0])])
            q = kdtree_starts(index, jnp.asarray(T_np[pad]), k, T_np.dtype)
            out[sel] = np.asarray(q)[:len(sel)]
        return jnp.asarray(out)

    def restart(self, cfg, T, q0, active, k, seed):
        """The restart pool on the active targets only (padded to its bucket by
        :func:`jaxik.multistart.entry.pool_call`); the other rows are left empty."""
        T_np = np.asarray(T)
        N = T_np.shape[0]
        idx = np.flatnonzero(np.asarray(active))
        out = empty_result((N,), self.chain.dof, T_np.dtype)._asdict()
        if len(idx):
            r = pool_call(self.chain, cfg, T_np[idx], None if q0 is None else
                          np.asarray(q0)[idx], seed, k)
            for name, v in r._asdict().items():
                v = np.asarray(v)
                out[name] = out[name].astype(v.dtype, copy=False)
                out[name][idx] = v
        return IKResult(**{name: jnp.asarray(v) for name, v in out.items()})

    def run_trials(self, cfgs, T, starts, active, stop_groups):
        T_np, st_np = np.asarray(T), np.asarray(starts)
        N, K, n = st_np.shape
        idx = np.flatnonzero(np.asarray(active))
        sets = []
        for c, tl in group_trials(cfgs):
            tgt = np.repeat(idx, len(tl))
            tri = np.tile(np.asarray(tl, np.int64), len(idx))
            for a in range(0, len(tgt), BLOCK_LANES):
                t_, r_ = tgt[a:a + BLOCK_LANES], tri[a:a + BLOCK_LANES]
                sets.append(_Lanes(self.chain, c, T_np[t_], st_np[t_, r_], t_, r_))
        solved = np.zeros(N, bool)
        while any(s.active for s in sets):
            for s in sets:
                if s.active:
                    s.run(self.ri)
            if stop_groups:
                for s in sets:
                    if s.active:
                        solved[s.solved_targets()] = True
            for s in sets:
                if s.active:
                    s.stop_and_compact(solved if stop_groups else None)
            if self.on_round is not None:
                self.on_round({"running": sum(s.running() for s in sets if s.active)})
        out = empty_result((N, K), n, T_np.dtype)._asdict()
        for s in sets:
            for k, v in (s.out or {}).items():
                if out[k].dtype != v.dtype:
                    out[k] = out[k].astype(v.dtype)
                out[k][s.target, s.trial] = v
        return IKResult(**{k: jnp.asarray(v) for k, v in out.items()})
