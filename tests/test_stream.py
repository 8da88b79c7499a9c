"""jaxik.stream: chunked target readers and resumable parquet streams.

The reference answer is :func:`jaxik.solve_batch` of the whole batch with pieces equal to the
stream's chunks; an interrupted run (a real SIGINT in this process, a SIGKILL of a subprocess)
resumed must give exactly the same file, every target once.
"""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

import jaxik
from jaxik.cli import main
from jaxik.stream import merge_results, open_targets, part_paths, quat_to_matrix, solve_stream
from jaxik.stream.manifest import describe, differences
from reference import dh_fk

N, CHUNK = 256, 64
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

KILL_SCRIPT = r"""
import sys, time
import jax
jax.config.update("jax_enable_x64", True)
import jaxik
from jaxik.stream import solve_stream
src, out = sys.argv[1], sys.argv[2]

def slow(info):                       # keeps the run going long enough to be killed mid-way
    print("chunk", info["chunks_done"], flush=True)
    time.sleep(2.0)

solve_stream(jaxik.load_robot("puma"), src, out, chunk_size=%d, progress=slow)
""" % CHUNK


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    d = tmp_path_factory.mktemp("stream")
    chain = jaxik.load_robot("puma")
    q = chain.random_q(N, seed=7)
    T = np.asarray(jaxik.fk(chain, q))
    np.savez(d / "t.npz", T=T)
    # a SIGKILLed run in a subprocess, started first so that it runs beside the tests below
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT, str(d / "t.npz"),
                             str(d / "killed.parquet")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    ref = jaxik.solve_batch(chain, T, chunk_size=CHUNK)
    ref_df = ref.to_dataframe(joint_names=chain.active_joint_names).reset_index()
    yield dict(dir=d, chain=chain, T=T, ref=ref_df, proc=proc)
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def _check_complete(df, ref):
    """Every target exactly once, in order, and the rows identical to the reference."""
    assert df["target"].tolist() == list(range(N))
    pd.testing.assert_frame_equal(df, ref, check_exact=True)


def test_reference_solutions_are_real(data):
    """The reference itself: every success reaches its target by an independent FK."""
    ref, T, chain = data["ref"], data["T"], data["chain"]
    ok = ref["success"].to_numpy()
    assert ok.mean() > 0.95
    q = ref[[f"q_{n}" for n in chain.active_joint_names]].to_numpy()[ok]
    Tq = np.stack([dh_fk("puma", x) for x in q])
    assert np.abs(Tq[:, :3, 3] - T[ok, :3, 3]).max() < 1e-5
    assert np.abs(Tq[:, :3, :3] - T[ok, :3, :3]).max() < 1e-5


def test_readers_return_the_file_rows(data, tmp_path):
    T = data["T"]
    flat = T.reshape(N, 16)
    w = T[:, [2, 1, 0], [1, 0, 2]]  # any finite numbers: 7-column rows are normalised
    quat = np.column_stack([T[:, :3, 3], np.ones(N), 0.1 * w])
    np.save(tmp_path / "a.npy", T)
    np.savez_compressed(tmp_path / "b.npz", poses=flat)
    pd.DataFrame(flat, columns=[f"c{i}" for i in range(16)]).to_parquet(
        tmp_path / "c.parquet", row_group_size=50)
    pd.DataFrame(np.column_stack([np.arange(N), quat]),
                 columns=["target"] + list("xyzwabc")).astype({"target": int}).to_parquet(
        tmp_path / "d.parquet", row_group_size=40)
    np.savetxt(tmp_path / "e.csv", flat, delimiter=",", fmt="%.17g",
               header=",".join(f"c{i}" for i in range(16)), comments="")
    spans = [(0, N), (0, 1), (3, 77), (49, 151), (N - 1, N)]
    for name in ("a.npy", "b.npz", "c.parquet", "e.csv"):
        with open_targets(tmp_path / name) as r:
            assert len(r) == N
            for a, b in spans:
                np.testing.assert_array_equal(r.read(a, b), T[a:b], err_msg=name)
    with open_targets(tmp_path / "d.parquet") as r:
        for a, b in spans:
            np.testing.assert_allclose(r.read(a, b), quat_to_matrix(quat[a:b]),
                                       rtol=0, atol=1e-15)


