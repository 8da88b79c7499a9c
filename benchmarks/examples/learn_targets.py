"""Learning through the IK solve: recover unknown target poses from observed joint configurations.

Each unknown target pose is parametrised by ``theta = (p, r)``, a position (m) and a rotation
vector (rad): ``T(theta) = [exp(r), p]``. Given the joint configurations ``q_obs`` the robot
took for the true targets, a jitted optax loop minimises

    L(theta) = mean_i |solve(chain, T(theta_i)).q - q_obs_i|^2

through ``jaxik.solve``: its gradient is the implicit-function derivative of the solution
(``jaxik.solvers.implicit``), one linear solve per target and step, the iterations are never
differentiated. Each step's solve starts from the previous step's solution (a warm start that
stays on the branch of the observed configuration; the first one starts from ``q_obs``).

    PYTHONPATH=. python benchmarks/examples/learn_targets.py [--targets 16] [--steps 300]
        [--optimizer adam|lbfgs]

prints the loss and the position / rotation errors of the recovered targets, and writes
``benchmarks/out/examples/learn_targets_<optimizer>.png`` when matplotlib is installed. The
robot is PUMA (6 dof, non-redundant: a locally unique solution, so the answer is the true
pose).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

import jaxik

OUT = pathlib.Path(__file__).resolve().parents[1] / "out" / "examples"
#: one trial from the warm start and no random restarts: the solution stays on the branch of
#: the observed configuration (a restart could land on another branch, a jump of the loss)
SEEDS = "restart:1"


def tolerances() -> dict:
    """Solve tolerances: 1e-10 m / rad in float64 (the recovered poses cannot be more accurate
    than the solutions they are fitted through; the default 1e-6 leaves a floor of ~1e-6),
    the float32 defaults otherwise."""
    return dict(pos_tol=1e-10, rot_tol=1e-10) if jax.config.jax_enable_x64 else {}


def pose(theta):
    """``T(theta) (..., 4, 4)`` from ``theta (..., 6) = (p, rotation vector)``."""
    R = jaxik.rotations.exp(theta[..., 3:])
    top = jnp.concatenate([R, theta[..., :3, None]], axis=-1)
    last = jnp.broadcast_to(jnp.asarray([0.0, 0.0, 0.0, 1.0], theta.dtype),
                            theta.shape[:-1] + (1, 4))
    return jnp.concatenate([top, last], axis=-2)


def _theta_of(T):
    """``(p, rotation vector)`` of poses (numpy)."""
    T = np.asarray(T)
    return np.concatenate([T[..., :3, 3], np.asarray(jaxik.rotations.log(T[..., :3, :3]))], -1)


def well_conditioned(chain, n: int, rng, lo_frac=0.3, hi_frac=0.7, max_cond=15.0):
    """``n`` configurations drawn in the middle of the joint ranges whose geometric Jacobian
    has a condition number below ``max_cond`` (away from singular configurations, where the
    solution's derivative blows up)."""
    lo, hi = chain.nominal_limits()
    out = []
    while len(out) < n:
        q = lo + (hi - lo) * rng.uniform(lo_frac, hi_frac, size=(4 * n, chain.dof))
        s = np.linalg.svd(np.asarray(jaxik.jacobian(chain, q)), compute_uv=False)
        out.extend(q[s[:, 0] < max_cond * s[:, -1]])
    return np.asarray(out[:n])


def problem(chain, n_targets: int, seed: int, q_noise=0.08):
    """True configurations (well-conditioned, in the middle of the joint ranges), their poses
    as ``theta*``, and the initial guess ``theta0``: the poses of the configurations moved by
    ``q_noise`` rad (reachable by construction; a few cm and about 0.1 rad from the truth)."""
    rng = np.random.default_rng(seed)
    q_obs = well_conditioned(chain, n_targets, rng)
    theta_true = _theta_of(jaxik.fk(chain, q_obs))
    q_guess = q_obs + rng.normal(size=q_obs.shape) * q_noise
    return q_obs, theta_true, _theta_of(jaxik.fk(chain, q_guess))


def make_step(chain, q_obs, tx, line_search=False):
    """The jitted training step ``(theta, opt_state, q_start) -> (theta, opt_state, q, loss,
    solved)``."""
    q_obs = jnp.asarray(q_obs)
    tol = tolerances()

    def loss_fn(theta, q_start):
        # an unsolved target keeps its (best visited) q in the loss, with a zero gradient
        res = jaxik.solve(chain, pose(theta), q0=q_start, seeds=SEEDS, **tol)
        err = res.q - q_obs
        return jnp.mean(jnp.sum(err * err, axis=-1)), res

    @jax.jit
    def step(theta, opt_state, q_start):
        (loss, res), g = jax.value_and_grad(loss_fn, has_aux=True)(theta, q_start)
        if line_search:   # L-BFGS: its line search evaluates the loss (and the solve) again
            updates, opt_state = tx.update(g, opt_state, theta, value=loss, grad=g,
                                           value_fn=lambda th: loss_fn(th, q_start)[0])
        else:
            updates, opt_state = tx.update(g, opt_state, theta)
        q_next = jnp.where(res.success[:, None], res.q, q_start)
        return optax.apply_updates(theta, updates), opt_state, q_next, loss, res.success
    return step


def errors(theta, theta_true):
    """Mean position error (m) and rotation angle (rad) between the poses."""
    Ta, Tb = np.asarray(pose(jnp.asarray(theta))), np.asarray(pose(jnp.asarray(theta_true)))
    dp = np.linalg.norm(Ta[:, :3, 3] - Tb[:, :3, 3], axis=-1)
    Rr = np.einsum("nij,nkj->nik", Ta[:, :3, :3], Tb[:, :3, :3])
    angle = np.linalg.norm(np.asarray(jaxik.rotations.log(Rr)), axis=-1)  # accurate near 0
    return float(dp.mean()), float(angle.mean())


def optimizer(name: str, lr: float, halve_every: int):
    """``"adam"``: Adam at rate ``lr``, halved every ``halve_every`` steps; ``"lbfgs"``:
    optax's L-BFGS with its zoom line search (``lr`` unused)."""
    if name == "lbfgs":
        return optax.lbfgs(), True
    if name == "adam":
        return optax.adam(optax.exponential_decay(lr, transition_steps=max(halve_every, 1),
                                                  decay_rate=0.5)), False
    raise ValueError(f"optimizer must be 'adam' or 'lbfgs', got {name!r}")


def run(n_targets=16, steps=300, seed=0, lr=1e-2, robot="puma", opt="adam", halve_every=None,
        verbose=True):
    """Train (``halve_every``: Adam's rate halves every so many steps, default a quarter of
    the steps); returns the history (``loss``, ``pos_err``, ``rot_err``, ``solved`` per step),
    ``final`` errors, ``compile_s`` and ``step_ms``."""
    chain = jaxik.load_robot(robot)
    q_obs, theta_true, theta0 = problem(chain, n_targets, seed)
    tx, line_search = optimizer(opt, lr, halve_every or steps // 4)
    step = make_step(chain, q_obs, tx, line_search)
    theta = jnp.asarray(theta0)
    opt_state = tx.init(theta)
    q_start = jnp.asarray(q_obs)
    hist = {"loss": [], "pos_err": [], "rot_err": [], "solved": []}
    t0 = time.perf_counter()
    for k in range(steps):
        p_err, r_err = errors(theta, theta_true)
        theta, opt_state, q_start, loss, ok = step(theta, opt_state, q_start)
        loss = float(loss)
        if k == 0:
            t_compile = time.perf_counter() - t0
            t1 = time.perf_counter()
        hist["loss"].append(loss)
        hist["pos_err"].append(p_err)
        hist["rot_err"].append(r_err)
        hist["solved"].append(float(np.mean(np.asarray(ok))))
        if verbose and (k % max(steps // 10, 1) == 0 or k == steps - 1):
            print(f"step {k:4d}  loss {loss:.3e}  pos err {p_err:.2e} m  rot err {r_err:.2e} rad"
                  f"  solved {hist['solved'][-1]:.0%}")
    hist["compile_s"] = t_compile
    hist["step_ms"] = 1e3 * (time.perf_counter() - t1) / max(steps - 1, 1)
    hist["final"] = errors(theta, theta_true)
    if verbose:
        p, r = hist["final"]
        print(f"final: mean position error {p:.3e} m, mean rotation error {r:.3e} rad "
              f"(from {hist['pos_err'][0]:.3e} m, {hist['rot_err'][0]:.3e} rad); "
              f"first step (compile) {t_compile:.1f} s, then {hist['step_ms']:.2f} ms/step")
    return hist


def plot(hist, path):
    """Convergence curves (log scale) as a PNG; None when matplotlib is missing."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.semilogy(hist["loss"], label="loss  mean |q - q_obs|^2 (rad^2)")
    ax.semilogy(hist["pos_err"], label="target position error (m)")
    ax.semilogy(hist["rot_err"], label="target rotation error (rad)")
    ax.set_xlabel("optax step")
    ax.set_title("Recovering target poses through jaxik.solve")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    os.makedirs(path.parent, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--targets", type=int, default=16)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lr", type=float, default=1e-2)
    ap.add_argument("--optimizer", choices=("adam", "lbfgs"), default="adam")
    ap.add_argument("--float32", action="store_true", help="run in float32 (default float64)")
    args = ap.parse_args()
    if not args.float32:
        jax.config.update("jax_enable_x64", True)
    hist = run(args.targets, args.steps, args.seed, args.lr, opt=args.optimizer)
    png = plot(hist, OUT / f"learn_targets_{args.optimizer}.png")
    if png:
        print(f"wrote {png}")


if __name__ == "__main__":
    main()
