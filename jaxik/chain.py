"""The :class:`Chain` pytree: static kinematic structure plus array parameters.

A chain is a list of *rows* (joints, including fixed ones). Row ``i`` has a parent row
(``-1`` is the chain base) and places its child link frame as::

    X_i = X_parent(i) @ pre_i @ M_i(q) @ post_i

where ``M_i`` is ``Rot_z(q)`` for a revolute row, ``Trans_z(q)`` for a prismatic row and the
identity for a fixed row. Every joint is turned into a z-axis joint at construction time
(an arbitrary URDF axis ``a`` becomes ``pre @ A`` and ``A.T @ post`` with ``A`` aligning z to
``a``), so forward kinematics never branches on array values, only on the static row kinds.

* standard DH (thesis eq. 2.1): ``Rot_z(theta) Trans_z(d) Trans_x(a) Rot_x(alpha)``: ``pre = I``,
  ``post = Rot_z(theta0) Trans_z(d) Trans_x(a) Rot_x(alpha)``;
* modified / Craig DH (eq. 2.2): ``Rot_x(alpha_{i-1}) Trans_x(a_{i-1}) Rot_z(theta) Trans_z(d)``:
  ``pre = Rot_x(alpha) Trans_x(a)``, ``post = Rot_z(theta0) Trans_z(d)``;
* URDF: ``pre = origin @ A``, ``post = A.T``.

A mimic row (``mimic_rows[i] >= 0``) moves by ``mimic_multiplier[i] * q_leader +
mimic_offset[i]`` and is not a variable of the chain; see :mod:`jaxik.assemble`.

Static (hashable) fields decide which computation runs; array fields (transforms, limits,
tool, task points) can change without recompiling anything.
"""

from __future__ import annotations

import dataclasses
import functools
import operator
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import jax
import numpy as np

from .assemble import assemble
from .dh import LENGTH_UNITS, dh_joint_specs, scale_translation, unit_scale
from .floating import add_floating_base
from .joints import FIXED, PRISMATIC, REVOLUTE, JointSpec
from .joints import as_point as _point
from .joints import as_transform as _transform
from .joints import entries as _triples

__all__ = ["Chain", "JointSpec", "REVOLUTE", "PRISMATIC", "FIXED", "dh_joint_specs"]


