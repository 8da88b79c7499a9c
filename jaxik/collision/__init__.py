"""Collision models and signed distances (docs/collision.md).

* :func:`from_urdf` -> :class:`CollisionModel`: spheres per link fitted to the URDF's
  ``<collision>`` geometry so that they contain it (primitives exactly, meshes through
  ``trimesh``), and the link pairs checked for self-collision (adjacent, SRDF-disabled and
  never-touching pairs dropped); :meth:`CollisionModel.save` / :func:`load` (JSON);
* :class:`World`: spheres, boxes, capsules and planes, optionally one world per target;
  :meth:`World.save` / :func:`load_world` (JSON);
* :func:`distance` / :func:`distances`: the smallest signed distance and the per-pair values,
  pure jax, batched over ``q``, differentiable;
* :func:`row_distances_lane` / :func:`row_distances_jacobian_lane`: the rows a solver adds
  to its residual (the closest sphere pair per pair of links and per link and obstacle),
  with their Jacobian in closed form.

The package sits on the kinematics floor (it uses forward kinematics, nothing above it).
"""

from .build import from_urdf
from .rows import point_jacobians_lane, row_distances_jacobian_lane, row_distances_lane
from .signed_distance import (Distances, distance, distances, distances_lane, sphere_box,
                              sphere_capsule, sphere_centres, sphere_plane, sphere_sphere)
from .model import CollisionModel, load
from .rehome import held_at
from .world import World, load_world

__all__ = ["from_urdf", "CollisionModel", "load", "held_at", "World", "load_world", "distance",
           "distances",
           "distances_lane", "row_distances_lane", "row_distances_jacobian_lane",
           "point_jacobians_lane", "Distances", "sphere_centres",
           "sphere_sphere", "sphere_box", "sphere_capsule", "sphere_plane"]
