"""Deploy-time policies: replayed targets (:class:`OpenLoop`), the learned MLP's forward pass
(:class:`MLP`, weights in a ``.npz`` without pickle) and the learned-policy controller
(:class:`PolicyController`, spec ``policy:FILE``) with the input noise of Table 6.1.

The MLP runs in JAX (``pip install 'superball[learning]'``); training it is
:class:`superball.learning.mdgps.global_policy.MLPPolicy`.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from superball.choices import HISTORY_ACTIONS, RL_ALGOS
from superball.control.base import nominal_rest
from superball.control.episode import ring_starts, run_controller
from superball.control.safety import SafeController, safe_wrapper
from superball.errors import UserError
from superball.extras import require
from superball.io.video import VideoWriter
from superball.model import get_robot
from superball.model.structure import Tensegrity
from superball.physics.mjcf import World
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import terrain_from_spec
from superball.sensors.corrupt import ObservationNoise
from superball.sensors.observation import observation_bounds, observation_range, observe


def forward(params, x):
    """The MLP's mean output for inputs ``x`` (B, d): ReLU hidden layers, linear output (JAX)."""
    jnp = require("jax.numpy", "learning")

    for W, b in params[:-1]:
        x = jnp.maximum(x @ W + b, 0.0)
    W, b = params[-1]
    return x @ W + b


