"""The safety layer's modes and its spec ``[MODE:]DIR`` (a database folder and how unsafe commands are replaced)."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path

from superball.control.packaged import resolve
from superball.errors import UserError


class SafetyMode(StrEnum):
    """How the layer replaces an unsafe command (:class:`superball.control.safety.layer.SafeController`)."""

    NEAREST = "nearest"  # the nearest (L1) safe database action: the thesis's layer
    RAY = "ray"  # the command scaled towards the nominal lengths until safe
    REACH = "reach"  # cut to one control period of motor travel, then as RAY
    STOP = "stop"  # cut as REACH, then the farthest safe point on the way from the motors' positions


SAFETY_MODES = tuple(m.value for m in SafetyMode)


def parse_safety(spec) -> tuple[Path, SafetyMode]:
    """A safety-layer spec: ``DIR`` (a database folder; unsafe commands replaced by the nearest
    safe database action, the thesis's layer), ``ray:DIR`` (replaced by the command scaled
    towards nominal until it is safe, the database only as a fallback), ``reach:DIR`` (each command
    first cut to what the motors reach in one control period, then checked as ``ray``) or ``stop:DIR``
    (cut as ``reach``; an unsafe one is replaced by the farthest safe point on the way to it from the
    motors' positions). ``DIR`` may be a shipped database, ``packaged:NAME`` (e.g. ``ray:packaged:safety-free-v1``).
    Returns (folder, mode)."""
    text = str(spec)
    mode, sep, rest = text.partition(":")
    if sep and mode in SAFETY_MODES:
        text = rest
    if not text.strip():
        raise UserError(f"safety spec {str(spec)!r}: names no database folder (DIR, ray:DIR, reach:DIR or stop:DIR)")
    return resolve(text), SafetyMode(mode) if sep and mode in SAFETY_MODES else SafetyMode.NEAREST
