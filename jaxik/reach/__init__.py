"""Reachability and inverse-reachability maps and base placement (docs/reach.md).

* :func:`reachability_map` -> :class:`ReachabilityMap` (a voxel grid over the arm's reach,
  evenly spread orientations per voxel, one IK per pose through :mod:`jaxik.stream`, every
  success re-checked by forward kinematics); :meth:`ReachabilityMap.to_npz`, :func:`load`,
  :meth:`ReachabilityMap.to_h5` (Reuleaux's HDF5 layout), :meth:`ReachabilityMap.plot`;
* :meth:`ReachabilityMap.inverse` -> :class:`InverseMap`;
* :func:`base_placement` -> :class:`BasePlacement` (inverse-map voting over floor poses, the
  best candidates confirmed by IK at that base).

The package sits above :mod:`jaxik.multistart` and :mod:`jaxik.stream` (it runs their
solver, it has none of its own).
"""

from .build import DEFAULT_STRATEGY, reachability_map, recheck
from .directions import fibonacci_sphere, sample_rotations
from .grid import estimate_reach, voxel_centers
from .maps import InverseMap, ReachabilityMap, load
from .placement import BasePlacement, base_placement

__all__ = ["reachability_map", "ReachabilityMap", "InverseMap", "load", "base_placement",
           "BasePlacement", "DEFAULT_STRATEGY", "recheck", "fibonacci_sphere",
           "sample_rotations", "estimate_reach", "voxel_centers"]
