"""Seed banks: precomputed configuration / pose pairs for starting-point lookup (thesis 3.2.2).

Two kinds of bank:

* ``"random"``: ``n`` uniform random configurations inside the joint limits (the thesis's
  RND10000 training set: ``n=10000``); unlimited joints are sampled in their nominal range
  (``Chain.nominal_limits``, +/- pi);
* ``"lattice"``: the joint-space grid (JSG) of eq. 3.30 at resolution ``N``: each joint range is
  cut into ``N`` equal intervals of width ``a_i = (q_u_i - q_l_i) / N`` and the lattice holds
  ``q_l + q_o + k_i a_i`` for ``k_i in {0, ..., N-1}`` with the offset ``q_o = a / 2`` the
  thesis suggests (the cell centres), ``N^n`` configurations in all, strictly inside the limits.
  The thesis writes the lattice relative to the lower limits; here it is in joint values.

The end-effector poses of a bank are computed by one batched call of :func:`jaxik.fk`. A bank is
built once per robot and kept on disk (``.npz``) in the cache directory (:func:`cache_dir`),
under a key that hashes the chain's parameters (arrays and static structure) and the bank
settings, so a changed robot or setting never reads a stale file.

:func:`build_seed_index` turns a bank into a :class:`SeedIndex` (bank + kd-tree over the pose
features of :mod:`jaxik.kdtree.features`), and :func:`lookup` returns the ``k`` configurations
whose poses are nearest a target pose: the starting points of the kd-tree trials (Tests 9-10).
"""

from __future__ import annotations

import hashlib
import os
import pathlib
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..chain import Chain
from ..kinematics import fk
from .features import check_orientation, check_weight, pose_features
from .query import DEFAULT_LANES, check_k, query
from .tree import KDTree, build, load, save

__all__ = ["SeedBank", "SeedIndex", "cache_dir", "chain_key", "random_configurations",
           "lattice_configurations", "seed_bank", "build_seed_index", "lookup", "BANK_KINDS"]

BANK_KINDS = ("random", "lattice")
_BANK_FORMAT = "jaxik.seedbank/1"
MAX_BANK_SIZE = 20_000_000


# ---------------------------------------------------------------------- cache location / keys
def cache_dir(path=None) -> pathlib.Path:
    """The directory for cached banks: ``path`` if given, else ``$JAXIK_CACHE``, else
    ``$XDG_CACHE_HOME/jaxik``, else ``~/.cache/jaxik``. Created on first write."""
    if path is not None:
        return pathlib.Path(path)
    env = os.environ.get("JAXIK_CACHE")
    if env:
        return pathlib.Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = pathlib.Path(xdg) if xdg else pathlib.Path.home() / ".cache"
    return base / "jaxik"


def chain_key(chain: Chain) -> str:
    """A hex digest of everything that determines the chain's kinematics: the static
    structure (joint kinds, parents, limited flags, end-effector and point rows) and the
    values of its arrays (transforms, limits, base, tools, points; mimic couplings where the
    chain has any). Names do not enter."""
    if not isinstance(chain, Chain):
        raise ValueError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    h = hashlib.sha256()
    h.update(repr((chain.kinds, chain.parents, chain.limited, chain.ee_rows,
                   chain.point_rows)).encode())
    if chain.has_mimic:  # mimic couplings change the kinematics (absent: the old key)
        h.update(repr(chain.mimic_rows).encode())
    names = ("pre", "post", "lower", "upper", "base", "tools", "points") + (
        ("mimic_multiplier", "mimic_offset") if chain.has_mimic else ())
    for name in names:
        a = np.ascontiguousarray(np.asarray(getattr(chain, name), dtype=np.float64))
        h.update(name.encode())
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------------- configurations
def random_configurations(chain: Chain, n: int, seed: int = 0) -> np.ndarray:
    """``n`` uniform random configurations inside the (nominal) joint limits, ``(n, dof)``
    (the thesis's RND bank). Deterministic for a given ``seed``."""
    if not isinstance(chain, Chain):
        raise ValueError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    n = _positive_int(n, "n")
    if n > MAX_BANK_SIZE:
        raise ValueError(f"n must be at most {MAX_BANK_SIZE}, got {n}")
    seed = _nonneg_int(seed, "seed")
    # A stream of its own (spawn key), so that a bank never repeats the configurations of
    # ``chain.random_q(n, seed)`` with the same seed: targets drawn that way would otherwise be
    # found exactly in the bank and kd-tree seeding would look perfect.
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0x5EED,)))
    lo, hi = chain.nominal_limits()
    return lo + (hi - lo) * rng.random((n, chain.dof))


