"""jaxik.reach: the grid and the directions, the map (index, FK re-check, files, inverse),
resume, base placement and the two commands. Small on purpose: one coarse PUMA map (0.3 m,
6 directions, ``restart:8``), built once per module and shared, so its compiled programs are
too. References: plain numpy (tests/reference.py's DH forward kinematics from the data file),
scipy's rotations, h5py."""

import json

import numpy as np
import pytest

import jaxik
from jaxik import reach
from jaxik.cli import main
from jaxik.reach.directions import sample_poses, spacing
from jaxik.reach.placement import floor_pose

from reference import dh_fk, load

ROBOT, RES, DIRS, STRATEGY = "puma", 0.3, 6, "restart:8"
#: the map, the placement (8 tasks) and docs/reach.md run the same two compiled programs
#: (the session's persistent compilation cache serves them to the page): the map's
#: 1,830 poses in two pieces of 915, the resumed build in two chunks of 915 on one worker


def _dh_reach_bound(name):
    """Sum of the DH translations' lengths: no end-effector is farther from the base."""
    d = load(name)
    return sum(np.hypot(r["a"], r["d"]) for r in d["rows"])


@pytest.fixture(scope="module")
def chain():
    return jaxik.load_robot(ROBOT)


@pytest.fixture(scope="module")
def built(chain, tmp_path_factory):
    """(uninterrupted map, map of a build interrupted after its first chunk and resumed)."""
    full = reach.reachability_map(chain, RES, DIRS, strategy=STRATEGY)
    work = tmp_path_factory.mktemp("reach-work")
    half = -(-full.n_poses // 2)

    def stop_after_first(info):
        if info["chunks_done"] == 1:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        reach.reachability_map(chain, RES, DIRS, strategy=STRATEGY, chunk_size=half,
                               work_dir=work, progress=stop_after_first, workers=1)
    assert len(jaxik.stream.part_paths(work / reach.build.RESULT_FILE)) == 1
    seen = []
    again = reach.reachability_map(chain, RES, DIRS, strategy=STRATEGY, chunk_size=half,
                                   work_dir=work, resume=True, progress=seen.append, workers=1)
    assert seen and seen[-1]["done"] == full.n_poses
    return full, again


@pytest.fixture(scope="module")
def rmap(built):
    return built[0]


def test_directions_are_unit_and_spread_evenly():
    for n in (1, 6, 50, 200):
        d = reach.fibonacci_sphere(n)
        assert d.shape == (n, 3)
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    d = reach.fibonacci_sphere(200)
    assert np.linalg.norm(d.mean(0)) < 0.02                    # no side favoured
    cos = np.clip(d @ d.T, -1, 1) - 2 * np.eye(200)
    nearest = np.arccos(cos.max(1))
    assert nearest.min() > 0.6 * spacing(200)                  # no two crowd together
    probe = np.random.default_rng(0).normal(size=(5000, 3))
    probe /= np.linalg.norm(probe, axis=1, keepdims=True)
    assert np.arccos(np.clip(probe @ d.T, -1, 1).max(1)).max() < 0.8 * spacing(200)  # no hole
    R = reach.sample_rotations(5, rolls=4)
    assert R.shape == (20, 3, 3)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(R[::4, :, 2], -reach.fibonacci_sphere(5), atol=1e-12)  # z = -d
    ang = np.arccos(np.clip(np.einsum("ij,ij->i", R[0, :, :1].T, R[1, :, :1].T), -1, 1))
    np.testing.assert_allclose(ang, np.pi / 2, atol=1e-12)     # rolls a quarter turn apart


def test_voxel_centres_on_the_lattice_and_beyond_reach_dropped(chain):
    center, radius = reach.estimate_reach(chain)
    q = chain.random_q(2000, seed=11)
    far = max(np.linalg.norm(dh_fk(ROBOT, qi)[:3, 3]) for qi in q)
    assert far <= radius <= 1.05 * _dh_reach_bound(ROBOT)      # holds fresh samples, bounded
    c = reach.voxel_centers(0.1, center, radius)
    k = c / 0.1
    np.testing.assert_allclose(k, np.rint(k), atol=1e-9)
    slack = radius + 0.1 * np.sqrt(3) / 2
    assert np.linalg.norm(c - center, axis=1).max() <= slack + 1e-12
    n = int(np.ceil(slack / 0.1)) + 1                           # brute force over a big box
    g = np.stack(np.meshgrid(*[np.arange(-n, n + 1)] * 3, indexing="ij"), -1).reshape(-1, 3)
    assert len(c) == np.sum(np.linalg.norm(g * 0.1 - center, axis=1) <= slack)
    box = reach.voxel_centers(0.1, center, radius, bounds=[[0, 0, 0], [0.3, 0.2, 0.25]])
    assert len(box) == 4 * 3 * 3 and box.min(0).tolist() == [0, 0, 0]


def test_bad_arguments_name_the_argument(chain):
    for kw, match in [(dict(resolution=0), "resolution must be"),
                      (dict(resolution=-0.1), "resolution must be"),
                      (dict(directions=0), "directions must be an integer >= 1"),
                      (dict(rolls=0), "rolls must be an integer >= 1"),
                      (dict(bounds=[[1, 0, 0], [0, 1, 1]]), "bounds are inverted .* along x"),
                      (dict(bounds=[0, 1]), "bounds must have shape"),
                      (dict(strategy="nonsense:3"), "strategy 'nonsense:3'"),
                      (dict(resume=True), "resume needs work_dir")]:
        with pytest.raises(ValueError, match=match):
            reach.reachability_map(chain, **{"resolution": RES, **kw})
    with pytest.raises(ValueError, match="unknown robot"):
        jaxik.load_robot("no_such_arm")


def test_map_index_and_every_reachable_pose_verified(rmap, chain):
    S = DIRS
    assert rmap.n_poses == rmap.n_voxels * S and rmap.rotations.shape == (S, 3, 3)
    assert np.array_equal(rmap.voxel, np.repeat(np.arange(rmap.n_voxels), S))
    P = rmap.poses
    np.testing.assert_array_equal(P[:, :3, 3], rmap.centers[rmap.voxel])
    for v in range(rmap.n_voxels):
        assert rmap.index[v] == pytest.approx(100 * np.mean(rmap.reachable[rmap.voxel == v]))
    assert 5 < 100 * rmap.reachable.mean() < 60 and rmap.false_claims == 0
    ok = np.nonzero(rmap.reachable)[0]
    assert np.isnan(rmap.q[~rmap.reachable]).all() and np.isfinite(rmap.q[ok]).all()
    for i in ok:
        T = dh_fk(ROBOT, rmap.q[i])
        assert np.linalg.norm(T[:3, 3] - P[i, :3, 3]) <= 1e-6
        c = (np.trace(T[:3, :3].T @ P[i, :3, :3]) - 1) / 2
        assert c >= np.cos(2e-6)
    hit = rmap.index > 0      # Yoshikawa's measure: |det J| for a 6-joint arm
    assert np.all(rmap.manipulability[hit] > 0) and np.all(rmap.manipulability[~hit] == 0)
    v = int(np.argmax(rmap.index))
    qs = rmap.q[(rmap.voxel == v) & rmap.reachable]
    ref = np.mean([abs(np.linalg.det(np.asarray(jaxik.jacobian(chain, qi)))) for qi in qs])
    assert rmap.manipulability[v] == pytest.approx(ref, rel=1e-9)


def test_resumed_build_gives_the_same_arrays(built):
    full, again = built
    for name in ("centers", "rotations", "voxel", "reachable", "index", "manipulability"):
        np.testing.assert_array_equal(getattr(again, name), getattr(full, name), err_msg=name)
    np.testing.assert_allclose(again.q, full.q, atol=1e-9, equal_nan=True)


def test_npz_round_trip(rmap, tmp_path):
    back = reach.load(rmap.to_npz(tmp_path / "m.npz"))
    for name in ("centers", "rotations", "voxel", "reachable", "q", "index", "manipulability",
                 "reach_center", "poses"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rmap, name), err_msg=name)
    for name in ("chain_name", "resolution", "directions", "rolls", "seed", "strategy",
                 "reach", "false_claims"):
        assert getattr(back, name) == getattr(rmap, name)
    assert back.bounds is None
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="bad.npz: not a reachability map"):
        reach.load(tmp_path / "bad.npz")


