"""URDF (standard-library XML) -> :class:`jaxik.Chain` for the serial path between two links, or
the tree joining a base link to several tip links (:mod:`jaxik.urdf_tree` walks the graph).

Read are the ``<joint>`` origins (xyz, rpy), axes, types, limits and ``<mimic>`` couplings, and
the links' ``<inertial>`` mass and origin (for :func:`jaxik.center_of_mass`); ``<visual>`` and
``<collision>`` origins are ignored on purpose.

What is checked where:

* the whole file: well-formed XML with a ``<robot>`` root; every ``<link>`` named, no two
  alike; every ``<joint>`` with a unique name, a ``type``, and ``<parent link>`` /
  ``<child link>`` naming links of the file (these make the link graph);
* the joints on the requested base -> tips tree only: a supported type (revolute, continuous,
  prismatic, fixed), numeric origin / axis / limits / mimic factors, a single parent joint per
  link; the inertials of the links that move with the tree. Everything off it (floating or
  planar joints, other roots, closed loops, malformed numbers) does not matter.

Mimic joints. A follower moves as ``multiplier * q_leader + offset`` (URDF defaults 1 and 0): it
is a row of the chain but not a variable (not in ``dof`` or ``active_joint_names``), and it
contributes ``multiplier`` times its own column to the leader's Jacobian column. Its limits,
where given, are mapped through the coupling and intersected into the leader's limits at
construction, so a solver that respects the leader's limits respects the follower's. A follower
whose leader is not on the chain (choose a tip that includes the leader) is a ``ValueError``.

Floating base. ``floating_base=True`` puts a free 6-DoF base (:mod:`jaxik.floating`) before
the first joint; its moving link is ``base_link``, whose inertial then moves with it.

Locked joints. ``locked={"joint": value}`` turns moving joints of the chain into fixed rows
with their transform at that value (radians or metres, inside the joint's limits): a reduced
model. Followers of a locked leader are locked with it.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np

from . import transforms as tf
from .joints import FIXED, PRISMATIC, REVOLUTE, JointSpec
from .urdf_tree import attached_links, tip_tuple, tree_rows

__all__ = ["chain_from_urdf", "parse_urdf"]

_TYPES = {"revolute": REVOLUTE, "continuous": REVOLUTE, "prismatic": PRISMATIC, "fixed": FIXED}


def _floats(text, n, what):
    try:
        vals = [float(v) for v in str(text).split()]
    except ValueError:
        raise ValueError(f"malformed URDF: {what} must be {n} numbers, got {text!r}") from None
    if len(vals) != n or not np.all(np.isfinite(vals)):
        raise ValueError(f"malformed URDF: {what} must be {n} finite numbers, got {text!r}")
    return vals


def _read_source(text_or_path) -> str:
    if isinstance(text_or_path, os.PathLike):
        text_or_path = os.fspath(text_or_path)
    if isinstance(text_or_path, bytes):
        text_or_path = text_or_path.decode("utf-8", errors="replace")
    if not isinstance(text_or_path, str):
        raise ValueError(f"URDF must be given as XML text or a path to a file, got "
                         f"{type(text_or_path).__name__}")
    if text_or_path.lstrip().startswith("<"):
        return text_or_path
    if os.path.isdir(text_or_path):
        raise ValueError(f"URDF path {text_or_path!r} is a directory, not a URDF file (pass "
                         f"the path of the .urdf file inside it)")
    if not os.path.isfile(text_or_path):
        raise ValueError(f"URDF file {text_or_path!r} does not exist (and the argument is not "
                         f"XML text)")
    try:
        with open(text_or_path, encoding="utf-8") as fh:
            return fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read URDF file {text_or_path!r}: {exc}") from None


def _graph(text_or_path) -> dict:
    """The link graph of a URDF: ``{"name", "links", "joints"}``, each joint a dict with
    ``name, type, parent, child, element`` (the XML element, read further on demand)."""
    text = _read_source(text_or_path)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"malformed URDF: XML parse error: {exc}") from None
    if root.tag != "robot":
        raise ValueError(f"malformed URDF: root element must be <robot>, got <{root.tag}>")
    links, link_el = [], {}
    for i, el in enumerate(root.findall("link")):
        nm = el.get("name")
        if not nm:
            raise ValueError(f"malformed URDF: <link> number {i + 1} has no name")
        links.append(nm)
        link_el[nm] = el
    if not links:
        raise ValueError("malformed URDF: no <link> elements")
    dup = sorted({n for n in links if links.count(n) > 1})
    if dup:
        raise ValueError(f"malformed URDF: duplicate <link> names {dup}")
    known = set(links)
    joints, names = [], set()
    for i, el in enumerate(root.findall("joint")):
        nm = el.get("name")
        if not nm:
            raise ValueError(f"malformed URDF: <joint> number {i + 1} has no name")
        if nm in names:
            raise ValueError(f"malformed URDF: duplicate <joint name={nm!r}>")
        names.add(nm)
        jt = el.get("type")
        if not jt:
            raise ValueError(f"malformed URDF: <joint name={nm!r}> has no type")
        ends = {}
        for tag in ("parent", "child"):
            sub = el.find(tag)
            if sub is None or not sub.get("link"):
                raise ValueError(f"malformed URDF: <joint name={nm!r}> needs <{tag} link=...>")
            if sub.get("link") not in known:
                raise ValueError(f"malformed URDF: <joint name={nm!r}> <{tag}> refers to unknown "
                                 f"link {sub.get('link')!r}")
            ends[tag] = sub.get("link")
        joints.append(dict(name=nm, type=jt, parent=ends["parent"], child=ends["child"],
                           element=el))
    return dict(name=root.get("name") or "robot", links=links, joints=joints,
                link_elements=link_el)


def _details(j: dict) -> dict:
    """Type, origin, axis and limits of one joint (``ValueError`` naming it when malformed)."""
    nm, jt, el = j["name"], j["type"], j["element"]
    if jt not in _TYPES:
        raise ValueError(f"joint {nm!r}: type {jt!r} is not supported (revolute, continuous, "
                         f"prismatic, fixed)")
    mimic, el_m = None, el.find("mimic")
    if el_m is not None and jt != "fixed":
        if not el_m.get("joint"):
            raise ValueError(f"malformed URDF: <joint name={nm!r}> <mimic> needs joint=...")
        mimic = (el_m.get("joint"),
                 _floats(el_m.get("multiplier", "1"), 1, f"<joint name={nm!r}> <mimic multiplier>")[0],
                 _floats(el_m.get("offset", "0"), 1, f"<joint name={nm!r}> <mimic offset>")[0])
    org = el.find("origin")
    xyz = _floats(org.get("xyz", "0 0 0"), 3, f"<joint name={nm!r}> <origin xyz>") \
        if org is not None else [0, 0, 0]
    rpy = _floats(org.get("rpy", "0 0 0"), 3, f"<joint name={nm!r}> <origin rpy>") \
        if org is not None else [0, 0, 0]
    origin = tf.trans(*xyz) @ tf.rpy_matrix(*rpy)
    axis = [1.0, 0.0, 0.0]
    if jt != "fixed":
        ax = el.find("axis")
        if ax is not None:
            axis = _floats(ax.get("xyz", "1 0 0"), 3, f"<joint name={nm!r}> <axis xyz>")
        if np.linalg.norm(axis) < 1e-12:
            raise ValueError(f"malformed URDF: <joint name={nm!r}> <axis xyz> must be non-zero, "
                             f"got {ax.get('xyz')!r}")
    lower, upper = -np.inf, np.inf
    if jt in ("revolute", "prismatic"):
        lim = el.find("limit")
        if lim is None:
            raise ValueError(f"malformed URDF: <joint name={nm!r}> ({jt}) needs <limit lower=.. "
                             f"upper=..>")
        # URDF: lower and upper default to 0
        lower = _floats(lim.get("lower", "0"), 1, f"<joint name={nm!r}> <limit lower>")[0]
        upper = _floats(lim.get("upper", "0"), 1, f"<joint name={nm!r}> <limit upper>")[0]
        if lower > upper:
            raise ValueError(f"joint {nm!r}: lower limit {lower} is greater than upper "
                             f"limit {upper}")
    return dict(j, origin=origin, axis=axis, lower=lower, upper=upper, mimic=mimic)


def parse_urdf(text_or_path) -> dict:
    """Parse a whole URDF into ``{"name", "links", "joints"}``; joints are dicts with ``name,
    type, parent, child, origin (4x4), axis, lower, upper``. Unlike :meth:`jaxik.Chain.from_urdf`
    this reads every joint, so any malformed or unsupported joint is a ``ValueError``."""
    g = _graph(text_or_path)
    joints = []
    for j in g["joints"]:
        d = _details(j)
        d.pop("element")
        joints.append(d)
    g = dict(g, joints=joints)
    g.pop("link_elements")
    return g


def _inertial(graph, link):
    """``(mass, com_xyz)`` of a link's ``<inertial>`` in the link frame, or None."""
    el = graph["link_elements"][link].find("inertial")
    if el is None or el.find("mass") is None:
        return None
    m = _floats(el.find("mass").get("value", "0"), 1, f"<link name={link!r}> <mass value>")[0]
    if m < 0:
        raise ValueError(f"malformed URDF: <link name={link!r}> has a negative mass {m}")
    org = el.find("origin")
    xyz = _floats(org.get("xyz", "0 0 0"), 3, f"<link name={link!r}> <inertial> <origin xyz>") \
        if org is not None else [0.0, 0.0, 0.0]
    return m, np.asarray(xyz, np.float64)