@dataclass
class MLP:
    """pi(o) = MLP(o): a learned policy's network, with exploration noise ``sigma`` [action units].

    Inputs and outputs are normalised with ``stats`` (``o_mean``, ``o_std``, ``u_mean``, ``u_std``).

    Args:
        obs_dim / act_dim: input and output sizes; hidden: hidden layer widths.
        sigma: (act_dim,) exploration std; stats: normalisation; info: metadata (robot, observation mode).
    """

    obs_dim: int
    act_dim: int
    hidden: tuple[int, ...] = (64, 64, 64)
    sigma: np.ndarray | None = None
    stats: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        self.params: list = []
        if self.sigma is None:
            self.sigma = np.ones(self.act_dim)

    def _norm(self, Ob):
        s = self.stats
        return (Ob - s["o_mean"]) / s["o_std"] if s else Ob

    def __call__(self, Ob: np.ndarray) -> np.ndarray:
        """Mean actions (B, act_dim) for observations (B, obs_dim)."""
        Ob = np.atleast_2d(np.asarray(Ob, float))
        out = np.asarray(forward(self.params, self._norm(Ob)))
        s = self.stats
        return out * s["u_std"] + s["u_mean"] if s else out

    def save(self, path: str | Path, info: dict | None = None) -> Path:
        """Weights, normalisation and exploration noise as ``.npz`` (no pickle); ``info`` = metadata
        such as the robot and observation mode (read back as ``.info``)."""
        path = Path(path)
        arrays = {f"W{i}": np.asarray(W) for i, (W, _) in enumerate(self.params)}
        arrays.update({f"b{i}": np.asarray(b) for i, (_, b) in enumerate(self.params)})
        arrays.update({f"stat_{k}": v for k, v in self.stats.items()})
        meta = {"obs_dim": self.obs_dim, "act_dim": self.act_dim, "hidden": list(self.hidden),
                "info": info if info is not None else self.info}  # fmt: skip
        with path.open("wb") as f:
            np.savez(f, sigma=self.sigma, meta=np.array(json.dumps(meta)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> MLP:
        """The policy saved at ``path``; a clear error for a missing, truncated or foreign file."""
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                pol = cls(meta["obs_dim"], meta["act_dim"], tuple(meta["hidden"]), sigma=z["sigma"])
                n = len(meta["hidden"]) + 1
                pol.params = [(z[f"W{i}"], z[f"b{i}"]) for i in range(n)]
                pol.stats = {k[5:]: z[k] for k in z.files if k.startswith("stat_")}
                pol.info = meta.get("info", {})
        except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile) as e:
            raise UserError(f"policy file {path}: not an MDGPS policy ({type(e).__name__}: {e})") from None
        return pol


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
        self.lo = nominal - np.array([c.motor.stroke for c in self.robot.motors])
        self.hi = nominal + np.array([c.motor.extension for c in self.robot.motors])
        self.corrupt = ObservationNoise(self.noise, self.dropout, self.range, self.seed)

    def reset(self, seed: int | None = None) -> None:
        """Restart the input noise (with ``seed``, or the controller's own)."""
        if seed is not None:
            self.seed = seed
        self.corrupt.reset(self.seed)

    def __call__(self, t: float, state) -> np.ndarray:
        o = self.corrupt(observe(self.robot, state, self.obs_mode, self.bounds).astype(float))
        return np.clip(self.policy(o[None])[0], self.lo, self.hi)


def load_policy_controller(path: str | Path, robot, noise: float = 0.0, seed: int = 0, dropout: float = 0.0,
                           safety: str | Path | None = None):  # fmt: skip
    """``policy:FILE``: a policy file from ``superball mdgps train`` for ``robot``; with ``safety`` (a
    database folder from ``superball safety build``) behind the safety layer."""
    ctrl = policy_controller(path, robot, noise, seed, dropout)
    if safety is None:
        return ctrl
    return safe_wrapper(ctrl, robot, safety)


def policy_controller(path, robot, noise, seed, dropout) -> PolicyController:
    pol = MLP.load(path)
    info = pol.info or {}
    if info.get("kind") != "mdgps":
        raise UserError(f"policy file {path}: no MDGPS metadata (field 'kind'); write it with `superball mdgps train`")
    if info.get("robot") not in (robot.name, None):
        raise UserError(f"policy file {path}: field 'robot' = {info.get('robot')!r}, but the robot is {robot.name}")
    return PolicyController(pol, robot, info["obs_mode"], noise, seed, info, dropout)


def evaluate_policy(path, robot_name: str, duration: float, trials: int, terrain: str = "flat", gravity: float = 1.0,
                    noise: float = 0.0, open_loop: bool = False, seed: int = 0, safety=None,
                    kind: str | None = None, video: str | Path | None = None) -> dict:  # fmt: skip
    """Distances [m] of ``trials`` runs of ``duration`` [s] from the ring faces in turn (Table 6.1's protocol) of an
    MDGPS policy (``.npz``) or an RL policy (``.zip`` / ``.json`` of ``superball rl train``), told apart by
    ``kind`` (``"mdgps"`` or ``"rl"``; None: by the file's suffix); with ``safety`` (a database folder) behind the safety layer (``replaced``: share of commands swapped).
    With ``video`` (an ``.mp4`` path) the first trial is also rendered offscreen at the control rate (written
    whole or not at all). Returns ``trials`` (one dict per trial) and over them ``mean_m``, ``std_m`` (the
    population standard deviation), ``se_m`` (standard error, ``std_m`` / sqrt(trials)), ``median_m`` [m] and
    ``mean_m_per_min``."""
    robot = get_robot(robot_name)
    sim = Simulator(robot, terrain_from_spec(terrain), World(gravity_scale=gravity))
    out = []
    rl = kind == "rl" if kind else Path(path).suffix in (".zip", ".json")
    load = load_rl_controller if rl else load_policy_controller
    for k, reset in enumerate(ring_starts(sim, trials, seed)):
        policy = load(path, robot, noise=noise, seed=seed + k, safety=safety)
        ctrl = OpenLoop.record(policy, sim, duration, reset) if open_loop else policy
        if video is not None and k == 0:
            r = _filmed(sim, ctrl, duration, reset, Path(video))
        else:
            r = run_controller(sim, ctrl, duration, reset)
        layer = policy if isinstance(policy, SafeController) else None  # its counters are of the closed-loop run
        replaced = layer.replaced / max(layer.calls, 1) if layer else 0.0
        shift = layer.moved_l1 / max(layer.replaced, 1) if layer else 0.0
        out.append({"distance_m": r.distance, "speed_m_per_min": r.speed_m_per_min, "peak_tension_N": r.peak_tension,
                    "faces": len(r.faces) - 1, "error": r.error, "replaced": replaced, "mean_shift_l1_m": shift})  # fmt: skip
    d = np.array([o["distance_m"] for o in out])
    return {
        "trials": out,
        "mean_m": float(d.mean()),
        "std_m": float(d.std()),
        "se_m": float(d.std() / np.sqrt(len(d))),
        "median_m": float(np.median(d)),
        "mean_m_per_min": float(d.mean() / duration * 60),
    }


def _filmed(sim: Simulator, ctrl, duration: float, reset: dict, path: Path):
    """:func:`run_controller` with every control step rendered into ``path`` (via a temporary file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    writer = VideoWriter(tmp, sim, fps=int(round(1 / sim.control_dt)))
    try:
        r = run_controller(sim, ctrl, duration, reset, on_step=writer.capture)
    finally:
        writer.close()
    tmp.replace(path)
    return r


#: Stable-Baselines3 algorithms of ``superball rl train`` (``policy.json``'s ``algo``).


def rl_obs_scale(robot, obs_mode: str) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half range) that an RL policy's observations are normalised with: (o - centre) / half, about
    [-1, 1] (``limited``: 0 and 1 g, the span of a bar-axis reading at rest)."""
    low, high = observation_bounds(robot, obs_mode)
    centre = np.zeros(low.shape) if obs_mode == "limited" else (low.astype(float) + high) / 2
    return centre, observation_range(robot, obs_mode) / 2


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
    stroke = np.array([c.motor.stroke for c in robot.motors])
    ext = np.array([c.motor.extension for c in robot.motors])
    return np.stack([rest - stroke, rest + ext])


#: What a policy with history reads as its past actions (``policy.json`` field ``history_actions``): ``applied``,
#: the commands the motors received, after any safety layer (what the robot's computer sent); ``policy``, the
#: policy's own outputs. Without a safety layer the two are the same.

#: ``history_actions`` of a policy or run written before the field existed.
HISTORY_ACTIONS_BEFORE = "policy"


def check_history_actions(value, where: str) -> str:
    """``value`` if it is one of :data:`HISTORY_ACTIONS`, else a :class:`UserError` naming ``where``."""
    if value not in HISTORY_ACTIONS:
        raise UserError(f"{where} = {value!r}: allowed {', '.join(HISTORY_ACTIONS)}")
    return value


class PolicyInput:
    """What an RL policy reads: its normalised observation and, with ``history`` K > 0, the K observations and
    the K actions before it (memory for a policy whose sensors do not show its own motors, e.g. ``limited``).

    The input of step t is ``[o_t, o_(t-1) .. o_(t-K), a_(t-1) .. a_(t-K)]`` (rows: robots); before an
    episode's start the past is zeros. The same class builds it in training (:mod:`superball.learning.rl`) and in
    :class:`RLPolicyController`, so a policy reads in deployment exactly what it was trained on.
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


class RLPolicyController:
    """``rl:FILE``: a Stable-Baselines3 policy of ``superball rl train`` (its ``policy.zip`` and the
    ``policy.json`` beside it) as a controller: the observation of its mode (with ``noise`` x range and
    ``dropout``, as Table 6.1's conditions), normalised, its deterministic action, mapped onto rest lengths."""

    open_loop = False

    def __init__(self, path: str | Path, robot: Tensegrity, noise: float = 0.0, seed: int = 0, dropout: float = 0.0):
        path = Path(path)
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
            self.model = getattr(sb3, algo.upper()).load(str(zip_path), device="cpu")
        except (OSError, EOFError, KeyError, ValueError, RuntimeError, zipfile.BadZipFile) as e:
            raise UserError(f"RL policy {zip_path}: not a Stable-Baselines3 {algo.upper()} file "
                            f"({type(e).__name__}: {e})") from None  # fmt: skip
        self.robot, self.obs_mode, self.info, self.seed = robot, obs_mode, info, seed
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
        self.centre, self.half = rl_obs_scale(robot, obs_mode)
        self.limits = rest_limits(robot)
        self.corrupt = ObservationNoise(noise, dropout, observation_range(robot, obs_mode), seed)

    def reset(self, seed: int | None = None) -> None:
        """Restart the input noise (with ``seed``, or the controller's own) and forget the past inputs."""
        self.corrupt.reset(self.seed if seed is None else seed)
        self.input.reset()

    def __call__(self, t: float, state) -> np.ndarray:
        o = self.corrupt(observe(self.robot, state, self.obs_mode, self.bounds).astype(float))
        o = np.clip(o, self.bounds[0], self.bounds[1])
        x = self.input(((o - self.centre) / self.half).astype(np.float32)[None])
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
