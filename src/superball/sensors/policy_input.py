"""What a learned policy reads and writes: observations normalised to about [-1, 1], actions in [-1, 1] mapped onto
the motors' rest-length range, and the history of past observations and actions (:class:`PolicyInput`) a policy
with memory reads. One implementation for training (the environments, :mod:`superball.learning.rl`) and
deployment (:mod:`superball.control.policies`), beside :mod:`superball.sensors.observation`.
"""

from __future__ import annotations

import numpy as np

from superball.choices import HISTORY_ACTIONS, ObsMode
from superball.errors import UserError
from superball.sensors.observation import observation_bounds, observation_range


def rl_obs_scale(robot, obs_mode: str) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half range) that an RL policy's observations are normalised with: (o - centre) / half, about
    [-1, 1] (``limited``: 0 and 1 g, the span of a bar-axis reading at rest)."""
    low, high = observation_bounds(robot, obs_mode)
    centre = np.zeros(low.shape) if obs_mode == ObsMode.LIMITED else (low.astype(float) + high) / 2
    return centre, observation_range(robot, obs_mode) / 2


def normalized_bounds(low: np.ndarray, high: np.ndarray, scale) -> tuple[np.ndarray, np.ndarray]:
    """Observation bounds (float32) after :func:`normalized_obs` with ``scale`` = (centre, half range) or None."""
    if scale is None:
        return low, high
    return normalized_obs(low, scale), normalized_obs(high, scale)


def normalized_obs(obs: np.ndarray, scale) -> np.ndarray:
    """``(obs - centre) / half`` as float32 for ``scale`` = (centre, half range); ``obs`` itself for None."""
    if scale is None:
        return obs
    return ((obs - scale[0]) / scale[1]).astype(np.float32)


def normalized_targets(action, rest_limits: np.ndarray) -> np.ndarray:
    """Rest-length targets [m] of actions in [-1, 1] (..., n_motors), mapped affinely onto ``rest_limits``
    (2, n_motors): -1 fully retracted, +1 fully paid out (the action of ``superball/Roll-v1``)."""
    lo, hi = rest_limits
    return lo + (np.clip(np.asarray(action, float), -1.0, 1.0) + 1.0) / 2.0 * (hi - lo)


def normalized_action(targets, rest_limits: np.ndarray) -> np.ndarray:
    """The actions in [-1, 1] (float32) that command rest-length ``targets`` [m] (..., n_motors): the inverse of
    :func:`normalized_targets` (a motor without range gets 0)."""
    lo, hi = rest_limits
    span = np.where(hi > lo, hi - lo, 1.0)
    return np.clip(2.0 * (np.asarray(targets, float) - lo) / span - 1.0, -1.0, 1.0).astype(np.float32)


def rest_limits(robot) -> np.ndarray:
    """(2, n_motors) lowest and highest rest length of each motor cable [m] (the stroke and extension)."""
    rest = np.array([robot.cable_rest_length(c) for c in robot.motors])
    stroke = np.array([c.drive.stroke for c in robot.motors])
    ext = np.array([c.drive.extension for c in robot.motors])
    return np.stack([rest - stroke, rest + ext])


#: ``history_actions`` of a policy or run written before the field existed.
HISTORY_ACTIONS_BEFORE = "policy"


def check_history_actions(value, where: str) -> str:
    """``value`` if it is one of :data:`superball.choices.HISTORY_ACTIONS` (the motors' commands or the policy's own), else a :class:`UserError` naming ``where``."""
    if value not in HISTORY_ACTIONS:
        raise UserError(f"{where} = {value!r}: allowed {', '.join(HISTORY_ACTIONS)}")
    return value


class PolicyInput:
    """What an RL policy reads: its normalised observation and, with ``history`` K > 0, the K observations and
    the K actions before it (memory for a policy whose sensors do not show its own motors, e.g. ``limited``).

    The input of step t is ``[o_t, o_(t-1) .. o_(t-K), a_(t-1) .. a_(t-K)]`` (rows: robots); before an
    episode's start the past is zeros. The same class builds it in training (:mod:`superball.learning.rl`) and in
    :class:`superball.control.policies.RLPolicyController`, so a policy reads in deployment exactly what it was trained on.
    """

    def __init__(self, n_obs: int, n_act: int, history: int = 0, n: int = 1):
        if not isinstance(history, int) or history < 0:
            raise UserError(f"history = {history!r}: must be a whole number of steps >= 0")
        self.n_obs, self.n_act, self.history = n_obs, n_act, history
        self.past_obs = np.zeros((n, history, n_obs), np.float32)
        self.past_act = np.zeros((n, history, n_act), np.float32)
        self.current = np.zeros((n, n_obs), np.float32)

    @property
    def size(self) -> int:
        """Length of one robot's input."""
        return (self.history + 1) * self.n_obs + self.history * self.n_act

    def bounds(self, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of the input, given those of one normalised observation (actions lie in [-1, 1])."""
        k, ones = self.history, np.ones(self.history * self.n_act, np.float32)
        past_lo, past_hi = np.minimum(low, 0.0), np.maximum(high, 0.0)  # the zeros before an episode's start
        lo = np.concatenate([low, np.tile(past_lo, k), -ones]).astype(np.float32)
        hi = np.concatenate([high, np.tile(past_hi, k), ones]).astype(np.float32)
        return lo, hi

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the past of the robots in ``mask`` (all: None)."""
        rows = slice(None) if mask is None else np.asarray(mask, bool)
        self.past_obs[rows], self.past_act[rows] = 0.0, 0.0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The input (n, size) with ``obs`` (n, n_obs), normalised, as the current observation."""
        self.current = np.asarray(obs, np.float32).reshape(len(self.past_obs), self.n_obs)
        if not self.history:
            return self.current
        n = len(self.current)
        return np.concatenate([self.current, self.past_obs.reshape(n, -1), self.past_act.reshape(n, -1)], axis=1)

    def state(self) -> dict[str, np.ndarray]:
        """The remembered past and current observation, to continue exactly (:meth:`set_state`)."""
        return {"past_obs": self.past_obs.copy(), "past_act": self.past_act.copy(), "current": self.current.copy()}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Continue from a :meth:`state` of an input of the same sizes."""
        for name, value in state.items():
            if np.shape(value) != getattr(self, name).shape:
                raise UserError(f"policy input state: {name} of shape {np.shape(value)}, this input's "
                                f"{getattr(self, name).shape}")  # fmt: skip
        self.past_obs, self.past_act = np.array(state["past_obs"], np.float32), np.array(state["past_act"], np.float32)
        self.current = np.array(state["current"], np.float32)

    def acted(self, actions: np.ndarray) -> None:
        """Remember the current observation and the ``actions`` (n, n_act) taken on it."""
        if self.history:
            self.past_obs = np.concatenate([self.current[:, None], self.past_obs[:, :-1]], axis=1)
            a = np.clip(np.asarray(actions, np.float32).reshape(len(self.current), self.n_act), -1.0, 1.0)
            self.past_act = np.concatenate([a[:, None], self.past_act[:, :-1]], axis=1)

    def amend(self, actions: np.ndarray) -> None:
        """Replace the newest remembered actions with ``actions`` (n, n_act) in [-1, 1]: the commands the motors
        received instead of those the policy took (a safety layer's cut or replacement)."""
        if self.history:
            a = np.asarray(actions, np.float32).reshape(len(self.past_act), self.n_act)
            self.past_act[:, 0] = np.clip(a, -1.0, 1.0)
