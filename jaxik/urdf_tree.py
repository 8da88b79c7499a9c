"""Walking a URDF's link graph: the serial path from a base link to a tip, the tree joining the
base to several tips, and the links rigidly attached to that tree (for the centre of mass).

The graph is the dict of :func:`jaxik.urdf.parse_urdf`'s first stage: ``{"name", "links",
"joints"}``, each joint a dict with ``name, type, parent, child`` (link names). Nothing here
reads XML; :mod:`jaxik.urdf` reads the elements of the joints and links chosen here.
"""

from __future__ import annotations

__all__ = ["serial_path", "tree_rows", "attached_links", "tip_tuple"]


def tip_tuple(tip_link) -> tuple | None:
    """``tip_link`` as a tuple of link names (None: the default single tip). A string is one
    tip; a list or tuple of strings is a tree, in that order."""
    if tip_link is None or isinstance(tip_link, str):
        return None if tip_link is None else (tip_link,)
    if isinstance(tip_link, (list, tuple)) and tip_link:
        tips = tuple(tip_link)
        for t in tips:
            if not isinstance(t, str):
                raise ValueError(f"unknown tip_link {t!r}: tip_link must be a link name or a "
                                 f"tuple of link names, got {tip_link!r}")
        dup = sorted({t for t in tips if tips.count(t) > 1})
        if dup:
            raise ValueError(f"tip_link names the links {dup} more than once")
        return tips
    raise ValueError(f"unknown tip_link {tip_link!r}: tip_link must be a link name or a "
                     f"non-empty tuple of link names")


def _adjacency(graph):
    parents: dict[str, list] = {}
    children: dict[str, list] = {}
    for j in graph["joints"]:
        parents.setdefault(j["child"], []).append(j)
        children.setdefault(j["parent"], []).append(j)
    return parents, children


def serial_path(graph: dict, base_link, tip_link) -> tuple[str, str, list]:
    """``(base_link, tip_link, joints base side first)`` of the serial path; defaults as in
    :meth:`jaxik.Chain.from_urdf` (the single leaf below the base, the root above the tip)."""
    links = graph["links"]
    parents, children = _adjacency(graph)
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


def tree_rows(graph: dict, base_link, tips) -> tuple[str, tuple, list, list, list]:
    """The tree joining ``base_link`` to every tip: ``(base_link, tips, joints, parents,
    tip_rows)``. Joints shared by several paths appear once, in the order of first appearance
    along the tips' paths (so a parent row always comes before its children, and one tip gives
    exactly the serial path); ``parents[i]`` is the row of joint i's parent link (-1: base);
    ``tip_rows[k]`` is the row whose child link is tip k."""
    tips = (None,) if tips is None else tuple(tips)
    rows, index, tip_rows, names = [], {}, [], []
    for tip in tips:
        base_link, tip, path = serial_path(graph, base_link, tip)
        for j in path:
            if j["name"] not in index:
                index[j["name"]] = len(rows)
                rows.append(j)
        tip_rows.append(index[path[-1]["name"]])
        names.append(tip)
    by_child = {j["child"]: i for i, j in enumerate(rows)}
    parents = [-1 if j["parent"] == base_link else by_child[j["parent"]] for j in rows]
    return base_link, tuple(names), rows, parents, tip_rows


def attached_links(graph: dict, base_link: str, rows: list) -> list[tuple]:
    """Links that move with the tree: ``(link, row, fixed_joint_path)`` for the base link
    (row -1), every row's child link, and every link hanging from one of those through
    ``fixed`` joints off the tree (``fixed_joint_path``: those joints, from the row's link
    down). Links past a moving joint that is not a row are not included."""
    _, children = _adjacency(graph)
    on_tree = {j["name"] for j in rows}
    out = [(base_link, -1, [])] + [(j["child"], i, []) for i, j in enumerate(rows)]
    seen = {ln for ln, _, _ in out}
    k = 0
    while k < len(out):
        link, row, chain = out[k]
        for j in children.get(link, []):
            if j["name"] in on_tree or j["type"] != "fixed" or j["child"] in seen:
                continue
            seen.add(j["child"])
            out.append((j["child"], row, chain + [j]))
        k += 1
    return out
