"""Deploy-time policy controllers: replayed targets (:class:`OpenLoop`), the learned MDGPS policy
(:class:`PolicyController`, spec ``policy:FILE``, its file format in :mod:`superball.control.policy_files`) and the
Stable-Baselines3 policy (:class:`RLPolicyController`, spec ``rl:FILE``), with the input noise of Table 6.1.
What a policy reads (normalisation, history) is :mod:`superball.sensors.policy_input`; the evaluation protocol is
:mod:`superball.control.evaluation`.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from superball.choices import OBS_MODES, RL_ALGOS
from superball.control.base import nominal_rest
from superball.control.episode import run_controller
from superball.control.packaged import resolve
from superball.control.policy_files import MLP
from superball.control.safety import safe_wrapper
from superball.errors import UserError
from superball.extras import require
from superball.model.structure import Tensegrity
from superball.sensors.corrupt import ObservationNoise
from superball.sensors.observation import observation_bounds, observation_range, observe
from superball.sensors.policy_input import (
    HISTORY_ACTIONS_BEFORE,
    PolicyInput,
    check_history_actions,
    normalized_action,
    normalized_obs,
    normalized_targets,
    rest_limits,
    rl_obs_scale,
)


class OpenLoop:
    """Replays recorded targets (n, n_motors) step by step: the open-loop mean actions of a policy."""

    open_loop = True

    def __init__(self, targets, dt: float = 0.1):
        self.targets, self.dt = np.asarray(targets, float), dt

    def __call__(self, t: float, state) -> np.ndarray:
        return self.targets[min(int(round(t / self.dt)), len(self.targets) - 1)]

    def reset(self, seed: int | None = None) -> None:
        return None

    @classmethod
    def record(cls, controller, sim, duration: float, reset: dict) -> OpenLoop:
        """The actions of ``controller`` run closed loop on ``sim`` for ``duration`` [s] from ``reset``."""
        recorder = _Recorder(controller)
        run_controller(sim, recorder, duration, reset)
        return cls(recorder.targets, sim.control_dt)


class _Recorder:
    """Runs a controller and keeps every target it returns."""

    open_loop = False

    def __init__(self, controller):
        self.controller, self.targets = controller, []

    def reset(self, seed: int | None = None) -> None:
        self.controller.reset(seed)
        self.targets = []

    def __call__(self, t: float, state) -> np.ndarray:
        self.targets.append(self.controller(t, state))
        return self.targets[-1]


@dataclass
class PolicyController:
    """A learned MDGPS policy as a controller ``(t, state) -> rest-length targets [m]`` (``policy:FILE``).

    Reads the clean observation of ``obs_mode`` from the state (add ``noise`` x range for the
    input-noise conditions of Table 6.1; ``dropout``: each reading is lost with this probability and
    its last value held, as a lost sensor packet) and clips the action to the motors' range."""

    policy: MLP
    robot: Tensegrity
    obs_mode: str
    noise: float = 0.0
    seed: int = 0
    info: dict = field(default_factory=dict)
    dropout: float = 0.0

    open_loop = False

    def __post_init__(self):
        self.bounds = observation_bounds(self.robot, self.obs_mode)
        self.range = observation_range(self.robot, self.obs_mode)
        nominal = nominal_rest(self.robot)
        self.lo = nominal - np.array([c.drive.stroke for c in self.robot.motors])
        self.hi = nominal + np.array([c.drive.extension for c in self.robot.motors])
        self.corrupt = ObservationNoise(self.noise, self.dropout, self.range, self.seed)

    def reset(self, seed: int | None = None) -> None:
        """Restart the input noise (with ``seed``, or the controller's own)."""
        if seed is not None:
            self.seed = seed
        self.corrupt.reset(self.seed)

    def __call__(self, t: float, state) -> np.ndarray:
        o = self.corrupt(observe(self.robot, state, self.obs_mode, self.bounds).astype(float))
        u = self.policy(o[None])[0]
        if not np.isfinite(u).all():
            raise UserError(f"the MDGPS policy's action is not finite at t = {t:.2f} s (overflowing weights?)")
        return np.clip(u, self.lo, self.hi)