def test_stream_equals_solve_batch_and_cli_resume_of_a_finished_file(data, capsys):
    d = data["dir"]
    s = solve_stream(data["chain"], d / "t.npz", d / "plain.parquet", chunk_size=CHUNK,
                     progress=False)
    assert s["n"] == N and s["chunks"] == N // CHUNK and s["skipped"] == 0 and s["new"] == N
    assert s["solved"] == int(data["ref"]["success"].sum())
    _check_complete(pd.read_parquet(d / "plain.parquet"), data["ref"])
    assert not os.path.exists(str(d / "plain.parquet") + ".parts")
    # the command line on a parquet copy of the targets gives the same file
    pd.DataFrame(data["T"].reshape(N, 16)).rename(columns=str).to_parquet(
        d / "t.parquet", row_group_size=100)
    assert main(["solve", "--robot", "puma", "--targets", str(d / "t.parquet"), "--out",
                 str(d / "cli.parquet"), "--chunk", str(CHUNK), "--quiet"]) == 0
    _check_complete(pd.read_parquet(d / "cli.parquet"), data["ref"])
    # resuming a finished run changes nothing
    before = os.stat(d / "cli.parquet").st_mtime_ns
    assert main(["solve", "--robot", "puma", "--targets", str(d / "t.parquet"), "--out",
                 str(d / "cli.parquet"), "--chunk", str(CHUNK), "--quiet", "--resume"]) == 0
    assert "resumed: 4 chunk(s) were already written" in capsys.readouterr().out
    assert os.stat(d / "cli.parquet").st_mtime_ns == before


def test_sigint_then_resume(data, capsys, monkeypatch):
    """A real SIGINT in the middle of a command-line run: exit 130, finished chunks kept,
    --resume completes the identical file. The signal is sent right after the first chunk's
    file is written (a watcher thread raced the run, which with warm programs can finish all
    chunks before the signal is handled)."""
    import jaxik.stream.run as stream_run
    d = data["dir"]
    out = str(d / "int.parquet")
    write = stream_run._write_part

    def write_then_interrupt(path, df):
        write(path, df)
        if len(part_paths(out)) == 1:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(stream_run, "_write_part", write_then_interrupt)
    args = ["solve", "--robot", "puma", "--targets", str(d / "t.npz"), "--out", out, "--chunk",
            str(CHUNK)]
    # Python's own SIGINT handler, the signal not blocked, as in a terminal (code run before
    # in this worker process may have left another handler or mask in place)
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])
    try:
        rc = main(args + ["--quiet"])
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        signal.signal(signal.SIGINT, old)
        monkeypatch.setattr(stream_run, "_write_part", write)
    assert rc == 130
    assert "run the same command with --resume" in capsys.readouterr().err
    kept = part_paths(out)
    assert 1 <= len(kept) < N // CHUNK and not os.path.exists(out)
    assert not [f for f in os.listdir(out + ".parts") if ".tmp-" in f]
    assert main(args + ["--resume"]) == 0  # with the progress line
    cap = capsys.readouterr()
    assert f"resumed: {len(kept)} chunk(s) were already written" in cap.out
    assert "ETA" in cap.err and f"{N:,}/{N:,}" in cap.err
    _check_complete(pd.read_parquet(out), data["ref"])


def test_sigkill_of_a_subprocess_then_resume(data):
    d = data["dir"]
    proc, out = data["proc"], str(d / "killed.parquet")
    t0 = time.time()
    while len(part_paths(out)) < 1:
        assert proc.poll() is None, proc.stderr.read()
        assert time.time() - t0 < 240, "the subprocess wrote no chunk"
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    kept = part_paths(out)
    assert 1 <= len(kept) < N // CHUNK and not os.path.exists(out)
    s = solve_stream(data["chain"], d / "t.npz", out, chunk_size=CHUNK, resume=True,
                     progress=False)
    assert s["skipped"] == len(kept) and s["new"] == N - CHUNK * len(kept)
    _check_complete(pd.read_parquet(out), data["ref"])


