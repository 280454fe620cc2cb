"""Gymnasium environment ``superball/Roll-v0``: roll SUPERball forward (§6.3.3 set-up).

Observation modes (REFERENCE §4):

* ``"full"``: motor positions [m] (cable reeled in, n_motors), then for every end cap the
  elevation [rad] and the rotation (azimuth) [rad] of its bar axis, as an accelerometer and a
  magnetometer give them: n_motors + 2 n_nodes values (36 for v1).
* ``"limited"``: the acceleration along the bar axis of every end-cap accelerometer [m/s^2]
  (specific force, gravity included): n_nodes values (12 for v1).

Action: motor rest-length targets [m], in ``Tensegrity.motors`` order, within the stroke.
Reward: forward progress, the displacement of the centre of mass along ``heading`` during the
step [m]. An episode ends (``terminated``) only if the simulation becomes unstable; the time limit
(default 60 s = 600 steps) truncates it.

Use ``gymnasium.make("superball.envs:superball/Roll-v0")`` (the module prefix registers the id).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from superball.errors import UserError
from superball.io.video import Camera
from superball.model import get_robot
from superball.physics.mjcf import Variant, World
from superball.physics.mujoco_sim import SimulationUnstable, Simulator
from superball.physics.terrain import Flat, Terrain, terrain_from_spec
from superball.sensors.observation import OBS_MODES, observation_bounds, observe

ENV_ID = "superball/Roll-v0"
#: Accelerometer range [m/s^2] (MPU6000, +-16 g, §4.2.2).


class SuperballRollEnv(gym.Env):
    """Rolling locomotion of a tensegrity on a terrain.

    Args:
        robot: built-in name or YAML path (default ``superball-v1``).
        terrain: a terrain object or spec string (default flat).
        obs_mode: ``"full"`` or ``"limited"``.
        heading: direction of progress in the ground plane, (2,) (default +x).
        world / variant: physics settings and robot variants.
        control_dt: control period [s] (default 0.1).
        random_start: start on a random equilateral face with a random yaw at each reset.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, robot: str = "superball-v1", terrain: Terrain | str | None = None, obs_mode: str = "full",
                 heading=(1.0, 0.0), world: World | None = None, variant: Variant | None = None,
                 control_dt: float = 0.1, random_start: bool = False, render_mode: str | None = None):  # fmt: skip
        if obs_mode not in OBS_MODES:
            raise UserError(f"obs_mode = {obs_mode!r}: allowed {OBS_MODES}")
        terrain = terrain_from_spec(terrain) if isinstance(terrain, str) else (terrain or Flat())
        self.sim = Simulator(get_robot(robot), terrain, world, variant, control_dt)
        self.obs_mode, self.random_start, self.render_mode = obs_mode, random_start, render_mode
        h = np.asarray(heading, float)
        self.heading = h / np.linalg.norm(h)
        lo, hi = self.sim.rest_limits
        self.action_space = spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32)
        low, high = observation_bounds(self.sim.robot, obs_mode)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._renderer = None

    def observation(self, state) -> np.ndarray:
        """The observation of a ``SimState`` in this environment's mode (float32, within the observation space)."""
        return observe(self.sim.robot, state, self.obs_mode, (self.observation_space.low, self.observation_space.high))

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        kwargs = dict(options or {})
        if self.random_start:
            kwargs.setdefault("face", "random")
            kwargs.setdefault("yaw", "random")
        kwargs.setdefault("seed", int(self.np_random.integers(2**31)))
        state = self.sim.reset(**kwargs)
        self._state = state
        return self.observation(state), {"bottom_face": state.bottom_face}

    def step(self, action):
        before = self._state.com[:2] @ self.heading
        try:
            state = self.sim.step(np.asarray(action, float))
        except SimulationUnstable as e:
            return self.observation(self._state), 0.0, True, False, {"unstable": str(e)}
        self._state = state
        reward = float(state.com[:2] @ self.heading - before)
        info = {"bottom_face": state.bottom_face, "peak_tension": float(state.cable_tension.max())}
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


def register() -> None:
    """Register ``superball/Roll-v0`` (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(ENV_ID, entry_point="superball.envs:SuperballRollEnv", max_episode_steps=600)


register()
