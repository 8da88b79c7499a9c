"""jaxik as most users run it: jax's default settings (x64 off), float64 numpy inputs.

The rest of the suite enables x64 for the whole process (``conftest.py``), so this module runs
its calls in a fresh subprocess with ``JAX_ENABLE_X64=0`` and checks the answers here, in
float64: the default solve, ``solve_batch``, a tracked path and the command line."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import jaxik
from jaxik.solvers import lm

SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    import jax
    import jaxik
    assert not jax.config.jax_enable_x64
    out = sys.argv[1]
    chain = jaxik.load_robot("puma")
    q_true = np.asarray(chain.random_q((40,), seed=77), np.float64)
    T = np.asarray(jaxik.fk(chain, q_true), dtype=np.float64)      # float64 numpy targets
    one = jaxik.solve(chain, T[0])
    many = jaxik.solve(chain, T)
    batch = jaxik.solve_batch(chain, T, workers=2)
    # a short straight path from the start pose, float64 numpy samples
    q0 = np.asarray(chain.random_q((), seed=3), np.float64)
    T0 = np.asarray(jaxik.fk(chain, q0), np.float64)
    path = np.repeat(T0[None], 20, axis=0)
    path[:, 2, 3] += np.linspace(0.0, 0.02, 20)
    traj = jaxik.control.track(chain, path, q0, dt=0.01)
    info = dict(one_dtype=str(one.q.dtype), many_dtype=str(many.q.dtype),
                batch_dtype=str(batch.q.dtype), result_dtype=str(many.dtype),
                traj_dtype=str(traj.q.dtype), traj_success=bool(traj.success),
                traj_pos=float(np.max(np.asarray(traj.pos_err))))
    np.savez(out + ".npz", T=T, q_one=np.asarray(one.q), ok_one=np.asarray(one.success),
             q_many=np.asarray(many.q), ok_many=np.asarray(many.success),
             q_batch=np.asarray(batch.q), ok_batch=np.asarray(batch.success),
             path=path, traj_q=np.asarray(traj.q))
    with open(out + ".json", "w") as f:
        json.dump(info, f)
    # the command line on a float64 target file
    np.save(out + "-targets.npy", T[:10])
    from jaxik.cli import main
    status = main(["solve", "--robot", "puma", "--targets", out + "-targets.npy",
                   "--out", out + "-cli.csv"])
    sys.exit(status)
""")


@pytest.fixture(scope="module")
def x64_off_run(tmp_path_factory):
    base = str(tmp_path_factory.mktemp("x64off") / "run")
    env = dict(os.environ, JAX_ENABLE_X64="0")
    proc = subprocess.run([sys.executable, "-c", SCRIPT, base], env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with open(base + ".json") as f:
        info = json.load(f)
    return info, dict(np.load(base + ".npz")), base


def _errors(chain, q, T):
    """True position distance and rotation angle, float64 forward kinematics here."""
    Ta = np.asarray(jaxik.fk(chain, np.asarray(q, np.float64)))
    pos = np.linalg.norm(Ta[..., :3, 3] - T[..., :3, 3], axis=-1)
    # the angle from both parts of the relative rotation (atan2): the targets came from
    # float32 forward kinematics, orthonormal to ~1e-7 only, which arccos of the trace alone
    # would magnify to ~3e-4 rad
    Rr = np.einsum("...ji,...jk->...ik", Ta[..., :3, :3], T[..., :3, :3])
    c = (np.trace(Rr, axis1=-2, axis2=-1) - 1) / 2
    w = np.stack([Rr[..., 2, 1] - Rr[..., 1, 2], Rr[..., 0, 2] - Rr[..., 2, 0],
                  Rr[..., 1, 0] - Rr[..., 0, 1]], axis=-1) / 2
    return pos, np.arctan2(np.linalg.norm(w, axis=-1), c)


def test_solves_run_in_float32_and_say_so(x64_off_run):
    info, _, _ = x64_off_run
    for key in ("one_dtype", "many_dtype", "batch_dtype", "result_dtype", "traj_dtype"):
        assert info[key] == "float32", key


@pytest.mark.parametrize("name", ["one", "many", "batch"])
def test_float64_numpy_targets_solve_at_float32_tolerances(x64_off_run, name):
    """Every claimed success re-checked in float64 at the float32 defaults (the float32
    rounding of ``q`` itself allowed for)."""
    _, d, _ = x64_off_run
    chain = jaxik.load_robot("puma")
    T = d["T"][0] if name == "one" else d["T"]
    q, ok = d[f"q_{name}"], d[f"ok_{name}"]
    assert np.mean(ok) >= 0.95
    pos, rot = _errors(chain, q, T)
    p, r = lm.FLOAT32_TOLERANCES
    assert np.all(pos[ok] <= p + 1e-6) and np.all(rot[ok] <= r + 2e-6)


def test_a_tracked_path_in_float32_follows_the_path(x64_off_run):
    info, d, _ = x64_off_run
    chain = jaxik.load_robot("puma")
    assert info["traj_success"]
    pos, rot = _errors(chain, d["traj_q"], d["path"])
    assert pos.max() <= 0.01 and rot.max() <= np.radians(1.0)   # the control defaults
    assert abs(info["traj_pos"] - pos.max()) <= 1e-5


def test_the_command_line_solves_float64_target_files(x64_off_run):
    import pandas as pd
    _, d, base = x64_off_run
    chain = jaxik.load_robot("puma")
    df = pd.read_csv(base + "-cli.csv")
    assert len(df) == 10 and df["success"].astype(bool).all()
    q = df[[c for c in df.columns if c.startswith("q_")]].to_numpy()
    pos, rot = _errors(chain, q, d["T"][:10])
    assert pos.max() <= 1e-6 + 1e-9 and rot.max() <= 1e-6 + 1e-9
