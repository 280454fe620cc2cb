"""``superball`` command line, generated from the experiment registry and the config dataclasses.

Building the parser imports only :mod:`superball.experiments.registry` and
:mod:`superball.experiments.configs` (no numpy, no MuJoCo), so ``--help`` of any command is fast; the
module that runs a command is imported when it runs. Bad input (:class:`superball.errors.UserError`, a
misspelt command, option or choice, with a "did you mean"), a missing extra, a file system refusal (a full
disk, an ``--out`` that is a file, a permission) become one line on stderr and exit 2; SIGTERM is handled as
Ctrl-C (the run stops cleanly, long studies keep their checkpoint; exit 130); a closed pipe (``| head``)
ends quietly. Any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import difflib
import errno
import importlib
import os
import re
import signal
import sys
import time
import warnings
from contextlib import nullcontext

from superball.cli.options import add_options, config_from
from superball.errors import UserError
from superball.experiments.registry import ENTRIES, GROUPS, SI
from superball.io.runfolder import complete, run_lock


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("superball")
    except PackageNotFoundError:
        return "unknown (not installed)"


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and a "did you mean" for a misspelt command, option or choice."""

    def error(self, message: str):
        hint = ""
        m = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if m:
            options = [c.strip().strip("'") for c in m.group(2).split(",")]
            close = difflib.get_close_matches(m.group(1), options, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
        m = re.search(r"unrecognized arguments: (\S+)", message)
        if m and m.group(1).startswith("-"):
            flag = m.group(1).split("=")[0]
            close = difflib.get_close_matches(flag, sorted(_option_strings(self)), n=1)
            hint = f"; did you mean {close[0]}?" if close else ""
        self.exit(2, f"error: {self.prog}: {message}{hint} (see {self.prog} --help)\n")


def _option_strings(p: argparse.ArgumentParser) -> set[str]:
    """Every option of ``p`` and of its sub-commands (an unknown option is reported by the top parser)."""
    out = set(p._option_string_actions)
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for sp in a.choices.values():
                out |= _option_strings(sp)
    return out


def parser() -> argparse.ArgumentParser:
    """The parser of every command (see :data:`superball.experiments.registry.ENTRIES`)."""
    p = _Parser(prog="superball", description="SUPERball tensegrity toolkit.", epilog=SI)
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
    words = sys.argv[1:] if argv is None else argv
    if not words:  # plain `superball`: what it can do
        parser().print_help()
        return 0
    args = parser().parse_args(words)
    e = args.entry
    try:
        config = config_from(e.config, args)
    except UserError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported, for offscreen video
    warnings.formatwarning = lambda message, *args, **kwargs: f"warning: {message}\n"
    module, name = e.run.split(":")
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        try:
            run = getattr(importlib.import_module(module), name)
        except UserError:  # a missing extra
            raise
        except (ImportError, AttributeError, OSError) as err:
            gl = os.environ.get("MUJOCO_GL")
            raise UserError(f"MuJoCo could not be loaded with MUJOCO_GL={gl} ({type(err).__name__}: {err}); install that "
                            "OpenGL back-end (Debian: libegl1 for egl, libosmesa6 for osmesa) or set MUJOCO_GL=egl") from None  # fmt: skip
        out = getattr(config, "out", None)
        line = " ".join(["superball", *words])
        folder = out if isinstance(out, str) and out != "-" else None
        t0 = time.perf_counter()
        with run_lock(folder, line) if folder else nullcontext():
            code = run(config)
            if folder and code in (0, 1, 4):  # a finished run (4: a fit that did not converge, still written)
                complete(folder, config, line, code, time.perf_counter() - t0)
        sys.stdout.flush()  # a closed pipe is met here, not in the interpreter's exit
        return code
    except UserError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of our output went away (| head): end quietly, as a pipe's writer does
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as err:
        print(f"error: {_os_error(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        print("terminated" if isinstance(err, Terminated) else "interrupted", file=sys.stderr)
        return 130
    except Exception as err:
        if type(err).__name__ == "SimulationUnstable":  # physics.mujoco_sim, not imported for --help
            print(f"error: {err}", file=sys.stderr)
            return 3
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is so that it stops as on Ctrl-C: logs closed, checkpoints kept."""


def _terminate(signum, frame):
    raise Terminated()


def _os_error(err: OSError) -> str:
    """One line for a file system refusal, naming the file and what to do."""
    where = f"{err.filename}: " if err.filename else ""
    if err.errno == errno.ENOSPC:
        return (
            f"{where}no space left on the device; free some or write elsewhere (--out); nothing was left half-written"
        )
    if err.errno == errno.EEXIST or isinstance(err, (FileExistsError, NotADirectoryError)):
        return f"{where}{err.strerror}: a folder is needed there (--out names a folder); choose another --out"
    if err.errno == errno.ELOOP:
        return f"{where}too many levels of symbolic links (a link loop?); choose another path"
    return f"{where}{err.strerror or err}"


if __name__ == "__main__":
    sys.exit(main())