@dataclass(frozen=True)
class Chain:
    """A kinematic chain or tree. Build it with :meth:`from_dh`, :meth:`from_urdf`,
    :meth:`from_joints` or :func:`jaxik.load_robot`.

    Static fields (part of the jit cache key): ``kinds``, ``parents``,
    ``joint_names`` (one per row, fixed rows included), ``link_names``, ``limited``,
    ``ee_rows``/``ee_names`` (end-effectors: the row each one is rigidly attached to, -1 for
    the base), ``point_rows``/``point_names`` (task points), ``mimic_rows`` (per row, the
    leader row of a mimic joint, -1 for none), ``body_rows``/``body_names`` (link masses) and
    ``floating_base`` (the name of the six virtual base joints of :meth:`with_floating_base`,
    ``""`` for a fixed base); names resolve to indices at trace time. The chain's own ``name``
    is a label outside the cache key (no recompiles).

    Array fields: ``pre``, ``post`` (rows x 4 x 4), ``lower``, ``upper`` (dof,), ``base`` (4x4,
    pose of the chain base in the world frame), ``tools`` (n_ee x 4 x 4, end-effector offsets),
    ``points`` (n_points x 3, coordinates in the frame of their row's link),
    ``mimic_multiplier``/``mimic_offset`` (rows,), ``masses`` (n_bodies,) and ``coms``
    (n_bodies x 3, centres of mass in the frame of their row's link).
    """

    # arrays
    pre: Any
    post: Any
    lower: Any
    upper: Any
    base: Any
    tools: Any
    points: Any
    # static structure
    name: str = field(metadata=dict(static=True))
    kinds: tuple = field(metadata=dict(static=True))
    parents: tuple = field(metadata=dict(static=True))
    joint_names: tuple = field(metadata=dict(static=True))
    link_names: tuple = field(metadata=dict(static=True))
    limited: tuple = field(metadata=dict(static=True))
    ee_rows: tuple = field(metadata=dict(static=True))
    ee_names: tuple = field(metadata=dict(static=True))
    point_rows: tuple = field(metadata=dict(static=True))
    point_names: tuple = field(metadata=dict(static=True))
    # mimic couplings and link inertials (see jaxik.assemble); empty for chains built without
    mimic_rows: tuple = field(default=(), metadata=dict(static=True))
    body_rows: tuple = field(default=(), metadata=dict(static=True))
    body_names: tuple = field(default=(), metadata=dict(static=True))
    floating_base: str = field(default="", metadata=dict(static=True))
    mimic_multiplier: Any = None
    mimic_offset: Any = None
    masses: Any = None
    coms: Any = None

    # ------------------------------------------------------------------ derived structure
    # (cached per chain object: entry points ask on every call, a loop over the rows each time)
    @property
    def n_rows(self) -> int:
        """Number of rows (joints including fixed ones)."""
        return len(self.kinds)

    def is_mimic(self, row: int) -> bool:
        """True when ``row`` follows another row (a mimic joint, not a variable)."""
        return bool(self.mimic_rows) and self.mimic_rows[row] >= 0

    @functools.cached_property
    def has_mimic(self) -> bool:
        return any(r >= 0 for r in self.mimic_rows)

    def _is_var(self, row: int) -> bool:
        return self.kinds[row] != FIXED and not self.is_mimic(row)

    @functools.cached_property
    def dof(self) -> int:
        """Number of independent (revolute or prismatic, not mimic) joints: the length of q."""
        return sum(self._is_var(i) for i in range(self.n_rows))

    @functools.cached_property
    def q_index(self) -> tuple:
        """For each row, the index into ``q`` of the variable that drives it: its own, its
        leader's for a mimic row, ``-1`` for fixed rows."""
        own, j = [], 0
        for i in range(self.n_rows):
            own.append(j if self._is_var(i) else -1)
            j += self._is_var(i)
        return tuple(own[self.mimic_rows[i]] if self.is_mimic(i) else own[i]
                     for i in range(self.n_rows))

    @functools.cached_property
    def active_joint_names(self) -> tuple:
        """Names of the independent joints, in ``q`` order (mimic joints are not listed)."""
        return tuple(n for i, n in enumerate(self.joint_names) if self._is_var(i))

    @functools.cached_property
    def active_kinds(self) -> tuple:
        """Kinds of the independent joints, in ``q`` order."""
        return tuple(k for i, k in enumerate(self.kinds) if self._is_var(i))

    @property
    def n_ee(self) -> int:
        return len(self.ee_rows)

    @functools.cached_property
    def is_serial(self) -> bool:
        """True when every row's parent is the row before it."""
        return all(p == i - 1 for i, p in enumerate(self.parents))

    def ancestors(self, row: int) -> tuple:
        """Rows on the path from the base to ``row`` (inclusive), base side first."""
        path = []
        while row >= 0:
            path.append(row)
            row = self.parents[row]
        return tuple(reversed(path))

    def ee_index(self, ee) -> int:
        """Resolve an end-effector given by index or name to its index."""
        if isinstance(ee, str):
            if ee not in self.ee_names:
                raise ValueError(f"unknown end-effector {ee!r} for chain {self.name!r}; "
                                 f"known: {list(self.ee_names)}")
            return self.ee_names.index(ee)
        if isinstance(ee, bool) or not isinstance(ee, (int, np.integer)):
            raise ValueError(f"end-effector must be an index or a name, got {ee!r}")
        i = int(ee)
        if not 0 <= i < self.n_ee:
            raise ValueError(f"end-effector index {ee!r} out of range for chain {self.name!r} "
                             f"with {self.n_ee} end-effector(s) {list(self.ee_names)}")
        return i

    def row_of_link(self, link) -> int:
        """Resolve a link (name, or row index; ``-1``/``"base"`` is the base) to its row."""
        if isinstance(link, str):
            if link in ("base", "") or (self.n_rows == 0):
                return -1
            if link in self.link_names:
                return self.link_names.index(link)
            if link in self.joint_names:
                return self.joint_names.index(link)
            raise ValueError(f"unknown link {link!r} for chain {self.name!r}; known links: "
                             f"{list(self.link_names)}")
        if isinstance(link, bool) or not isinstance(link, (int, np.integer)):
            raise ValueError(f"link must be a name or a row index, got {link!r}")
        i = int(link)
        if not -1 <= i < self.n_rows:
            raise ValueError(f"link index {link!r} out of range (-1..{self.n_rows - 1})")
        return i

    def __repr__(self) -> str:  # short and useful
        return (f"Chain(name={self.name!r}, dof={self.dof}, rows={self.n_rows}, "
                f"joints={list(self.active_joint_names)}, end_effectors={list(self.ee_names)})")

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_joints(cls, joints: Sequence[JointSpec], *, name: str = "chain", base=None,
                    end_effectors: Sequence[tuple] | None = None,
                    points: Sequence[tuple] | None = None,
                    bodies: Sequence[tuple] | None = None) -> "Chain":
        """Assemble a chain or tree from :class:`JointSpec` rows (see :mod:`jaxik.assemble`).

        ``end_effectors``: list of ``(name, link_or_row, tool_4x4)``; default one end-effector
        ``"ee"`` on the last row with an identity tool. ``points``: list of
        ``(name, link_or_row, xyz)`` task points. ``bodies``: list of ``(name, link_or_row,
        mass, com_xyz)`` point masses for :func:`jaxik.center_of_mass`. A spec with ``mimic``
        set follows its leader row and is not a variable.
        """
        return _frozen(assemble(cls, joints, name=name, base=base, end_effectors=end_effectors,
                                points=points, bodies=bodies))

    @classmethod
    def from_dh(cls, rows, *, convention: str, angle_unit: str, length_unit: str,
                name: str = "dh_chain", base=None, tool=None, points=None) -> "Chain":
        """Build a serial chain from a DH table.

        ``rows``: a sequence of mappings (or a pandas DataFrame) with keys ``theta``,
        ``alpha``, ``a``, ``d`` and optionally ``type`` (``"revolute"`` (default),
        ``"prismatic"``, ``"fixed"``), ``lower``, ``upper``, ``name``, ``limited``
        (``False``: nominal range, not enforced). For a revolute row ``theta`` is a constant
        offset added to ``q``; for a prismatic row ``d`` is the offset; a fixed row uses
        ``theta`` and ``d`` as constants (thesis Table 6.4).

        ``convention``: ``"standard"`` (thesis eq. 2.1, row i holds alpha_i, a_i) or
        ``"modified"`` (Craig, eq. 2.2, row i holds alpha_{i-1}, a_{i-1}).
        ``angle_unit`` (``"deg"``/``"rad"``) applies to theta, alpha and revolute limits;
        ``length_unit`` (``"m"``/``"mm"``) to a, d, prismatic limits and the translations of
        ``base``, ``tool`` and ``points``. Limits missing or ``None`` mean unlimited.
        """
        specs = dh_joint_specs(rows, convention=convention, angle_unit=angle_unit,
                               length_unit=length_unit)
        ls = unit_scale(LENGTH_UNITS, length_unit, "length_unit")

        def scale(T, what):
            return None if T is None else scale_translation(T, ls, what)

        pts = None if points is None else [
            (n, l, _point(n, x) * ls) for n, l, x in _triples(points, "points", "name, link, xyz")]
        ees = [("ee", len(specs) - 1, scale(tool, "tool"))]
        return cls.from_joints(specs, name=name, base=scale(base, "base"), end_effectors=ees,
                               points=pts)

    @classmethod
    def from_urdf(cls, text_or_path, base_link: str | None = None, tip_link=None, *,
                  name: str | None = None, locked: dict | None = None,
                  floating_base: bool = False) -> "Chain":
        """Build the chain (one tip) or tree (a tuple of tips) joining ``base_link`` to the
        tip links of a URDF, one end-effector per tip named by its link, in the given order.

        ``text_or_path``: URDF XML text or a path to a ``.urdf`` file. Default tip: the single
        leaf link below the base (an error lists the leaves when there are several); default
        base: the root link above the (first) tip. Revolute, continuous (unlimited), prismatic
        and fixed joints are supported on the chain; ``<mimic>`` joints follow their leader;
        ``locked={"joint": value}`` makes joints fixed at a value; link ``<inertial>`` masses
        feed :func:`jaxik.center_of_mass`. ``floating_base=True``: a free 6-DoF base before the
        first joint (:meth:`with_floating_base`, its moving link named after ``base_link``).
        See :mod:`jaxik.urdf` and :mod:`jaxik.urdf_tree`.
        """
        from .urdf import chain_from_urdf

        return chain_from_urdf(cls, text_or_path, base_link=base_link, tip_link=tip_link,
                               name=name, locked=locked, floating_base=floating_base)

    # ------------------------------------------------------------------ modifiers
    def with_tool(self, tool, ee=0) -> "Chain":
        """A copy with end-effector ``ee``'s tool transform replaced (4x4, metres)."""
        i = self.ee_index(ee)
        tools = np.array(self.tools, dtype=np.float64, copy=True)
        tools[i] = _transform(tool, "tool")
        return _frozen(dataclasses.replace(self, tools=tools))

    def with_base(self, base) -> "Chain":
        """A copy with the pose of the chain base in the world frame replaced."""
        return _frozen(dataclasses.replace(self, base=_transform(base, "base")))

    def with_floating_base(self, name: str = "floating_base", link: str | None = None) -> "Chain":
        """A copy on a free 6-DoF base: six unlimited virtual joints first in ``q``, prismatic
        along world x, y, z then revolute about z, y, x (``{name}_x``, ``_y``, ``_z``,
        ``_yaw``, ``_pitch``, ``_roll``): the base pose is ``Trans(x, y, z) Rz(yaw) Ry(pitch)
        Rx(roll)`` in the world frame, singular (gimbal lock) at ``pitch = +-pi/2``. The rest
        of ``q`` keeps its order; ``fk`` at ``q`` is that pose times the fixed chain's ``fk`` at
        the rest of ``q`` (the old ``base`` is folded into the first rows, the new one is the
        identity). ``link``: the moving frame's link name (default ``name``). Random starts use
        +-1 m for the translations. A second floating base is a ValueError. See
        :mod:`jaxik.floating`."""
        return _frozen(add_floating_base(self, name, link))

    def with_limits(self, lower, upper) -> "Chain":
        """A copy with new joint limits (radians / metres, shape ``(dof,)``)."""
        try:
            lo = np.asarray(lower, dtype=np.float64)
            hi = np.asarray(upper, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"lower and upper must be arrays of numbers, got {lower!r}, "
                             f"{upper!r}") from None
        for nm, v in (("lower", lo), ("upper", hi)):
            if v.shape != (self.dof,):
                raise ValueError(f"{nm} must have shape ({self.dof},), got {v.shape}")
            if np.any(np.isnan(v)):
                raise ValueError(f"{nm} contains NaN")
        bad = np.nonzero(lo > hi)[0]
        if bad.size:
            raise ValueError("lower > upper for joints "
                             f"{[self.active_joint_names[i] for i in bad]}")
        limited = tuple(bool(m) and np.isfinite(a) and np.isfinite(b)
                        for m, a, b in zip(self.limited, lo, hi))
        return _frozen(dataclasses.replace(self, lower=lo, upper=hi, limited=limited))

    def with_end_effectors(self, end_effectors: Iterable[tuple]) -> "Chain":
        """A copy with end-effectors ``[(name, link, tool_4x4_or_None), ...]``."""
        rows, names, tools = [], [], []
        for nm, link, tool in _triples(end_effectors, "end_effectors", "name, link, tool"):
            rows.append(self.row_of_link(link))
            names.append(str(nm))
            tools.append(np.eye(4) if tool is None else _transform(tool, f"tool {nm!r}"))
        if not rows:
            raise ValueError("end_effectors must not be empty")
        return _frozen(dataclasses.replace(self, ee_rows=tuple(rows), ee_names=tuple(names),
                                           tools=np.stack(tools)))

    def with_points(self, points: Iterable[tuple]) -> "Chain":
        """A copy with task points ``[(name, link, xyz_in_link_frame), ...]`` (metres)."""
        rows, names, pts = [], [], []
        for nm, link, xyz in _triples(points, "points", "name, link, xyz"):
            v = _point(nm, xyz)
            rows.append(self.row_of_link(link))
            names.append(str(nm))
            pts.append(v)
        return _frozen(dataclasses.replace(
            self, point_rows=tuple(rows), point_names=tuple(names),
            points=np.stack(pts) if pts else np.zeros((0, 3))))

    def midrange(self) -> np.ndarray:
        """Mid-range configuration (``(lower + upper) / 2``, 0 for unbounded joints)."""
        lo, hi = np.asarray(self.lower), np.asarray(self.upper)
        mid = 0.5 * (lo + hi)
        return np.where(np.isfinite(mid), mid, 0.0)

    def nominal_limits(self, unbounded_range: float = np.pi) -> tuple[np.ndarray, np.ndarray]:
        """Finite limits for sampling: infinite bounds become +/- ``unbounded_range``."""
        lo = np.where(np.isfinite(self.lower), self.lower, -unbounded_range)
        hi = np.where(np.isfinite(self.upper), self.upper, unbounded_range)
        return np.asarray(lo, float), np.asarray(hi, float)

    def random_q(self, n: int | tuple = (), seed: int = 0) -> np.ndarray:
        """Uniform random configurations inside the (nominal) limits, shape ``(*n, dof)``."""
        rng = np.random.default_rng(seed)
        lo, hi = self.nominal_limits()
        shape = (n,) if isinstance(n, int) else tuple(n)
        return lo + (hi - lo) * rng.random(shape + (self.dof,))


