"""URDF (standard-library XML) -> :class:`jaxik.Chain` for the serial path between two links.

Only the kinematic elements are read: ``<joint>`` origins (xyz, rpy), axes, types and limits.
Links' ``<inertial>``/``<visual>``/``<collision>`` origins are ignored on purpose.

What is checked where:

* the whole file: well-formed XML with a ``<robot>`` root; every ``<link>`` named, no two
  alike; every ``<joint>`` with a unique name, a ``type``, and ``<parent link>`` /
  ``<child link>`` naming links of the file (these make the link graph);
* the joints on the requested base -> tip path only: a supported type (revolute, continuous,
  prismatic, fixed), numeric origin / axis / limits, no ``<mimic>``, a single parent joint per
  link. Everything off that path (floating or planar joints, other roots, closed loops, mimic
  joints, malformed numbers) does not matter.

``<mimic>`` joints on the path are refused with a ``ValueError`` naming the joint and its
leader: a follower joint moves as ``multiplier * q_leader + offset``, a coupling between two
rows that a :class:`~jaxik.Chain` (one independent ``q`` entry per actuated row) cannot
express; silently treating the follower as a free joint would give the model an extra joint.
Choose a ``tip_link`` before the follower, or edit the follower into a ``fixed`` joint at the
position you need.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np

from . import transforms as tf
from .joints import FIXED, PRISMATIC, REVOLUTE, JointSpec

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
    links = []
    for i, el in enumerate(root.findall("link")):
        nm = el.get("name")
        if not nm:
            raise ValueError(f"malformed URDF: <link> number {i + 1} has no name")
        links.append(nm)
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
    return dict(name=root.get("name") or "robot", links=links, joints=joints)


def _details(j: dict) -> dict:
    """Type, origin, axis and limits of one joint (``ValueError`` naming it when malformed)."""
    nm, jt, el = j["name"], j["type"], j["element"]
    if jt not in _TYPES:
        raise ValueError(f"joint {nm!r}: type {jt!r} is not supported (revolute, continuous, "
                         f"prismatic, fixed)")
    mimic = el.find("mimic")
    if mimic is not None and jt != "fixed":
        raise ValueError(
            f"joint {nm!r} is a <mimic> joint (follows {mimic.get('joint')!r} with multiplier "
            f"{mimic.get('multiplier', '1')}, offset {mimic.get('offset', '0')}): mimic joints on "
            f"the chain are not supported, because a chain has one independent value per joint "
            f"and treating it as free would add a joint; choose a tip_link before it or make it "
            f"a fixed joint")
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
    return dict(j, origin=origin, axis=axis, lower=lower, upper=upper)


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
    return dict(g, joints=joints)


def _path(graph: dict, base_link, tip_link) -> tuple[str, str, list]:
    links, joints = graph["links"], graph["joints"]
    parents: dict[str, list] = {}
    children: dict[str, list] = {}
    for j in joints:
        parents.setdefault(j["child"], []).append(j)
        children.setdefault(j["parent"], []).append(j)
    for what, ln in (("base_link", base_link), ("tip_link", tip_link)):
        if ln is not None and (not isinstance(ln, str) or ln not in links):
            raise ValueError(f"unknown {what} {ln!r}; links: {links}")
    if base_link is None and tip_link is None:
        roots = [ln for ln in links if ln not in parents]
        if len(roots) != 1:
            raise ValueError(f"the URDF has {len(roots)} root links {roots}: pass base_link= "
                             f"and tip_link= to choose the chain")
        base_link = roots[0]
    if tip_link is None:
        leaves, seen, stack = [], {base_link}, [base_link]
        while stack:
            ln = stack.pop()
            kids = [j["child"] for j in children.get(ln, [])]
            if not kids and ln != base_link:
                leaves.append(ln)
            for c in kids:
                if c not in seen:
                    seen.add(c)
                    stack.append(c)
        if len(leaves) != 1:
            raise ValueError(f"the URDF has several leaf links {sorted(leaves)} below "
                             f"{base_link!r}: pass tip_link= to choose one" if leaves else
                             f"base_link {base_link!r} has no links below it")
        tip_link = leaves[0]
    path, link, seen = [], tip_link, {tip_link}
    while link != base_link:
        up = parents.get(link, [])
        if len(up) > 1:
            raise ValueError(f"malformed URDF: link {link!r} on the chain has more than one parent "
                             f"joint {[j['name'] for j in up]}")
        if not up:
            if base_link is None:
                base_link = link  # the root above tip_link
                break
            raise ValueError(f"tip_link {tip_link!r} is not a descendant of base_link "
                             f"{base_link!r}")
        j = up[0]
        if j["parent"] in seen:
            raise ValueError(f"malformed URDF: the joints above tip_link {tip_link!r} form a "
                             f"cycle through link {j['parent']!r}")
        seen.add(j["parent"])
        path.append(j)
        link = j["parent"]
    path.reverse()
    if not path:
        raise ValueError(f"base_link {base_link!r} and tip_link {tip_link!r} are the same link")
    return base_link, tip_link, path


def chain_from_urdf(cls, text_or_path, base_link=None, tip_link=None, name=None):
    """See :meth:`jaxik.Chain.from_urdf`."""
    graph = _graph(text_or_path)
    base_link, tip_link, path = _path(graph, base_link, tip_link)
    specs = []
    for i, j in enumerate(_details(j) for j in path):
        kind = _TYPES[j["type"]]
        if kind == FIXED:
            pre, post = j["origin"], np.eye(4)
        else:
            A = tf.align_z_to(j["axis"])
            pre, post = j["origin"] @ A, A.T
        specs.append(JointSpec(name=j["name"], kind=kind, parent=i - 1, pre=pre, post=post,
                               lower=j["lower"], upper=j["upper"],
                               limited=j["type"] != "continuous", link_name=j["child"]))
    if all(s.kind == FIXED for s in specs):
        raise ValueError(f"the chain from {base_link!r} to {tip_link!r} has only fixed joints")
    return cls.from_joints(specs, name=name or graph["name"],
                           end_effectors=[(tip_link, len(specs) - 1, np.eye(4))])
