"""Learning and studies of ch. 6: the episode executor, open-loop policy classes, crater escape
(two-stage Monte Carlo and CMA-ES) and cooperative co-evolution.

The names below load on first use, so that importing a light submodule (:mod:`superball.learning.settings`,
read by the command line) does not import MuJoCo.
"""

from importlib import import_module

_HOMES = {
    "SineClusters": "superball.control.gaits", "StepSignals": "superball.control.gaits",
    "load_policy": "superball.control.gaits", "save_policy": "superball.control.gaits",
    "EpisodeJob": "superball.learning.executor", "Outcome": "superball.learning.executor",
    "evaluate": "superball.learning.executor",
}  # fmt: skip

__all__ = sorted(_HOMES)


def __getattr__(name: str):
    if name in _HOMES:
        return getattr(import_module(_HOMES[name]), name)
    raise AttributeError(f"module 'superball.learning' has no attribute {name!r}")
