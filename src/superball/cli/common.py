"""Helpers shared by the command modules: lazy command functions and the common options.

Nothing here imports numpy, MuJoCo or any study: building the parser (and so ``--help``) stays fast,
and a command's module is imported only when that command runs.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable

EPILOG = "All quantities are SI (m, kg, s, N; angles in degrees on the command line). Same seed, same result."


def lazy(module: str, name: str) -> Callable:
    """A command function imported from ``module`` only when it is called."""

    def call(args):
        return getattr(importlib.import_module(module), name)(args)

    call.__qualname__ = f"{module}.{name}"
    return call


def out_option(p: argparse.ArgumentParser, default: str) -> None:
    """``--out DIR``: the run folder (every command writes its files into one folder)."""
    p.add_argument("--out", default=default, metavar="DIR", help=f"run folder (default: {default})")


def seed_option(p: argparse.ArgumentParser, default: int = 0, what: str = "random seed") -> None:
    p.add_argument("--seed", type=int, default=default, help=f"{what} (default: {default})")


def quiet_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def parallel_options(p: argparse.ArgumentParser) -> None:
    """``--workers N`` and ``--ray ADDRESS``."""
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    p.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run on a Ray cluster: 'auto' (a running cluster), 'local' or ray://HOST:PORT "
                        "(needs superball[cluster]) (default: local pool)")  # fmt: skip
