"""Parsing of the ``NAME[:key=value,...]`` specs (terrains, controllers) and of comma-separated lists.

One parser with typed fields: each spec kind declares its options and their types, and every bad
value is refused with a message naming the spec, the option, the value and what is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

from superball.choices import RANDOMIZABLE
from superball.errors import UserError


def float_list(text: str, option: str, example: str) -> list[float]:
    """Comma-separated finite numbers of a command-line option, or a clear error naming it."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise UserError(f"{option} {text!r}: give comma-separated numbers, e.g. {example}") from None
    if not all(math.isfinite(v) for v in values):
        raise UserError(f"{option} {text!r}: every value must be a finite number, e.g. {example}")
    return values


def split_spec(spec: str) -> tuple[str, str]:
    """``"NAME:args"`` -> (NAME, args); the args may be empty."""
    name, _, args = str(spec).partition(":")
    return name.strip(), args


def one_of(*allowed: str) -> Callable[[str], str]:
    """A converter that accepts only the ``allowed`` words (for :func:`parse_options`)."""

    def word(value: str) -> str:
        if value not in allowed:
            raise ValueError(value)
        return value

    word.__name__ = " or ".join(allowed)
    return word


def number(kind: type = float, *, minimum: float | None = None, above: float | None = None,
           maximum: float | None = None) -> Callable[[str], float]:  # fmt: skip
    """A converter (for :func:`parse_options`) to a finite ``kind`` (float or int) within the given bounds."""

    def convert(value: str):
        v = kind(value)
        if not math.isfinite(v) or (minimum is not None and v < minimum) or (above is not None and v <= above) \
                or (maximum is not None and v > maximum):  # fmt: skip
            raise ValueError(value)
        return v

    bounds = [f">= {minimum:g}" if minimum is not None else "", f"> {above:g}" if above is not None else "",
              f"<= {maximum:g}" if maximum is not None else ""]  # fmt: skip
    what = "an integer" if kind is int else "a number"
    convert.__name__ = " ".join([what, " and ".join(b for b in bounds if b)]).strip()
    return convert


_KINDS: dict[object, str] = {float: "a number", int: "an integer", str: "text"}


def parse_options(kind: str, spec: str, args: str, types: Mapping[str, Callable[[str], object]],
                  error: type[UserError] = UserError) -> dict:  # fmt: skip
    """The ``key=value,...`` options of a spec, each converted by its type in ``types``.

    Args:
        kind: what the spec describes, for messages ("controller", "terrain").
        spec: the whole spec, for messages.
        args: the part after ``NAME:``.
        types: allowed option names and their converters (``int``, ``float``, ``str``, :func:`one_of`, ...).
        error: the :class:`UserError` subclass to raise.

    Raises:
        UserError: an item without ``=``, an unknown option, or a value its type refuses.
    """
    name = split_spec(spec)[0]
    out: dict = {}
    for item in filter(None, (s.strip() for s in args.split(","))):
        key, eq, val = item.partition("=")
        key = key.strip()
        if not eq:
            raise error(f"{kind} {spec!r}: expected key=value, got {item!r}")
        if key not in types:
            allowed = ", ".join(sorted(types)) or "none"
            raise error(f"{kind} {spec!r}: unknown option {key!r}; parameters of {name}: {allowed}")
        if key in out:
            raise error(f"{kind} {spec!r}: {key} is given twice; give each option once")
        conv = types[key]
        try:
            value = conv(val.strip())
        except (TypeError, ValueError):
            what = _KINDS.get(conv, getattr(conv, "__name__", "an allowed value"))
            raise error(f"{kind} {spec!r}: {key} must be {what}, got {val!r}") from None
        if isinstance(value, float) and not math.isfinite(value):
            raise error(f"{kind} {spec!r}: {key} = {val!r} must be a finite number")
        out[key] = value
    return out


def check_randomize(randomize: dict | None) -> dict:
    """A domain-randomisation mapping parameter -> (low, high) checked: names among :data:`RANDOMIZABLE`,
    finite 0 < low <= high (``terrain_seed``: 0 <= low)."""
    out = {}
    for name, span in (randomize or {}).items():
        if name not in RANDOMIZABLE:
            raise UserError(f"randomize: unknown parameter {name!r}: allowed {', '.join(RANDOMIZABLE)}")
        try:
            lo, hi = (float(v) for v in span)
        except (TypeError, ValueError):
            raise UserError(f"randomize[{name!r}] = {span!r}: give a (low, high) pair") from None
        ok = math.isfinite(lo) and math.isfinite(hi) and lo <= hi and (lo > 0 or name == "terrain_seed") and lo >= 0
        if not ok:
            raise UserError(f"randomize[{name!r}] = {span!r}: need finite 0 < low <= high (terrain_seed: 0 <= low)")
        out[name] = (lo, hi)
    return out


def parse_randomize(spec: str | None, option: str = "--randomize") -> dict | None:
    """``NAME=LOW:HIGH[,NAME=LOW:HIGH...]`` (e.g. ``gravity_scale=0.1:1,mass_scale=0.9:1.1``) -> the
    ``randomize`` mapping of :class:`superball.envs.SuperballRollVecEnv`, checked; None or ``""``: None."""
    if not spec:
        return None
    out = {}
    for part in spec.split(","):
        name, eq, span = part.strip().partition("=")
        lo, colon, hi = span.partition(":")
        if not (eq and colon and name):
            raise UserError(f"{option} {spec!r}: {part!r} is not NAME=LOW:HIGH; NAME one of {', '.join(RANDOMIZABLE)}")
        if name in out:
            raise UserError(f"{option} {spec!r}: {name} is given twice")
        try:
            out[name] = (float(lo), float(hi))
        except ValueError:
            raise UserError(f"{option} {spec!r}: {part!r}: LOW and HIGH must be numbers") from None
    try:
        return check_randomize(out)
    except UserError as e:
        raise UserError(f"{option} {spec!r}: {e}") from None
