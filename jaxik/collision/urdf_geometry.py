"""The collision geometry of a URDF (standard-library XML): the ``<collision>`` elements of each
link, its joints (for adjacency and for links fixed to a chain row), ``package://`` mesh paths
resolved, and an SRDF's ``<disable_collisions>`` pairs.

A shape is a dict ``{"kind", "origin" (4x4, shape frame in the link frame), ...}``:

* ``sphere``: ``radius``;
* ``box``: ``size`` (3,) (full edge lengths, centred at the origin);
* ``cylinder`` / ``capsule``: ``radius``, ``length`` (along the shape frame's z axis, centred;
  a capsule's length is that of its straight part, its caps add ``radius`` at each end);
* ``mesh``: ``path`` (resolved file), ``scale`` (3,).
"""

from __future__ import annotations

import os
import pathlib
import xml.etree.ElementTree as ET

import numpy as np

from .. import transforms as tf

__all__ = ["read_urdf_geometry", "read_srdf_disabled", "resolve_mesh_path"]


def _floats(text, n, what):
    try:
        vals = [float(v) for v in str(text).split()]
    except ValueError:
        vals = []
    if len(vals) != n or not np.all(np.isfinite(vals)):
        raise ValueError(f"malformed URDF: {what} must be {n} finite numbers, got {text!r}")
    return np.asarray(vals, np.float64)


def _origin(el, what):
    org = el.find("origin")
    if org is None:
        return np.eye(4)
    xyz = _floats(org.get("xyz", "0 0 0"), 3, f"{what} <origin xyz>")
    rpy = _floats(org.get("rpy", "0 0 0"), 3, f"{what} <origin rpy>")
    return tf.trans(*xyz) @ tf.rpy_matrix(*rpy)


def _xml_root(path, what, tag):
    if isinstance(path, os.PathLike):
        path = os.fspath(path)
    if not isinstance(path, str):
        raise ValueError(f"{what} must be a path to a file or XML text, got {type(path).__name__}")
    if path.lstrip().startswith("<"):
        text, where = path, None
    else:
        if not os.path.isfile(path):
            raise ValueError(f"{what} file {path!r} does not exist")
        with open(path, encoding="utf-8") as fh:
            text, where = fh.read(), path
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ValueError(f"malformed {what}: XML parse error: {exc}") from None
    if root.tag != tag:
        raise ValueError(f"malformed {what}: root element must be <{tag}>, got <{root.tag}>")
    return root, where


def resolve_mesh_path(filename: str, urdf_path, package_dirs=None) -> str:
    """The file a ``<mesh filename>`` names: ``package://pkg/rest`` is looked up as
    ``D/pkg/rest`` (or ``D/rest`` when ``D`` is itself the folder ``pkg``) for each folder ``D``
    of ``package_dirs`` and then each folder above the URDF file; ``file://`` and plain paths
    are taken relative to the URDF's folder. ``ValueError`` naming the folders tried."""
    if isinstance(package_dirs, (str, os.PathLike)):
        package_dirs = [package_dirs]
    dirs = [pathlib.Path(d) for d in (package_dirs or [])]
    here = pathlib.Path(urdf_path).resolve().parent if urdf_path else pathlib.Path.cwd()
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://"):].partition("/")
        tried = dirs + [here, *here.parents]
        for d in tried:
            for cand in (d / pkg / rest, d / rest if d.name == pkg else None):
                if cand is not None and cand.is_file():
                    return str(cand)
        raise ValueError(f"mesh {filename!r}: package {pkg!r} not found in package_dirs "
                         f"{[str(d) for d in dirs]} nor in the folders above the URDF "
                         f"({here}); pass package_dirs= with the folder that holds {pkg!r}")
    name = filename[len("file://"):] if filename.startswith("file://") else filename
    cand = pathlib.Path(name) if os.path.isabs(name) else here / name
    if not cand.is_file():
        raise ValueError(f"mesh {filename!r}: file {cand} does not exist")
    return str(cand)


def _shape(el, link, k, urdf_path, package_dirs):
    what = f"<link name={link!r}> <collision> number {k + 1}"
    geo = el.find("geometry")
    if geo is None or len(geo) == 0:
        raise ValueError(f"malformed URDF: {what} has no <geometry>")
    g = geo[0]
    origin = _origin(el, what)
    num = lambda attr: _floats(g.get(attr), 1, f"{what} <{g.tag} {attr}>")[0]  # noqa: E731
    if g.tag == "sphere":
        out = dict(kind="sphere", radius=num("radius"))
    elif g.tag == "box":
        out = dict(kind="box", size=_floats(g.get("size"), 3, f"{what} <box size>"))
    elif g.tag in ("cylinder", "capsule"):
        out = dict(kind=g.tag, radius=num("radius"), length=num("length"))
    elif g.tag == "mesh":
        if not g.get("filename"):
            raise ValueError(f"malformed URDF: {what} <mesh> has no filename")
        scale = _floats(g.get("scale", "1 1 1"), 3, f"{what} <mesh scale>")
        out = dict(kind="mesh", path=resolve_mesh_path(g.get("filename"), urdf_path,
                                                       package_dirs), scale=scale)
    else:
        raise ValueError(f"{what}: geometry <{g.tag}> is not supported (sphere, box, cylinder, "
                         f"capsule, mesh)")
    for key in ("radius", "length"):
        if key in out and out[key] < 0:
            raise ValueError(f"malformed URDF: {what} <{g.tag} {key}> is negative")
    if "size" in out and np.any(out["size"] < 0):
        raise ValueError(f"malformed URDF: {what} <box size> has a negative edge")
    out["origin"] = origin
    return out


def read_urdf_geometry(urdf, package_dirs=None) -> dict:
    """``{"name", "links": {link: [shape, ...]}, "joints": [{name, type, parent, child,
    origin}]}`` of a URDF file (or XML text; mesh paths then resolve from the current folder
    and ``package_dirs``). Links without ``<collision>`` have an empty list."""
    root, where = _xml_root(urdf, "URDF", "robot")
    links = {}
    for el in root.findall("link"):
        nm = el.get("name")
        if not nm:
            raise ValueError("malformed URDF: a <link> has no name")
        links[nm] = [_shape(c, nm, k, where, package_dirs)
                     for k, c in enumerate(el.findall("collision"))]
    joints = []
    for el in root.findall("joint"):
        nm = el.get("name")
        par, chi = el.find("parent"), el.find("child")
        if not nm or par is None or chi is None:
            raise ValueError(f"malformed URDF: <joint name={nm!r}> needs a name, <parent link> "
                             f"and <child link>")
        joints.append(dict(name=nm, type=el.get("type", ""), parent=par.get("link"),
                           child=chi.get("link"), origin=_origin(el, f"<joint name={nm!r}>")))
    return dict(name=root.get("name") or "robot", links=links, joints=joints)


def read_srdf_disabled(srdf) -> set:
    """The ``<disable_collisions link1= link2=>`` pairs of an SRDF, as frozensets of names."""
    root, _ = _xml_root(srdf, "SRDF", "robot")
    out = set()
    for el in root.findall("disable_collisions"):
        a, b = el.get("link1"), el.get("link2")
        if not a or not b:
            raise ValueError("malformed SRDF: <disable_collisions> needs link1= and link2=")
        out.add(frozenset((a, b)))
    return out
