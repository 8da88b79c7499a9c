"""Assembly of a :class:`jaxik.Chain` from :class:`~jaxik.joints.JointSpec` rows: validation,
end-effectors and task points, mimic couplings and link inertials (the body of
:meth:`jaxik.Chain.from_joints`).

Mimic rows. A row whose spec names a ``mimic`` leader moves as ``multiplier * q_leader +
offset`` and is not a variable of the chain. The static field ``mimic_rows`` holds, per row,
the row of its leader (``-1``: independent); ``mimic_multiplier`` / ``mimic_offset`` are array
fields (one entry per row, 1 and 0 where unused), so changing them never recompiles. A leader
that is itself a follower is resolved to the independent row at the end of the coupling
(multipliers multiply, offsets compose). A follower's finite limits are mapped through the
coupling and intersected into its leader's limits, so a solver that keeps the leader inside its
limits keeps the follower inside its own.

Bodies. ``bodies`` lists ``(name, link_or_row, mass, com_xyz)``: a point mass at ``com_xyz`` in
the frame of a row's child link (``-1``/``"base"``: the chain base frame), the data of
:func:`jaxik.center_of_mass`. The static fields ``body_rows``/``body_names`` say where; the
masses and centres are the array fields ``masses`` (n_bodies,) and ``coms`` (n_bodies, 3).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .joints import FIXED, check_joint
from .joints import as_point, as_transform, entries

__all__ = ["assemble", "resolve_mimic", "check_bodies"]


def _number(v, what):
    try:
        x = float(v)
    except (TypeError, ValueError):
        x = float("nan")
    if not np.isfinite(x):
        raise ValueError(f"{what} must be a finite number, got {v!r}")
    return x


def resolve_mimic(joints) -> tuple[list, np.ndarray, np.ndarray]:
    """Per row: the leader row (-1 for none), the multiplier and the offset, with chains of
    followers resolved to the independent row at their end. ``ValueError`` naming the joint
    when its leader is unknown, fixed, itself or part of a cycle of followers."""
    index = {j.name: i for i, j in enumerate(joints)}
    n = len(joints)
    lead, mult, off = [-1] * n, np.ones(n), np.zeros(n)
    for i, j in enumerate(joints):
        if not j.mimic:
            continue
        if not isinstance(j.mimic, str):
            raise ValueError(f"joint {j.name!r}: mimic must be the name of a joint, got "
                             f"{j.mimic!r}")
        if j.kind == FIXED:
            raise ValueError(f"joint {j.name!r} is fixed and cannot mimic {j.mimic!r}")
        m = _number(j.multiplier, f"joint {j.name!r}: mimic multiplier")
        o = _number(j.offset, f"joint {j.name!r}: mimic offset")
        seen, k = {i}, j.mimic
        while True:
            if k not in index:
                raise ValueError(f"joint {j.name!r} mimics {k!r}, which is not a joint of the "
                                 f"chain (the leader of a mimic joint must be on the chain; "
                                 f"joints: {list(index)})")
            r = index[k]
            if r in seen:
                raise ValueError(f"joint {j.name!r}: its mimic leaders form a cycle through "
                                 f"{joints[r].name!r}")
            seen.add(r)
            if joints[r].kind == FIXED:
                raise ValueError(f"joint {j.name!r} mimics {k!r}, which is a fixed joint")
            if not joints[r].mimic:
                break
            # q_j = m (m_r q_lead + o_r) + o
            o += m * _number(joints[r].offset, f"joint {joints[r].name!r}: mimic offset")
            m *= _number(joints[r].multiplier, f"joint {joints[r].name!r}: mimic multiplier")
            k = joints[r].mimic
        lead[i], mult[i], off[i] = r, m, o
    return lead, mult, off


def _intersect_follower_limits(joints, lead, mult, off, lim):
    """Map each limited follower's range through its coupling into its leader's range."""
    for i, r in enumerate(lead):
        if r < 0 or lim[i] is None or mult[i] == 0:
            continue
        lo, hi, limited = lim[i]
        if not limited:
            continue
        a, b = (lo - off[i]) / mult[i], (hi - off[i]) / mult[i]
        a, b = min(a, b), max(a, b)
        llo, lhi, llim = lim[r]
        nlo, nhi = max(llo, a), min(lhi, b)
        if nlo > nhi:
            raise ValueError(f"mimic joint {joints[i].name!r} (limits [{lo}, {hi}], "
                             f"{mult[i]} * q + {off[i]}) leaves no value of its leader "
                             f"{joints[r].name!r} inside [{llo}, {lhi}]")
        lim[r] = (nlo, nhi, bool(np.isfinite(nlo) and np.isfinite(nhi)))


def check_bodies(proto, bodies) -> tuple[tuple, tuple, np.ndarray, np.ndarray]:
    """``(body_rows, body_names, masses, coms)`` from ``[(name, link, mass, xyz), ...]``."""
    if bodies is None:
        return (), (), np.zeros(0), np.zeros((0, 3))
    if isinstance(bodies, (str, bytes)) or not hasattr(bodies, "__iter__"):
        raise ValueError(f"bodies must be a sequence of (name, link, mass, xyz) tuples, got "
                         f"{bodies!r}")
    rows, names, ms, cs = [], [], [], []
    for b in bodies:
        if isinstance(b, (str, bytes)) or not hasattr(b, "__len__") or len(b) != 4:
            raise ValueError(f"each entry of bodies must be a (name, link, mass, xyz) tuple, "
                             f"got {b!r}")
        nm, link, mass, xyz = b
        m = _number(mass, f"mass of body {nm!r}")
        if m < 0:
            raise ValueError(f"mass of body {nm!r} must be >= 0, got {m}")
        rows.append(proto.row_of_link(link))
        names.append(str(nm))
        ms.append(m)
        cs.append(as_point(nm, xyz))
    return (tuple(rows), tuple(names), np.asarray(ms, np.float64),
            np.stack(cs) if cs else np.zeros((0, 3)))


def assemble(cls, joints, *, name="chain", base=None, end_effectors=None, points=None,
             bodies=None):
    """See :meth:`jaxik.Chain.from_joints`."""
    if isinstance(joints, (str, bytes)) or not hasattr(joints, "__iter__"):
        raise ValueError(f"joints must be a sequence of JointSpec, got {joints!r}")
    joints = list(joints)
    if not joints:
        raise ValueError("joints must not be empty")
    lims = [check_joint(i, j) for i, j in enumerate(joints)]
    names = [j.name for j in joints]
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ValueError(f"duplicate joint names {dup}")
    lead, mult, off = resolve_mimic(joints)
    _intersect_follower_limits(joints, lead, mult, off, lims)
    var = [lims[i] for i in range(len(joints)) if lims[i] is not None and lead[i] < 0]
    if not var:
        raise ValueError("a chain needs at least one revolute or prismatic joint that is not a "
                         "mimic joint; all rows are fixed or mimic joints")
    pre = [as_transform(j.pre, f"joint {j.name!r} fixed transform (pre)") for j in joints]
    post = [as_transform(j.post, f"joint {j.name!r} fixed transform (post)") for j in joints]
    base = np.eye(4) if base is None else as_transform(base, "base")
    n = len(joints)
    proto = cls(pre=None, post=None, lower=None, upper=None, base=None, tools=None,
                points=None, name=str(name), kinds=tuple(j.kind for j in joints),
                parents=tuple(int(j.parent) for j in joints), joint_names=tuple(names),
                link_names=tuple(str(j.link_name or j.name) for j in joints),
                limited=tuple(v[2] for v in var), ee_rows=(), ee_names=(), point_rows=(),
                point_names=(), mimic_rows=tuple(lead))
    if end_effectors is None:
        end_effectors = [("ee", n - 1, np.eye(4))]
    ee_rows, ee_names, tools = [], [], []
    for ee_name, link, tool in entries(end_effectors, "end_effectors", "name, link, tool"):
        ee_rows.append(proto.row_of_link(link))
        ee_names.append(str(ee_name))
        tools.append(np.eye(4) if tool is None
                     else as_transform(tool, f"tool of end-effector {ee_name!r}"))
    if not ee_rows:
        raise ValueError("end_effectors must not be empty")
    pt_rows, pt_names, pts = [], [], []
    for pt_name, link, xyz in entries(points or [], "points", "name, link, xyz"):
        pt_rows.append(proto.row_of_link(link))
        pt_names.append(str(pt_name))
        pts.append(as_point(pt_name, xyz))
    body_rows, body_names, masses, coms = check_bodies(proto, bodies)
    return dataclasses.replace(
        proto, pre=np.stack(pre), post=np.stack(post),
        lower=np.asarray([v[0] for v in var], dtype=np.float64),
        upper=np.asarray([v[1] for v in var], dtype=np.float64),
        base=base, tools=np.stack(tools),
        points=np.stack(pts) if pts else np.zeros((0, 3)),
        ee_rows=tuple(ee_rows), ee_names=tuple(ee_names),
        point_rows=tuple(pt_rows), point_names=tuple(pt_names),
        mimic_multiplier=mult, mimic_offset=off, masses=masses, coms=coms,
        body_rows=body_rows, body_names=body_names)
