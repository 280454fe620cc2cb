"""Settings as typed dataclasses whose fields carry their command-line option: one definition of each setting.

A library's settings class declares each field with :func:`opt` (its default, and as metadata the help with
its unit, the option's name, choices and bounds); the command line (:mod:`superball.cli.options`) and
``docs/commands.md`` are generated from the same class, and the help shows the default itself. A class that
mixes in :class:`Checked` refuses values that are empty, not finite, out of range or not among the choices
when it is made, with a message naming the option, the value and what is allowed. Importing this module is
cheap (no numpy, no MuJoCo), so the settings modules that use it keep ``--help`` fast.
"""

from __future__ import annotations

import math
from dataclasses import field, fields

from superball.choices import HISTORY_ACTIONS
from superball.errors import UserError

#: Largest magnitude any numeric option may have (a typo guard; each option also has its own range).
LARGEST = 1e12
#: The smallest physics step any command accepts [s]: 100 000 steps per simulated second (the landing
#: cross-check needs 50 us; below 10 us a run of seconds takes hours).
MIN_PHYSICS_DT = 1e-5
#: The largest impact speed a drop accepts [m/s] (the thesis designs for 15 m/s; beyond 100 m/s no
#: tensegrity lander survives and the contact model leaves its validated range).
MAX_IMPACT_SPEED = 100.0


def opt(default, help: str, *, flag: str | None = None, choices: tuple | None = None, metavar: str | tuple[str, ...] | None = None,
        positional: bool = False, minimum: float | None = None, above: float | None = None,
        maximum: float | None = None, below: float | None = None):  # fmt: skip
    """A config field: its default and, as metadata, the command-line help (unit included) and checks.

    Args:
        default: the default (None for a positional argument: the command line requires it).
        help: what the option does, with its unit; the default is appended on the command line.
        flag: the option's name when it is not ``--field-name``.
        choices: allowed values; metavar: the placeholder in ``--help`` (one per value of a fixed-length tuple).
        positional: a positional argument (a file) instead of an option.
        minimum / above: the value must be >= ``minimum`` / > ``above`` (None: no bound).
        maximum / below: the value must be <= ``maximum`` / < ``below`` (None: no bound).
    """
    meta = {"help": help, "flag": flag, "choices": choices, "metavar": metavar, "positional": positional,
            "minimum": minimum, "above": above, "maximum": maximum, "below": below}  # fmt: skip
    return field(default=default, metadata=meta)


def option_name(f) -> str:
    """The command-line name of a config field."""
    return f.metadata.get("flag") or ("--" + f.name.replace("_", "-"))


def check(config) -> None:
    """Refuse a config whose values are empty, not finite, out of range or not among the choices (each value of a
    repeatable option checked alike)."""
    for f in fields(config):
        v, m = getattr(config, f.name), f.metadata
        name = f.name if m.get("positional") else option_name(f)
        for item in v if isinstance(v, tuple) else (v,):
            check_value(name, item, m)


def check_value(name: str, v, m) -> None:
    """Refuse one value ``v`` of option ``name`` that is not finite, empty, out of the range or not among the choices
    of the field metadata ``m``; None and booleans pass."""
    if isinstance(v, float) and not math.isfinite(v):
        raise UserError(f"{name} {v!r}: must be a finite number")
    if v is None or isinstance(v, bool):
        return
    if isinstance(v, str) and not v.strip():
        raise UserError(f"{name} {v!r}: must not be empty")
    if m.get("choices") and v not in m["choices"]:
        raise UserError(f"{name} {v!r}: allowed {', '.join(map(str, m['choices']))}")
    if isinstance(v, (int, float)) and abs(v) > LARGEST:
        raise UserError(f"{name} {v!r}: implausibly large (|value| <= {LARGEST:g})")
    if isinstance(v, (int, float)):
        bounds = [("minimum", ">=", v >= (m.get("minimum") or 0)), ("above", ">", v > (m.get("above") or 0)),
                  ("maximum", "<=", v <= (m.get("maximum") or 0)), ("below", "<", v < (m.get("below") or 0))]  # fmt: skip
        for key, rel, ok in bounds:
            if m.get(key) is not None and not ok:
                raise UserError(f"{name} {v!r}: must be {rel} {m[key]:g} ({allowed_range(m)})")