def test_h5_in_reuleaux_layout(rmap, tmp_path):
    import h5py  # the test extra installs it
    from scipy.spatial.transform import Rotation

    rmap.to_h5(tmp_path / "m.h5")
    with h5py.File(tmp_path / "m.h5", "r") as f:
        sph = f["/Spheres/sphere_dataset"][()]
        res = f["/Spheres/sphere_dataset"].attrs["Resolution"]
        poses = f["/Poses/poses_dataset"][()]
    assert res == RES and sph.shape == (rmap.n_voxels, 4)
    np.testing.assert_array_equal(sph[:, :3], rmap.centers)
    np.testing.assert_array_equal(sph[:, 3], rmap.index)
    ok = np.nonzero(rmap.reachable)[0]
    assert poses.shape == (len(ok), 7)
    P = rmap.poses[ok]
    np.testing.assert_array_equal(poses[:, :3], P[:, :3, 3])
    np.testing.assert_allclose(Rotation.from_quat(poses[:, 3:]).as_matrix(), P[:, :3, :3],
                               atol=1e-12)                     # scipy: x, y, z, w


def test_h5_without_h5py_says_how_to_install(rmap, tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "h5py", None)             # import h5py now fails
    with pytest.raises(ImportError, match=r"pip install 'jaxik\[reach\]'"):
        rmap.to_h5(tmp_path / "m.h5")
    assert not (tmp_path / "m.h5").exists()


