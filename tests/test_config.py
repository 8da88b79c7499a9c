"""The solver config language (jaxik.solvers.tokens / config / validation): keys round-trip,
a key and its typed config solve identically, bad tokens and hyperparameters are errors, and the
metric is a pytree child (new weights never recompile)."""

import itertools
import math
import random

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxik
import jaxik.metrics as M
from jaxik.solvers import SolverConfig, make_config, parse_config
from jaxik.solvers.residual import resolve_metric
from jaxik.solvers.tokens import NUMERIC_TOKENS, TOKENS, split_key

ALG = [t.text for t in TOKENS if t.family == "algorithm"] + ["HBN", "DLS(MADF)"]
JL = [t.text for t in TOKENS if t.family == "joint limits"] + ["NONE"]
CRIT = ["", "THESIS", "STRICT", "GEODESIC", "GEODESIC-PTOL0.005-RTOL0.02", "PTOL1e-05"]
METRICS = ["AxInPr(ijk)", "DiCaCo+ReOrVe(CGR)", "DiCaCo", "EuDi+DiUnQu", "ReRoAn",
           "DiCaCo(xy)+AxInPr(k)"]
NUMS = ["", "MNI30", "MNI0-K0.5", "DF0.002-G3", "IDF0.1-DFG1.5-K2"]


def generated_keys():
    """Every algorithm token with every joint-limit token, the other families cycled in; then
    every base metric key once."""
    keys = []
    for i, (alg, jl) in enumerate(itertools.product(ALG, JL)):
        toks = [alg, jl, METRICS[i % len(METRICS)], NUMS[i % len(NUMS)], CRIT[i % len(CRIT)]]
        if i % 3 == 0:
            toks.append("GWPI")
        if i % 4 == 1:
            toks.append("CHIAVERINI")
        keys.append("-".join(t for t in toks if t))
    keys += [f"JPI-NM-{m}-MNI10" for m in M.names()]
    return keys


KEYS = generated_keys()


def test_generated_keys_cover_every_token():
    toks = {t.upper() for k in KEYS for t in split_key(k)}
    for t in TOKENS:
        assert t.text.upper() in toks, t.text
    for prefix in NUMERIC_TOKENS:
        assert any(x.startswith(prefix) and x[len(prefix):][:1].isdigit() for x in toks), prefix


def test_every_key_round_trips():
    for key in KEYS:
        cfg = parse_config(key)
        canon = cfg.to_key()
        assert parse_config(canon) == cfg, (key, canon)
        assert parse_config(canon).to_key() == canon
        assert cfg.name == canon


def test_token_order_does_not_matter():
    rnd = random.Random(3)
    for key in KEYS[::7]:
        toks = split_key(key)
        for _ in range(3):
            rnd.shuffle(toks)
            assert parse_config("-".join(toks)) == parse_config(key), key
    # solver tokens are case-insensitive
    assert parse_config("mni30-dls(cdf)-vjm(lm)-gwpi-df0.25-strict-AxInPr(ijk)") == \
        parse_config("AxInPr(ijk)-STRICT-DF0.25-GWPI-VJM(LM)-DLS(CDF)-MNI30")


def test_typed_configs_round_trip():
    n = 0
    for method, damping, jl, rir, w, proj in itertools.product(
            ("jt", "jpi", "dls", "halley", "newton", "lbfgs"),
            (None, "none", "constant", "adaptive", "manipulability"),
            ("none", "gpm", "vjm_linear", "clamp"), (None, False), ("none", "gwpi"),
            ("pinv", "dls")):
        cfg = SolverConfig(method=method, damping=damping, joint_limits=jl,
                           require_in_range=rir, weighting=w, projector=proj,
                           damping_factor=0.125, pos_tol=0.002, criterion="geodesic")
        has_key = (damping in (None, "none") or method in ("jpi", "dls", "halley", "newton")) \
            and not (method == "newton" and damping == "manipulability") \
            and (rir is None or jl == "gpm" or (jl == "none" and w == "none"))
        if has_key:
            assert parse_config(cfg.to_key()) == cfg, cfg.name
            n += 1
        else:
            with pytest.raises(ValueError, match="no thesis key"):
                cfg.to_key()
            cfg.name  # a description never raises
    assert n > 300


