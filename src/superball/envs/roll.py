"""Gymnasium environments ``superball/Roll-v0`` and ``superball/Roll-v1``: roll SUPERball forward (§6.3.3 set-up).

Observation modes (REFERENCE §4):

* ``"full"``: motor positions [m] (cable reeled in, n_motors), then for every end cap the
  elevation [rad] and the rotation (azimuth) [rad] of its bar axis, as an accelerometer and a
  magnetometer give them: n_motors + 2 n_nodes values (36 for v1).
* ``"limited"``: the acceleration along the bar axis of every end-cap accelerometer [m/s^2]
  (specific force, gravity included): n_nodes values (12 for v1).

Action (``action_mode``): ``"raw"`` (v0): motor rest-length targets [m], in ``Tensegrity.motors``
order, within the stroke; ``"normalized"`` (v1): one value in [-1, 1] per motor, mapped affinely onto
its rest-length range (-1 = fully retracted, +1 = fully paid out; :meth:`SuperballRollEnv.targets`
and :meth:`SuperballRollEnv.action` convert), so a fresh policy's mean action 0 is mid-stroke.
Reward: forward progress, the displacement of the centre of mass along ``heading`` during the
step [m] (``reward="distance"``: the growth of its horizontal distance from the episode's start [m],
whatever the direction, the measure of Table 6.1), minus ``tension_penalty`` [m/N] times the largest
tension above the motors' safe tension over the step's physics substeps [N]. An episode ends (``terminated``) only if the simulation becomes
unstable; the time limit (default 60 s = 600 steps) truncates it (Gymnasium 1.x semantics).
Observation noise and drop-out (``input_noise``, ``dropout``) come from
:class:`superball.sensors.corrupt.ObservationNoise` (noise a share of each reading's range).

The ids are registered by :mod:`superball.envs`.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from superball.choices import OBS_MODES, REWARDS
from superball.errors import UserError
from superball.io.video import Camera
from superball.model import Tensegrity, get_robot
from superball.physics.mjcf import Variant, World, stable_physics_dt
from superball.physics.mujoco_sim import SimulationUnstable, Simulator
from superball.physics.terrain import Flat, Terrain, terrain_from_spec
from superball.sensors.corrupt import ObservationNoise
from superball.sensors.observation import observation_bounds, observation_range, observe
from superball.sensors.policy_input import (
    normalized_action,
    normalized_bounds,
    normalized_obs,
    normalized_targets,
    rl_obs_scale,
)

ACTION_MODES = ("raw", "normalized")


def check_settings(
    obs_mode: str,
    action_mode: str,
    tension_penalty: float,
    random_start: bool = False,
    ring_start: bool = False,
    reward: str = "heading",
) -> None:
    """Refuse an unknown observation, action or reward mode, a negative or non-finite tension penalty, or both
    start modes."""
    if reward not in REWARDS:
        raise UserError(f"reward = {reward!r}: allowed {REWARDS}")
    if random_start and ring_start:
        raise UserError("random_start and ring_start: choose one")
    if obs_mode not in OBS_MODES:
        raise UserError(f"obs_mode = {obs_mode!r}: allowed {OBS_MODES}")
    if action_mode not in ACTION_MODES:
        raise UserError(f"action_mode = {action_mode!r}: allowed {ACTION_MODES}")
    if not (tension_penalty >= 0 and np.isfinite(tension_penalty)):
        raise UserError(f"tension_penalty = {tension_penalty!r}: must be a finite number >= 0 [m/N]")


def start_options(robot: Tensegrity, rng: np.random.Generator, random_start: bool, ring_start: bool) -> dict:
    """The face and yaw of a reset: ``random_start``: a random stable face and a random yaw; ``ring_start``:
    one of the robot's ring faces drawn from ``rng``, heading 0 (Table 6.1's starts; the default face for a
    robot without a ring); neither: the robot's default face, heading 0."""
    if ring_start:
        ring = list(robot.ring.faces if robot.ring else [None])
        return {"face": ring[int(rng.integers(len(ring)))], "yaw": 0.0}
    return {"face": "random", "yaw": "random"} if random_start else {}


