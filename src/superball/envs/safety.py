"""The safety layer (§6.3.3) as Gymnasium wrappers: every action a policy takes reaches the motors only
once its static cable tensions are below the layer's limit (else the layer's replacement).

:class:`SafeAction` wraps a single ``superball/Roll-v*`` environment, :class:`SafeActions` the batched
one. Both take a database spec of :func:`superball.control.safety.parse_safety` (``DIR``: the nearest safe
database action; ``ray:DIR``: the command scaled towards nominal until safe; ``reach:DIR`` and
``stop:DIR``: the command first cut to one control period of motor travel, then as ``ray``, or stopped at
the last safe point on the motors' way to it). A safe action passes unchanged (bit for bit); a replaced one becomes the action of its safe rest lengths. ``info`` gets
``safety_replaced``, ``safety_shift_m``, the L1 distance between the commanded and the safe rest
lengths [m], and ``safety_action``, the action sent to the motors (per step; per robot for the batched env). With ``shift_penalty`` [m of reward per m of
shift] the reward pays for the layer's intervention, so a policy learns to command safe configurations
instead of leaning on the layer (a replaced command varies little with the policy's output).
"""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
from gymnasium.vector import VectorWrapper

from superball.control.safety import SafetyModel, safe_wrapper
from superball.errors import UserError
from superball.sensors.policy_input import normalized_action


