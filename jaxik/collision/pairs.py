"""Which link pairs a model checks for self-collision.

All pairs of the model's links, minus

1. *adjacent* links: links of one rigid body (the same chain row, or rows joined by fixed
   joints: they never move against each other) and links of bodies joined by one moving joint
   (parent and child in the kinematic tree, fixed joints in between included);
2. the SRDF's ``<disable_collisions link1= link2=>``;
3. pairs whose spheres never touch in ``samples`` random configurations (uniform inside the
   joint limits, ``chain.random_q(samples, seed)``: reproducible), and pairs whose spheres touch
   in *every* one of them (an overlap built into the geometry, e.g. at a joint, would flag every
   configuration; the SRDF's ``Default`` / ``Always`` pairs are of that kind).

A pair missed by the sample (in collision in fewer than about ``1 / samples`` of the
configuration space) is not checked; raise ``samples`` to lower that fraction.
"""

from __future__ import annotations

import numpy as np

from ..chain import FIXED, Chain

__all__ = ["body_of", "candidate_pairs", "sampled_rates"]


def body_of(chain: Chain, row: int) -> int:
    """The moving row (or -1, the base) that carries ``row`` rigidly."""
    while row >= 0 and chain.kinds[row] == FIXED:
        row = chain.parents[row]
    return row


def _adjacent(chain, b1, b2):
    up = lambda b: body_of(chain, chain.parents[b]) if b >= 0 else None  # noqa: E731
    return b1 == b2 or up(b1) == b2 or up(b2) == b1


def candidate_pairs(chain: Chain, links, rows, disabled) -> tuple[list, list]:
    """``(pairs, report)``: link index pairs not adjacent and not disabled by the SRDF, and a
    row ``{link1, link2, status}`` for every pair (status ``adjacent``, ``srdf`` or
    ``candidate``)."""
    bodies = [body_of(chain, r) for r in rows]
    pairs, report = [], []
    for i in range(len(links)):
        for j in range(i + 1, len(links)):
            if _adjacent(chain, bodies[i], bodies[j]):
                status = "adjacent"
            elif frozenset((links[i], links[j])) in disabled:
                status = "srdf"
            else:
                status = "candidate"
                pairs.append((i, j))
            report.append(dict(link1=links[i], link2=links[j], status=status))
    return pairs, report


def sampled_rates(self_distance, chain: Chain, samples: int, seed: int, chunk: int = 2048):
    """Per pair, the fraction of ``samples`` random configurations in which its sphere
    distance ``self_distance(q) (n, n_pairs)`` is <= 0."""
    q = chain.random_q(samples, seed)
    hits = None
    for s in range(0, samples, chunk):
        h = np.sum(np.asarray(self_distance(q[s:s + chunk])) <= 0, axis=0)
        hits = h if hits is None else hits + h
    return hits / samples
