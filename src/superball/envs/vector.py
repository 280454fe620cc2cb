"""``superball/Roll-v1`` vectorised: N robots stepped in one call on MuJoCo's thread pool (``mujoco.batch``).

``gymnasium.make_vec("superball.envs:superball/Roll-v1", num_envs=N)`` returns a
:class:`SuperballRollVecEnv`. Sub-environment ``i`` gives, bit for bit, what a single
``superball/Roll-v1`` environment gives with the same seed (``reset(seed=s)`` seeds it with
``s + i``, as Gymnasium's ``SyncVectorEnv`` does), the same actions and the parameters of
:meth:`SuperballRollVecEnv.single_kwargs`: observations, rewards, terminations, truncations, through
Gymnasium's next-step autoreset. ``randomize`` draws each sub-environment's mass, cable stiffness, end-cap
friction, gravity and terrain seed anew at each of its resets, from its own stream (seeded from its
reset seed), so the rest of the episode's random draws stay those of a single environment.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from superball.choices import OBS_MODES
from superball.envs.roll import check_settings, progress, start_options
from superball.errors import UserError
from superball.io.video import Camera
from superball.model import Tensegrity, get_robot
from superball.physics.batch import BatchSimulator
from superball.physics.mjcf import Variant, World, stable_physics_dt
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import Flat, Terrain, terrain_from_spec
from superball.seeding import generator_from_state, generator_state
from superball.sensors.corrupt import ObservationNoise
from superball.sensors.observation import observation_bounds, observation_range, observe, observe_batch
from superball.sensors.policy_input import normalized_bounds, normalized_obs, normalized_targets, rl_obs_scale
from superball.specs import check_randomize


@dataclass(frozen=True)
class SimParams:
    """The randomised parameters of one sub-environment (1 / None: the environment's own).

    Attributes:
        mass_scale: multiplies every rod and payload mass.
        stiffness_scale: multiplies every cable's stiffness (rest lengths unchanged).
        cap_friction: sliding friction coefficient of the end caps (None: the world's).
        gravity_scale: gravity as a multiple of 9.81 m/s^2 (None: the world's).
        terrain_seed: seed of a random terrain (``rocky``; None: the terrain's own).
    """

    mass_scale: float = 1.0
    stiffness_scale: float = 1.0
    cap_friction: float | None = None
    gravity_scale: float | None = None
    terrain_seed: int | None = None


class SuperballRollVecEnv(VectorEnv):
    """``num_envs`` copies of :class:`superball.envs.roll.SuperballRollEnv` stepped as one batch.

    Args:
        num_envs: number of sub-environments (>= 1).
        max_episode_steps: the time limit in control steps (default 600 = 60 s): truncation.
        randomize: parameter name (one of :data:`RANDOMIZABLE`) -> (low, high), drawn uniformly at each
            reset of each sub-environment (``terrain_seed``: an integer in [low, high]); None: no randomisation.
        nthread: threads of the batch (default: the usable CPU cores).
        privileged_obs: another observation mode (``full`` or ``limited``) also kept, noise-free, for every
            robot (:attr:`privileged_observation`), e.g. for a teacher policy that sees more than the one trained
            (:mod:`superball.learning.distill`); None: none.
        The other arguments are those of :class:`~superball.envs.roll.SuperballRollEnv`
        (``action_mode`` defaults to ``"normalized"``, as for ``superball/Roll-v1``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 8, robot: str | Tensegrity = "superball-v1", terrain: Terrain | str | None = None,
                 obs_mode: str = "full", heading=(1.0, 0.0), world: World | None = None, variant: Variant | None = None,
                 control_dt: float = 0.1, random_start: bool = False, render_mode: str | None = None,
                 action_mode: str = "normalized", input_noise: float = 0.0, dropout: float = 0.0,
                 tension_penalty: float = 0.0, max_episode_steps: int = 600, randomize: dict | None = None,
                 nthread: int | None = None, ring_start: bool = False, reward: str = "heading",
                 privileged_obs: str | None = None, normalize_obs: bool = False):  # fmt: skip
        if not (isinstance(num_envs, (int, np.integer)) and num_envs >= 1):
            raise UserError(f"num_envs = {num_envs!r}: must be an integer >= 1")
        if not (isinstance(max_episode_steps, (int, np.integer)) and max_episode_steps >= 1):
            raise UserError(f"max_episode_steps = {max_episode_steps!r}: must be an integer >= 1")
        check_settings(obs_mode, action_mode, tension_penalty, random_start, ring_start, reward)
        self.num_envs, self.max_episode_steps = int(num_envs), int(max_episode_steps)
        self.robot = robot if isinstance(robot, Tensegrity) else get_robot(robot)
        self.terrain = terrain_from_spec(terrain) if isinstance(terrain, str) else (terrain or Flat())
        self.world = world or World(physics_dt=stable_physics_dt(self.robot, control_dt))
        self.variant, self.control_dt = variant or Variant(), control_dt
        self.randomize = check_randomize(randomize)
        if "terrain_seed" in self.randomize and not hasattr(self.terrain, "seed"):
            raise UserError(f"randomize['terrain_seed']: the terrain {self.terrain.name} has no seed (use rocky)")
        self.obs_mode, self.random_start, self.render_mode = obs_mode, random_start, render_mode
        self.ring_start, self.reward = bool(ring_start), reward
        h = np.asarray(heading, float)
        self.heading = h / np.linalg.norm(h)
        self.action_mode, self.tension_penalty = action_mode, float(tension_penalty)
        self.params = [SimParams() for _ in range(self.num_envs)]
        sims = [self._simulator(p) for p in self.params]
        self.batch = BatchSimulator(sims, nthread)
        self.rest_limits = lo, hi = sims[0].rest_limits  # (2, n_motors) [m]
        n = sims[0].n_motors
        if action_mode == "normalized":
            self.single_action_space = spaces.Box(-np.ones(n, np.float32), np.ones(n, np.float32), dtype=np.float32)
        else:
            self.single_action_space = spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32)
        low, high = observation_bounds(sims[0].robot, obs_mode)
        self.normalize_obs = bool(normalize_obs)
        self._scale = rl_obs_scale(sims[0].robot, obs_mode) if self.normalize_obs else None
        self.single_observation_space = spaces.Box(*normalized_bounds(low, high, self._scale), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._bounds = (low, high)
        self.noises = None
        if input_noise or dropout:
            scale = observation_range(sims[0].robot, obs_mode)
            self.noises = [ObservationNoise(input_noise, dropout, scale) for _ in range(self.num_envs)]
        self._safe_min = float(np.min(self.batch.layout.safe_tension)) if n else np.inf
        self._rngs: list = [None] * self.num_envs
        self._param_rngs: list = [None] * self.num_envs
        self._clean = np.zeros((self.num_envs, low.size), np.float32)  # noise-free observations
        self.privileged_obs = privileged_obs
        if privileged_obs is not None:
            if privileged_obs not in OBS_MODES:
                raise UserError(f"privileged_obs = {privileged_obs!r}: allowed {OBS_MODES} or None")
            self._priv_bounds = observation_bounds(sims[0].robot, privileged_obs)
            self._priv = np.zeros((self.num_envs, self._priv_bounds[0].size), np.float32)
        self._obs = np.zeros((self.num_envs, low.size), np.float32)
        self._com = np.zeros((self.num_envs, 3))
        self._start = np.zeros((self.num_envs, 2))  # ground position at the episode's start [m]
        self._steps = np.zeros(self.num_envs, int)
        self._autoreset = np.zeros(self.num_envs, bool)
        self._cameras: dict[int, Camera] = {}

    # ---- the sub-environments ----------------------------------------------------------
    def _parts(self, p: SimParams) -> tuple[Tensegrity, Terrain, World, Variant]:
        robot = self.robot if p.stiffness_scale == 1.0 else self.robot.scaled_stiffness(p.stiffness_scale)
        terrain = self.terrain if p.terrain_seed is None else replace(self.terrain, seed=p.terrain_seed)  # type: ignore[arg-type]  # a seeded (rocky) terrain, checked at construction
        world = self.world
        if p.cap_friction is not None:
            world = replace(world, cap_friction=p.cap_friction)
        if p.gravity_scale is not None:
            world = replace(world, gravity_scale=p.gravity_scale)
        variant = self.variant
        if p.mass_scale != 1.0:
            variant = replace(variant, mass_scale=variant.mass_scale * p.mass_scale)
        return robot, terrain, world, variant

    def _simulator(self, p: SimParams) -> Simulator:
        return Simulator(*self._parts(p), self.control_dt)

    def single_kwargs(self, i: int) -> dict:
        """Keyword arguments of the single ``SuperballRollEnv`` that sub-environment ``i`` is, with its
        current parameters (:attr:`params`)."""
        robot, terrain, world, variant = self._parts(self.params[i])
        return dict(robot=robot, terrain=terrain, world=world, variant=variant, control_dt=self.control_dt,
                    obs_mode=self.obs_mode, heading=tuple(self.heading), random_start=self.random_start,
                    ring_start=self.ring_start, reward=self.reward, action_mode=self.action_mode,
                    tension_penalty=self.tension_penalty, normalize_obs=self.normalize_obs,
                    input_noise=self.noises[0].noise if self.noises else 0.0,
                    dropout=self.noises[0].dropout if self.noises else 0.0)  # fmt: skip

    def _draw_params(self, i: int) -> None:
        rng = self._param_rngs[i]
        p: dict[str, Any] = {}  # SimParams field -> its drawn value
        for name, (lo, hi) in self.randomize.items():
            p[name] = int(rng.integers(int(lo), int(hi) + 1)) if name == "terrain_seed" else float(rng.uniform(lo, hi))
        self.params[i] = SimParams(**p)
        self.batch.sims[i] = self._simulator(self.params[i])

    def _reset_one(self, i: int, seed: int | None, options: dict | None) -> dict:
        if seed is not None or self._rngs[i] is None:
            self._rngs[i], _ = seeding.np_random(seed)
            self._param_rngs[i] = np.random.default_rng(None if seed is None else [int(seed), 0x5EED])
        if self.randomize:
            self._draw_params(i)
        rng, sim = self._rngs[i], self.batch.sims[i]
        kwargs = dict(options or {})
        for key, value in start_options(sim.robot, rng, self.random_start, self.ring_start).items():
            kwargs.setdefault(key, value)
        kwargs.setdefault("seed", int(rng.integers(2**31)))
        if self.noises is not None:
            self.noises[i].reset(int(rng.integers(2**31)))
        state = sim.reset(**kwargs)
        self.batch.load(i)
        self._com[i] = state.com
        self._start[i] = state.com[:2]
        self._clean[i] = observe(sim.robot, state, self.obs_mode, self._bounds)
        if self.privileged_obs is not None:
            self._priv[i] = observe(sim.robot, state, self.privileged_obs, self._priv_bounds)
        self._obs[i] = self._noisy(i, self._clean[i])
        self._steps[i] = 0
        self._autoreset[i] = False
        return {"bottom_face": state.bottom_face}

    def _noisy(self, i: int, clean: np.ndarray) -> np.ndarray:
        if self.noises is not None:
            clean = np.clip(self.noises[i](clean), self._bounds[0], self._bounds[1]).astype(np.float32)
        return normalized_obs(clean, self._scale)

    # ---- Gymnasium's vector API ----------------------------------------------------------
    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        seeds: list[int | None]
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise UserError(f"reset(seed=...): {len(seeds)} seeds for {self.num_envs} sub-environments")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        mask = np.ones(self.num_envs, bool) if mask is None else np.asarray(mask, bool)
        faces = np.full(self.num_envs, -1)
        for i in np.flatnonzero(mask):
            faces[i] = self._reset_one(int(i), seeds[i], options)["bottom_face"]
        if self.randomize:
            self.batch.set_models()
        return self._obs.copy(), {"bottom_face": faces, "_bottom_face": mask.copy()}

    def state(self) -> dict[str, Any]:
        """Everything that continues these episodes exactly (:meth:`set_state`), e.g. for a training run resumed
        from a checkpoint: every robot's simulation state and randomised parameters, the random streams of its
        starts, parameters and sensor noise, its observation, reward reference and step count."""
        arrays = {k: getattr(self, k).copy() for k in self._state_arrays()}
        return {"num_envs": self.num_envs, "params": [asdict(p) for p in self.params],
                "rngs": [generator_state(r) for r in self._rngs],
                "param_rngs": [generator_state(r) for r in self._param_rngs],
                "noises": None if self.noises is None else [n.state() for n in self.noises],
                "arrays": arrays, "batch": self.batch.state()}  # fmt: skip

    def set_state(self, state: dict[str, Any]) -> None:
        """Continue from a :meth:`state` of an environment made with the same arguments; a :class:`UserError`
        when it is of another number of robots, observation or noise."""
        if state.get("num_envs") != self.num_envs or (state.get("noises") is None) != (self.noises is None):
            raise UserError(f"environment state of {state.get('num_envs')} robots does not fit this environment "
                            f"of {self.num_envs}, or one has sensor noise and the other not")  # fmt: skip
        for k in self._state_arrays():
            if np.shape(state["arrays"].get(k)) != getattr(self, k).shape:
                raise UserError(f"environment state: {k} of shape {np.shape(state['arrays'].get(k))} does not fit "
                                f"this environment's {getattr(self, k).shape}")  # fmt: skip
        for i in range(self.num_envs):
            self._rngs[i] = generator_from_state(state["rngs"][i], f"environment state, robot {i}")
            self._param_rngs[i] = generator_from_state(state["param_rngs"][i], f"environment state, robot {i}")
            if self.noises is not None:
                self.noises[i].set_state(state["noises"][i])
            params = SimParams(**state["params"][i])
            if params != self.params[i]:
                self.params[i] = params
                self.batch.sims[i] = self._simulator(params)
        if self.randomize:
            self.batch.set_models()
        self.batch.set_state(state["batch"])
        for k in self._state_arrays():
            getattr(self, k)[...] = state["arrays"][k]

    def _state_arrays(self) -> tuple[str, ...]:
        keep = ("_clean", "_obs", "_com", "_start", "_steps", "_autoreset")
        return keep + (("_priv",) if self.privileged_obs is not None else ())

    @property
    def privileged_observation(self) -> np.ndarray:
        """The noise-free observation in mode ``privileged_obs`` of every robot, now (num_envs, d), float32."""
        if self.privileged_obs is None:
            raise UserError("privileged_observation: the env was made without privileged_obs ('full' or 'limited')")
        return self._priv.copy()

    @property
    def motor_position(self) -> np.ndarray:
        """Cable reeled in by each motor relative to nominal [m], (num_envs, n_motors), now."""
        return self.batch.motor_position()

    def targets(self, actions) -> np.ndarray:
        """Rest-length targets [m], (num_envs, n_motors), of a batch of actions."""
        a = np.asarray(actions, float)
        if self.action_mode == "raw":
            return a
        return normalized_targets(a, self.rest_limits)

    def step(self, actions):
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise UserError(f"actions must have shape {self.action_space.shape}, got {actions.shape}")
        n = self.num_envs
        rewards, term, trunc = np.zeros(n), np.zeros(n, bool), np.zeros(n, bool)
        peak, excess, over = np.zeros(n), np.zeros(n), np.zeros(n, int)
        stepped = np.zeros(n, bool)
        unstable = np.full(n, None, object)
        resetting = self._autoreset.copy()
        reset_ids = np.flatnonzero(resetting)
        for i in reset_ids:  # next-step autoreset: this step's action is ignored
            self._reset_one(int(i), None, None)
        if len(reset_ids) and self.randomize:
            self.batch.set_models()
        ids = np.flatnonzero(~resetting)
        if len(ids):
            period = self.batch.step(self.targets(actions[ids]), ids)
            com = self.batch.com(ids)
            readings = (self.batch.node_pos(ids), self.batch.motor_position(ids), self.batch.imu_acc(ids))
            clean = observe_batch(self.robot, *readings, self.obs_mode, self._bounds)
            if self.privileged_obs is not None:
                priv = observe_batch(self.robot, *readings, self.privileged_obs, self._priv_bounds)
            for k, i in enumerate(ids.tolist()):
                stepped[i] = True
                self._steps[i] += 1
                if period.unstable[k] is not None:
                    term[i], unstable[i] = True, period.unstable[k]
                    self._obs[i] = self._noisy(i, self._clean[i])
                else:
                    r = progress(self.reward, self.heading, self._start[i], self._com[i, :2], com[k, :2])
                    peak[i], over[i] = period.peak_tension[k], period.substeps_over[k]
                    if self.tension_penalty and np.isfinite(self._safe_min):
                        excess[i] = max(0.0, peak[i] - self._safe_min)
                        r -= self.tension_penalty * excess[i]
                    rewards[i] = r
                    self._com[i] = com[k]
                    self._clean[i] = clean[k]
                    if self.privileged_obs is not None:
                        self._priv[i] = priv[k]
                    self._obs[i] = self._noisy(i, clean[k])
                trunc[i] = self._steps[i] >= self.max_episode_steps
        self._autoreset = term | trunc
        ok = stepped & (unstable == None)  # noqa: E711 (elementwise on an object array)
        info = {"peak_tension": peak, "_peak_tension": ok, "tension_excess": excess, "_tension_excess": ok,
                "substeps_over_safe": over, "_substeps_over_safe": ok}  # fmt: skip
        if term.any():
            info["unstable"], info["_unstable"] = unstable, term.copy()
        return self._obs.copy(), rewards, term, trunc, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        frames = []
        for i, sim in enumerate(self.batch.sims):
            self.batch.batch.get_data(i, sim.data)
            mujoco.mj_forward(sim.model, sim.data)
            if i not in self._cameras or self._cameras[i].sim is not sim:
                self._cameras[i] = Camera(sim, 480, 360)
            frames.append(self._cameras[i].frame())
        return tuple(frames)

    def close(self, **kwargs):
        for cam in self._cameras.values():
            cam.close()
        self._cameras = {}
