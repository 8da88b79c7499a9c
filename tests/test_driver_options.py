"""The driver's options that the default solver is made of: the closed-form Jacobian provider,
the active-set step and the stall exit (jaxik.solvers.driver / problem), each a SolverConfig
field any config can take, checked against the generic path and by their definitions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
from jaxik.solvers import driver
from jaxik.solvers.config import SolverConfig
from jaxik.solvers.result import Status


@pytest.fixture(scope="module")
def pa10():
    return jaxik.load_robot("pa10")


def _lanes(chain, cfg, T, q0):
    cfg = cfg.cast(jnp.float64)
    run = jax.jit(jax.vmap(lambda t, q: driver.run_lane(chain, cfg, t,
                                                        driver.init_lane(chain, cfg, t, q))))
    return run(jnp.asarray(T), jnp.asarray(q0))


def test_closed_form_jacobian_runs_the_same_iterations_as_autodiff(pa10):
    """jacobian="closed_form" is the autodiff Jacobian of the same residual: the same
    iterations, the same answers (to the rounding of two computations of one matrix)."""
    T = np.array(jaxik.fk(pa10, pa10.random_q(16, seed=21)))
    q0 = np.broadcast_to(pa10.midrange(), (16, 7))
    cf = jaxik.DEFAULT_CONFIG.replace(max_iters=60, stall_exit=False)
    a = _lanes(pa10, cf, T, q0)
    b = _lanes(pa10, cf.replace(jacobian="autodiff"), T, q0)
    np.testing.assert_array_equal(np.asarray(a.ok), np.asarray(b.ok))
    np.testing.assert_array_equal(np.asarray(a.it), np.asarray(b.it))
    ok = np.asarray(a.ok)
    assert ok.mean() >= 0.5
    np.testing.assert_allclose(np.asarray(a.q)[ok], np.asarray(b.q)[ok], atol=1e-9)


def test_stall_exit_ends_a_hopeless_trial_early_with_its_own_status(pa10):
    T = np.array(jaxik.fk(pa10, pa10.random_q(4, seed=22)))
    T[:, :3, 3] += 5.0                                     # out of reach: no trial succeeds
    q0 = np.broadcast_to(pa10.midrange(), (4, 7))
    on = _lanes(pa10, jaxik.DEFAULT_CONFIG.replace(max_iters=200), T, q0)
    off = _lanes(pa10, jaxik.DEFAULT_CONFIG.replace(max_iters=200, stall_exit=False), T, q0)
    assert np.all(np.asarray(on.status) == Status.STALLED)
    assert np.all(np.asarray(on.it) < 200)
    assert np.all(np.asarray(off.status) == Status.MAX_ITERATIONS)
    assert np.all(np.asarray(off.it) == 200)
    # the stall rule itself: the last stall_limit iterations cut the merit by less than 0.8
    # (or the damping hit its maximum); reproduced by running the lanes step by step
    cfg = jaxik.DEFAULT_CONFIG.replace(max_iters=200).cast(jnp.float64)
    s = driver.init_lane(pa10, cfg, jnp.asarray(T[0]), jnp.asarray(q0[0]))
    merits, lams = [float(s.merit)], [float(s.lam)]
    step = jax.jit(lambda st: driver.step_lane(pa10, cfg, jnp.asarray(T[0]), st))
    while not bool(s.done):
        s = step(s)
        merits.append(float(s.merit))
        lams.append(float(s.lam))
    assert len(merits) - 1 == int(on.it[0])
    m = np.array(merits)
    hit_max = lams[-1] >= 1e3
    last3 = m[-4:]
    assert hit_max or np.all(~(last3[1:] < 0.8 * last3[:-1]))


def test_a_config_with_the_stall_exit_keeps_its_result_under_restarts(pa10):
    """A thesis config with the stall exit and the active set runs under the default
    strategy as well as alone: its trials are driver trials."""
    T = np.array(jaxik.fk(pa10, pa10.random_q(8, seed=23)))
    cfg = SolverConfig(method="dls", joint_limits="clamp", metric="ReOrVe(IDTY)",
                       criterion="geodesic", pos_tol=1e-6, rot_tol=1e-6, max_iters=40,
                       active_set=True, stall_exit=True)
    res = jaxik.solve(pa10, T, config=cfg, seeds="restart:16")
    assert np.asarray(res.success).all()
    assert (np.asarray(res.pos_err) <= 1e-6).all() and (np.asarray(res.rot_err) <= 1e-6).all()


@pytest.mark.parametrize("changes, says", [
    (dict(jacobian="closed_form"), "closed_form"),              # metric AxInPr(ijk)
    (dict(active_set=True), "active_set"),                      # joint_limits vjm_trig
    (dict(stall_ratio=1.5), "stall_ratio"),
    (dict(stall_ratio=0.0), "stall_ratio"),
    (dict(stall_limit=0), "stall_limit"),
    (dict(stall_limit=2.5), "stall_limit"),
    (dict(stall_exit="yes"), "stall_exit"),
    (dict(jacobian="numeric"), "jacobian"),
])
def test_option_errors_name_the_field(pa10, changes, says):
    with pytest.raises(ValueError, match=says):
        cfg = SolverConfig(**changes)
        cfg.validate(pa10, 6)


def test_options_have_no_thesis_token_and_say_so():
    cfg = SolverConfig(stall_exit=True)
    with pytest.raises(ValueError, match="stall_exit"):
        cfg.to_key()
    assert "stall" not in SolverConfig().to_key().lower()