def _bodies(graph, base_link, rows):
    """Point masses of the links that move with the tree, in their row's link frame."""
    out = []
    for link, row, fixed in attached_links(graph, base_link, rows):
        inert = _inertial(graph, link)
        if inert is None:
            continue
        T = np.eye(4)
        for j in fixed:
            T = T @ _details(j)["origin"]
        out.append((link, row, inert[0], T[:3, :3] @ inert[1] + T[:3, 3]))
    return out


def _motion(kind, value):
    return tf.trans(0, 0, value) if kind == PRISMATIC else tf.rpy_matrix(0, 0, value)


def _locked_values(locked, details, where):
    """Validated ``{joint: value}`` with the followers of locked leaders added."""
    if locked is None:
        return {}
    if not isinstance(locked, dict):
        raise ValueError(f"locked must be a dict {{joint name: value}}, got {locked!r}")
    moving = {j["name"]: j for j in details if _TYPES[j["type"]] != FIXED}
    out = {}
    for nm, v in locked.items():
        if nm not in moving:
            raise ValueError(f"locked joint {nm!r} (argument locked) is not a moving joint of "
                             f"the chain {where}; moving joints: {sorted(moving)}")
        try:
            x = float(v) if not isinstance(v, (str, bytes, bool)) else float("nan")
        except (TypeError, ValueError):
            x = float("nan")
        j = moving[nm]
        if not j["lower"] <= x <= j["upper"]:
            raise ValueError(f"locked value {v!r} of joint {nm!r} (argument locked) must be a "
                             f"number inside its limits [{j['lower']}, {j['upper']}]")
        out[nm] = x
    grew = True
    while grew:  # a follower of a locked joint is locked with it
        grew = False
        for j in details:
            if j["mimic"] and j["name"] not in out and j["mimic"][0] in out:
                out[j["name"]] = j["mimic"][1] * out[j["mimic"][0]] + j["mimic"][2]
                grew = True
    return out