def test_inverse_composes_to_identity(rmap):
    inv = rmap.inverse()
    assert len(inv) == int(rmap.reachable.sum())
    P = rmap.poses[inv.sample]
    eye = np.broadcast_to(np.eye(4), P.shape)
    np.testing.assert_allclose(P @ inv.poses, eye, atol=1e-12)
    np.testing.assert_allclose(inv.poses @ P, eye, atol=1e-12)
    assert np.array_equal(inv.voxel, rmap.voxel[inv.sample])
    np.testing.assert_array_equal(rmap.voxel_of(P[:, :3, 3] + 0.4 * RES), inv.voxel)


def test_base_placement_confirms_its_successes(rmap, chain):
    true_base = floor_pose(1.2, -0.4, 0.7, floor_z=0.1)
    q = chain.random_q(8, seed=5)
    tasks = np.array([true_base @ dh_fk(ROBOT, qi) for qi in q])
    bp = reach.base_placement(rmap, tasks, floor_z=0.1, candidates=3, seeds=STRATEGY)
    assert bp.candidates.shape == (3, 5) and np.all(np.diff(bp.candidates[:, 3]) <= 0)
    assert bp.n_solved == bp.candidates[:, 4].max() and bp.n_solved >= 3
    np.testing.assert_allclose(bp.base, floor_pose(bp.x, bp.y, bp.yaw, 0.1), atol=1e-12)
    for i in np.nonzero(bp.success)[0]:                         # re-checked by numpy FK
        T = bp.base @ dh_fk(ROBOT, bp.q[i])
        assert np.linalg.norm(T[:3, 3] - tasks[i, :3, 3]) <= 1e-6
    assert np.isnan(bp.q[~bp.success]).all()
    assert bp.votes.max() == bp.candidates[0, 3] and bp.score.shape == (len(bp.xs), len(bp.ys))
    with pytest.raises(ValueError, match="task_poses"):
        reach.base_placement(rmap, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="candidates must be"):
        reach.base_placement(rmap, tasks, candidates=0)
    with pytest.raises(ValueError, match="is not the map's robot"):
        reach.base_placement(rmap, tasks, jaxik.load_robot("ur5"))


def test_plots_write_pngs(rmap, chain, tmp_path):
    path = rmap.plot(tmp_path / "m.png", slices=2)
    assert open(path, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="no voxel layer"):
        rmap.plot(tmp_path / "x.png", z=[5.0])


def test_reach_and_place_commands(tmp_path, capsys, rmap, chain):
    out = tmp_path / "puma.npz"
    args = ["reach", "--robot", ROBOT, "--resolution", str(RES), "--directions", str(DIRS),
            "--seeds", STRATEGY, "--quiet", "--out", str(out)]
    assert main(args) == 0
    assert "FK re-check refused 0" in capsys.readouterr().out
    m = reach.load(out)
    np.testing.assert_array_equal(m.reachable, rmap.reachable)
    assert not (tmp_path / "puma.npz.work").exists()
    tasks = np.asarray(jaxik.fk(chain.with_base(floor_pose(0.5, 0.2, -1.0)),
                                chain.random_q(8, seed=2)))
    np.savez(tmp_path / "grasps.npz", T=tasks)
    assert main(["place", "--map", str(out), "--tasks", str(tmp_path / "grasps.npz"),
                 "--candidates", "2", "--seeds", STRATEGY, "--json", "--out", str(tmp_path / "pl.npz")]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["tasks"] == 8 and 0 <= s["solved"] <= 8 and len(s["candidates"]) == 2
    assert np.load(tmp_path / "pl.npz")["success"].sum() == s["solved"]


@pytest.mark.parametrize("argv, match", [
    (["reach", "--robot", "puma", "--resolution", "0", "--out", "m.npz"],
     "argument --resolution: must be > 0"),
    (["reach", "--robot", "puma", "--directions", "0", "--out", "m.npz"],
     "argument --directions: must be an integer >= 1"),
    (["reach", "--robot", "puma", "--bounds", "1", "0", "0", "0", "1", "1", "--out", "m.npz"],
     "--bounds are inverted"),
    (["reach", "--robot", "nope", "--out", "m.npz"], "--robot: unknown robot 'nope'"),
    (["reach", "--robot", "puma", "--out", "m.txt"], "--out m.txt: unknown file type"),
    (["reach", "--robot", "puma", "--out", "m.npz", "--seeds", "bogus"], "--seeds"),
    (["reach", "--robot", "puma", "--out", "m.npz", "--plot-z", "0.1"], "--plot-z needs --plot"),
    (["place", "--map", "missing.npz", "--tasks", "t.npz"], "--map missing.npz: no such file"),
    (["place", "--map", "m.h5", "--tasks", "t.npz"], "--map m.h5: place reads the .npz map"),
])
def test_command_errors_name_the_flag(argv, match, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert match in capsys.readouterr().err


def test_place_bad_tasks_names_the_flag(rmap, tmp_path, capsys):
    rmap.to_npz(tmp_path / "m.npz")
    np.savez(tmp_path / "t.npz", T=np.zeros((3, 5)))
    with pytest.raises(SystemExit):
        main(["place", "--map", str(tmp_path / "m.npz"), "--tasks", str(tmp_path / "t.npz")])
    assert "--tasks" in capsys.readouterr().err