def test_fields_of_keys():
    """The meaning of each token, spelled out independently of the token table."""
    c = parse_config("DLS(ADF)-VJM(TM)-AxInPr(ijk)-MNI60")
    assert c == SolverConfig()
    assert (c.method, c.effective_damping, c.joint_limits) == ("dls", "adaptive", "vjm_trig")
    assert c.metric == M.get("DiCaCo+AxInPr(ijk)")
    # one meaning for DLS: the typed default, adaptive damping
    assert parse_config("DLS") == parse_config("DLS(ADF)") == SolverConfig(method="dls") \
        == SolverConfig(method="dls", damping="adaptive")
    assert parse_config("DLS(CDF)").effective_damping == "constant"
    assert parse_config("DLS(MAF)").effective_damping == "manipulability"
    assert parse_config("DLS(NONE)").effective_damping == "none"
    assert parse_config("HBN(CDF)") == SolverConfig(method="newton", damping="constant")
    c = parse_config("JPI-GPM*-MNI100")
    assert c.joint_limits == "gpm" and not c.in_range_required and c.max_iters == 100
    assert SolverConfig(method="jpi", joint_limits="GPM*") == c.replace(max_iters=60) == \
        parse_config(None, method="jpi", joint_limits="gpm*")
    assert parse_config("JPI-GPM").in_range_required
    c = parse_config("HALLEY-NM-STRICT")
    assert (c.criterion, c.pos_tol, c.rot_tol) == ("geodesic", 1e-6, 1e-6)
    c = parse_config("THESIS")
    assert (c.criterion, c.pos_tol, c.rot_tol) == ("thesis", 0.01, math.radians(1.0))
    c = parse_config("GEODESIC-PTOL1e-05-RTOL0.002-K0.5-DF0.003-G4")
    assert (c.criterion, c.pos_tol, c.rot_tol) == ("geodesic", 1e-5, 0.002)
    assert (c.step_size, c.damping_factor, c.damping_gain) == (0.5, 0.003, 4.0)
    c = parse_config("JPI-GWPI-CHIAVERINI")
    assert c.weighting == "gwpi" and c.projector == "dls"
    # overrides win over the key
    assert parse_config("MNI60-DLS(CDF)", max_iters=5, damping="adaptive") == \
        SolverConfig(max_iters=5)


def test_orientation_key_means_pose_task_everywhere():
    pose = M.get("DiCaCo+AxInPr(ijk)")
    for cfg in (SolverConfig(metric="AxInPr(ijk)"), parse_config("AxInPr(ijk)"),
                parse_config(None, metric="AxInPr(ijk)"), SolverConfig().replace(metric="AxInPr(ijk)"),
                make_config(SolverConfig(metric="DiCaCo"), metric="AxInPr(ijk)"),
                make_config("DLS-ReRoAn", metric="AxInPr(ijk)")):
        assert cfg.metric == pose
    assert SolverConfig(metric="ReRoAn+AxInPr(k)").metric == M.get("DiCaCo+ReRoAn+AxInPr(k)")
    assert SolverConfig(metric="DiCaCo").metric == M.get("DiCaCo")
    assert SolverConfig(metric="EuDi+ReRoAn").metric == M.get("EuDi+ReRoAn")
    # a metric object is taken as given: orientation-only, and it has no key
    ori = SolverConfig(metric=M.get("AxInPr(ijk)"))
    assert ori.metric == M.get("AxInPr(ijk)") and ori.metric.size == 3
    with pytest.raises(ValueError, match="metric"):
        ori.to_key()
    assert "<AxInPr(ijk)>" in ori.name


def _solve_cases():
    """(key, typed fields) written out by hand: every family, typed spelled differently."""
    return [
        ("JT-NM-MNI5-K0.5", dict(method="jacobian_transpose", joint_limits="none",
                                 max_iters=5, step_size=0.5)),
        ("JPI-GPM*-AxInPr(ij)-MNI5", dict(method="jpi", joint_limits="gpm",
                                          require_in_range=False,
                                          metric="DiCaCo+AxInPr(ij)", max_iters=5)),
        ("DLS-VJM(TM)-MNI6", dict(max_iters=6)),
        ("DLS(CDF)-VJM(LM)-DF0.002-ReOrVe(CGR)-MNI5",
         dict(damping="constant", joint_limits="vjm_linear", damping_factor=0.002,
              metric=M.get("DiCaCo+ReOrVe(CGR)"), max_iters=5)),
        ("MNI5-DLS(MAF)-CLAMP-G3-STRICT", dict(damping="manipulability", joint_limits="clamp",
                                              damping_gain=3.0, criterion="strict",
                                              pos_tol=1e-6, rot_tol=1e-6, max_iters=5)),
        ("JPI-GPM-GWPI-CHIAVERINI-MNI5", dict(method="pseudo_inverse", joint_limits="gpm",
                                              weighting="gwpi", projector="chiaverini",
                                              max_iters=5)),
        ("SDLS-NM-DiCaCo-MNI5-GEODESIC-PTOL0.005",
         dict(method="sdls", joint_limits="nm", metric="DiCaCo", criterion="geodesic",
              pos_tol=0.005, max_iters=5)),
        ("HALLEY(CDF)-NM-MNI4", dict(method="halley", damping="cdf", joint_limits="none",
                                     max_iters=4)),
        ("HBN-NM-MNI4-RTOL0.03", dict(method="newton", joint_limits="none", rot_tol=0.03,
                                      max_iters=4)),
    ]


