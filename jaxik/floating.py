"""A free-floating base: six virtual joints put before a chain's first row (the body of
:meth:`jaxik.Chain.with_floating_base`; :meth:`jaxik.Chain.from_urdf` with
``floating_base=True`` calls it).

Parametrization. The six joints come first in ``q``, in this order::

    x, y, z, yaw, pitch, roll   ->   F = Trans(x, y, z) @ Rz(yaw) @ Ry(pitch) @ Rx(roll)

three prismatic joints along the world x, y and z axes, then three revolute joints about z, y
and x (the URDF ``rpy`` convention). ``F`` is the pose of the floating base, and ``(x, y, z)``
its position, in the world frame. The rest of ``q`` keeps its order. The joints are named
``{name}_x``, ``{name}_y``, ``{name}_z``, ``{name}_yaw``, ``{name}_pitch``, ``{name}_roll``
(listed in ``chain.active_joint_names``); the moving frame, the child link of the roll row,
is the link ``link`` (default ``name``; ``from_urdf`` uses its base link's name).

Singular set. At ``pitch = +-pi/2`` the yaw and roll axes align (gimbal lock): the Jacobian
loses a rank in orientation there, and a target rotation has a one-parameter family of angles.
An upright pelvis or a mobile base stays far from it (pitch near 0); a solver started near it
can still leave it, since the other joints and the translations keep the task's rank.

Limits. All six are unlimited (``chain.limited`` False: no solver enforces a range). For
starts and sampling only (``random_q``, ``nominal_limits``, seed banks, the default start),
the translations have the nominal range ``+-FLOATING_BASE_RANGE`` (1 m) around 0 and the
angles ``+-pi``, as continuous joints have; ``chain.with_limits`` replaces them.

Base. The chain's ``base`` transform ``B`` is folded into its first rows (and into the
tools, task points and bodies attached to the base), and the new chain's ``base`` is the
identity: the six joints carry the whole chain as it stood, ``fk_floating(q) =
F(q_base) @ fk_fixed(q_rest)``, and at ``q_base = 0`` the poses are the fixed chain's. The
new ``base`` (:meth:`jaxik.Chain.with_base`) is the pose, in the world frame, of the frame in
which the virtual joints start; the base coordinates are expressed in it. Everything
attached to the old base (row -1: end-effectors, task points, link masses such as a URDF's
root link) now moves with the floating base (the roll row), so
:func:`jaxik.center_of_mass` is the whole robot's, in the world frame.

Row indices. The six rows are rows 0-5; every other row index moves by 6 (parents, the
end-effector, task-point and body rows, mimic leaders), and the limit and per-row arrays
(``lower``, ``upper``, ``limited``, ``pre``, ``post``, mimic factors) get six entries in front.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .joints import PRISMATIC, REVOLUTE

__all__ = ["add_floating_base", "FLOATING_BASE_RANGE", "FLOATING_BASE_AXES", "N_FLOATING"]

#: metres: the nominal range (+-) of the base translations, for random starts only
FLOATING_BASE_RANGE = 1.0
#: (suffix, kind, axis) of the six virtual joints, in q order
FLOATING_BASE_AXES = (("x", PRISMATIC, "x"), ("y", PRISMATIC, "y"), ("z", PRISMATIC, "z"),
                      ("yaw", REVOLUTE, "z"), ("pitch", REVOLUTE, "y"), ("roll", REVOLUTE, "x"))
N_FLOATING = len(FLOATING_BASE_AXES)

# exact rotations whose z column is the axis (cyclic permutations, det +1): a joint about
# axis a is pre = A, post = A.T, so A Rot_z(q) A.T = Rot_a(q) and A Trans_z(d) A.T = Trans_a(d)
_ALIGN = {"x": np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]]),
          "y": np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]]),
          "z": np.eye(3)}


def _hom(R):
    T = np.eye(4)
    T[:3, :3] = R
    return T


def add_floating_base(chain, name: str = "floating_base", link: str | None = None):
    """See :meth:`jaxik.Chain.with_floating_base` and the module docstring."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"name (of the floating base) must be a non-empty string, got "
                         f"{name!r}")
    link = name if link is None else link
    if not isinstance(link, str) or not link:
        raise ValueError(f"link (of the floating base) must be a non-empty string, got "
                         f"{link!r}")
    if chain.floating_base:
        raise ValueError(f"chain {chain.name!r} already has a floating base "
                         f"{chain.floating_base!r} (its first six joints); a second one is "
                         f"refused")
    joints = tuple(f"{name}_{s}" for s, _, _ in FLOATING_BASE_AXES)
    links = joints[:-1] + (link,)
    taken = set(chain.joint_names) | set(chain.link_names)
    clash = [n for n in dict.fromkeys(joints + links) if n in taken]
    if clash:
        raise ValueError(f"name {name!r}: the floating base's joint or link names {clash} are "
                         f"already names of chain {chain.name!r}; choose another name")
    n = N_FLOATING
    B = np.asarray(chain.base, np.float64)
    pre = np.array(chain.pre, np.float64)
    for i, p in enumerate(chain.parents):
        if p < 0:   # the first rows hang from the moving base: the old base offset comes first
            pre[i] = B @ pre[i]
    tools = np.array(chain.tools, np.float64)
    for i, r in enumerate(chain.ee_rows):
        if r < 0:
            tools[i] = B @ tools[i]

    def moved(xyz, rows):
        xyz = np.array(xyz, np.float64).reshape(-1, 3)
        for i, r in enumerate(rows):
            if r < 0:
                xyz[i] = B[:3, :3] @ xyz[i] + B[:3, 3]
        return xyz

    def row(r):
        return r + n if r >= 0 else n - 1

    A = [_hom(_ALIGN[ax]) for _, _, ax in FLOATING_BASE_AXES]
    inf = np.inf
    lo = [-FLOATING_BASE_RANGE] * 3 + [-inf] * 3
    hi = [FLOATING_BASE_RANGE] * 3 + [inf] * 3
    kw = {}
    if chain.mimic_multiplier is not None:
        kw["mimic_multiplier"] = np.concatenate([np.ones(n), np.asarray(chain.mimic_multiplier,
                                                                         np.float64)])
    if chain.mimic_offset is not None:
        kw["mimic_offset"] = np.concatenate([np.zeros(n), np.asarray(chain.mimic_offset,
                                                                      np.float64)])
    if chain.mimic_rows:
        kw["mimic_rows"] = (-1,) * n + tuple(r + n if r >= 0 else -1 for r in chain.mimic_rows)
    if chain.coms is not None:
        kw["coms"] = moved(chain.coms, chain.body_rows)
    return dataclasses.replace(
        chain,
        pre=np.concatenate([np.stack(A), pre]),
        post=np.concatenate([np.stack([a.T for a in A]), np.asarray(chain.post, np.float64)]),
        lower=np.concatenate([lo, np.asarray(chain.lower, np.float64)]),
        upper=np.concatenate([hi, np.asarray(chain.upper, np.float64)]),
        base=np.eye(4), tools=tools, points=moved(chain.points, chain.point_rows),
        kinds=tuple(k for _, k, _ in FLOATING_BASE_AXES) + chain.kinds,
        parents=tuple(range(-1, n - 1)) + tuple(row(p) for p in chain.parents),
        joint_names=joints + chain.joint_names, link_names=links + chain.link_names,
        limited=(False,) * n + tuple(chain.limited),
        ee_rows=tuple(row(r) for r in chain.ee_rows),
        point_rows=tuple(row(r) for r in chain.point_rows),
        body_rows=tuple(row(r) for r in chain.body_rows),
        floating_base=name, **kw)