def progress(reward: str, heading: np.ndarray, start, before, after) -> float:
    """The progress term of the reward [m] for centre-of-mass ground positions (2,) [m]: ``heading``: the
    displacement ``after - before`` along ``heading``; ``distance``: the growth of the distance from ``start``
    (the episode's first position), whatever the direction, Table 6.1's measure."""
    if reward == "distance":
        return float(np.linalg.norm(after - start) - np.linalg.norm(before - start))
    return float(after @ heading - before @ heading)


class SuperballRollEnv(gym.Env):
    """Rolling locomotion of a tensegrity on a terrain.

    Args:
        robot: built-in name, YAML path or a ``Tensegrity`` (default ``superball-v1``).
        terrain: a terrain object or spec string (default flat).
        obs_mode: ``"full"`` or ``"limited"``.
        heading: direction of progress in the ground plane, (2,) (default +x).
        world / variant: physics settings and robot variants (default world: the robot's stable physics step,
            :func:`~superball.physics.mjcf.stable_physics_dt`, 10 ms for v1).
        control_dt: control period [s] (default 0.1).
        random_start: start on a random equilateral face with a random yaw at each reset.
        ring_start: start on one of the robot's ring faces, drawn at each reset, heading 0 (Table 6.1's
            starts; :func:`start_options`).
        action_mode: ``"raw"`` rest lengths [m] or ``"normalized"`` [-1, 1] (see the module docstring).
        input_noise / dropout: observation noise (share of each reading's range) and drop-out
            probability, both in [0, 1) (default 0).
        tension_penalty: reward penalty per newton above the safe tension [m/N] (default 0).
        reward: the progress term, ``"heading"`` (along ``heading``, the default) or ``"distance"`` (growth of
            the distance from the episode's start; :func:`progress`).
        normalize_obs: observations as ``(o - centre) / half range``, about [-1, 1]
            (:func:`~superball.sensors.policy_input.rl_obs_scale`), noise applied before; False: in SI units.
    """

    observation_space: spaces.Box
    action_space: spaces.Box
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, robot: str | Tensegrity = "superball-v1", terrain: Terrain | str | None = None, obs_mode: str = "full",
                 heading=(1.0, 0.0), world: World | None = None, variant: Variant | None = None,
                 control_dt: float = 0.1, random_start: bool = False, render_mode: str | None = None,
                 action_mode: str = "raw", input_noise: float = 0.0, dropout: float = 0.0,
                 tension_penalty: float = 0.0, ring_start: bool = False, reward: str = "heading",
                 normalize_obs: bool = False):  # fmt: skip
        check_settings(obs_mode, action_mode, tension_penalty, random_start, ring_start, reward)
        terrain = terrain_from_spec(terrain) if isinstance(terrain, str) else (terrain or Flat())
        robot = robot if isinstance(robot, Tensegrity) else get_robot(robot)
        world = world or World(physics_dt=stable_physics_dt(robot, control_dt))
        self.sim = Simulator(robot, terrain, world, variant, control_dt)
        self.obs_mode, self.random_start, self.render_mode = obs_mode, random_start, render_mode
        self.ring_start, self.reward = bool(ring_start), reward
        h = np.asarray(heading, float)
        self.heading = h / np.linalg.norm(h)
        self.action_mode, self.tension_penalty = action_mode, float(tension_penalty)
        lo, hi = self.sim.rest_limits
        if action_mode == "normalized":
            n = self.sim.n_motors
            self.action_space = spaces.Box(-np.ones(n, np.float32), np.ones(n, np.float32), dtype=np.float32)
        else:
            self.action_space = spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32)
        low, high = observation_bounds(self.sim.robot, obs_mode)
        self._raw_bounds = (low, high)
        self.normalize_obs = bool(normalize_obs)
        self._scale = rl_obs_scale(self.sim.robot, obs_mode) if self.normalize_obs else None
        self.observation_space = spaces.Box(*normalized_bounds(low, high, self._scale), dtype=np.float32)
        self.noise = None
        if input_noise or dropout:
            self.noise = ObservationNoise(input_noise, dropout, observation_range(self.sim.robot, obs_mode))
        motors = self.sim.robot.motors
        self._safe = np.array([c.drive.safe_tension for c in motors]) if motors else np.zeros(0)
        self._renderer = None

    @property
    def robot(self) -> Tensegrity:
        """The simulated robot."""
        return self.sim.robot

    @property
    def rest_limits(self) -> np.ndarray:
        """(2, n_motors) lowest and highest rest length of each motor [m] (the ends of the action range)."""
        return self.sim.rest_limits

    @property
    def control_dt(self) -> float:
        """Control period [s]."""
        return self.sim.control_dt

    @property
    def motor_position(self) -> np.ndarray:
        """Cable reeled in by each motor relative to nominal [m], (n_motors,), now."""
        return self._state.motor_position

    def targets(self, action) -> np.ndarray:
        """Rest-length targets [m], (n_motors,), of an action of this environment's ``action_mode``."""
        a = np.asarray(action, float)
        if self.action_mode == "raw":
            return a
        return normalized_targets(a, self.sim.rest_limits)

    def action(self, targets) -> np.ndarray:
        """The action (float32) that commands rest-length ``targets`` [m]; the inverse of :meth:`targets`."""
        t = np.asarray(targets, float)
        if self.action_mode == "raw":
            return t.astype(np.float32)
        return normalized_action(t, self.sim.rest_limits)

    def observation(self, state) -> np.ndarray:
        """The observation of a ``SimState`` in this environment's mode (float32, within the observation space),
        with the environment's noise and drop-out when it has them."""
        bounds = self._raw_bounds
        obs = observe(self.sim.robot, state, self.obs_mode, bounds)
        if self.noise is not None:
            obs = np.clip(self.noise(obs), bounds[0], bounds[1]).astype(np.float32)
        return normalized_obs(obs, self._scale)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        kwargs = dict(options or {})
        for key, value in start_options(self.sim.robot, self.np_random, self.random_start, self.ring_start).items():
            kwargs.setdefault(key, value)
        kwargs.setdefault("seed", int(self.np_random.integers(2**31)))
        if self.noise is not None:
            self.noise.reset(int(self.np_random.integers(2**31)))
        state = self.sim.reset(**kwargs)
        self._state, self._start = state, state.com[:2].copy()
        return self.observation(state), {"bottom_face": state.bottom_face}

    def step(self, action):
        before = self._state.com[:2]
        over_before = self.sim.limits.substeps_over
        try:
            if self.action_mode == "raw" and not self.tension_penalty:
                state = self.sim.step(np.asarray(action, float))  # the v0 path, unchanged
                peak = float(state.cable_tension.max())
            else:
                peak = self.sim.advance_peak(self.targets(action))
                state = self.sim.state()
        except SimulationUnstable as e:
            return self.observation(self._state), 0.0, True, False, {"unstable": str(e)}
        self._state = state
        reward = progress(self.reward, self.heading, self._start, before, state.com[:2])
        excess = 0.0
        if self.tension_penalty and len(self._safe):
            excess = max(0.0, peak - float(self._safe.min()))
            reward -= self.tension_penalty * excess
        info = {"bottom_face": state.bottom_face, "peak_tension": peak, "tension_excess": excess,
                "substeps_over_safe": self.sim.limits.substeps_over - over_before}  # fmt: skip
        return self.observation(state), reward, False, False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None

        if self._renderer is None:
            self._renderer = Camera(self.sim, 480, 360)
        return self._renderer.frame()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
