"""Array-based kd-tree with exact k-nearest-neighbour queries in jax, pose features and seed
banks for starting-point lookup (thesis 3.2.2, eq. 3.30).

* :func:`build` (host, numpy) -> :class:`KDTree` (a pytree of flat arrays);
  :func:`query` (jax, exact, ``jit``/``vmap``-safe) -> ``(distances, indices)``;
  :func:`brute_force` (same outputs, the reference); :func:`save` / :func:`load` (``.npz``).
* :func:`pose_features`: position + weighted orientation feature of ``(..., 4, 4)`` poses.
* :func:`seed_bank` (random RND / joint-space lattice JSG banks, cached on disk),
  :func:`build_seed_index` and :func:`lookup`: the ``k`` bank configurations nearest a target.
"""

from .bank import (
    BANK_KINDS,
    SeedBank,
    SeedIndex,
    build_seed_index,
    cache_dir,
    chain_key,
    lattice_configurations,
    lookup,
    random_configurations,
    seed_bank,
)
from .features import ORIENTATIONS, canonical_quaternion, feature_dim, pose_features
from .query import DEFAULT_LANES, brute_force, query, query_one
from .tree import SPLIT_RULES, KDTree, build, load, save

__all__ = [
    "KDTree", "build", "query", "query_one", "brute_force", "save", "load", "SPLIT_RULES",
    "DEFAULT_LANES",
    "pose_features", "feature_dim", "canonical_quaternion", "ORIENTATIONS",
    "SeedBank", "SeedIndex", "seed_bank", "build_seed_index", "lookup", "cache_dir",
    "chain_key", "random_configurations", "lattice_configurations", "BANK_KINDS",
]