def load_policy_controller(path: str | Path, robot, noise: float = 0.0, seed: int = 0, dropout: float = 0.0,
                           safety: str | Path | None = None):  # fmt: skip
    """``policy:FILE``: a policy file from ``superball mdgps train`` for ``robot``; with ``safety`` (a
    database folder from ``superball safety build``) behind the safety layer."""
    ctrl = policy_controller(path, robot, noise, seed, dropout)
    if safety is None:
        return ctrl
    return safe_wrapper(ctrl, robot, safety)


def policy_controller(path, robot, noise, seed, dropout) -> PolicyController:
    pol = MLP.load(resolve(path))
    info = pol.info or {}
    if info.get("kind") != "mdgps":
        raise UserError(f"policy file {path}: no MDGPS metadata (field 'kind'); write it with `superball mdgps train`")
    if info.get("robot") not in (robot.name, None):
        raise UserError(f"policy file {path}: field 'robot' = {info.get('robot')!r}, but the robot is {robot.name}")
    obs_mode = info.get("obs_mode")
    if obs_mode not in OBS_MODES:
        raise UserError(f"policy file {path}: field 'obs_mode' = {obs_mode!r}: allowed {', '.join(OBS_MODES)}")
    n_obs = len(observation_bounds(robot, obs_mode)[0])
    if (pol.obs_dim, pol.act_dim) != (n_obs, len(robot.motors)):
        raise UserError(f"policy file {path}: maps {pol.obs_dim} inputs to {pol.act_dim} actions, but {robot.name} "
                        f"gives {n_obs} inputs in mode {obs_mode} and has {len(robot.motors)} motors")  # fmt: skip
    lo, hi = observation_bounds(robot, obs_mode)
    probe = np.stack([lo, hi, (lo.astype(float) + hi) / 2])
    with np.errstate(all="ignore"):
        finite = np.isfinite(pol(probe)).all()
    if not finite:
        raise UserError(f"policy file {path}: its actions are not finite on the observation range (overflowing "
                        "or damaged weights)")  # fmt: skip
    return PolicyController(pol, robot, obs_mode, noise, seed, info, dropout)


