"""The ``superball`` command line (imported by nothing in the package)."""

from superball.cli.main import main

__all__ = ["main"]