def allowed_range(m) -> str:
    """The allowed range of a field's metadata as text, e.g. ``allowed: 0 <= value < 1``."""
    lo = (
        f"{m['minimum']:g} <= "
        if m.get("minimum") is not None
        else (f"{m['above']:g} < " if m.get("above") is not None else "")
    )
    hi = (
        f" <= {m['maximum']:g}"
        if m.get("maximum") is not None
        else (f" < {m['below']:g}" if m.get("below") is not None else "")
    )
    return f"allowed: {lo}value{hi}"


class Checked:
    """Mixin: check the values when a config is made (see :func:`check`)."""

    def __post_init__(self):
        check(self)


def shown_default(f) -> str | None:
    """The default of field ``f`` as ``--help`` shows it (None for a positional argument or a switch)."""
    if f.metadata.get("positional") or f.type in ("bool", bool):
        return None
    d = f.default
    if d is None or d == ():
        return "none"
    if isinstance(d, tuple):
        return " ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in d)
    return f"{d:g}" if isinstance(d, float) else str(d)


def help_text(f) -> str:
    """The help of field ``f`` with its default appended, unless the help says what the default means itself."""
    text, shown = f.metadata["help"], shown_default(f)
    return text if shown is None or "default:" in text else f"{text} (default: {shown})"


# ---- the options that many commands share, written once ----------------------------------------------------------
def robot_opt(default: str = "superball-v1", help: str = "built-in robot or YAML file"):
    """The ``--robot`` option: a built-in name or a robot YAML file."""
    return opt(default, help)


def terrain_opt(default: str = "flat", help: str = "terrain spec (see superball sim --help)"):
    """The ``--terrain`` option: a terrain spec (:func:`superball.physics.terrain.terrain_from_spec`)."""
    return opt(default, help)


def out_opt(default: str, help: str = "run folder"):
    """The ``--out`` option: the folder a command writes."""
    return opt(default, help, metavar="DIR")


def seed_opt(default: int = 0, help: str = "random seed"):
    """The ``--seed`` option: a seed >= 0 (the same seed gives the same result)."""
    return opt(default, help, minimum=0)


def history_actions_opt(who: str):
    """The ``--history-actions`` option (:data:`superball.choices.HISTORY_ACTIONS`) of ``who``'s memory."""
    return opt(
        "applied",
        f"with --history and --safety, the past actions {who} reads: applied = the commands the motors received, "
        "after the safety layer's cut or replacement (what the robot's computer sent); policy = the policy's own "
        "outputs; the same without a layer",
        choices=HISTORY_ACTIONS,
    )


def safety_opt(what: str):
    """The ``--safety`` option: a safety database and the layer's mode (:func:`superball.control.safety.parse_safety`)."""
    return opt(
        None,
        f"safety database (superball safety build): {what}; DIR: unsafe commands replaced by the nearest safe "
        "database action (the thesis's layer); ray:DIR: by the command scaled towards nominal until safe; "
        "reach:DIR: cut to one control period of motor travel, then as ray; stop:DIR: cut as reach, then the "
        "motors stop at the last safe point on their way to it",
        metavar="DIR",
    )


def dynamic_filter_opt():
    """The ``--dynamic-filter MARGIN`` option (:class:`superball.control.safety.dynamic.DynamicFilter`)."""
    return opt(
        None,
        "run behind the dynamic safety filter with this tension margin [N] below the motors' safe tension: each "
        "command is simulated from the true state for one control period and one of holding, with candidates "
        "scaled towards the current and the nominal rest lengths, and the closest one predicted under the limit "
        "in every physics substep is sent (about 5-11 ms per control step on one core); after --safety if both are given",
        minimum=0,
        metavar="MARGIN",
    )


def settings_of(config, cls):
    """The ``cls`` part of a command's config that extends it (``RlTrainConfig`` -> ``RLSettings``): the same values,
    without the command's own options (``--out``, ``--quiet``)."""
    return cls(**{f.name: getattr(config, f.name) for f in fields(cls)})
