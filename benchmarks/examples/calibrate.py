"""Calibrating a tool offset through forward kinematics and the IK solve.

A robot carries a tool whose offset from the flange is unknown: ``phi = (t, r)``, a translation
(m) and a rotation vector (rad), ``tool = [exp(r), t]``. We commanded joint configurations
``q_cmd`` and measured the end-effector poses ``T_meas`` they reached (for example with a
tracker). A chain with the right tool maps each measured pose back to the commanded joints, so
a jitted optax loop minimises

    L(phi) = mean_i |solve(chain(phi), T_meas_i).q - q_cmd_i|^2

with the gradient w.r.t. the chain's tool leaf given by the implicit-function derivative of the
solution (``jaxik.solvers.implicit``: ``dq = -J_e^+ J_c dchain``, ``J_c`` by autodiff of the
pose residual through forward kinematics). Every solve starts from the commanded configuration
``q_cmd``, with one trial (no random restarts: the solution stays on the commanded branch).

    PYTHONPATH=. python benchmarks/examples/calibrate.py [--poses 16] [--steps 300]

prints the loss and the tool's translation / rotation errors, and writes
``benchmarks/out/examples/calibrate.png`` when matplotlib is installed.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

import jaxik

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from learn_targets import SEEDS, pose, tolerances, well_conditioned  # noqa: E402

OUT = pathlib.Path(__file__).resolve().parents[1] / "out" / "examples"
#: the tool the measurements were taken with (unknown to the calibration)
TOOL_TRUE = np.array([0.02, -0.015, 0.12, 0.05, -0.10, 0.20])
#: the nominal tool the calibration starts from
TOOL_GUESS = np.array([0.0, 0.0, 0.10, 0.0, 0.0, 0.0])


def with_tool(chain, phi):
    """The chain with its end-effector tool ``[exp(r), t]`` (works on traced ``phi``)."""
    return dataclasses.replace(chain, tools=pose(phi)[None].astype(phi.dtype))


def measurements(chain, n_poses: int, seed: int):
    """Commanded configurations (well-conditioned, middle of the ranges) and the poses the
    true tool reached."""
    rng = np.random.default_rng(seed)
    q_cmd = well_conditioned(chain, n_poses, rng)
    T_meas = np.asarray(jaxik.fk(with_tool(chain, jnp.asarray(TOOL_TRUE)), q_cmd))
    return q_cmd, T_meas


def make_step(chain, q_cmd, T_meas, tx):
    q_cmd, T_meas = jnp.asarray(q_cmd), jnp.asarray(T_meas)
    tol = tolerances()

    def loss_fn(phi):
        res = jaxik.solve(with_tool(chain, phi), T_meas, q0=q_cmd, seeds=SEEDS, **tol)
        err = jnp.where(res.success[:, None], res.q - q_cmd, 0.0)
        return jnp.mean(jnp.sum(err * err, axis=-1)), res

    @jax.jit
    def step(phi, opt_state):
        (loss, res), g = jax.value_and_grad(loss_fn, has_aux=True)(phi)
        updates, opt_state = tx.update(g, opt_state, phi)
        return optax.apply_updates(phi, updates), opt_state, loss, res.success
    return step


def tool_errors(phi):
    """Translation error (m) and rotation angle (rad) of the tool estimate ``phi``."""
    A = np.asarray(pose(jnp.asarray(phi)))
    B = np.asarray(pose(jnp.asarray(TOOL_TRUE)))
    angle = np.linalg.norm(np.asarray(jaxik.rotations.log(A[:3, :3] @ B[:3, :3].T)))
    return float(np.linalg.norm(A[:3, 3] - B[:3, 3])), float(angle)


def run(n_poses=16, steps=300, seed=0, lr=5e-3, robot="puma", verbose=True):
    chain = jaxik.load_robot(robot)
    q_cmd, T_meas = measurements(chain, n_poses, seed)
    tx = optax.adam(optax.exponential_decay(lr, transition_steps=max(steps // 4, 1),
                                            decay_rate=0.5))
    step = make_step(chain, q_cmd, T_meas, tx)
    phi = jnp.asarray(TOOL_GUESS)
    opt_state = tx.init(phi)
    hist = {"loss": [], "t_err": [], "r_err": [], "solved": []}
    t0 = time.perf_counter()
    for k in range(steps):
        t_err, r_err = tool_errors(phi)
        phi, opt_state, loss, ok = step(phi, opt_state)
        loss = float(loss)
        if k == 0:
            t_compile = time.perf_counter() - t0
            t1 = time.perf_counter()
        hist["loss"].append(loss)
        hist["t_err"].append(t_err)
        hist["r_err"].append(r_err)
        hist["solved"].append(float(np.mean(np.asarray(ok))))
        if verbose and (k % max(steps // 10, 1) == 0 or k == steps - 1):
            print(f"step {k:4d}  loss {loss:.3e}  tool translation err {t_err:.2e} m  "
                  f"rotation err {r_err:.2e} rad  solved {hist['solved'][-1]:.0%}")
    hist["compile_s"] = t_compile
    hist["step_ms"] = 1e3 * (time.perf_counter() - t1) / max(steps - 1, 1)
    hist["final"] = tool_errors(phi)
    hist["phi"] = np.asarray(phi)
    if verbose:
        t, r = hist["final"]
        print(f"final tool estimate {np.round(hist['phi'], 6)} (true {TOOL_TRUE}); translation "
              f"error {t:.3e} m, rotation error {r:.3e} rad; first step (compile) "
              f"{t_compile:.1f} s, then {hist['step_ms']:.2f} ms/step")
    return hist


def plot(hist, path):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.semilogy(hist["loss"], label="loss  mean |q - q_cmd|^2 (rad^2)")
    ax.semilogy(hist["t_err"], label="tool translation error (m)")
    ax.semilogy(hist["r_err"], label="tool rotation error (rad)")
    ax.set_xlabel("optax step")
    ax.set_title("Tool calibration through FK and jaxik.solve")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    os.makedirs(path.parent, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=16)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lr", type=float, default=5e-3)
    ap.add_argument("--float32", action="store_true", help="run in float32 (default float64)")
    args = ap.parse_args()
    if not args.float32:
        jax.config.update("jax_enable_x64", True)
    hist = run(args.poses, args.steps, args.seed, args.lr)
    png = plot(hist, OUT / "calibrate.png")
    if png:
        print(f"wrote {png}")


if __name__ == "__main__":
    main()
