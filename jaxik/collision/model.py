"""The robot's collision model: spheres fixed in link frames and the link pairs checked for
self-collision, a pytree saved to and loaded from a small JSON file.

Static structure (part of the jit cache key): ``link_names``, ``frames`` (per link, the chain
link whose frame holds its spheres: the link itself, the chain link it is fixed to, or
``"base"`` for the chain's base frame), ``sphere_link`` (per sphere, its link's index) and
``pairs`` (link index pairs ``(i, j)``, ``i < j``, checked against each other). Arrays:
``centres`` (S, 3) in the frame's coordinates and ``radii`` (S,): editing them never
recompiles. The fit's figures (:attr:`CollisionModel.fit_report`) ride along outside the key.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

import jax
import numpy as np

from ..chain import Label
from .files import read_json

__all__ = ["CollisionModel", "load", "FORMAT"]

FORMAT = "jaxik-collision-model"


@dataclass(frozen=True)
class CollisionModel:
    """Spheres per link and self-collision pairs; build it with
    :func:`jaxik.collision.from_urdf`, :meth:`from_links` or :func:`jaxik.collision.load`."""

    centres: Any
    radii: Any
    link_names: tuple = field(metadata=dict(static=True))
    frames: tuple = field(metadata=dict(static=True))
    sphere_link: tuple = field(metadata=dict(static=True))
    pairs: tuple = field(metadata=dict(static=True))
    robot: str = ""
    report: Any = None

    @property
    def n_spheres(self) -> int:
        return len(self.sphere_link)

    @property
    def n_links(self) -> int:
        return len(self.link_names)

    @property
    def pair_names(self) -> list:
        """The self-collision pairs as ``(link, link)`` names, in the order of
        :func:`jaxik.collision.distances`' ``self`` values."""
        return [(self.link_names[i], self.link_names[j]) for i, j in self.pairs]

    def spheres(self, link) -> np.ndarray:
        """``(k, 4)`` rows ``x, y, z, radius`` of one link's spheres, in its frame."""
        if link not in self.link_names:
            raise ValueError(f"unknown link {link!r}; the model's links: {list(self.link_names)}")
        i = self.link_names.index(link)
        sel = [s for s, l in enumerate(self.sphere_link) if l == i]
        return np.c_[np.asarray(self.centres)[sel], np.asarray(self.radii)[sel]]

    @property
    def fit_report(self):
        """The fit's figures per link as a pandas DataFrame (``spheres``, ``max_overshoot``
        and ``mean_overshoot`` in metres, ``containment_margin``: the worst check point's
        distance outside the spheres, <= 0 when all are inside); empty for a model whose
        spheres were not fitted."""
        import pandas as pd
        return pd.DataFrame(list((self.report or {}).get("links", [])))

    @property
    def pair_report(self):
        """Every link pair of the fit as a pandas DataFrame: ``status`` ``checked`` (in
        :attr:`pairs`), ``adjacent``, ``srdf``, ``never`` or ``always`` (touching in none or all
        of the sampled configurations), and ``collision_rate`` (that fraction) where sampled;
        empty for a loaded model."""
        import pandas as pd
        return pd.DataFrame(list((self.report or {}).get("pairs", [])))

    def __repr__(self) -> str:
        return (f"CollisionModel(robot={self.robot!r}, links={self.n_links}, "
                f"spheres={self.n_spheres}, pairs={len(self.pairs)})")

    @classmethod
    def from_links(cls, links: dict, pairs=(), robot: str = "", report=None) -> "CollisionModel":
        """A model from ``{link: (frame, spheres (k, 4) rows x, y, z, radius)}`` and link-name
        pairs. ``ValueError`` naming the link for bad spheres or unknown pair links."""
        if not isinstance(links, dict) or not links:
            raise ValueError(f"links must be a non-empty dict {{link: (frame, spheres)}}, got "
                             f"{links!r}")
        names, frames, C, R, owner = [], [], [], [], []
        for i, (name, val) in enumerate(links.items()):
            if not isinstance(name, str) or not isinstance(val, (tuple, list)) or len(val) != 2:
                raise ValueError(f"links[{name!r}] must be (frame name, spheres (k, 4))")
            frame, sph = val
            if not isinstance(frame, str) or not frame:
                raise ValueError(f"links[{name!r}]: the frame must be a link name or 'base', "
                                 f"got {frame!r}")
            sph = np.asarray(sph, np.float64).reshape(-1, 4) if np.size(sph) else np.zeros((0, 4))
            if not np.all(np.isfinite(sph)):
                raise ValueError(f"links[{name!r}]: spheres must be finite numbers")
            if np.any(sph[:, 3] < 0):
                raise ValueError(f"links[{name!r}]: sphere radii must be >= 0")
            names.append(name)
            frames.append(frame)
            C.append(sph[:, :3])
            R.append(sph[:, 3])
            owner += [i] * len(sph)
        index = {n: i for i, n in enumerate(names)}
        out = set()
        for p in pairs:
            if not isinstance(p, (tuple, list)) or len(p) != 2 or any(x not in index for x in p):
                raise ValueError(f"pairs: {p!r} must be two link names of the model "
                                 f"{names}")
            a, b = sorted((index[p[0]], index[p[1]]))
            if a == b:
                raise ValueError(f"pairs: {p!r} pairs a link with itself")
            out.add((a, b))
        return cls(centres=np.vstack(C), radii=np.concatenate(R), link_names=tuple(names),
                   frames=tuple(frames), sphere_link=tuple(owner), pairs=tuple(sorted(out)),
                   robot=robot, report=report)

    def save(self, path) -> None:
        """Write the model as JSON: one line per sphere (``[x, y, z, radius]`` in metres, in
        the link's frame) so it can be edited by hand; :func:`load` reads it back."""
        C, R = np.asarray(self.centres, np.float64), np.asarray(self.radii, np.float64)
        fit = {d["link"]: d for d in (self.report or {}).get("links", [])}
        lines = ["{", f'  "format": {json.dumps(FORMAT)},', '  "version": 1,',
                 f'  "robot": {json.dumps(self.robot)},', '  "links": [']
        for i, name in enumerate(self.link_names):
            sel = [s for s, l in enumerate(self.sphere_link) if l == i]
            rows = ",\n".join("        " + json.dumps([float(x) for x in (*C[s], R[s])])
                              for s in sel)
            extra = f',\n      "fit": {json.dumps(fit[name])}' if name in fit else ""
            lines.append(f'    {{"name": {json.dumps(name)}, "frame": '
                         f'{json.dumps(self.frames[i])}{extra},\n      "spheres": [\n{rows}\n'
                         f'      ]}}' + ("," if i < self.n_links - 1 else ""))
        pairs = ",\n".join("    " + json.dumps(list(p)) for p in self.pair_names)
        lines += ["  ],", '  "pairs": [', pairs, "  ]", "}"]
        with open(path, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines) + "\n")