def test_resume_refuses_other_settings_and_restart_discards(data):
    d, chain = data["dir"], data["chain"]
    out = str(d / "cut.parquet")

    def cut(info):
        if info["chunks_done"] == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        solve_stream(chain, d / "t.npz", out, chunk_size=CHUNK, progress=cut, workers=1)
    assert len(part_paths(out)) == 1
    with pytest.raises(ValueError, match=r"other settings \(chunk_size differ\)"):
        solve_stream(chain, d / "t.npz", out, chunk_size=2 * CHUNK, resume=True, workers=1)
    with pytest.raises(ValueError, match=r"other settings \(solve\.seed differ\)"):
        solve_stream(chain, d / "t.npz", out, chunk_size=CHUNK, resume=True, seed=3, workers=1)
    assert len(part_paths(out)) == 1                # a refused resume removes nothing
    # the worker count decides the schedule, not the answer: resuming with another one goes on
    s = solve_stream(chain, d / "t.npz", out, chunk_size=CHUNK, resume=True, workers=2,
                     progress=False)
    assert s["skipped"] == 1 and s["new"] == N - CHUNK
    _check_complete(pd.read_parquet(out), data["ref"])
    # a finished file: the same settings (any worker count) keep it, others are refused
    before = os.stat(out).st_mtime_ns
    s = solve_stream(chain, d / "t.npz", out, chunk_size=CHUNK, resume=True, progress=False)
    assert s["skipped"] == N // CHUNK and s["new"] == 0 and os.stat(out).st_mtime_ns == before
    with pytest.raises(ValueError, match=r"finished run with other settings \(solve\.seed "):
        solve_stream(chain, d / "t.npz", out, chunk_size=CHUNK, resume=True, seed=3)
    # shares: two halves merged are the whole run
    a = solve_stream(chain, d / "t.npz", d / "h0.parquet", chunk_size=CHUNK, share=(0, 128),
                     progress=False)
    b = solve_stream(chain, d / "t.npz", d / "h1.parquet", chunk_size=CHUNK, share=(128, N),
                     progress=False)
    assert a["n"] == b["n"] == 128
    assert merge_results([d / "h1.parquet", d / "h0.parquet"], d / "m.parquet") == N
    _check_complete(pd.read_parquet(d / "m.parquet"), data["ref"])
    with pytest.raises(ValueError, match="missing or duplicated"):
        merge_results([d / "h0.parquet", d / "h0.parquet"], d / "bad.parquet")


def _stop_at_start(info):
    """A progress callback that interrupts a run before its first chunk is solved (the
    manifest is written by then)."""
    if info["chunks_done"] == 0:
        raise KeyboardInterrupt


def test_manifest_describes_arguments_by_content():
    """Arrays are recorded by content (numpy's repr elides all but a few entries of a large
    array), configs and chains field by field."""
    q = np.linspace(-1.0, 1.0, 5000 * 6).reshape(5000, 6)
    q1 = q.copy()
    q1[2500, 3] = np.nextafter(q1[2500, 3], 2.0)
    assert repr(q) == repr(q1)
    assert describe(q) != describe(q1)
    assert describe(np.asfortranarray(q)) == describe(q) == json.loads(json.dumps(describe(q)))
    assert describe(q.astype(np.float32)) != describe(q)
    assert describe(q.reshape(6, 5000)) != describe(q)
    assert differences({"solve": {"q0": describe(q), "seed": 1}},
                       {"solve": {"q0": describe(q1), "seed": 1}}) == ["solve.q0"]
    cfg = jaxik.DEFAULT_CONFIG
    assert differences(describe(cfg), describe(dataclasses.replace(cfg, max_iters=26))) == \
        ["max_iters"]
    chain = jaxik.load_robot("puma")
    moved = dataclasses.replace(chain, base=np.asarray(chain.base) + np.eye(4, k=3) * 1e-9)
    assert differences(describe(chain), describe(moved)) == ["base"]
    assert describe(chain) == describe(jaxik.load_robot("puma"))


def test_resume_refuses_changed_arrays_configs_and_chains(data):
    """Stopped before its first chunk, a run has written its manifest; resuming with one
    entry of a 4,200-entry argument changed, a config field changed or the chain changed is
    refused with the differing field named, and the same arguments (an array in another
    memory layout, another worker count) are accepted."""
    d, chain = data["dir"], data["chain"]
    out = str(d / "args.parquet")
    big = np.tile(np.asarray(chain.random_q(1, seed=1)), (700, 1))      # 4,200 entries
    cfg = jaxik.DEFAULT_CONFIG
    kw = dict(chunk_size=CHUNK, config=cfg, workers=1)
    with pytest.raises(KeyboardInterrupt):
        solve_stream(chain, d / "t.npz", out, q0=big, progress=_stop_at_start, **kw)
    assert part_paths(out) == [] and os.path.exists(os.path.join(out + ".parts",
                                                                 "manifest.json"))
    changed = big.copy()
    changed[699, 5] += 1e-9
    with pytest.raises(ValueError, match=r"other settings \(solve\.q0 differ\)"):
        solve_stream(chain, d / "t.npz", out, resume=True, q0=changed, **kw)
    with pytest.raises(ValueError, match=r"other settings \(solve\.config\.pos_tol differ"):
        solve_stream(chain, d / "t.npz", out, resume=True, q0=big,
                     **dict(kw, config=dataclasses.replace(cfg, pos_tol=2e-6)))
    limits = dataclasses.replace(chain, upper=np.asarray(chain.upper) - 1e-3)
    with pytest.raises(ValueError, match=r"other settings \(chain\.upper differ\)"):
        solve_stream(limits, d / "t.npz", out, resume=True, q0=big, **kw)
    with pytest.raises(ValueError, match=r"other settings \(dtype differ\)"):
        solve_stream(chain, d / "t.npz", out, resume=True, q0=big, dtype=np.float32, **kw)
    # accepted (workers and piece_size only schedule the work): the run goes on (and is
    # stopped again before solving)
    with pytest.raises(KeyboardInterrupt):
        solve_stream(chain, d / "t.npz", out, resume=True, q0=np.asfortranarray(big),
                     progress=_stop_at_start, **dict(kw, workers=3, piece_size=7))


