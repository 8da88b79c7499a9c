"""Bundled robot models, stored as TOML data files in ``jaxik/robots/data``.

``load_robot(name)`` returns a :class:`jaxik.Chain`; ``robot_names()`` lists the models and
``robot_info(name)`` returns their title, source and size. Two kinds of file exist:

* ``kind = "dh"``: a DH table (``convention``, ``angle_unit``, ``length_unit``, ``rows``) and an
  optional ``tool`` / ``base`` given as ``{xyz, rpy}`` in those units;
* ``kind = "assembly"``: URDF-like ``joints`` (``parent`` by name, ``xyz``/``rpy`` origin,
  ``axis``) plus ``arms``, each a bundled DH robot mounted on one of those joints. Several arms
  make a kinematic tree with one end-effector per arm.
"""

from __future__ import annotations

import functools
import tomllib
from importlib import resources

import numpy as np

from .. import transforms as tf
from ..chain import Chain
from ..dh import ANGLE_UNITS, LENGTH_UNITS, dh_joint_specs
from ..joints import FIXED, REVOLUTE, JointSpec, nearest_first

from .example_data import example_robot_names, example_robot_urdf

__all__ = ["load_robot", "robot_names", "robot_info", "posture", "example_robot_urdf",
           "example_robot_names"]

_ALIASES = {
    "puma560": "puma", "puma_560": "puma", "pa-10": "pa10", "pa_10": "pa10",
    "pr2_arm": "pr2_right_arm", "pr2arm": "pr2_right_arm", "pr2_r_arm": "pr2_right_arm",
    "pr2_l_arm": "pr2_left_arm", "franka_panda": "panda", "fr3": "panda",
    "iiwa": "iiwa14", "kuka_iiwa14": "iiwa14", "lbr_iiwa_14": "iiwa14", "iiwa_14": "iiwa14",
    "ur5_e": "ur5e", "ur-5e": "ur5e", "exoskeleton": "exo",
}


def robot_names() -> list[str]:
    """Names of the bundled robots."""
    files = resources.files(__package__).joinpath("data").iterdir()
    return sorted(f.name[:-5] for f in files if f.name.endswith(".toml"))


def _canonical(name: str) -> str:
    if not isinstance(name, str):
        raise ValueError(f"robot name must be a string, got {type(name).__name__} {name!r}")
    key = name.strip().lower()
    key = _ALIASES.get(key, key)
    names = robot_names()
    if key not in names:
        near = nearest_first(key, names + list(_ALIASES))[:3]
        raise ValueError(f"unknown robot {name!r}; nearest: {near}; bundled robots: {names}")
    return key


@functools.lru_cache(maxsize=None)
def _data(name: str) -> dict:
    text = resources.files(__package__).joinpath("data", f"{name}.toml").read_text("utf-8")
    return tomllib.loads(text)


def robot_info(name: str) -> dict:
    """Title, source, kind, dof and end-effectors of a bundled robot."""
    key = _canonical(name)
    d = _data(key)
    chain = load_robot(key)
    return dict(name=key, title=d.get("title", key), kind=d["kind"], source=d.get("source", ""),
                dof=chain.dof, rows=chain.n_rows, end_effectors=list(chain.ee_names))


def _pose(spec, ka: float, kl: float) -> np.ndarray:
    if spec is None:
        return np.eye(4)
    xyz = np.asarray(spec.get("xyz", [0, 0, 0]), float) * kl
    rpy = np.asarray(spec.get("rpy", [0, 0, 0]), float) * ka
    return tf.trans(*xyz) @ tf.rpy_matrix(*rpy)


def _dh_parts(key: str):
    d = _data(key)
    ka, kl = ANGLE_UNITS[d["angle_unit"]], LENGTH_UNITS[d["length_unit"]]
    specs = dh_joint_specs(d["rows"], convention=d["convention"], angle_unit=d["angle_unit"],
                           length_unit=d["length_unit"])
    return specs, _pose(d.get("base"), ka, kl), _pose(d.get("tool"), ka, kl)


def _assembly(key: str) -> Chain:
    d = _data(key)
    ka, kl = ANGLE_UNITS[d["angle_unit"]], LENGTH_UNITS[d["length_unit"]]
    specs: list[JointSpec] = []
    index: dict[str, int] = {}
    for j in d["joints"]:
        kind = {"continuous": REVOLUTE}.get(j["type"], j["type"])
        origin = _pose(j, ka, kl)
        if kind == FIXED:
            pre, post = origin, np.eye(4)
        else:
            A = tf.align_z_to(j.get("axis", [0, 0, 1]))
            pre, post = origin @ A, A.T
        unit = ka if kind == REVOLUTE else kl
        parent = index[j["parent"]] if j.get("parent") else -1
        specs.append(JointSpec(name=j["name"], kind=kind, parent=parent, pre=pre, post=post,
                               lower=float(j.get("lower", -np.inf)) * unit,
                               upper=float(j.get("upper", np.inf)) * unit,
                               limited=bool(j.get("limited", True)), link_name=j["name"]))
        index[j["name"]] = len(specs) - 1
    ees = []
    for arm in d["arms"]:
        arm_specs, arm_base, arm_tool = _dh_parts(_canonical(arm["robot"]))
        mount = _pose(arm, ka, kl) @ arm_base
        offset = len(specs)
        prefix = arm.get("prefix", "")
        for i, s in enumerate(arm_specs):
            parent = index[arm["parent"]] if i == 0 else offset + s.parent
            pre = mount @ s.pre if i == 0 else s.pre
            specs.append(JointSpec(name=prefix + s.name, kind=s.kind, parent=parent, pre=pre,
                                   post=s.post, lower=s.lower, upper=s.upper, limited=s.limited,
                                   link_name=prefix + s.link_name))
        ees.append((arm["name"], len(specs) - 1, arm_tool))
    return Chain.from_joints(specs, name=key, end_effectors=ees)


@functools.lru_cache(maxsize=None)
def _load(key: str) -> Chain:
    d = _data(key)
    if d["kind"] == "dh":
        specs, base, tool = _dh_parts(key)
        return Chain.from_joints(specs, name=key, base=base, end_effectors=[("ee", len(specs) - 1, tool)])
    if d["kind"] == "assembly":
        return _assembly(key)
    raise ValueError(f"robot data file {key!r} has unknown kind {d['kind']!r}")


def load_robot(name: str) -> Chain:
    """Load a bundled robot by name (see :func:`robot_names`; common aliases such as
    ``"puma560"``, ``"pr2_arm"``, ``"franka_panda"`` are accepted)."""
    return _load(_canonical(name))

from .postures import posture  # noqa: E402  (named PR2 postures, thesis 6.3-6.4)