def chain_from_urdf(cls, text_or_path, base_link=None, tip_link=None, name=None, locked=None,
                    floating_base=False):
    """See :meth:`jaxik.Chain.from_urdf`."""
    if not isinstance(floating_base, (bool, np.bool_)):
        raise ValueError(f"floating_base must be True or False, got {floating_base!r}")
    graph = _graph(text_or_path)
    tips = tip_tuple(tip_link)
    base_link, tips, rows, parents, tip_rows = tree_rows(graph, base_link, tips)
    details = [_details(j) for j in rows]
    where = f"from {base_link!r} to {tips[0]!r}" if len(tips) == 1 else \
        f"from {base_link!r} to {list(tips)}"
    lock = _locked_values(locked, details, where)
    specs = []
    for j, parent in zip(details, parents):
        kind = _TYPES[j["type"]]
        mimic = j["mimic"] if kind != FIXED and j["name"] not in lock else None
        if kind == FIXED:
            pre, post = j["origin"], np.eye(4)
        elif j["name"] in lock:
            A = tf.align_z_to(j["axis"])
            pre, post, kind = j["origin"] @ A @ _motion(kind, lock[j["name"]]) @ A.T, np.eye(4), FIXED
        else:
            A = tf.align_z_to(j["axis"])
            pre, post = j["origin"] @ A, A.T
        specs.append(JointSpec(name=j["name"], kind=kind, parent=parent, pre=pre, post=post,
                               lower=j["lower"], upper=j["upper"],
                               limited=j["type"] != "continuous", link_name=j["child"],
                               mimic=mimic[0] if mimic else "",
                               multiplier=mimic[1] if mimic else 1.0,
                               offset=mimic[2] if mimic else 0.0))
    if all(s.kind == FIXED for s in specs):
        raise ValueError(f"the chain {where} has only fixed joints" if not lock else
                         f"the chain {where} has only fixed or locked joints")
    chain = cls.from_joints(specs, name=name or graph["name"],
                            end_effectors=[(t, r, np.eye(4)) for t, r in zip(tips, tip_rows)],
                            bodies=_bodies(graph, base_link, rows))
    # the moving frame of the floating base is the base link: bodies fixed to it move with it
    return chain.with_floating_base(link=base_link) if floating_base else chain