def test_unreadable_manifest_is_an_error_and_restart_discards(data):
    d, chain = data["dir"], data["chain"]
    out = str(d / "damaged.parquet")
    mpath = os.path.join(out + ".parts", "manifest.json")

    def cut(info):
        if info["chunks_done"] == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        solve_stream(chain, d / "t.npz", out, chunk_size=CHUNK, progress=cut)
    assert len(part_paths(out)) == 1
    for text in ('{"chunk_size": 6', "[1, 2]"):
        with open(mpath, "w") as f:
            f.write(text)
        with pytest.raises(ValueError, match=r"manifest\.json: the manifest of the previous "
                                             r"run cannot be read .*delete the folder .*\.parts "
                                             r"or run without resume"):
            solve_stream(chain, d / "t.npz", out, chunk_size=CHUNK, resume=True)
        assert len(part_paths(out)) == 1
    # without resume the unfinished run is discarded and a new one starts
    with pytest.raises(KeyboardInterrupt):
        solve_stream(chain, d / "t.npz", out, chunk_size=2 * CHUNK, progress=_stop_at_start)
    assert part_paths(out) == []
    with open(mpath) as f:
        assert json.load(f)["chunk_size"] == 2 * CHUNK
    # a damaged result file is not taken for "no previous run" either
    broken = d / "broken.parquet"
    broken.write_bytes(b"PAR1 not a parquet file")
    with pytest.raises(ValueError, match=r"broken\.parquet: the manifest of the previous run "
                                         r"cannot be read .*delete .*or run without resume"):
        solve_stream(chain, d / "t.npz", broken, chunk_size=CHUNK, resume=True)
    with pytest.raises(KeyboardInterrupt):          # without resume it is simply replaced
        solve_stream(chain, d / "t.npz", broken, chunk_size=CHUNK, progress=_stop_at_start)


def test_bad_paths_and_formats(data, tmp_path):
    chain = data["chain"]
    src = data["dir"] / "t.npz"
    cases = [
        (tmp_path / "absent.npz", tmp_path / "o.parquet", "does not exist"),
        (tmp_path, tmp_path / "o.parquet", "is a directory"),
        (src, tmp_path / "o.csv", "writes a .parquet file"),
        (src, tmp_path / "nodir" / "o.parquet", "does not exist"),
        (src, tmp_path, "writes a .parquet file"),
    ]
    for s, o, match in cases:
        with pytest.raises(ValueError, match=match):
            solve_stream(chain, s, o)
    (tmp_path / "x.xlsx").write_text("1,2")
    (tmp_path / "n.npy").write_text("not numpy")
    np.savez(tmp_path / "two.npz", a=np.zeros((2, 16)), b=np.zeros((2, 16)))
    np.save(tmp_path / "five.npy", np.zeros((3, 5)))
    pd.DataFrame({"a": ["x"] * 16}).to_parquet(tmp_path / "s.parquet")
    pd.DataFrame(np.zeros((2, 5))).rename(columns=str).to_parquet(tmp_path / "w.parquet")
    (tmp_path / "g.parquet").write_text("garbage")
    for name, match in [("x.xlsx", "unknown targets file type"), ("n.npy", "not a readable"),
                        ("two.npz", "npz must hold an array named T"),
                        ("five.npy", r"shape \(3, 5\)"), ("s.parquet", "not numeric"),
                        ("w.parquet", "16 .* or 7"), ("g.parquet", "not a readable parquet")]:
        with pytest.raises(ValueError, match=match):
            open_targets(tmp_path / name)
    for kw, match in [(dict(chunk_size=0), "chunk_size"), (dict(share=(1, 5)), "share"),
                      (dict(progress="yes"), "progress")]:
        with pytest.raises(ValueError, match=match):
            solve_stream(chain, src, tmp_path / "o.parquet", **kw)
    # a bad row is reported with its row number when its chunk is read
    T = data["T"][:10].reshape(10, 16).copy()
    T[7, 3] = np.nan
    np.savetxt(tmp_path / "bad.csv", T, delimiter=",")
    with open_targets(tmp_path / "bad.csv") as r:
        r.read(0, 7)
        with pytest.raises(ValueError, match=r"pose 7 \(0-based\) has non-finite"):
            r.read(5, 10)
    with pytest.raises(SystemExit, match="--resume needs a stream"):
        main(["solve", "--robot", "puma", "--random", "4", "--resume"])