@pytest.fixture(scope="module")
def pa10():
    chain = jaxik.load_robot("pa10")
    q = chain.random_q(3, seed=11)
    return chain, np.asarray(jaxik.fk(chain, q))


@pytest.mark.parametrize("key,typed", _solve_cases(), ids=[k for k, _ in _solve_cases()])
def test_key_and_typed_config_solve_identically(pa10, key, typed):
    chain, T = pa10
    cfg = SolverConfig(**typed)
    assert cfg == parse_config(key) and cfg.to_key() == parse_config(key).to_key()
    a = jaxik.solve(chain, T, config=key)
    b = jaxik.solve(chain, T, config=cfg)
    for name in ("q", "success", "iterations", "pos_err", "rot_err"):
        np.testing.assert_array_equal(np.asarray(getattr(a, name)),
                                      np.asarray(getattr(b, name)), err_msg=name)
    assert np.all(np.isfinite(np.asarray(a.q)))


@pytest.mark.parametrize("key,near", [
    ("DLS-VJM(TN)", "VJM(TM)"), ("DSL(ADF)-NM", "DLS(ADF)"), ("JPI-AxInPr(ijq)", "AxInPr(ijk)"),
    ("JPI-DiCaCo+ReOrVe(CRG)", "ReOrVe(CGR)"), ("CHIAVRINI", "CHIAVERINI"), ("GPMX", "GPM*"),
    ("DLS-STRICTLY", "STRICT"), ("JT(CDF)", "JPI(CDF)"), ("MNIX", "MNI60")])
def test_unknown_token_lists_nearest(key, near):
    with pytest.raises(ValueError, match="nearest valid tokens") as err:
        parse_config(key)
    assert repr(near) in str(err.value)


@pytest.mark.parametrize("key,a,b", [
    ("DLS-JPI", "DLS", "JPI"), ("DLS(CDF)-DLS(ADF)", "DLS(CDF)", "DLS(ADF)"),
    ("AxInPr(ijk)-ReOrVe(CGR)", "AxInPr(ijk)", "ReOrVe(CGR)"),
    ("STRICT-THESIS", "STRICT", "THESIS"), ("THESIS-STRICT", "THESIS", "STRICT"),
    ("VJM(TM)-GPM", "VJM(TM)", "GPM"), ("GPM-GPM*", "GPM", "GPM*"),
    ("MNI60-MNI50", "MNI60", "MNI50"), ("DF0.1-IDF0.2", "DF0.1", "IDF0.2"),
    ("STRICT-PTOL0.01", "STRICT", "PTOL0.01"), ("GEODESIC-THESIS", "GEODESIC", "THESIS")])
def test_conflicting_tokens_name_both(key, a, b):
    with pytest.raises(ValueError, match="conflicting") as err:
        parse_config(key)
    assert repr(a) in str(err.value) and repr(b) in str(err.value)


def test_repeated_equal_tokens_are_not_conflicts():
    assert parse_config("MNI60-MNI60-DLS-DLS(ADF)-STRICT-GEODESIC") == \
        parse_config("DLS-MNI60-STRICT")


BAD = [("damping_factor", 0.0), ("damping_factor", -0.1), ("damping_factor", math.nan),
       ("damping_gain", 1.0), ("damping_gain", 0.5), ("damping_gain", math.nan),
       ("damping_min", 0.0), ("damping_max", -1.0), ("damping_max", math.nan),
       ("step_size", 0.0), ("step_size", -1.0), ("step_size", math.nan),
       ("pos_tol", -0.01), ("pos_tol", math.nan), ("pos_tol", math.inf), ("pos_tol", 0.0),
       ("rot_tol", -1.0), ("rot_tol", math.inf), ("rot_tol", math.nan),
       ("max_iters", 60.5), ("max_iters", -1), ("max_iters", math.inf), ("max_iters", True),
       ("max_iters", np.float64(2.5)), ("max_step", 0.0), ("max_step", -1.0),
       ("max_step", math.nan), ("manip_threshold", 0.0), ("stiffness", np.array([1.0, -1.0])),
       ("learning_rate", 0.0), ("sdls_gamma_max", -1.0), ("gpm_gain", math.nan),
       ("gpm_gain", -1.0), ("lbfgs_memory", 0), ("ee", -1), ("damping_factor", "0.4")]


