"""Usage errors of the command line: every refused input names its flag.

A subcommand raises ``ValueError`` for a bad input (its own checks say ``--flag ...``); the
library's checks name their Python argument (``q0 ...``, ``poses ...``), and :func:`flag_message`
puts the flag in its place. :func:`jaxik.cli.main` hands the message to the subcommand's
``parser.error`` (usage line, the message, exit status 2), as argparse does for the flags it
checks itself.

Rows of target and path files are counted from 0, as the ``target`` column of the results and
an array index are (:func:`zero_based`).
"""

from __future__ import annotations

import argparse
import re
import sys

import numpy as np

__all__ = ["Parser", "UsageExit", "flag_message", "zero_based", "number", "positive",
           "non_negative", "int_at_least"]


class UsageExit(SystemExit):
    """The ``SystemExit`` of a refused command line: exit status ``code`` (2 for a usage
    error); ``str()`` is the message printed, so a caller that runs :func:`jaxik.cli.main`
    in-process sees what the user saw."""

    def __init__(self, code, message=None):
        super().__init__(code)
        self.message = (message or "").strip()

    def __str__(self):
        return self.message or str(self.code)


class Parser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose exits raise :class:`UsageExit` (usage and message on
    stderr as usual, exit status 2 for an error); sub-parsers are of the same class."""

    def exit(self, status=0, message=None):
        if message:
            self._print_message(message, sys.stderr)
        raise UsageExit(status, message)

_INDEX = re.compile(r"at index \((\d+),\)")
_INDEX2 = re.compile(r"at index \((\d+), (\d+)\)")
_ROW = re.compile(r"\b(?:row|pose) (\d+)\b(?! \(0-based\))")


def zero_based(message: str) -> str:
    """A message about file rows or array indices, with its row numbers marked as counted
    from 0: ``at index (3,)`` becomes ``in row 3 (0-based)``, ``at index (1, 3)`` (a batch of
    paths) ``in path 1, sample 3 (0-based)``, and an unmarked ``row N`` / ``pose N`` becomes
    ``row N (0-based)`` (the readers of :mod:`jaxik.stream.readers` mark theirs already)."""
    message = _INDEX.sub(r"in row \1 (0-based)", message)
    message = _INDEX2.sub(r"in path \1, sample \2 (0-based)", message)
    return _ROW.sub(lambda m: f"row {m.group(1)} (0-based)", message)


def flag_message(exc, flags: dict, default: str | None = None) -> str:
    """The message of ``exc`` with the flag in place of the library argument it starts with
    (``flags``: ``{"q0": "--q0", ...}``); a message that names no known argument is prefixed
    with ``default`` (when given). Messages that already start with ``--`` are kept."""
    msg = str(exc)
    if msg.startswith("--"):
        return msg
    head = re.match(r"[A-Za-z_][A-Za-z_0-9.]*", msg)
    if head is not None:
        word = head.group(0).rstrip(".")
        if word in flags:
            return flags[word] + msg[len(word):]
        base = word.split(".")[0]
        if base in flags:  # a field of an argument: "config.pos_tol=..."
            return f"{flags[base]}: {msg}"
    return f"{default}: {msg}" if default else msg


def number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not np.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def positive(text: str) -> float:
    """argparse type: a finite number > 0 (``argument --dt: must be > 0, got '0'``)."""
    v = number(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


def non_negative(text: str) -> float:
    """argparse type: a finite number >= 0."""
    v = number(text)
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def int_at_least(lo: int):
    """argparse type: an integer >= ``lo`` (``argument --chunk: must be an integer >= 1,
    got '0'``)."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"must be an integer >= {lo}, got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"must be an integer >= {lo}, got {text!r}")
        return v

    parse.__name__ = f"integer >= {lo}"
    return parse
