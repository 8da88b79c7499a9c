"""``from_urdf``: a chain's collision model from its URDF's ``<collision>`` elements (and SRDF).

The links modelled are those that move with the chain: the base link, every row's child link
and links hanging from those through fixed joints (their spheres are expressed in the frame of
the chain link they are fixed to). Links past a moving joint that is not a row of the chain
are left out, as for the centre of mass.
"""

from __future__ import annotations

import numpy as np

from ..chain import Chain
from .signed_distance import distances
from .fit import fit_link, load_shapes
from .model import CollisionModel
from .pairs import candidate_pairs, sampled_rates
from .urdf_geometry import read_srdf_disabled, read_urdf_geometry

__all__ = ["from_urdf"]


def _base_link(chain, joints):
    by_name = {j["name"]: j for j in joints}
    for i, p in enumerate(chain.parents):
        if p < 0 and chain.joint_names[i] in by_name:
            return by_name[chain.joint_names[i]]["parent"]
    return None


def _frames(chain, graph):
    """Per URDF link with geometry: ``(frame, row, T frame<-link)``, or None off the chain."""
    up = {j["child"]: j for j in graph["joints"]}
    base = _base_link(chain, graph["joints"])
    out = {}
    for link, shapes in graph["links"].items():
        if not shapes:
            continue
        T, cur = np.eye(4), link
        while True:
            if cur in chain.link_names:
                out[link] = (cur, chain.link_names.index(cur), T)
                break
            if cur == base:
                out[link] = ("base", -1, T)
                break
            j = up.get(cur)
            if j is None or j["type"] != "fixed":
                break
            T, cur = j["origin"] @ T, j["parent"]
    return out


def _budget(spheres_per_link, link):
    b = spheres_per_link.get(link, spheres_per_link.get("*", 16)) \
        if isinstance(spheres_per_link, dict) else spheres_per_link
    if isinstance(b, bool) or not isinstance(b, (int, np.integer)) or b < 1:
        raise ValueError(f"spheres_per_link must be a positive integer or a dict {{link: "
                         f"int}}, got {b!r} for link {link!r}")
    return int(b)


def from_urdf(path, chain: Chain, srdf=None, package_dirs=None, spheres_per_link=16,
              pair_samples: int = 10_000, seed: int = 0, samples: int = 2000) -> CollisionModel:
    """Fit the collision model of ``chain`` from the URDF at ``path``.

    * ``srdf``: path (or XML text) of an SRDF whose ``<disable_collisions>`` pairs are skipped;
    * ``package_dirs``: folders where ``package://`` mesh paths are looked up (the folders above
      the URDF are tried after them);
    * ``spheres_per_link``: the budget of spheres per link (an int, or ``{link: int}`` with
      ``"*"`` for the rest; default 16);
    * ``pair_samples``, ``seed``: the random configurations that drop the pairs that never (or
      always) touch (:mod:`jaxik.collision.pairs`);
    * ``samples``: the surface points per link the fit and its containment check use.

    Meshes need ``trimesh`` (``pip install 'jaxik[collision]'``). The result's ``fit_report``
    and ``pair_report`` give the fit's figures and each pair's fate.
    """
    if not isinstance(chain, Chain):
        raise ValueError(f"chain must be a jaxik.Chain, got {type(chain).__name__}")
    for nm, v, lo in (("pair_samples", pair_samples, 0), ("seed", seed, 0), ("samples", samples, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"{nm} must be an integer >= {lo}, got {v!r}")
    graph = read_urdf_geometry(path, package_dirs)
    disabled = read_srdf_disabled(srdf) if srdf is not None else set()
    frames = _frames(chain, graph)
    if not frames:
        raise ValueError(f"no link of chain {chain.name!r} has <collision> geometry in {path!r}")
    rng = np.random.default_rng(seed)
    links, report = {}, []
    for link, (frame, _, T) in frames.items():
        shapes = load_shapes(graph["links"][link], T)
        C, r, rep = fit_link(shapes, _budget(spheres_per_link, link), link, samples, rng)
        links[link] = (frame, np.c_[C, r])
        report.append(dict(rep, frame=frame))
    names = list(links)
    rows = [frames[n][1] for n in names]
    cand, pair_report = candidate_pairs(chain, names, rows, disabled)
    model = CollisionModel.from_links(links, [(names[i], names[j]) for i, j in cand],
                                      robot=graph["name"])
    keep = list(model.pair_names)
    if pair_samples and cand:
        rate = sampled_rates(lambda q: distances(chain, model, q).self, chain, pair_samples, seed)
        by = dict(zip(model.pair_names, rate))
        keep = [p for p in model.pair_names if 0 < by[p] < 1]
        for row in pair_report:
            p = (row["link1"], row["link2"])
            if p in by:
                row["collision_rate"] = float(by[p])
                row["status"] = "checked" if p in keep else "never" if by[p] == 0 else "always"
    else:
        for row in pair_report:
            row["status"] = "checked" if row["status"] == "candidate" else row["status"]
    return CollisionModel.from_links(links, keep, robot=graph["name"],
                                     report=dict(links=report, pairs=pair_report))
