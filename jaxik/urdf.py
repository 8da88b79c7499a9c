"""URDF (standard-library XML) -> :class:`jaxik.Chain` for the serial path between two links.

Only the kinematic elements are read: ``<joint>`` origins (xyz, rpy), axes, types and limits.
Links' ``<inertial>``/``<visual>``/``<collision>`` origins are ignored on purpose.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np

from . import transforms as tf
from .chain import FIXED, PRISMATIC, REVOLUTE, JointSpec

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
        with open(text_or_path, encoding="utf-8") as fh:
            return fh.read()
    if not isinstance(text_or_path, str):
        raise TypeError("URDF must be given as XML text or a path to a file")
    if text_or_path.lstrip().startswith("<"):
        return text_or_path
    if not os.path.exists(text_or_path):
        raise ValueError(f"URDF file {text_or_path!r} does not exist (and the argument is not "
                         f"XML text)")
    with open(text_or_path, encoding="utf-8") as fh:
        return fh.read()


def parse_urdf(text_or_path) -> dict:
    """Parse a URDF into ``{"name", "links", "joints"}``; joints are dicts with ``name, type,
    parent, child, origin (4x4), axis, lower, upper``. Raises ``ValueError`` on malformed
    input."""
    text = _read_source(text_or_path)
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"malformed URDF: XML parse error: {exc}") from None
    if root.tag != "robot":
        raise ValueError(f"malformed URDF: root element must be <robot>, got <{root.tag}>")
    links = []
    for el in root.findall("link"):
        nm = el.get("name")
        if not nm:
            raise ValueError("malformed URDF: a <link> has no name")
        links.append(nm)
    if len(set(links)) != len(links):
        raise ValueError("malformed URDF: duplicate link names")
    joints = []
    for el in root.findall("joint"):
        nm = el.get("name")
        jt = el.get("type")
        if not nm or not jt:
            raise ValueError("malformed URDF: every <joint> needs a name and a type")
        if jt not in _TYPES:
            raise ValueError(f"joint {nm!r}: type {jt!r} is not supported (revolute, continuous, "
                             f"prismatic, fixed)")
        par, chi = el.find("parent"), el.find("child")
        if par is None or chi is None or not par.get("link") or not chi.get("link"):
            raise ValueError(f"malformed URDF: joint {nm!r} needs <parent link=..> and "
                             f"<child link=..>")
        for ln in (par.get("link"), chi.get("link")):
            if ln not in links:
                raise ValueError(f"malformed URDF: joint {nm!r} refers to unknown link {ln!r}")
        org = el.find("origin")
        xyz = _floats(org.get("xyz", "0 0 0"), 3, f"joint {nm!r} origin xyz") if org is not None else [0, 0, 0]
        rpy = _floats(org.get("rpy", "0 0 0"), 3, f"joint {nm!r} origin rpy") if org is not None else [0, 0, 0]
        origin = tf.trans(*xyz) @ tf.rpy_matrix(*rpy)
        ax = el.find("axis")
        axis = _floats(ax.get("xyz", "1 0 0"), 3, f"joint {nm!r} axis") if ax is not None else [1, 0, 0]
        lower, upper = -np.inf, np.inf
        if jt in ("revolute", "prismatic"):
            lim = el.find("limit")
            if lim is None or lim.get("lower") is None or lim.get("upper") is None:
                raise ValueError(f"joint {nm!r} ({jt}) needs <limit lower=.. upper=..>")
            lower = _floats(lim.get("lower"), 1, f"joint {nm!r} lower limit")[0]
            upper = _floats(lim.get("upper"), 1, f"joint {nm!r} upper limit")[0]
            if lower > upper:
                raise ValueError(f"joint {nm!r}: lower limit {lower} is greater than upper "
                                 f"limit {upper}")
        joints.append(dict(name=nm, type=jt, parent=par.get("link"), child=chi.get("link"),
                           origin=origin, axis=axis, lower=lower, upper=upper))
    children = [j["child"] for j in joints]
    dup = sorted({c for c in children if children.count(c) > 1})
    if dup:
        raise ValueError(f"malformed URDF: links {dup} have more than one parent joint")
    return dict(name=root.get("name", "robot"), links=links, joints=joints)


def chain_from_urdf(cls, text_or_path, base_link=None, tip_link=None, name=None):
    """See :meth:`jaxik.Chain.from_urdf`."""
    model = parse_urdf(text_or_path)
    links, joints = model["links"], model["joints"]
    if not links:
        raise ValueError("malformed URDF: no <link> elements")
    by_child = {j["child"]: j for j in joints}
    parents_of = {j["parent"] for j in joints}
    roots = [ln for ln in links if ln not in by_child]
    if len(roots) != 1:
        raise ValueError(f"malformed URDF: expected exactly one root link, found {roots}")
    if base_link is None:
        base_link = roots[0]
    elif base_link not in links:
        raise ValueError(f"unknown base_link {base_link!r}; links: {links}")
    if tip_link is None:
        leaves = [ln for ln in links if ln not in parents_of]
        if len(leaves) != 1:
            raise ValueError(f"the URDF has several leaf links {leaves}: pass tip_link= to "
                             f"choose one")
        tip_link = leaves[0]
    elif tip_link not in links:
        raise ValueError(f"unknown tip_link {tip_link!r}; links: {links}")
    path = []
    link = tip_link
    seen = set()
    while link != base_link:
        if link not in by_child or link in seen:
            raise ValueError(f"tip_link {tip_link!r} is not a descendant of base_link "
                             f"{base_link!r}")
        seen.add(link)
        j = by_child[link]
        path.append(j)
        link = j["parent"]
    path.reverse()
    specs = []
    for i, j in enumerate(path):
        kind = _TYPES[j["type"]]
        if kind == FIXED:
            pre, post = j["origin"], np.eye(4)
        else:
            A = tf.align_z_to(j["axis"])
            pre, post = j["origin"] @ A, A.T
        specs.append(JointSpec(name=j["name"], kind=kind, parent=i - 1, pre=pre, post=post,
                               lower=j["lower"], upper=j["upper"],
                               limited=j["type"] != "continuous", link_name=j["child"]))
    if not specs:
        raise ValueError(f"base_link {base_link!r} and tip_link {tip_link!r} are the same link")
    return cls.from_joints(specs, name=name or model["name"],
                           end_effectors=[(tip_link, len(specs) - 1, np.eye(4))])
