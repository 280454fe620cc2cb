"""Random generators' states, to continue a run exactly where it stopped (a checkpoint's part)."""

from __future__ import annotations

from typing import Any

import numpy as np

from superball.errors import UserError


def generator_state(rng: np.random.Generator | None) -> dict[str, Any] | None:
    """The state of ``rng`` (its bit generator's, a plain dict), None for None."""
    return None if rng is None else dict(rng.bit_generator.state)


def generator_from_state(state: dict[str, Any] | None, where: str) -> np.random.Generator | None:
    """A generator continuing from a :func:`generator_state` (None for None); a :class:`UserError` naming
    ``where`` when it is not one."""
    if state is None:
        return None
    kind = state.get("bit_generator") if isinstance(state, dict) else None
    bit = getattr(np.random, kind, None) if isinstance(kind, str) else None
    if not (isinstance(bit, type) and issubclass(bit, np.random.BitGenerator)):
        raise UserError(f"{where}: not a random generator's state (bit_generator {kind!r})")
    gen = bit()
    try:
        gen.state = state
    except (TypeError, ValueError, KeyError) as e:
        raise UserError(f"{where}: a damaged random generator's state ({type(e).__name__}: {e})") from None
    return np.random.Generator(gen)
