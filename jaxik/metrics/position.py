"""Position residuals (thesis 5.1): difference of Cartesian coordinates and Euclidean distance."""

from __future__ import annotations

import dataclasses
from typing import Tuple

import jax
import jax.numpy as jnp

from .. import rotations as rot
from .constraints import Constraints
from .base import PositionMetric, register_metric

__all__ = ["CartesianDifference", "EuclideanDistance", "COORD_SELECTIONS"]

#: coordinate selections accepted by ``DiCaCo(...)``
COORD_SELECTIONS = ("xyz", "xy", "xz", "yz", "x", "y", "z")
_IDX = {"x": 0, "y": 1, "z": 2}


@dataclasses.dataclass(frozen=True, repr=False)
class CartesianDifference(PositionMetric):
    """``DiCaCo(coords)``: difference of Cartesian coordinates, 5.1.1,
    ``f_k = (x_a,k - x_d,k)^power_k`` for the selected coordinates ``k`` (the basis error
    whose powers and weighting the thesis combines through eq. 5.4; weight it with
    :class:`jaxik.metrics.Weighted`). ``power`` holds positive integers (default 1); an even
    power loses the sign and flattens the Jacobian at the target (rank drops there).

    Size ``len(coords)``. Zero iff the selected coordinates are equal ("xyz": iff the
    positions are equal)."""

    coords: str = "xyz"
    power: Tuple[int, ...] = ()

    def __post_init__(self):
        if self.coords not in COORD_SELECTIONS:
            raise ValueError(f"coords must be one of {list(COORD_SELECTIONS)}, got "
                             f"{self.coords!r}")
        power = tuple(self.power) if self.power else (1,) * len(self.coords)
        if len(power) != len(self.coords) or not all(
                isinstance(p, int) and not isinstance(p, bool) and p >= 1 for p in power):
            raise ValueError(f"power must be {len(self.coords)} positive integers (one per "
                             f"coordinate of {self.coords!r}), got {self.power!r}")
        object.__setattr__(self, "power", power)

    @property
    def key(self) -> str:
        base = "DiCaCo" if self.coords == "xyz" else f"DiCaCo({self.coords})"
        if any(p != 1 for p in self.power):
            base += "^(" + ",".join(str(p) for p in self.power) + ")"
        return base

    @property
    def size(self) -> int:
        return len(self.coords)

    def _groups(self) -> tuple:
        # one group per coordinate: a weight can drop a single coordinate
        return tuple((i, i + 1, Constraints(c, "")) for i, c in enumerate(self.coords))

    def _points(self, pa, pt):
        d = pa - pt
        cols = []
        for c, p in zip(self.coords, self.power):
            e = d[..., _IDX[c]]
            cols.append(e if p == 1 else e ** p)
        return jnp.stack(cols, -1)


@dataclasses.dataclass(frozen=True, repr=False)
class EuclideanDistance(PositionMetric):
    """``EuDi``: Euclidean distance, thesis eq. 5.5, ``e = (x_a - x_d)^T (x_a - x_d)`` (the
    squared distance, as printed; its gradient vanishes at the target). ``EuDi(norm)``
    (``squared=False``): the distance ``|x_a - x_d|`` itself (gradient guarded to 0 at the
    target, where the norm has a cone-shaped minimum). Size 1."""

    squared: bool = True

    @property
    def key(self) -> str:
        return "EuDi" if self.squared else "EuDi(norm)"

    @property
    def size(self) -> int:
        return 1

    def _points(self, pa, pt):
        d = pa - pt
        d2 = rot.fsum(d * d, -1)
        if self.squared:
            return d2[..., None]
        pos = d2 > 0
        return jnp.where(pos, jnp.sqrt(jnp.where(pos, d2, 1.0)), 0.0)[..., None]


for _cls in (CartesianDifference, EuclideanDistance):
    register_metric(_cls)