class RLPolicyController:
    """``rl:FILE``: a Stable-Baselines3 policy of ``superball rl train`` (its ``policy.zip`` and the
    ``policy.json`` beside it) as a controller: the observation of its mode (with ``noise`` x range and
    ``dropout``, as Table 6.1's conditions), normalised, its deterministic action, mapped onto rest lengths."""

    open_loop = False

    def __init__(self, path: str | Path, robot: Tensegrity, noise: float = 0.0, seed: int = 0, dropout: float = 0.0):
        path = resolve(path)
        if path.suffix not in (".zip", ".json"):
            raise UserError(f"RL policy {path}: expected the policy.zip (or policy.json) of `superball rl train`")
        zip_path, meta_path = path.with_suffix(".zip"), path.with_suffix(".json")
        try:
            info = json.loads(meta_path.read_text())
            algo, obs_mode = info["algo"], info["obs_mode"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise UserError(f"RL policy {path}: its metadata {meta_path} is missing or unreadable "
                            f"({type(e).__name__}: {e}); write it with `superball rl train`") from None  # fmt: skip
        if algo not in RL_ALGOS:
            raise UserError(f"RL policy {meta_path}: field 'algo' = {algo!r}: allowed {', '.join(RL_ALGOS)}")
        if info.get("robot") not in (robot.name, None):
            raise UserError(
                f"RL policy {meta_path}: field 'robot' = {info.get('robot')!r}, but the robot is {robot.name}"
            )
        sb3 = require("stable_baselines3", "rl")
        try:
            with zipfile.ZipFile(zip_path) as z:
                missing = {"data", "policy.pth"} - set(z.namelist())
            if missing:
                raise UserError(f"RL policy {zip_path}: the archive lacks {', '.join(sorted(missing))}; not a whole "
                                "Stable-Baselines3 file (write it with `superball rl train`)")  # fmt: skip
            self.model = getattr(sb3, algo.upper()).load(str(zip_path), device="cpu")
        except UserError:
            raise
        except Exception as e:  # noqa: BLE001 - SB3 and torch raise many types for a damaged archive
            raise UserError(f"RL policy {zip_path}: not a Stable-Baselines3 {algo.upper()} file "
                            f"({type(e).__name__}: {e})") from None  # fmt: skip
        if self.model.action_space.shape != (len(robot.motors),):
            raise UserError(f"RL policy {zip_path}: {self.model.action_space.shape} actions, but {robot.name} has "
                            f"{len(robot.motors)} motors")  # fmt: skip
        self.robot, self.obs_mode, self.info, self.seed = robot, obs_mode, info, seed
        hist = info.get("history", 0)
        #: the observation set as reported: ``full`` or ``limited`` (the accelerometers alone), with ``+memory<N>``
        #: when the policy also reads its last N observations and commands (command memory is not the thesis's set)
        self.observation_set = obs_mode + (f"+memory{hist}" if isinstance(hist, int) and hist > 0 else "")
        self.bounds = observation_bounds(robot, obs_mode)
        history = info.get("history", 0)
        if not isinstance(history, int) or history < 0:
            raise UserError(f"RL policy {meta_path}: field 'history' = {history!r}: allowed a whole number >= 0")
        self.input = PolicyInput(len(self.bounds[0]), len(robot.motors), history)
        self.history_actions = check_history_actions(
            info.get("history_actions", HISTORY_ACTIONS_BEFORE), f"RL policy {meta_path}: field 'history_actions'"
        )
        if self.model.observation_space.shape != (self.input.size,):
            raise UserError(f"RL policy {zip_path}: inputs {self.model.observation_space.shape}, but {robot.name} "
                            f"gives ({self.input.size},) in mode {obs_mode} with history {history}")  # fmt: skip
        self.scale = rl_obs_scale(robot, obs_mode)
        self.limits = rest_limits(robot)
        self.corrupt = ObservationNoise(noise, dropout, observation_range(robot, obs_mode), seed)

    def reset(self, seed: int | None = None) -> None:
        """Restart the input noise (with ``seed``, or the controller's own) and forget the past inputs."""
        self.corrupt.reset(self.seed if seed is None else seed)
        self.input.reset()

    def __call__(self, t: float, state) -> np.ndarray:
        o = self.corrupt(observe(self.robot, state, self.obs_mode, self.bounds).astype(float))
        o = np.clip(o, self.bounds[0], self.bounds[1])
        x = self.input(normalized_obs(o, self.scale)[None])
        action, _ = self.model.predict(x[0], deterministic=True)
        self.input.acted(action)
        return normalized_targets(action, self.limits)

    def commanded(self, targets: np.ndarray) -> None:
        """Told by a safety layer the rest-length targets (n_motors,) [m] the motors received for the last
        action: a policy of ``history_actions`` ``applied`` remembers them as that action."""
        if self.history_actions == "applied":
            self.input.amend(normalized_action(targets, self.limits)[None])


def load_rl_controller(path: str | Path, robot, noise: float = 0.0, seed: int = 0, dropout: float = 0.0,
                       safety: str | Path | None = None):  # fmt: skip
    """``rl:FILE``, with ``safety`` (a database folder) behind the safety layer."""
    ctrl = RLPolicyController(path, robot, noise, seed, dropout)
    return ctrl if safety is None else safe_wrapper(ctrl, robot, safety)
