"""Gymnasium environments: ``superball/Roll-v0`` (raw rest-length actions) and ``superball/Roll-v1``
(actions in [-1, 1]; ``gymnasium.make_vec`` gives the batched :class:`SuperballRollVecEnv`).

Use ``gymnasium.make("superball.envs:superball/Roll-v1")`` (the module prefix registers the ids). Without
a display, importing this package before MuJoCo selects the EGL back-end for ``render_mode="rgb_array"``
(unless ``MUJOCO_GL`` is set).
"""

from __future__ import annotations

import os
import sys

if "mujoco" not in sys.modules and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering: the back-end is read when MuJoCo loads

import gymnasium as gym  # noqa: E402

from superball.choices import RANDOMIZABLE  # noqa: E402
from superball.envs.roll import ACTION_MODES, SuperballRollEnv  # noqa: E402
from superball.envs.safety import SafeAction, SafeActions, StaticTensionPenalty  # noqa: E402
from superball.envs.vector import SimParams, SuperballRollVecEnv  # noqa: E402
from superball.specs import parse_randomize  # noqa: E402

ENV_ID = "superball/Roll-v0"
ENV_ID_V1 = "superball/Roll-v1"

__all__ = ["ACTION_MODES", "ENV_ID", "ENV_ID_V1", "RANDOMIZABLE", "SafeAction", "SafeActions", "SimParams",
           "StaticTensionPenalty", "SuperballRollEnv", "SuperballRollVecEnv", "parse_randomize", "register"]  # fmt: skip


def register() -> None:
    """Register ``superball/Roll-v0`` and ``superball/Roll-v1`` (with its vector entry point) (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(ENV_ID, entry_point="superball.envs:SuperballRollEnv", max_episode_steps=600)
    if ENV_ID_V1 not in gym.registry:
        gym.register(ENV_ID_V1, entry_point="superball.envs:SuperballRollEnv", max_episode_steps=600,
                     vector_entry_point="superball.envs:SuperballRollVecEnv",
                     kwargs={"action_mode": "normalized"})  # fmt: skip


register()
