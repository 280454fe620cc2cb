"""Gymnasium environments: ``superball/Roll-v0`` (raw rest-length actions), ``superball/Roll-v1``
(actions in [-1, 1]; ``gymnasium.make_vec`` gives the batched :class:`SuperballRollVecEnv`) and the benchmark
``superball/Table61-v1``.

``superball/Table61-v1`` is Table 6.1's protocol by default:
- 60 s episodes of 10 Hz control with actions in [-1, 1];
- 10 % input noise;
- the distance reward (growth of the horizontal distance from the start);
- a random equilateral face and heading at every reset;
- observations normalised to about [-1, 1];
- ``obs_mode`` ``"full"`` (motor positions and bar angles) or ``"limited"`` (the accelerometers alone).

Its vector form runs each world single-threaded (``nthread=1``). Train on reset seeds below
:data:`HELD_OUT_SEEDS`' first, and report on those 30 seeds, starts no training run drew.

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

from superball.choices import HELD_OUT_SEEDS, RANDOMIZABLE  # noqa: E402
from superball.envs.roll import ACTION_MODES, SuperballRollEnv  # noqa: E402
from superball.envs.safety import SafeAction, SafeActions, StaticTensionPenalty  # noqa: E402
from superball.envs.vector import SimParams, SuperballRollVecEnv  # noqa: E402
from superball.specs import parse_randomize  # noqa: E402

ENV_ID = "superball/Roll-v0"
ENV_ID_V1 = "superball/Roll-v1"
BENCHMARK_ID = "superball/Table61-v1"
#: the benchmark's keyword arguments: Table 6.1's protocol (see the module docstring)
BENCHMARK_KWARGS = {"action_mode": "normalized", "input_noise": 0.1, "reward": "distance", "random_start": True,
                    "normalize_obs": True}  # fmt: skip

__all__ = ["ACTION_MODES", "BENCHMARK_ID", "BENCHMARK_KWARGS", "ENV_ID", "ENV_ID_V1", "HELD_OUT_SEEDS", "RANDOMIZABLE", "SafeAction", "SafeActions", "SimParams",
           "StaticTensionPenalty", "SuperballRollEnv", "SuperballRollVecEnv", "benchmark_vector_env", "parse_randomize",
           "register"]  # fmt: skip


def register() -> None:
    """Register ``superball/Roll-v0``, ``superball/Roll-v1`` and ``superball/Table61-v1`` (with vector entry points)
    (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(ENV_ID, entry_point="superball.envs:SuperballRollEnv", max_episode_steps=600)
    if ENV_ID_V1 not in gym.registry:
        gym.register(ENV_ID_V1, entry_point="superball.envs:SuperballRollEnv", max_episode_steps=600,
                     vector_entry_point="superball.envs:SuperballRollVecEnv",
                     kwargs={"action_mode": "normalized"})  # fmt: skip
    if BENCHMARK_ID not in gym.registry:
        gym.register(BENCHMARK_ID, entry_point="superball.envs:SuperballRollEnv", max_episode_steps=600,
                     vector_entry_point="superball.envs:benchmark_vector_env", kwargs=dict(BENCHMARK_KWARGS))  # fmt: skip


def benchmark_vector_env(num_envs: int = 8, **kwargs) -> SuperballRollVecEnv:
    """The batched ``superball/Table61-v1``: :class:`SuperballRollVecEnv` with the benchmark's settings and one thread
    per world (``nthread=1``) unless ``kwargs`` say otherwise."""
    return SuperballRollVecEnv(num_envs, **{"nthread": 1, **BENCHMARK_KWARGS, **kwargs})


register()
