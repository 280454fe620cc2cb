"""The safety layer (§6.3.3) as Gymnasium wrappers: every action a policy takes reaches the motors only
once its static cable tensions are below the layer's limit (else the layer's replacement).

:class:`SafeAction` wraps a single ``superball/Roll-v*`` environment, :class:`SafeActions` the batched
one. Both take a database spec of :func:`superball.control.safety.parse_safety` (``DIR``: the nearest safe
database action; ``ray:DIR``: the command scaled towards nominal until safe). A safe action passes
unchanged (bit for bit); a replaced one becomes the action of its safe rest lengths. ``info`` gets
``safety_replaced`` (per step; per robot for the batched env).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorWrapper

from superball.control.policies import normalized_action
from superball.control.safety import safe_wrapper


class _Layer:
    """Actions -> safe actions of a Roll env (its ``robot``, ``targets``, ``rest_limits`` and ``action_mode``)."""

    def __init__(self, env, database):
        self.env, self.layer = env, safe_wrapper(None, env.robot, database)
        self.raw = env.action_mode == "raw"

    def __call__(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(safe actions, replaced mask) of a batch of actions (n, n_motors)."""
        a = np.asarray(actions)
        targets = self.env.targets(a)
        model = self.layer.model
        ok = model.is_safe(np.clip(model.nominal - targets, model.lo, model.hi))
        if ok.all():
            return a, ~ok
        out = np.array(a, copy=True)
        safe = self.layer.safe_batch(targets[~ok])
        out[~ok] = safe.astype(out.dtype) if self.raw else normalized_action(safe, self.env.rest_limits)
        return out, ~ok


class SafeAction(gym.Wrapper):
    """A single Roll environment behind the safety layer of ``database``."""

    def __init__(self, env: gym.Env, database):
        super().__init__(env)
        self.safety = _Layer(env.unwrapped, database)

    def step(self, action):
        safe, replaced = self.safety(np.asarray(action)[None])
        obs, reward, terminated, truncated, info = self.env.step(safe[0])
        return obs, reward, terminated, truncated, {**info, "safety_replaced": bool(replaced[0])}


class SafeActions(VectorWrapper):
    """The batched Roll environment (:class:`superball.envs.SuperballRollVecEnv`) behind the safety layer."""

    def __init__(self, env, database):
        super().__init__(env)
        self.safety = _Layer(env.unwrapped, database)

    def step(self, actions):
        safe, replaced = self.safety(actions)
        obs, reward, terminated, truncated, info = self.env.step(safe)
        info = {**info, "safety_replaced": replaced, "_safety_replaced": np.ones_like(replaced)}
        return obs, reward, terminated, truncated, info
