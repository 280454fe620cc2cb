"""Optional dependencies, installed by extras: a missing one is a one-line error naming the extra.

==============  =====================================================================
``learning``    JAX + optax (MDGPS, learned policies, the JAX UKF backend), cma (CMA-ES searches)
``safety``      faiss (the safe-action lookup)
``estimation``  JAX (the compiled Madgwick filter of the IMUs, the UKF's default backend)
``cluster``     Ray (studies on a cluster)
``ros``         rosbags (ROS 2 bags to sensor logs: ``superball import-ros2``)
``runtime``     eclipse-zenoh + rosbags (the robot runtime: ``superball runtime up``)
``live``        foxglove-sdk (the live view in Foxglove: ``--live`` of ``sim`` and ``runtime up``)
``all``         everything above; ``make setup`` installs it
==============  =====================================================================
"""

from __future__ import annotations

import importlib
from types import ModuleType

from superball.errors import UserError


class MissingExtra(UserError, ImportError):
    """An optional dependency is not installed; the message says which extra brings it."""


def require(module: str, extra: str) -> ModuleType:
    """Import ``module``; if it is missing, raise :class:`MissingExtra` naming ``pip install 'superball[extra]'``."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as e:
        raise MissingExtra(
            f"{module} is not installed ({e.name} missing); it comes with the '{extra}' extra: "
            f"pip install 'superball[{extra}]' (or 'superball[all]')"
        ) from None
