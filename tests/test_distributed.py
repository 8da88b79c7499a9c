"""jaxik.distributed: sharded targets over 4 host devices, pieces over devices, and a two-process
run over 127.0.0.1.

Each run is a subprocess (the host device count is fixed when jax starts); the three start
together and this process only compares numbers, so it compiles nothing itself.
"""

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

import jaxik
from jax.sharding import PartitionSpec
from jaxik.distributed import process_share
from jaxik.stream import merge_results
from reference import dh_fk

N, SHARD = 256, 64
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

DEVICES_SCRIPT = r"""
import json, sys
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
import jaxik
from jaxik import distributed as D

src, out = sys.argv[1], sys.argv[2]
T = np.load(src)["T"]
chain = jaxik.load_robot("puma")
devs = jax.devices()
mesh = Mesh(np.array(devs), ("d",))
sh = NamedSharding(mesh, P("d"))
Ts = jax.device_put(T, sh)
res = D.solve_sharded(chain, Ts)
jax.block_until_ready(res)
again = D.solve_sharded(chain, jax.device_put(T[::-1].copy(), sh))   # new values: no retrace
jax.block_until_ready(again)
traces = jaxik.memo.TRACES["distributed.sharded"]
api = jaxik.solve(chain, Ts)          # the public entry hands sharded targets over
api_devices = jaxik.solve_batch(chain, T, devices=devs[:2], chunk_size=%d)
info = dict(n_devices=len(devs), traces=traces,
            api_sharded=all(x.sharding == y.sharding for x, y in zip(api, res)),
            specs=sorted({str(x.sharding.spec) for x in res}),
            same_mesh=all(x.sharding.mesh == mesh for x in res),
            shard_devices=[[s.device.id, s.index[0].start] for s in res.q.addressable_shards],
            target_devices=[[s.device.id, s.index[0].start] for s in Ts.addressable_shards])
ref = [jaxik.solve(chain, T[a:a + %d]) for a in range(0, len(T), %d)]
on = D.solve_batch_on_devices(chain, T, devices=devs[:2], chunk_size=%d)
arrays = {}
for f in res._fields:
    arrays["sharded_" + f] = np.asarray(getattr(res, f))
    arrays["ref_" + f] = np.concatenate([np.asarray(getattr(r, f)) for r in ref])
    arrays["on_" + f] = np.asarray(getattr(on, f))
    arrays["api_" + f] = np.asarray(getattr(api, f))
    arrays["apidev_" + f] = np.asarray(getattr(api_devices, f))
np.savez(out, **arrays)
print(json.dumps(info))
""" % (SHARD, SHARD, SHARD, SHARD)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("distributed")
    chain = jaxik.load_robot("puma")
    T = np.asarray(jaxik.fk(chain, chain.random_q(N, seed=11)))
    np.savez(d / "t.npz", T=T)
    base = dict(os.environ, JAX_PLATFORMS="cpu",
                PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    flags = " ".join(f for f in base.get("XLA_FLAGS", "").split()   # keep the suite's flags
                     if "xla_force_host_platform_device_count" not in f)
    base["XLA_FLAGS"] = flags
    procs = {"devices": subprocess.Popen(
        [sys.executable, "-c", DEVICES_SCRIPT, str(d / "t.npz"), str(d / "dev.npz")],
        env=dict(base, XLA_FLAGS=(flags + " --xla_force_host_platform_device_count=4").strip()),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)}
    port = _free_port()
    for i in range(2):
        procs[f"p{i}"] = subprocess.Popen(
            [sys.executable, "-m", "jaxik.cli", "solve", "--robot", "puma", "--targets",
             str(d / "t.npz"), "--out", str(d / "r.parquet"), "--chunk", str(SHARD), "--quiet",
             "--distributed", "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2",
             "--process-id", str(i)], env=base, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)
    outs = {}
    try:
        for k, p in procs.items():
            o, e = p.communicate(timeout=300)
            assert p.returncode == 0, f"{k} failed:\n{e[-3000:]}"
            outs[k] = o
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    arrays = dict(np.load(d / "dev.npz"))
    info = json.loads(outs["devices"].strip().splitlines()[-1])
    return dict(dir=d, T=T, chain=chain, a=arrays, info=info, outs=outs)


DISCRETE = ("success", "reached", "in_range", "iterations", "status", "trial", "n_trials",
            "stage")
FLOATS = ("q", "pos_err", "rot_err", "residual_norm")


def _compare(a, b, what):
    for f in DISCRETE:
        np.testing.assert_array_equal(a[f], b[f], err_msg=f"{what}: {f}")
    for f in FLOATS:  # separately compiled programs: equal up to last-bit rounding
        np.testing.assert_allclose(a[f], b[f], rtol=0, atol=1e-9, err_msg=f"{what}: {f}")


def _fields(arrays, prefix):
    return {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}


def test_sharded_result_equals_single_device_and_stays_sharded(runs):
    info, a = runs["info"], runs["a"]
    assert info["n_devices"] == 4
    assert info["traces"] == 1                      # the second call reused the program
    assert info["specs"] == [str(PartitionSpec("d"))] and info["same_mesh"]
    assert sorted(info["shard_devices"]) == sorted(info["target_devices"])
    assert sorted(start for _, start in info["shard_devices"]) == [0, 64, 128, 192]
    ref = _fields(a, "ref_")
    _compare(_fields(a, "sharded_"), ref, "sharded")
    assert ref["success"].mean() > 0.95
    # every success is real (independent FK of the returned joints)
    ok = ref["success"]
    Tq = np.stack([dh_fk("puma", q) for q in a["sharded_q"][ok]])
    assert np.abs(Tq[:, :3, :] - runs["T"][ok, :3, :]).max() < 1e-5


def test_pieces_on_two_devices_equal_single_device(runs):
    _compare(_fields(runs["a"], "on_"), _fields(runs["a"], "ref_"), "solve_batch_on_devices")


def test_public_entry_points_take_sharded_targets_and_devices(runs):
    """jaxik.solve hands sharded targets to solve_sharded (same sharding, same answer) and
    jaxik.solve_batch(devices=...) runs solve_batch_on_devices."""
    a = runs["a"]
    assert runs["info"]["api_sharded"]
    _compare(_fields(a, "api_"), _fields(a, "sharded_"), "jaxik.solve on sharded targets")
    _compare(_fields(a, "apidev_"), _fields(a, "on_"), "jaxik.solve_batch(devices=...)")


def test_two_processes_union_equals_single_process(runs):
    d, chain = runs["dir"], runs["chain"]
    shares = [process_share(N, SHARD, index=i, count=2) for i in range(2)]
    assert shares == [(0, 128), (128, 256)]
    files = [d / f"r.process-{i:05d}-of-00002.parquet" for i in range(2)]
    for i, f in enumerate(files):
        df = pd.read_parquet(f)
        assert df["target"].tolist() == list(range(*shares[i]))
        assert f"process {i} of 2: targets {shares[i][0]}:{shares[i][1]}" in runs["outs"][f"p{i}"]
    assert merge_results(files, d / "all.parquet") == N
    got = pd.read_parquet(d / "all.parquet")
    ref = jaxik.IKResult(**_fields(runs["a"], "ref_")).to_dataframe(
        joint_names=chain.active_joint_names).reset_index()
    assert got["target"].tolist() == list(range(N))
    for c in ref.columns:
        if c.startswith("q_") or c in FLOATS:
            np.testing.assert_allclose(got[c], ref[c], rtol=0, atol=1e-9, err_msg=c)
        else:
            np.testing.assert_array_equal(got[c].to_numpy(), ref[c].to_numpy(), err_msg=c)


def test_shares_and_bad_arguments():
    for n, chunk, count in [(10, 3, 3), (7, 1, 4), (2, 5, 3), (100, 7, 1), (0, 4, 2)]:
        got = [process_share(n, chunk, index=i, count=count) for i in range(count)]
        assert got[0][0] == 0 and got[-1][1] == n
        assert all(got[i][1] == got[i + 1][0] for i in range(count - 1))
        assert all(a % chunk == 0 or a == n for a, _ in got)
        sizes = [-(-(b - a) // chunk) for a, b in got]
        assert max(sizes) - min(sizes) <= 1
    from jaxik import distributed as D

    with pytest.raises(ValueError, match="index"):
        process_share(10, 1, index=2, count=2)
    with pytest.raises(ValueError, match="chunk"):
        process_share(10, 0)
    with pytest.raises(ValueError, match="NamedSharding"):
        D.solve_sharded(jaxik.load_robot("puma"), np.eye(4)[None])
    with pytest.raises(ValueError, match="devices"):
        D.solve_batch_on_devices(jaxik.load_robot("puma"), np.eye(4)[None], devices=[])
    import jax

    with pytest.raises(ValueError, match="workers"):
        D.solve_batch_on_devices(jaxik.load_robot("puma"), np.eye(4)[None],
                                 devices=jax.devices(), workers=2)
    with pytest.raises(ValueError, match="process_id must be below"):
        D.initialize("127.0.0.1:1", 2, 2)
    with pytest.raises(ValueError, match="host:port"):
        D.initialize("localhost", 2, 0)
    assert not D.is_sharded(np.eye(4)[None])
