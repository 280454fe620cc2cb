"""Command-line options generated from a config dataclass (:mod:`superball.settings`).

A field ``name: T = opt(default, help, ...)`` becomes ``--name`` (``bool``: a switch; ``tuple[T, ...]``: a
repeatable option; ``tuple[T, T]``: an option taking that many values; a positional field: an argument, ``tuple[str, ...]`` one or more); the
help gets the default appended unless it names one itself. A field declared without :func:`opt` (no help) is
not an option: the command uses its default. :func:`config_from` turns the parsed options back into the config, which checks them.
"""

from __future__ import annotations

import argparse
from dataclasses import fields

from superball.settings import help_text, option_name

_TYPES = {"int": int, "float": float, "str": str}


def _base_type(annotation) -> str:
    if not isinstance(annotation, str):  # a class defined without ``from __future__ import annotations``
        annotation = getattr(annotation, "__name__", None) or str(annotation).replace("typing.", "")
    return annotation.replace(" | None", "").replace("None | ", "").strip()


def add_options(p: argparse.ArgumentParser, cls) -> None:
    """Add one option per field of the config class ``cls`` to ``p``."""
    for f in fields(cls):
        m, kind = f.metadata, _base_type(f.type)
        if "help" not in m:
            continue
        if m.get("positional"):
            many: dict = {"nargs": "+"} if kind.startswith("tuple") else {}
            p.add_argument(f.name, help=m["help"], metavar=m.get("metavar") or f.name.upper(), **many)
            continue
        kw: dict = {"dest": f.name, "help": help_text(f)}
        if kind == "bool":  # a switch; a field that defaults to True is switched off by its (negative) flag
            if f.default is True and not m.get("flag"):
                raise TypeError(
                    f"{cls.__name__}.{f.name}: a bool option that defaults to True needs a flag that turns it off"
                )
            kw["action"] = "store_false" if f.default is True else "store_true"
        elif kind.startswith("tuple"):
            items = [t.strip() for t in kind.removeprefix("tuple[").removesuffix("]").split(",")]
            if "..." in items:  # repeatable: tuple[str, ...], tuple[int, ...]
                kw.update(action="append", default=None, type=_TYPES.get(items[0], str))
            else:  # a fixed number of values: tuple[float, float]
                kw.update(nargs=len(items), default=None, type=_TYPES.get(items[0], str))
        else:
            kw.update(type=_TYPES[kind], default=f.default)
        if m.get("choices"):
            kw["choices"] = m["choices"]
        if isinstance(m.get("metavar"), tuple):
            kw["metavar"] = m["metavar"]
        elif kind != "bool" and (m.get("metavar") or m.get("flag")):
            kw["metavar"] = m.get("metavar") or option_name(f).lstrip("-").replace("-", "_").upper()
        p.add_argument(option_name(f), **kw)


def config_from(cls, args: argparse.Namespace):
    """The config ``cls`` of the parsed ``args`` (repeatable options as tuples); its checks run."""
    values = {}
    for f in fields(cls):
        if "help" not in f.metadata:
            continue
        v = getattr(args, f.name)
        if _base_type(f.type).startswith("tuple"):  # not given: the field's default
            v = f.default if v is None else tuple(v)
        values[f.name] = v
    return cls(**values)
