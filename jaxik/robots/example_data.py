"""Find a robot's URDF in the installed ``example-robot-data`` package (the URDF collection of
the Pinocchio ecosystem, an optional dependency: ``pip install 'jaxik[robots]'``).

The package installs its robots under ``cmeel.prefix/share/example-robot-data/robots``; the
path is found through the distribution's metadata, so nothing of it is imported.
"""

from __future__ import annotations

import importlib.metadata
import pathlib

from ..joints import nearest_first

__all__ = ["example_robot_urdf", "example_robot_names", "example_robots_dir"]

#: short names of a few robots -> their URDF inside the ``robots`` folder
_KNOWN = {
    "baxter": "baxter_description/urdf/baxter.urdf",
    "panda": "panda_description/urdf/panda.urdf",
    "ur3": "ur_description/urdf/ur3_robot.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "talos": "talos_data/robots/talos_reduced.urdf",
    "talos_full": "talos_data/robots/talos_full_v2.urdf",
    "g1": "g1_description/urdf/g1_29dof_rev_1_0.urdf",
    "g1_with_hands": "g1_description/urdf/g1_29dof_with_hand_rev_1_0.urdf",
    "pr2": "pr2_description/urdf/pr2.urdf",
    "tiago": "tiago_description/robots/tiago.urdf",
    "tiago_dual": "tiago_description/robots/tiago_dual.urdf",
    "kinova": "kinova_description/robots/kinova.urdf",
    "xarm7": "xarm_description/urdf/xarm7.urdf",
    "z1": "z1_description/urdf/z1.urdf",
    "solo12": "solo_description/robots/solo12.urdf",
    "go2": "go2_description/urdf/go2.urdf",
    "icub": "icub_description/robots/icub_reduced.urdf",
    "romeo": "romeo_description/urdf/romeo.urdf",
}

_MISSING = ("example_robot_urdf needs the example-robot-data package, which is not installed: "
            "pip install example-robot-data (or pip install 'jaxik[robots]')")


def example_robots_dir() -> pathlib.Path:
    """The ``robots`` folder of the installed example-robot-data (``ImportError`` if absent)."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise ImportError(_MISSING) from None
    for rel in ("cmeel.prefix/share/example-robot-data/robots",
                "share/example-robot-data/robots"):
        p = pathlib.Path(dist.locate_file(rel))
        if p.is_dir():
            return p
    raise ImportError(f"example-robot-data {dist.version} is installed but its robots folder "
                      f"was not found under {dist.locate_file('')}")


def example_robot_names() -> list[str]:
    """Names ``example_robot_urdf`` accepts: the short names and every URDF file's stem."""
    stems = {p.stem for p in example_robots_dir().rglob("*.urdf")}
    return sorted(stems | set(_KNOWN))


def example_robot_urdf(name: str) -> str:
    """Path of a robot's URDF in example-robot-data: a short name (``"baxter"``, ``"panda"``,
    ``"ur5"``, ``"talos"``, ``"g1"``, ...), a URDF file stem (``"ur5_gripper"``) or a path
    inside the ``robots`` folder (``"panda_description/urdf/panda.urdf"``)."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a robot name (a string), got {name!r}")
    root = example_robots_dir()
    if name in _KNOWN:
        return str(root / _KNOWN[name])
    direct = root / name
    if name.endswith(".urdf") and direct.is_file():
        return str(direct)
    hits = sorted(root.rglob(f"{name}.urdf"))
    if len(hits) == 1:
        return str(hits[0])
    if len(hits) > 1:
        raise ValueError(f"several URDFs are named {name!r}: "
                         f"{[str(h.relative_to(root)) for h in hits]}; pass one of those paths")
    near = nearest_first(name, example_robot_names())[:5]
    raise ValueError(f"unknown example-robot-data robot {name!r}; nearest: {near}")
