"""SUPERball as an MDGPS environment (§6.3.3, "Experimental Setup").

* State x (96,): the 12 bar-endpoint positions [m] and velocities [m/s] (72) and the 12 motor
  positions [m] and velocities [m/s] (24).
* Action u (12,): motor rest-length targets [m], sent at 10 Hz.
* Cost l(x, u) = -(mean bar-endpoint velocity along the heading) [m/s] (+ a tiny action term so
  that the LQR is well posed).
* Observation (the global policy's input), from the gym environment: ``full`` (36: motor positions
  and bar elevation/rotation angles) or ``limited`` (12: acceleration along each bar). Training
  noise: Gaussian with standard deviation ``noise`` x the observation range
  (:func:`superball.envs.observation_range`: 2 g for the accelerations) (10 %); dropout: each
  reading is dropped with probability ``dropout`` (10 %) and replaced by its last value.
"""

from __future__ import annotations

from types import MappingProxyType

import numpy as np

from superball.control.safety import SafeController
from superball.envs import SuperballRollEnv
from superball.learning.mdgps.lqr import QuadraticCost
from superball.physics.mujoco_sim import Snapshot
from superball.sensors.corrupt import ObservationNoise
from superball.sensors.observation import observation_bounds, observation_range, observe

ACTION_COST = 1e-4  # per m^2 of rest-length deviation from nominal


class SuperballMDGPSEnv:
    """Stateful adapter: ``reset`` places the robot on ``conditions[c]`` (a bottom face), ``step``
    advances the simulator (the ``x`` argument is the current state, kept for the interface)."""

    def __init__(self, robot: str = "superball-v1", obs_mode: str = "limited", T: int = 50, heading=(1.0, 0.0),
                 noise: float = 0.1, dropout: float = 0.1, conditions=None, terrain=None, world=None, variant=None):  # fmt: skip
        self.gym = SuperballRollEnv(robot, terrain, obs_mode, heading, world, variant)
        self.sim = self.gym.sim
        self.noise, self.dropout, self.T = float(noise), float(dropout), int(T)
        self.heading = np.array([*self.gym.heading, 0.0])
        ring = self.sim.robot.ring.faces if self.sim.robot.ring else (self.sim.default_face(),)
        self.conditions = tuple(conditions if conditions is not None else ring)
        n, m = self.sim.robot.n_nodes, self.sim.n_motors
        self.dx, self.du = 6 * n + 2 * m, m
        self._obs_bounds = observation_bounds(self.sim.robot, obs_mode)
        self._corrupt = ObservationNoise(self.noise, self.dropout, observation_range(self.sim.robot, obs_mode))
        self._starts: dict[int, Snapshot] = {}  # condition -> snapshot to start from (sequential local policies)
        self.faces: dict = {}  # condition -> start face when there is no snapshot
        self.safety: SafeController | None = None  # the layer every sampled command passes (set_safety)
        self.clean_obs: np.ndarray | None = None  # the last observation before noise and drop-out

    def set_conditions(self, faces: dict[int, int]) -> None:
        """Train the conditions ``faces`` names (condition -> the ring face it starts resting on)."""
        self.conditions, self.faces = tuple(faces), dict(faces)

    @property
    def starts(self) -> MappingProxyType[int, Snapshot]:
        """Condition -> the snapshot it starts from (read-only; :meth:`set_start` / :meth:`set_starts`)."""
        return MappingProxyType(self._starts)

    def set_starts(self, starts: dict[int, Snapshot]) -> None:
        """Start each condition of ``starts`` from its snapshot, the others from their faces."""
        self._starts = dict(starts)

    def set_start(self, condition: int, snapshot: Snapshot) -> None:
        """Start ``condition`` from ``snapshot`` (the chain: where the previous condition ended)."""
        self._starts[condition] = snapshot

    def set_safety(self, layer: SafeController | None) -> None:
        """Pass every sampled command through the safety layer ``layer`` (None: none)."""
        self.safety = layer

    def _state_vector(self, state, prev_motor) -> np.ndarray:
        mv = (state.motor_position - prev_motor) / self.sim.control_dt
        return np.concatenate([state.node_pos.ravel(), state.node_vel.ravel(), state.motor_position, mv])

    def reset(self, condition, rng: np.random.Generator) -> np.ndarray:
        """Start condition ``condition``: from its snapshot in ``starts`` when there is one
        (sequential local policies), else resting on face ``faces[condition]`` (or the face
        ``condition`` itself when ``faces`` is not set)."""
        self._corrupt.use(rng)  # the training loop's generator draws the noise too
        seed = int(rng.integers(2**31))
        if condition in self._starts:
            state = self.restore(self._starts[condition])
        else:
            state = self.sim.reset(face=int(self.faces.get(condition, condition)), seed=seed)
        self.state = state
        return self._state_vector(state, state.motor_position)

    def snapshot(self) -> Snapshot:
        """The simulator's full state (:meth:`Simulator.snapshot`)."""
        return self.sim.snapshot()

    def restore(self, snap: Snapshot):
        """Put the simulator back into a :meth:`snapshot`; returns the state."""
        return self.sim.restore(snap)

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        prev = self.state.motor_position
        self.state = self.sim.step(np.asarray(u, float))
        return self._state_vector(self.state, prev)

    def observe(self, x: np.ndarray) -> np.ndarray:
        """The (noisy, drop-out) observation of the current simulator state."""
        o = observe(self.sim.robot, self.state, self.gym.obs_mode, self._obs_bounds).astype(float)
        self.clean_obs = o.copy()
        return self._corrupt(o)

    def cost(self, x: np.ndarray, u: np.ndarray) -> float:
        n = self.sim.robot.n_nodes
        v = x[3 * n : 6 * n].reshape(n, 3)
        du = np.asarray(u) - self.sim.nominal_rest
        return float(-(v @ self.heading).mean() + 0.5 * ACTION_COST * du @ du)

    def quadratic_cost(self) -> QuadraticCost:
        n, dz = self.sim.robot.n_nodes, self.dx + self.du
        C, c = np.zeros((self.T, dz, dz)), np.zeros((self.T, dz))
        c[:, 3 * n : 6 * n] = -np.tile(self.heading, n) / n
        C[:, self.dx :, self.dx :] = ACTION_COST * np.eye(self.du)
        c[:, self.dx :] = -ACTION_COST * self.sim.nominal_rest
        return QuadraticCost(C, c)