class _Layer:
    """Actions -> safe actions of a Roll env (its ``robot``, ``targets``, ``rest_limits`` and ``action_mode``).

    Each robot's checks start from the equilibrium of its previous command (a few Newton iterations), and a
    batch's unsafe commands are searched together (:meth:`superball.control.safety.SafeController.filter`)."""

    def __init__(self, env, database):
        self.env, self.layer = env, safe_wrapper(None, env.robot, database)
        self.raw = env.action_mode == "raw"
        self.warm = None  # each robot's last checked motor positions and their equilibrium

    def reset(self) -> None:
        self.warm = None

    def __call__(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(safe actions, replaced mask, L1 shift of the rest lengths [m]) of a batch of actions (n, n_motors).
        In ``reach`` and ``stop`` modes the commands are first cut to what the motors reach in one period (not a
        shift)."""
        a = np.asarray(actions)
        targets = self.env.targets(a)
        now = self.env.motor_position if self.layer.mode in ("reach", "stop") else None
        if now is not None:
            targets = self.layer.reachable(targets, now, self.env.control_dt)
            a = targets.astype(a.dtype) if self.raw else normalized_action(targets, self.env.rest_limits)
            targets = self.env.targets(a)
        safe, replaced, self.warm = self.layer.filter(targets, self.warm, now)
        shift = np.zeros(len(a))
        if not replaced.any():
            return a, replaced, shift
        out = np.array(a, copy=True)
        shift[replaced] = np.abs(safe[replaced] - targets[replaced]).sum(axis=1)
        out[replaced] = (
            safe[replaced].astype(out.dtype) if self.raw else normalized_action(safe[replaced], self.env.rest_limits)
        )
        return out, replaced, shift


def _check_penalty(shift_penalty: float) -> float:
    if not (np.isfinite(shift_penalty) and shift_penalty >= 0):
        raise UserError(f"shift_penalty = {shift_penalty!r}: must be a finite number >= 0 [m/m]")
    return float(shift_penalty)


class SafeAction(gym.Wrapper):
    """A single Roll environment behind the safety layer of ``database`` (``shift_penalty``: see the module)."""

    def __init__(self, env: gym.Env, database, shift_penalty: float = 0.0):
        super().__init__(env)
        self.safety, self.shift_penalty = _Layer(env.unwrapped, database), _check_penalty(shift_penalty)

    def reset(self, **kwargs):
        self.safety.reset()
        return super().reset(**kwargs)

    def step(self, action):
        safe, replaced, shift = self.safety(np.asarray(action)[None])
        obs, reward, terminated, truncated, info = self.env.step(safe[0])
        info = {
            **info,
            "safety_replaced": bool(replaced[0]),
            "safety_shift_m": float(shift[0]),
            "safety_action": safe[0],
        }
        return obs, reward - self.shift_penalty * float(shift[0]), terminated, truncated, info


class SafeActions(VectorWrapper):
    """The batched Roll environment (:class:`superball.envs.SuperballRollVecEnv`) behind the safety layer."""

    def __init__(self, env, database, shift_penalty: float = 0.0):
        super().__init__(env)
        self.safety, self.shift_penalty = _Layer(env.unwrapped, database), _check_penalty(shift_penalty)

    def reset(self, **kwargs):
        self.safety.reset()
        return super().reset(**kwargs)

    def state(self) -> dict:
        """The wrapped environment's :meth:`~superball.envs.SuperballRollVecEnv.state` and each robot's warm start
        of the safety checks."""
        return {"env": self.env.state(), "warm": copy.deepcopy(self.safety.warm)}

    def set_state(self, state: dict) -> None:
        """Continue from a :meth:`state`."""
        self.env.set_state(state["env"])
        self.safety.warm = copy.deepcopy(state["warm"])

    def step(self, actions):
        safe, replaced, shift = self.safety(actions)
        obs, reward, terminated, truncated, info = self.env.step(safe)
        every = np.ones_like(replaced)
        info = {**info, "safety_replaced": replaced, "_safety_replaced": every, "safety_shift_m": shift,
                "_safety_shift_m": every, "safety_action": safe, "_safety_action": every}  # fmt: skip
        return obs, reward - self.shift_penalty * shift, terminated, truncated, info


class StaticTensionPenalty(VectorWrapper):
    """The batched Roll environment with its reward charged for statically unsafe configurations.

    After every step the reward loses ``penalty`` [m/N] times the excess over the layer's limit of the
    largest static cable tension of the configuration the motors are in: the spring-net equilibrium
    without gravity or ground of the current motor positions (:class:`superball.control.safety.SafetyModel` with
    ``"free"`` statics, the thesis's check: the check on the ground solves every face the robot can rest on and
    costs ~30 times as much, too much for every step of every robot; warm-started from the robot's previous step where its motors moved
    little, :meth:`~superball.control.safety.SafetyModel.warm_start`). A policy trained with it learns to
    move through configurations that the safety layer lets through, without the layer's replacements in
    the loop. ``info["static_tension"]`` [N] per robot.

    Args:
        env: a :class:`superball.envs.SuperballRollVecEnv` (or a wrapper of it).
        penalty: reward per newton of excess [m/N], >= 0. limit: tension limit [N] (default: the motors'
            safe tension, the layer's).
    """

    def __init__(self, env, penalty: float, limit: float | None = None):
        super().__init__(env)
        self.model = SafetyModel(env.unwrapped.robot, limit, statics="free")
        self.penalty = _check_penalty(penalty)
        self._warm = None  # each robot's last motor positions and equilibrium, the next solve's start

    def reset(self, **kwargs):
        self._warm = None
        return super().reset(**kwargs)

    def state(self) -> dict:
        """The wrapped environment's state and each robot's warm start of the static solve."""
        return {"env": self.env.state(), "warm": copy.deepcopy(self._warm)}

    def set_state(self, state: dict) -> None:
        """Continue from a :meth:`state`."""
        self.env.set_state(state["env"])
        self._warm = copy.deepcopy(state["warm"])

    def step(self, actions):
        obs, reward, terminated, truncated, info = self.env.step(actions)
        mp = np.clip(self.env.unwrapped.motor_position, self.model.lo, self.model.hi)
        tension, nodes = self.model.max_tension(mp, self.model.warm_start(mp, self._warm))
        self._warm = (mp, nodes)
        excess = np.maximum(tension - self.model.limit, 0.0)
        info = {**info, "static_tension": tension, "_static_tension": np.ones(len(tension), bool)}
        return obs, reward - self.penalty * excess, terminated, truncated, info
