"""The flags every ``supcov`` command spells the same way, and the old spellings still accepted.

One scheme across commands:

* ``--time-mode lockstep|realtime``: how simulated time advances (``run`` and every role);
* ``--mode peer|client|router``: Zenoh's session mode, where a command opens a session of its own;
* ``--out DIR``: the folder a command writes its results into (``sim``, ``run``, ``report``);
* ``-o FILE`` / ``--output FILE``: the one file a command writes (``record``, ``export``, ``recover``,
  ``acl``, ``bench``).

Old spellings that users and scripts already depend on keep working and print one deprecation line
on stderr naming the new one: ``run --mode lockstep|realtime``; ``--out FILE`` of ``record``, ``acl``
and ``bench``; ``report -o DIR``; the positional OUT of ``export`` and ``recover``.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

TIME_MODES = ("lockstep", "realtime")


def deprecated(old: str, new: str) -> None:
    """The one line an old spelling prints (stderr, so it never mixes with a command's output)."""
    print(f"supcov: {old} is deprecated; use {new}", file=sys.stderr)


class DeprecatedAlias(argparse.Action):
    """An old flag: stores into the new flag's ``dest`` and says which flag to use instead."""

    def __init__(self, option_strings, dest, *, new: str, **kw: Any) -> None:
        self.new = new
        super().__init__(option_strings, dest, **kw)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        deprecated(f"{option_string} {values}", f"{self.new} {values}")
        setattr(namespace, self.dest, values)


def add_time_mode(p: argparse.ArgumentParser, *, legacy_mode: bool = False, help: str | None = None) -> None:
    """``--time-mode``; with ``legacy_mode`` also the old ``--mode lockstep|realtime`` of ``supcov run``."""
    p.add_argument("--time-mode", dest="time_mode", choices=TIME_MODES, default="lockstep",
                   help=help or "lockstep (deterministic barriers) or realtime (wall clock × --speed); "
                   "default lockstep")
    if legacy_mode:
        p.add_argument("--mode", dest="time_mode", choices=TIME_MODES, action=DeprecatedAlias, new="--time-mode",
                       help=argparse.SUPPRESS)


def add_output_file(p: argparse.ArgumentParser, *, help: str, required: bool = False,
                    legacy_out: bool = True) -> None:
    """``-o/--output FILE``; with ``legacy_out`` also the old ``--out FILE``.

    ``required`` only says so in the help: the command checks it (argparse cannot require one of
    two spellings), as :func:`output_from` does.
    """
    p.add_argument("-o", "--output", dest="output", metavar="FILE", default=None,
                   help=help + (" (required)" if required else ""))
    if legacy_out:
        # Exact match beats argparse's abbreviation of --output, so the old spelling lands here.
        p.add_argument("--out", dest="output", action=DeprecatedAlias, new="--output", help=argparse.SUPPRESS)


def add_legacy_positional_output(p: argparse.ArgumentParser) -> None:
    """The old positional OUT of ``export``/``recover`` beside ``-o/--output``."""
    p.add_argument("legacy_out", nargs="?", metavar="OUT", default=None, help=argparse.SUPPRESS)


def output_from(ns: argparse.Namespace, prog: str) -> str:
    """The output file of a command with ``-o`` and a legacy positional OUT; SystemExit(2) naming the problem."""
    legacy = getattr(ns, "legacy_out", None)
    if legacy is not None and ns.output is not None:
        raise SystemExit(f"{prog}: give the output file once: -o {ns.output} or {legacy}, not both")
    if legacy is not None:
        deprecated(f"the output file as a second argument ({legacy})", f"-o {legacy}")
        return legacy
    if ns.output is None:
        raise SystemExit(f"{prog}: -o/--output FILE is required (the MCAP file to write)")
    return ns.output


def non_negative_int(text: str) -> int:
    """argparse type of ``--seed``: an integer ≥ 0 (numpy's generators take no negative seed)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be ≥ 0, got {v}")
    return v
