"""Reading the collision package's small JSON files (models and worlds)."""

from __future__ import annotations

import json

__all__ = ["read_json"]


def read_json(path, fmt: str, what: str) -> dict:
    """The JSON object of ``path`` whose ``"format"`` is ``fmt``; a ``ValueError`` naming the
    file (``what``: "collision model", "world") when it cannot be read or is another file."""
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read {what} {path!r}: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != fmt:
        raise ValueError(f"{path!r} is not a jaxik {what} (its \"format\" must be {fmt!r})")
    return data
