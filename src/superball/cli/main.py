"""``superball`` command line, generated from the experiment registry and the config dataclasses.

Building the parser imports only :mod:`superball.experiments.registry` and
:mod:`superball.experiments.configs` (no numpy, no MuJoCo), so ``--help`` of any command is fast; the
module that runs a command is imported when it runs. Only bad input (:class:`superball.errors.UserError`,
a missing file) becomes a one-line message (exit 2); any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import warnings

from superball.cli.options import add_options, config_from
from superball.errors import UserError
from superball.experiments.registry import ENTRIES, GROUPS, SI


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("superball")
    except PackageNotFoundError:
        return "unknown (not installed)"


def parser() -> argparse.ArgumentParser:
    """The parser of every command (see :data:`superball.experiments.registry.ENTRIES`)."""
    p = argparse.ArgumentParser(prog="superball", description="SUPERball tensegrity toolkit.", epilog=SI)
    p.add_argument("--version", action="version", version=f"superball {_version()}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    groups: dict = {}  # group name -> its sub-parsers
    for e in ENTRIES:
        target = sub
        if len(e.command) == 2:
            g = e.command[0]
            if g not in groups:
                gp = sub.add_parser(g, help=GROUPS[g][0], description=GROUPS[g][0], epilog=GROUPS[g][1])
                groups[g] = gp.add_subparsers(dest=f"{g}_command", required=True, metavar="COMMAND")
            target = groups[g]
        desc = e.help + (f" [thesis: {e.thesis}]" if e.thesis else "")
        sp = target.add_parser(e.command[-1], help=e.help, description=desc, epilog=e.epilog)
        add_options(sp, e.config)
        sp.set_defaults(entry=e)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run ``superball ARGV``; returns the exit code (0 ok, 2 bad input, 3 unstable simulation, 4 a fit that did
    not reach its noise or determine its unknowns, 130 Ctrl-C)."""
    args = parser().parse_args(argv)
    e = args.entry
    try:
        config = config_from(e.config, args)
    except UserError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported, for offscreen video
    warnings.formatwarning = lambda message, *args, **kwargs: f"warning: {message}\n"
    module, name = e.run.split(":")
    run = getattr(importlib.import_module(module), name)
    from superball.physics.mujoco_sim import SimulationUnstable

    try:
        return run(config)
    except (UserError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except SimulationUnstable as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