_DATA_FIELDS = ("pre", "post", "lower", "upper", "base", "tools", "points",
                "mimic_multiplier", "mimic_offset", "masses", "coms")
_META_FIELDS = ("kinds", "parents", "joint_names", "link_names", "limited", "ee_rows",
                "ee_names", "point_rows", "point_names", "mimic_rows", "body_rows", "body_names",
                "floating_base")


class Label:
    """Static pytree data outside the jit cache key (equal to every other label)."""

    __slots__ = ("value",)

    def __init__(self, value):
        self.value = value

    def __eq__(self, other):
        return isinstance(other, Label)

    def __hash__(self):
        return 0


_DATA_OF = operator.attrgetter(*_DATA_FIELDS)
_META_OF = operator.attrgetter(*_META_FIELDS)


def _flatten(c: Chain):
    return _DATA_OF(c), (Label(c.name),) + _META_OF(c)


def _unflatten(aux, children):
    kw = dict(zip(_DATA_FIELDS, children))
    kw.update(zip(_META_FIELDS, aux[1:]))
    return Chain(name=aux[0].value, **kw)


jax.tree_util.register_pytree_node(Chain, _flatten, _unflatten)


def _frozen(chain: Chain) -> Chain:
    """Make the numpy array fields read-only (chains are shared, e.g. by load_robot's cache)."""
    for f in _DATA_FIELDS:
        v = getattr(chain, f)
        if isinstance(v, np.ndarray):
            v.flags.writeable = False
    return chain