@pytest.mark.parametrize("name,value", BAD, ids=[f"{n}={v!r}" for n, v in BAD])
def test_bad_hyperparameter_names_the_field(name, value):
    with pytest.raises(ValueError, match=name):
        SolverConfig(**{name: value})
    with pytest.raises(ValueError, match=name):
        SolverConfig().replace(**{name: value})
    with pytest.raises(ValueError, match=name):
        parse_config("DLS", **{name: value})
    if isinstance(value, float) and np.ndim(value) == 0:
        with pytest.raises(ValueError, match=name):
            SolverConfig(**{name: jnp.asarray(value)})   # concrete jax arrays are checked


@pytest.mark.parametrize("key,field", [("DLS-DF0", "damping_factor"), ("K0", "step_size"),
                                       ("G1", "damping_gain"), ("PTOL0", "pos_tol"),
                                       ("MNI6.5", "max_iters"), ("DF0.5-DLS-RTOLinf", "rot_tol")])
def test_bad_numbers_in_keys(key, field):
    with pytest.raises(ValueError, match=field):
        parse_config(key)


def test_unknown_field_is_an_error():
    with pytest.raises(ValueError, match="damping_factor"):
        parse_config("DLS", damping_facter=0.3)
    with pytest.raises(ValueError, match="unknown field"):
        SolverConfig().replace(tolerance=1.0)


def test_good_values_accepted_and_traced_values_not_checked():
    c = SolverConfig(max_iters=np.int64(7), max_step=math.inf, damping_max=math.inf,
                     stiffness=np.array([1.0, 2.0]), gpm_gain=0.0)
    assert int(c.max_iters) == 7
    # under a caller's jit nothing is checked: the traced value is passed through
    out = jax.jit(lambda x: SolverConfig(damping_factor=x, max_iters=x).damping_factor)(-1.0)
    assert float(out) == -1.0


def _count_traces():
    n = [0]

    def f(cfg, x):
        n[0] += 1
        T = jnp.eye(4, dtype=x.dtype).at[:3, 3].set(x)
        return resolve_metric(cfg.metric)(T, jnp.eye(4, dtype=x.dtype)) * cfg.damping_factor

    return jax.jit(f), n


def test_new_weights_do_not_recompile():
    f, n = _count_traces()
    base = M.get("DiCaCo+AxInPr(ijk)")
    x = jnp.asarray([0.1, -0.2, 0.3])
    w1, w2 = jnp.arange(1.0, 7.0), jnp.asarray([2.0, 0.5, 1.0, 3.0, 1.0, 1.0])
    e1 = f(SolverConfig(metric=M.Weighted(base, w1)), x)
    e2 = f(SolverConfig(metric=M.Weighted(base, w2), damping_factor=0.7), x)
    assert n[0] == 1
    raw = np.asarray(base(np.asarray(jnp.eye(4).at[:3, 3].set(x)), np.eye(4)))
    np.testing.assert_allclose(np.asarray(e1), raw * np.asarray(w1) * 0.4, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(e2), raw * np.asarray(w2) * 0.7, rtol=1e-12)
    # a different weight shape (a full matrix) is a different computation
    f(SolverConfig(metric=M.Weighted(base, jnp.eye(6))), x)
    assert n[0] == 2


def test_same_key_configs_are_equal_and_share_the_cache():
    f, n = _count_traces()
    a, b = parse_config("DLS(ADF)-VJM(TM)-ReOrVe(CGR)-MNI30"), parse_config("MNI30-ReOrVe(CGR)-DLS")
    assert a == b and a.metric == b.metric
    x = jnp.zeros(3)
    f(a, x), f(b, x), f(SolverConfig(metric="ReOrVe(CGR)", max_iters=30), x)
    assert n[0] == 1
    f(parse_config("DLS-ReRoAn"), x)   # another metric is another computation
    assert n[0] == 2


def test_cast_casts_the_metric_leaves():
    cfg = SolverConfig(metric=M.Weighted(M.get("DiCaCo+AxInPr(ijk)"), np.ones(6)))
    c32 = cfg.cast(jnp.float32)
    assert c32.metric.W.dtype == jnp.float32 and c32.damping_factor.dtype == jnp.float32
    assert c32.max_iters.dtype == jnp.int32 and int(c32.max_iters) == 60
    leaves = jax.tree_util.tree_leaves(c32)
    assert any(leaf is c32.metric.W for leaf in leaves)


def test_objectives_have_no_key():
    cfg = SolverConfig(objectives=(jaxik.solvers.JointMidrange(),))
    with pytest.raises(ValueError, match="objectives"):
        cfg.to_key()
    assert cfg.name == SolverConfig().to_key()
