"""The command reference (``docs/commands.md``), generated from the parser so it cannot drift.

``python -m superball.cli.reference > docs/commands.md`` (``make docs``); a test checks the file is current.
"""

from __future__ import annotations

import argparse
import sys

from superball.cli.main import parser
from superball.experiments.registry import ENTRIES, GROUPS


def _subparser(p: argparse.ArgumentParser, words: tuple[str, ...]) -> argparse.ArgumentParser:
    for w in words:
        action = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        p = action.choices[w]
    return p


def _row(a: argparse.Action) -> str:
    name = ", ".join(a.option_strings) or a.dest.upper()
    if a.option_strings and a.nargs != 0:
        name += f" {a.metavar or a.dest.upper()}"
    text = (a.help or "").replace("|", "\\|").replace("\n", " ")
    if a.choices and a.option_strings:
        text += f" Choices: {', '.join(map(str, a.choices))}."
    return f"| `{name}` | {text} |"


def reference() -> str:
    """The whole reference as Markdown."""
    p = parser()
    out = ["# Command reference", "",
           "Generated from the command-line parser by `make docs` (`python -m superball.cli.reference`); do not edit.",
           "Every option's unit and default is in its help. `superball --version` prints the version.", ""]  # fmt: skip
    groups_done = set()
    for e in ENTRIES:
        if len(e.command) == 2 and e.command[0] not in groups_done:
            groups_done.add(e.command[0])
            out += [f"## superball {e.command[0]}", "", GROUPS[e.command[0]][0], ""]
        level = "###" if len(e.command) == 2 else "##"
        sp = _subparser(p, e.command)
        out += [f"{level} superball {' '.join(e.command)}", "", e.help + (f" (thesis: {e.thesis})" if e.thesis else "")]
        out += ["", "| option | meaning |", "|---|---|"]
        out += [_row(a) for a in sp._actions if not isinstance(a, argparse._HelpAction)]
        out += ["", e.epilog, ""]
    return "\n".join(out).rstrip() + "\n"


if __name__ == "__main__":
    sys.stdout.write(reference())
