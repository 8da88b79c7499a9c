"""Holding links of a model rigidly: :func:`held_at`, a model of one chain re-expressed for a
smaller chain (the Panda's fingers, say, fitted on the chain that moves them, then held at one
opening in the frame of the hand of a 7-joint arm chain)."""

from __future__ import annotations

import numpy as np

from ..chain import Chain
from ..kinematics import link_frames_lane
from .model import CollisionModel

__all__ = ["held_at"]


def held_at(model: CollisionModel, chain: Chain, q, target: Chain) -> CollisionModel:
    """``model`` (built for ``chain``) for the chain ``target``: each link whose frame is not
    a link of ``target`` is moved, with its spheres, into the frame of its nearest ancestor in
    ``chain`` that is (or the base), at the pose configuration ``q (chain.dof,)`` gives it; the
    other links and all pairs stay. ``ValueError`` when ``q`` has the wrong shape."""
    q = np.asarray(q, np.float64)
    if q.shape != (chain.dof,):
        raise ValueError(f"q must have shape ({chain.dof},) for chain {chain.name!r}, got "
                         f"{q.shape}")
    frames = link_frames_lane(chain, q)
    F = {chain.link_names[i]: (np.asarray(R), np.asarray(p)) for i, (R, p) in
         enumerate(frames)}
    links = {}
    C, Rad = np.asarray(model.centres, np.float64), np.asarray(model.radii, np.float64)
    for i, (name, frame) in enumerate(zip(model.link_names, model.frames)):
        sph = np.c_[C[[s for s, l in enumerate(model.sphere_link) if l == i]],
                    Rad[[s for s, l in enumerate(model.sphere_link) if l == i]]]
        if frame == "base" or frame in target.link_names:
            links[name] = (frame, sph)
            continue
        row = chain.row_of_link(frame)
        new = "base"
        for a in reversed(chain.ancestors(row)[:-1]):            # nearest first
            if chain.link_names[a] in target.link_names:
                new = chain.link_names[a]
                break
        R, p = F[frame]
        X = sph[:, :3] @ R.T + p                                   # world
        if new == "base":
            B = np.asarray(chain.base, np.float64)
            Rn, pn = B[:3, :3], B[:3, 3]
        else:
            Rn, pn = F[new]
        links[name] = (new, np.c_[(X - pn) @ Rn, sph[:, 3]])
    return CollisionModel.from_links(links, model.pair_names, robot=model.robot,
                                     report=model.report)