def lattice_configurations(chain_or_limits, resolution: int, offset: float = 0.5) -> np.ndarray:
    """The joint-space lattice of eq. 3.30, ``(N^n, dof)``: joint ``i`` takes the values
    ``q_l_i + (k_i + offset) * a_i``, ``a_i = (q_u_i - q_l_i) / N``, ``k_i = 0 .. N-1``
    (``offset=0.5``: the thesis's ``q_o = a/2``, the centres of the ``N`` cells). Rows are in
    C order: the last joint varies fastest.

    ``chain_or_limits``: a :class:`jaxik.Chain` (its nominal limits are used) or a pair
    ``(lower, upper)`` of finite arrays ``(n,)``."""
    if isinstance(chain_or_limits, Chain):
        lo, hi = chain_or_limits.nominal_limits()
    else:
        try:
            lo, hi = chain_or_limits
        except (TypeError, ValueError):
            raise ValueError("chain_or_limits must be a Chain or a pair (lower, upper)") from None
        lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
        if lo.ndim != 1 or lo.shape != hi.shape or lo.size == 0:
            raise ValueError(f"chain_or_limits: lower and upper must be 1-D arrays of the "
                             f"same length, got shapes {lo.shape} and {hi.shape}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("chain_or_limits: limits must be finite")
        if np.any(lo > hi):
            raise ValueError("chain_or_limits: lower > upper for joints "
                             f"{np.nonzero(lo > hi)[0].tolist()}")
    N = _positive_int(resolution, "resolution")
    off = float(offset)
    if not 0.0 <= off <= 1.0:
        raise ValueError(f"offset must be in [0, 1], got {offset!r}")
    n = lo.shape[0]
    if N ** n > MAX_BANK_SIZE:
        raise ValueError(f"resolution {N} gives {N}^{n} = {N ** n} configurations, more than "
                         f"{MAX_BANK_SIZE}; lower the resolution")
    a = (hi - lo) / N  # eq. 3.30
    ks = np.indices((N,) * n, dtype=np.float64).reshape(n, -1).T  # (N^n, n), C order
    return lo + (ks + off) * a


def _positive_int(v, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
        raise ValueError(f"{name} must be a positive integer, got {v!r}")
    return int(v)


def _nonneg_int(v, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
        raise ValueError(f"{name} must be a non-negative integer, got {v!r}")
    return int(v)


# ---------------------------------------------------------------------- banks
@dataclass(frozen=True)
class SeedBank:
    """Configurations ``q`` ``(M, dof)`` and their end-effector poses ``poses`` ``(M, 4, 4)``
    (numpy, host side), with the settings that made them and their cache ``key``."""

    q: np.ndarray
    poses: np.ndarray
    kind: str
    settings: dict
    key: str

    def __len__(self) -> int:
        return int(self.q.shape[0])


def _bank_settings(kind, n, seed, resolution, offset, ee, dtype) -> dict:
    if kind == "random":
        return dict(kind=kind, n=_positive_int(n, "n"), seed=_nonneg_int(seed, "seed"),
                    ee=ee, dtype=dtype)
    return dict(kind=kind, resolution=_positive_int(resolution, "resolution"),
                offset=float(offset), ee=ee, dtype=dtype)


def seed_bank(chain: Chain, kind: str = "random", *, n: int = 10_000, seed: int = 0,
              resolution: int = 4, offset: float = 0.5, ee=0, cache: bool = True,
              cache_path=None) -> SeedBank:
    """The seed bank of ``chain``: ``kind="random"`` (``n`` configurations, ``seed``) or
    ``kind="lattice"`` (eq. 3.30 at ``resolution``, ``offset``), with the poses of
    end-effector ``ee`` from one batched :func:`jaxik.fk` call.

    With ``cache=True`` the bank is read from / written to ``cache_dir(cache_path)`` as
    ``bank-<key>.npz``; the key hashes :func:`chain_key` and the settings (and the float
    precision jax runs in, so a float32 bank is not served to a float64 session)."""
    if not isinstance(chain, Chain):
        raise ValueError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    if kind not in BANK_KINDS:
        raise ValueError(f"kind must be one of {BANK_KINDS}, got {kind!r}")
    ee_i = chain.ee_index(ee)
    dtype = str(jnp.result_type(float))
    settings = _bank_settings(kind, n, seed, resolution, offset, ee_i, dtype)
    key = hashlib.sha256((_BANK_FORMAT + chain_key(chain) + repr(sorted(settings.items())))
                         .encode()).hexdigest()[:32]
    path = cache_dir(cache_path) / f"bank-{key}.npz"
    if cache and path.exists():
        try:
            with np.load(path, allow_pickle=False) as z:
                if str(z["format"]) == _BANK_FORMAT and str(z["key"]) == key:
                    return SeedBank(q=z["q"], poses=z["poses"], kind=kind,
                                    settings=settings, key=key)
        except (OSError, KeyError, ValueError):
            pass  # unreadable or foreign file: rebuild and overwrite
    if kind == "random":
        q = random_configurations(chain, settings["n"], settings["seed"])
    else:
        q = lattice_configurations(chain, settings["resolution"], settings["offset"])
    poses = np.asarray(fk(chain, q, ee_i))  # one batched call over the whole bank
    q = q.astype(poses.dtype)
    if cache:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name[:-4] + f".{os.getpid()}.tmp.npz")
        with open(tmp, "wb") as fh:
            np.savez(fh, format=np.array(_BANK_FORMAT), key=np.array(key), q=q, poses=poses)
        os.replace(tmp, path)
    return SeedBank(q=q, poses=poses, kind=kind, settings=settings, key=key)


# ---------------------------------------------------------------------- index + lookup
@dataclass(frozen=True)
class SeedIndex:
    """A kd-tree over the pose features of a seed bank, with the bank's configurations: a
    pytree (``tree``, ``q``, ``weight`` are arrays; ``orientation`` is static), so it can be
    passed to jitted code and :func:`lookup` runs inside ``jit``."""

    tree: KDTree
    q: Any
    weight: Any
    orientation: str = field(metadata=dict(static=True))


jax.tree_util.register_dataclass(SeedIndex, data_fields=["tree", "q", "weight"],
                                 meta_fields=["orientation"])


def build_seed_index(bank: SeedBank, orientation: str = "matrix", weight=0.1, *,
                     split: str = "widest", leaf_size: int = 32, cache: bool = True,
                     cache_path=None) -> SeedIndex:
    """Build (or read from the cache) the kd-tree over ``pose_features(bank.poses,
    orientation, weight)`` and wrap it with the bank's configurations. The tree file is keyed
    by the bank key and the feature and tree settings."""
    if not isinstance(bank, SeedBank):
        raise ValueError(f"bank must be a SeedBank, got {type(bank).__name__}")
    check_orientation(orientation)
    w = float(check_weight(weight))
    key = hashlib.sha256(repr((bank.key, orientation, w, split, leaf_size)).encode()) \
        .hexdigest()[:32]
    path = cache_dir(cache_path) / f"tree-{key}.npz"
    tree = None
    if cache and path.exists():
        try:
            tree = load(path)
        except (OSError, KeyError, ValueError):
            tree = None
        if tree is not None and tree.n_points != len(bank):
            tree = None
    if tree is None:
        feats = np.asarray(pose_features(bank.poses, orientation, w))
        tree = build(feats, leaf_size=leaf_size, split=split)
        if cache:
            path.parent.mkdir(parents=True, exist_ok=True)
            save(tree, path)  # atomic: written to a temporary file, then renamed
    return SeedIndex(tree=tree, q=bank.q, weight=np.asarray(w, bank.poses.dtype),
                     orientation=orientation)


def lookup(index: SeedIndex, T_target, k: int = 1, *, lanes: int | None = DEFAULT_LANES):
    """The ``k`` bank configurations whose poses are nearest ``T_target`` ``(..., 4, 4)`` in
    the index's feature space: ``(q (..., k, dof), distances (..., k), indices (..., k))``,
    nearest first (exact k-NN; ties broken by the lower bank index)."""
    if not isinstance(index, SeedIndex):
        raise ValueError(f"index must be a SeedIndex, got {type(index).__name__}")
    k = check_k(k, index.tree.n_points)
    T = jnp.asarray(T_target)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise ValueError(f"T_target must have shape (..., 4, 4), got shape {tuple(T.shape)}")
    if not isinstance(T, jax.core.Tracer) and not np.all(np.isfinite(np.asarray(T))):
        raise ValueError("T_target contains NaN or infinite values")
    feats = pose_features(T, index.orientation, index.weight)
    d, i = query(index.tree, feats, k, lanes=lanes)
    return jnp.asarray(index.q)[i], d, i
