"""The one result type of every IK entry point: :class:`IKResult`, and its :class:`Status` codes.

:func:`jaxik.solve`, :func:`jaxik.solve_batch` and :func:`jaxik.multistart_solve` all return an
``IKResult`` (a NamedTuple, hence a pytree that passes through ``jit`` and ``vmap``), whatever
the multi-start strategy: a single start is a strategy with one trial, so the multi-start
fields ``trial``, ``n_trials`` and ``stage`` are always present.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

__all__ = ["IKResult", "Status"]


class Status:
    """Status codes of :attr:`IKResult.status` (``Status.names`` maps code -> name)."""

    RUNNING = -1
    SUCCESS = 0            #: success criterion met (and joints in range where required)
    MAX_ITERATIONS = 1     #: MNI used up without reaching the target
    OUT_OF_RANGE = 2       #: target pose reached, but a limited joint is out of range
    NUMERICAL_FAILURE = 3  #: a step produced non-finite values; last finite state returned
    INVALID_TARGET = 4     #: non-finite or non-rigid target or start (seen under a caller's jit)
    STALLED = 5            #: the stall exit ended the iterations (``SolverConfig.stall_exit``)
    IN_COLLISION = 6       #: target pose reached (joints in range), but only in collision

    names = {0: "success", 1: "max_iterations", 2: "out_of_range", 3: "numerical_failure",
             4: "invalid_target", 5: "stalled", 6: "in_collision", -1: "running"}

    @classmethod
    def name_of(cls, codes) -> np.ndarray:
        """Status names (an object array of strings) of an array of codes."""
        codes = np.asarray(codes)
        out = np.empty(codes.shape, dtype=object)
        for c, n in cls.names.items():
            out[codes == c] = n
        return out


class IKResult(NamedTuple):
    """Result of an IK solve; every field has the targets' leading shape (``q`` adds ``dof``).

    ``q``: joint values (the successful configuration, otherwise the best one visited);
    ``success``: the success criterion holds on what the task constrains and, where the config
    requires it, every limited joint is in range; ``reached``: the pose criterion alone;
    ``in_range``: every limited joint within its limits; ``iterations``: update steps spent on
    the target's trials (int32; the default restart pool counts the trials up to the winning
    one, what running them one after the other costs, whatever ran beside them);
    ``pos_err`` (m) / ``rot_err`` (rad): the true position distance and rotation angle
    between the reached and the target pose (finite; 0 for invalid targets, whose ``status``
    says so); ``residual_norm``: ``|e|`` of the metric; ``status``: a :class:`Status` code;
    ``trial``: the winning trial of the multi-start strategy (-1 where no trial succeeded; 0
    for a solved single start; for ``stepwise`` the number of waypoint poses used);
    ``n_trials``: trials started for the target (the restart pool: the trials up to the
    winning one, all of them where none won); ``stage``: the cascade stage that solved the
    target (-1 where none did; 0 without a cascade).
    """

    q: Any
    success: Any
    reached: Any
    in_range: Any
    iterations: Any
    pos_err: Any
    rot_err: Any
    residual_norm: Any
    status: Any
    trial: Any
    n_trials: Any
    stage: Any

    @property
    def dtype(self):
        """The floating dtype the solve ran in (and judged its tolerances in): the targets'
        dtype as jax computes it, so float32 for float64 inputs when jax runs without x64."""
        return np.dtype(self.q.dtype)

    @property
    def success_rate(self) -> float:
        """Fraction of targets solved (0.0 for an empty batch)."""
        s = np.asarray(self.success)
        return float(s.mean()) if s.size else 0.0

    def to_dataframe(self, joint_names=None):
        """One row per target (flattened in C order; the index ``target`` is the flat index)
        with the columns ``success, status`` (names), ``pos_err, rot_err, iterations, trial,
        n_trials, stage, reached, in_range, residual_norm`` and one column per joint,
        ``q_<name>`` (``joint_names``, e.g. ``chain.joint_names``; default ``q0, q1, ...``)."""
        import pandas as pd

        q = np.asarray(self.q)
        dof = q.shape[-1]
        q = q.reshape(-1, dof)
        n = q.shape[0]
        if joint_names is None:
            cols = [f"q{i}" for i in range(dof)]
        else:
            joint_names = list(joint_names)
            if len(joint_names) != dof:
                raise ValueError(f"joint_names must have {dof} entries, got {len(joint_names)}")
            cols = [f"q_{j}" for j in joint_names]

        def flat(x, dtype=None):
            a = np.asarray(x).reshape(n)
            return a.astype(dtype) if dtype is not None else a

        data = {"success": flat(self.success, bool),
                "status": Status.name_of(flat(self.status)),
                "pos_err": flat(self.pos_err), "rot_err": flat(self.rot_err),
                "iterations": flat(self.iterations), "trial": flat(self.trial),
                "n_trials": flat(self.n_trials), "stage": flat(self.stage),
                "reached": flat(self.reached, bool), "in_range": flat(self.in_range, bool),
                "residual_norm": flat(self.residual_norm)}
        for i, c in enumerate(cols):
            data[c] = q[:, i]
        df = pd.DataFrame(data)
        df.index.name = "target"
        return df