def load(path) -> CollisionModel:
    """Read a model written by :meth:`CollisionModel.save` (possibly edited by hand)."""
    data = read_json(path, FORMAT, "collision model")
    if not isinstance(data.get("links"), list):
        raise ValueError(f"{path!r}: \"links\" must be a list of {{name, frame, spheres}}")
    links, report = {}, []
    for k, el in enumerate(data["links"]):
        if not isinstance(el, dict) or not {"name", "frame", "spheres"} <= set(el):
            raise ValueError(f"{path!r}: links[{k}] needs \"name\", \"frame\" and \"spheres\"")
        sph = el["spheres"]
        if not isinstance(sph, list) or any(not isinstance(s, list) or len(s) != 4 for s in sph):
            raise ValueError(f"{path!r}: link {el['name']!r}: \"spheres\" must be a list of "
                             f"[x, y, z, radius]")
        if any(not isinstance(x, (int, float)) or isinstance(x, bool) or not math.isfinite(x)
               for s in sph for x in s):
            raise ValueError(f"{path!r}: link {el['name']!r}: sphere values must be numbers")
        if el["name"] in links:
            raise ValueError(f"{path!r}: link {el['name']!r} appears twice")
        links[el["name"]] = (el["frame"], sph)
        if isinstance(el.get("fit"), dict):
            report.append(el["fit"])
    return CollisionModel.from_links(links, data.get("pairs", []), robot=data.get("robot", ""),
                                     report=dict(links=report))


_DATA = ("centres", "radii")
_META = ("link_names", "frames", "sphere_link", "pairs")


def _flatten(m: CollisionModel):
    return (m.centres, m.radii), (Label((m.robot, m.report)),) + tuple(getattr(m, f) for f in _META)


def _unflatten(aux, children):
    robot, report = aux[0].value
    return CollisionModel(*children, *aux[1:], robot=robot, report=report)


jax.tree_util.register_pytree_node(CollisionModel, _flatten, _unflatten)
