"""The collision options of ``jaxik solve``: ``--collision MODEL.json`` (a saved sphere model)
or a fit from ``--urdf`` (``--srdf``, ``--spheres``), ``--world SCENE.json`` and ``--margin``
(docs/collision.md). A bad combination or file is a ``ValueError`` naming the flag."""

from __future__ import annotations

import time

import numpy as np

from .usage import int_at_least

__all__ = ["add_collision_args", "collision_options", "wants_collision_options"]

FLAGS = ("collision", "srdf", "world", "spheres", "margin")


def add_collision_args(p) -> None:
    """Add the collision options to the ``solve`` parser."""
    c = p.add_argument_group(
        "collision-aware IK", "success also needs the robot's spheres clear of themselves and "
        "of the world by --margin (docs/collision.md)")
    c.add_argument("--collision", metavar="MODEL.json",
                   help="the robot's sphere model, as CollisionModel.save writes it")
    c.add_argument("--srdf", metavar="FILE",
                   help="with --urdf: fit the sphere model from the URDF's collision geometry, "
                        "without the SRDF's disabled pairs (meshes need trimesh)")
    c.add_argument("--spheres", type=int_at_least(1), default=None, metavar="K",
                   help="with --urdf and no --collision: spheres per link of the fit "
                        "(default 16)")
    c.add_argument("--world", metavar="SCENE.json",
                   help="obstacles, as World.save writes them (spheres, boxes, capsules, "
                        "planes); with --urdf and no --collision the model is fitted")
    c.add_argument("--margin", type=float, default=None, metavar="M",
                   help="clearance in metres (default 0)")


def wants_collision_options(args) -> bool:
    """Whether any collision option was given."""
    return any(getattr(args, k) is not None for k in FLAGS)


def collision_options(args, chain) -> dict:
    """``{collision, world, margin}`` for :func:`jaxik.solve_batch` from ``--collision`` /
    ``--srdf`` / ``--spheres`` / ``--world`` / ``--margin``; a ``ValueError`` naming the flag
    otherwise."""
    from .. import collision as col

    if args.collision is not None and (args.srdf is not None or args.spheres is not None):
        raise ValueError("--collision: a saved model is used as it is; --srdf and --spheres "
                         "are options of a fit from --urdf")
    if args.collision is None and args.urdf is None:
        flag = next(f for f, v in (("--srdf", args.srdf), ("--world", args.world),
                                   ("--spheres", args.spheres), ("--margin", args.margin))
                    if v is not None)
        raise ValueError(f"{flag} needs the robot's sphere model: --collision MODEL.json, or "
                         f"--urdf FILE to fit one from its collision geometry")
    if args.margin is not None and not (np.isfinite(args.margin) and args.margin >= 0):
        raise ValueError(f"--margin must be a finite number of metres >= 0, got "
                         f"{args.margin}")
    world = None
    if args.world is not None:
        try:
            world = col.load_world(args.world)
        except ValueError as exc:
            raise ValueError(f"--world {exc}") from None
    if args.collision is not None:
        try:
            model = col.load(args.collision)
        except ValueError as exc:
            raise ValueError(f"--collision {exc}") from None
    else:
        t0 = time.perf_counter()
        try:
            model = col.from_urdf(args.urdf, chain, srdf=args.srdf,
                                  spheres_per_link=args.spheres or 16)
        except (ValueError, ImportError) as exc:
            raise ValueError(f"--urdf: cannot fit the sphere model: {exc}") from None
        print(f"fitted {model!r} in {time.perf_counter() - t0:.1f} s")
    return dict(collision=model, world=world,
                margin=0.0 if args.margin is None else float(args.margin))
