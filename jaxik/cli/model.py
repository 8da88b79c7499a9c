"""The robot-model options shared by the subcommands: ``--robot NAME`` or ``--urdf FILE``
(with ``--base-link`` / ``--tip-link``). A model that cannot be loaded is a ``ValueError``
naming the flag (the command line turns it into a usage error, :mod:`jaxik.cli.usage`)."""

from __future__ import annotations

import argparse

__all__ = ["add_model_args", "load_model"]


def add_model_args(p: argparse.ArgumentParser) -> None:
    """Add ``--robot`` / ``--urdf`` (one of them required), ``--base-link``, ``--tip-link``."""
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--robot", help="bundled robot name (see 'jaxik robots')")
    g.add_argument("--urdf", metavar="FILE", help="robot model from a URDF file")
    p.add_argument("--base-link", metavar="LINK",
                   help="with --urdf: the chain's base link (default: the root above the tip)")
    p.add_argument("--tip-link", metavar="LINK",
                   help="with --urdf: the chain's tip link (default: the single leaf link)")


def load_model(args):
    """The :class:`jaxik.Chain` the options name; a ``ValueError`` naming the flag otherwise
    (``--robot``, ``--urdf``, ``--base-link``, ``--tip-link``)."""
    from ..chain import Chain
    from ..robots import load_robot

    if args.urdf is None and (args.base_link is not None or args.tip_link is not None):
        raise ValueError("--base-link and --tip-link need --urdf FILE")
    if args.urdf is None:
        try:
            return load_robot(args.robot)
        except ValueError as exc:
            raise ValueError(f"--robot: {exc}") from None
    try:
        return Chain.from_urdf(args.urdf, base_link=args.base_link, tip_link=args.tip_link)
    except ValueError as exc:
        msg = str(exc)
        flag = "--urdf"
        if msg.startswith("unknown tip_link") or msg.startswith("tip_link"):
            flag = "--tip-link"
        elif msg.startswith("unknown base_link") or msg.startswith("base_link"):
            flag = "--base-link"
        raise ValueError(f"{flag}: {msg}") from None
