"""The traced runner: every lane of a stage in one fixed-shape computation (usable under a
caller's ``jit`` and ``vmap``); rounds are a ``lax.while_loop``."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..solvers.driver import finalize_lane, init_lane, run_lane
from .pool import lanes_for, pool_solve
from .starts import kdtree_starts

__all__ = ["TracedRunner", "group_trials"]


def group_trials(cfgs):
    """Trials that share a config object -> ``[(cfg, [trial indices])]`` in first-seen order
    (one compiled lane set per distinct config)."""
    groups = []
    for t, c in enumerate(cfgs):
        for gc, tl in groups:
            if gc is c:
                tl.append(t)
                break
        else:
            groups.append((c, [t]))
    return groups


class TracedRunner:
    """``run_trials`` over all ``N * K`` lanes at once (see :mod:`jaxik.multistart.engine`)."""

    def __init__(self, chain, round_iters, bank=None):
        self.chain = chain
        self.ri = jnp.asarray(round_iters, jnp.int32)
        self.bank = bank       # the restart pool's seed bank (None: built in the trace)

    def kdtree_starts(self, index, T, k, active):
        return kdtree_starts(index, T, k, T.dtype)

    def restart(self, cfg, T, q0, active, k, seed):
        return pool_solve(self.chain, cfg, T, active, seed, k, q0,
                          None if q0 is not None else self.bank, lanes=lanes_for(T.shape[0]))

    def run_trials(self, cfgs, T, starts, active, stop_groups):
        chain = self.chain
        N, K, n = starts.shape
        sets = []
        for c, tl in group_trials(cfgs):
            Kc = len(tl)
            Tl = jnp.repeat(T, Kc, axis=0)
            ql = starts[:, jnp.asarray(tl)].reshape(N * Kc, n)
            g = jnp.repeat(jnp.arange(N), Kc)
            s = jax.vmap(lambda t, x, c=c: init_lane(chain, c, t, x))(Tl, ql)
            s = s._replace(done=s.done | ~active[g])
            sets.append((c, Tl, s, g, tl))
        single = len(sets) == 1 and len(sets[0][4]) == 1
        if not stop_groups or single:
            # no group stopping: each lane runs to its end (rounds would change nothing)
            states = [jax.vmap(lambda t, x, c=c: run_lane(chain, c, t, x))(Tl, s)
                      for c, Tl, s, _, _ in sets]
        else:
            ri = self.ri

            def cond(states):
                return jnp.any(jnp.stack([jnp.any(~s.done) for s in states]))

            def body(states):
                states = [jax.vmap(lambda t, x, c=c: run_lane(chain, c, t, x, ri))(Tl, s)
                          for (c, Tl, _, _, _), s in zip(sets, states)]
                solved = jnp.zeros((N,), bool)
                for (_, _, _, g, _), s in zip(sets, states):
                    solved = solved.at[g].max(s.ok)
                return [s._replace(done=s.done | solved[g])
                        for (_, _, _, g, _), s in zip(sets, states)]

            states = jax.lax.while_loop(cond, body, [s for _, _, s, _, _ in sets])
        parts = [None] * K
        for (c, Tl, _, _, tl), s in zip(sets, states):
            r = jax.vmap(lambda t, x, c=c: finalize_lane(chain, c, t, x))(Tl, s)
            r = jax.tree_util.tree_map(lambda a: a.reshape((N, len(tl)) + a.shape[1:]), r)
            for j, t in enumerate(tl):
                parts[t] = jax.tree_util.tree_map(lambda a, j=j: a[:, j], r)
        return jax.tree_util.tree_map(lambda *a: jnp.stack(a, axis=1), *parts)
