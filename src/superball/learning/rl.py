"""Reinforcement-learning baselines: Stable-Baselines3 PPO and SAC on the batched ``superball/Roll-v1``.

Stable-Baselines3 (PyTorch, CPU; ``pip install 'superball[rl]'``) because it is the maintained reference
implementation of both algorithms that tensegrity RL work uses, with checkpoints that resume exactly.
The batched environment (:class:`superball.envs.SuperballRollVecEnv`) is adapted to SB3's ``VecEnv``
(SB3's same-step autoreset, ``terminal_observation``, ``TimeLimit.truncated``); observations are
normalised to about [-1, 1] with fixed scales (:func:`~superball.sensors.policy_input.rl_obs_scale`), so a
policy needs no running statistics and runs as the ``rl:FILE`` controller.

Ctrl-C or a SIGTERM stops a run where the next rollout starts (PPO: within one rollout; SAC: within one step),
with a checkpoint of the whole run there, so a run resumed from it (the same command again) gives, bit for bit,
the weights, learning curve and counters of a run never stopped; a second signal stops it at once, and the run
then resumes from its last checkpoint (the steps since are done again, the same way). A kill leaves the last
checkpoint, resumed alike. A run folder holds ``config.json``; the checkpoint ``checkpoint.json`` (steps, wall
time, the curve so far, the SHA-256 of its files), ``checkpoint.zip`` (the learner), ``checkpoint_state.pkl``
(the environments' simulations, episodes and random streams, the random generators) and, for SAC,
``replay_buffer.npz``; ``curve.csv`` / ``curve.png`` (learning curve), ``policy.zip`` + ``policy.json`` (the
deployable policy) and ``summary.json``; with in-run evaluations (``eval_every``) also ``best_policy.zip`` +
``best_policy.json`` and ``best_eval.json``, the policy of the best evaluation so far.
"""

from __future__ import annotations

import csv
import json
import pickle
import random
import shutil
import signal
import threading
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from superball.choices import EXPLORATIONS, RL_ALGOS, START_ACTIONS, STARTS
from superball.control.base import nominal_rest
from superball.control.evaluation import evaluate_policy
from superball.control.policies import RLPolicyController
from superball.envs import SafeActions, StaticTensionPenalty, SuperballRollVecEnv
from superball.errors import UserError
from superball.extras import require
from superball.io.figures import pyplot
from superball.io.runfolder import atomic_write, commit_checkpoint, open_checkpoint, write_json, write_text
from superball.learning.settings import RLSettings
from superball.seeding import generator_state
from superball.sensors.policy_input import (
    HISTORY_ACTIONS_BEFORE,
    PolicyInput,
    check_history_actions,
    normalized_action,
    normalized_bounds,
    normalized_obs,
    rl_obs_scale,
)
from superball.thesis import MDGPS_FULL_M, MDGPS_LIMITED_M

sb3 = require("stable_baselines3", "rl")
vec_env = require("stable_baselines3.common.vec_env", "rl")
callbacks = require("stable_baselines3.common.callbacks", "rl")
torch = require("torch", "rl")

#: torch's intra-op threads while learning: the policy (two layers of 128 or 256) and its minibatches are too small
#: to gain from splitting, and MuJoCo's batch already keeps every core busy stepping the robots. With one thread
#: `rl train` learned 1.2-1.3x faster on 2 cores (``benchmarks/bench_rl_train.py``); it also makes a seed's result
#: independent of the machine's core count.
TORCH_THREADS = 1

#: Settings that may change when a run resumes.
RESUMABLE = ("steps", "checkpoint_every", "eval_every", "eval_trials")
#: The in-run evaluations start on ``seed + EVAL_SEED_OFFSET``, apart from ``rl eval``'s default seed, so that a
#: policy chosen on them can be checked on trials that did not choose it.
EVAL_SEED_OFFSET = 10_000
#: What a run did before a setting existed, where that is not the setting's default.
PREDATED = {"history_actions": HISTORY_ACTIONS_BEFORE}


class SB3VecEnv(vec_env.VecEnv):  # type: ignore[name-defined]  # SB3, imported through require() for a clear error
    """:class:`SuperballRollVecEnv` (or a wrapper of it, e.g. :class:`superball.envs.SafeActions`) as
    Stable-Baselines3's ``VecEnv``, observations normalised (unless the env normalises them, ``normalize_obs``).
    Public: an outside training loop uses it with SB3 as with any ``VecEnv`` (``SB3VecEnv(gym.make_vec(
    "superball/Table61-v1", 16), seed=0)``); ``history`` past observations and actions are appended to each
    observation (:class:`~superball.sensors.policy_input.PolicyInput`).

    Episode statistics go into ``info["episode"]`` (``r`` return, ``l`` length, ``t`` wall time) at each
    episode end, as SB3's ``Monitor`` writes them, and into :attr:`episodes` (return, length, distance [m]).
    :attr:`sent` holds the actions (num_envs, n_motors) the motors received at the last step (behind a safety layer
    its output, else the actions given); with ``applied`` the input's past actions are those.
    """

    def __init__(self, env, seed: int, history: int = 0, applied: bool = True):
        self.env = env
        space = env.single_observation_space
        base = env.unwrapped
        self.scale = None if base.normalize_obs else rl_obs_scale(base.robot, base.obs_mode)  # None: the env does it
        low, high = normalized_bounds(space.low, space.high, self.scale)
        self.input = PolicyInput(len(low), env.single_action_space.shape[0], history, env.num_envs)
        obs_space = type(space)(*self.input.bounds(low, high), dtype=np.float32)
        super().__init__(env.num_envs, obs_space, env.single_action_space)
        self.next_seed, self.pending, self.applied = seed, None, applied
        self.sent: np.ndarray | None = None
        self._ret, self._len = np.zeros(env.num_envs), np.zeros(env.num_envs, int)
        self.episodes: list[tuple[float, int]] = []
        self.commands = self.replaced = 0  # actions sent, and those the safety layer replaced
        self._t0 = time.perf_counter()

    def counters(self) -> dict:
        """What a checkpoint keeps of this env: finished ``episodes`` (return, length), actions sent
        (``commands``) and replaced by the safety layer (``replaced``)."""
        return {"episodes": list(self.episodes), "commands": self.commands, "replaced": self.replaced}

    def resume(self, *, episodes=(), commands: int = 0, replaced: int = 0, next_seed: int | None = None) -> None:
        """Continue from a checkpoint's :meth:`counters` (and, where given, the seed of the next full reset)."""
        self.episodes = [(float(r), int(n)) for r, n in episodes]
        self.commands, self.replaced = int(commands), int(replaced)
        if next_seed is not None:
            self.next_seed = int(next_seed)

    def state(self) -> dict:
        """Everything that continues this env exactly (:meth:`set_state`): the batched env's (and its wrappers')
        :meth:`~superball.envs.SuperballRollVecEnv.state`, the policy input's past, the episodes' running returns
        and lengths, the seed of the next full reset and the :meth:`counters`."""
        return {"env": self.env.state(), "input": self.input.state(), "ret": self._ret.copy(), "len": self._len.copy(),
                "next_seed": self.next_seed, "sent": None if self.sent is None else self.sent.copy(),
                **self.counters()}  # fmt: skip

    def set_state(self, state: dict) -> None:
        """Continue from a :meth:`state` of an env made with the same settings."""
        self.env.set_state(state["env"])
        self.input.set_state(state["input"])
        self._ret[:], self._len[:] = state["ret"], state["len"]
        self.sent = None if state["sent"] is None else np.array(state["sent"], np.float32)
        self.resume(episodes=state["episodes"], commands=state["commands"], replaced=state["replaced"],
                    next_seed=state["next_seed"])  # fmt: skip

    def _norm(self, obs):
        return normalized_obs(obs, self.scale)

    def reset(self):
        obs, _ = self.env.reset(seed=self.next_seed)
        self.next_seed += self.num_envs  # the next full reset draws new episodes
        self._ret[:], self._len[:] = 0.0, 0
        self.input.reset()
        return self.input(self._norm(obs))

    def step_async(self, actions):
        self.pending = np.asarray(actions, np.float32)
        self.input.acted(self.pending)

    def step_wait(self):
        obs, rew, term, trunc, info = self.env.step(self.pending)
        self.sent = np.asarray(info.get("safety_action", self.pending), np.float32)
        if self.applied:
            self.input.amend(self.sent)
        self.commands += self.num_envs
        self.replaced += int(np.sum(info.get("safety_replaced", 0)))
        done = term | trunc
        self._ret += rew
        self._len += 1
        infos = [{} for _ in range(self.num_envs)]
        if done.any():
            final = self.input(self._norm(obs))
            obs, _ = self.env.reset(options={"reset_mask": done})  # SB3's same-step autoreset
            self.input.reset(done)
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = final[i]
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                infos[i]["episode"] = {"r": float(self._ret[i]), "l": int(self._len[i]),
                                       "t": round(time.perf_counter() - self._t0, 6)}  # fmt: skip
                self.episodes.append((float(self._ret[i]), int(self._len[i])))
                self._ret[i], self._len[i] = 0.0, 0
        return self.input(self._norm(obs)), rew.astype(np.float32), done, infos

    def close(self):
        self.env.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.env, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None):
        setattr(self.env, attr_name, value)

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [getattr(self.env, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]


def make_env(s: RLSettings, privileged_obs: str | None = None) -> SB3VecEnv:
    """The batched env of ``s`` as SB3's ``VecEnv`` (with ``privileged_obs``: that observation mode also kept,
    :attr:`superball.envs.SuperballRollVecEnv.privileged_observation`)."""
    steps = int(round(s.episode_s / 0.1))
    if s.start_action not in START_ACTIONS:
        raise UserError(f"start_action = {s.start_action!r}: allowed {', '.join(START_ACTIONS)}")
    if s.start_action != "mid" and s.init is not None:
        raise UserError(f"start_action = {s.start_action!r} with init = {s.init}: a policy that starts from "
                        "another's weights has its own mean action")  # fmt: skip
    if s.starts not in STARTS:
        raise UserError(f"starts = {s.starts!r}: allowed {', '.join(STARTS)}")
    check_history_actions(s.history_actions, "history_actions")
    env: SuperballRollVecEnv | StaticTensionPenalty | SafeActions = SuperballRollVecEnv(s.envs, robot=s.robot, terrain=s.terrain, obs_mode=s.obs_mode,
                              random_start=s.starts == "random", ring_start=s.starts == "ring", reward=s.reward,
                              input_noise=s.noise, tension_penalty=s.tension_penalty, max_episode_steps=steps,
                              randomize=s.randomization(), privileged_obs=privileged_obs)  # fmt: skip
    if s.safety_penalty and s.safety is None:
        raise UserError(f"safety_penalty = {s.safety_penalty}: needs a safety layer (--safety DIR)")
    if s.static_penalty:
        env = StaticTensionPenalty(env, s.static_penalty)
    env = env if s.safety is None else SafeActions(env, s.safety, s.safety_penalty)
    return SB3VecEnv(env, s.seed, s.history, applied=s.history_actions == "applied")


def make_model(s: RLSettings, env: SB3VecEnv):
    """A fresh learner with the hyper-parameters of SB3's locomotion defaults, scaled to ``s.envs``."""
    if s.exploration not in EXPLORATIONS:
        raise UserError(f"exploration = {s.exploration!r}: allowed {', '.join(EXPLORATIONS)}")
    sde = {"use_sde": True, "sde_sample_freq": 4} if s.exploration == "gsde" else {}
    if s.algo == "ppo":
        log_std = -2.0 if sde else -0.5  # gSDE: the scale of the noise weights (the RL Zoo's value)
        n_steps = max(8, min(2048 // s.envs, -(-s.steps // s.envs)))  # a short run: one rollout of its steps
        return sb3.PPO("MlpPolicy", env, n_steps=n_steps, batch_size=min(256, n_steps * s.envs), n_epochs=10,
                       learning_rate=s.learning_rate, gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0,
                       policy_kwargs={"net_arch": [128, 128], "log_std_init": log_std}, seed=s.seed, device="cpu",
                       verbose=0, **sde)  # fmt: skip
    if s.algo == "sac":
        return sb3.SAC("MlpPolicy", env, learning_rate=s.learning_rate, buffer_size=300_000, batch_size=256, gamma=0.99,
                       learning_starts=2_000, train_freq=1, gradient_steps=max(1, s.envs // 8),
                       policy_kwargs={"net_arch": [256, 256], **({"log_std_init": -3.0} if sde else {})},
                       seed=s.seed, device="cpu", verbose=0, **sde)  # fmt: skip
    raise UserError(f"algo = {s.algo!r}: allowed {', '.join(RL_ALGOS)}")


def start_from(model, s: RLSettings, robot) -> None:
    """Load the weights of the policy ``s.init`` into a fresh ``model`` (its optimiser state too), after
    checking that it is a policy of the same algorithm, observation mode, history and exploration for ``robot``."""
    assert s.init is not None, "start_from needs settings with init"
    source = RLPolicyController(s.init, robot)  # checks the files, the robot and the observation size
    info = source.info
    for key, want in (("algo", s.algo), ("obs_mode", s.obs_mode), ("history", s.history)):
        if info.get(key, 0 if key == "history" else None) != want:
            raise UserError(f"--init {s.init}: its {key} is {info.get(key)!r}, this run's {want!r}")
    if bool(getattr(source.model, "use_sde", False)) != (s.exploration == "gsde"):
        raise UserError(f"--init {s.init}: trained with other exploration than {s.exploration!r}")
    try:
        model.set_parameters(source.model.get_parameters(), exact_match=True, device="cpu")
    except (ValueError, RuntimeError, KeyError) as e:
        raise UserError(f"--init {s.init}: its network does not fit this run's ({type(e).__name__}: {e})") from None


def start_at_nominal(model, env) -> np.ndarray:
    """Set the output bias of a fresh ``model``'s policy so that its mean action, for any observation the
    initial weights map near 0, is the action of ``env``'s nominal rest lengths (PPO: the action mean; SAC:
    its tanh-squashed mean, the bias the atanh of the action cut to +-0.95). Returns that action (n_motors,)."""
    target = normalized_action(nominal_rest(env.robot), env.rest_limits).astype(np.float32)
    with torch.no_grad():
        if hasattr(model.policy, "action_net"):  # PPO
            model.policy.action_net.bias.copy_(torch.as_tensor(target))
        else:  # SAC (with gSDE its mean layer is followed by a hard tanh)
            mu = model.policy.actor.mu
            mu = mu if isinstance(mu, torch.nn.Linear) else next(m for m in mu if isinstance(m, torch.nn.Linear))
            mu.bias.copy_(torch.as_tensor(np.arctanh(np.clip(target, -0.95, 0.95)), dtype=torch.float32))
    return target


class _Progress(callbacks.BaseCallback):  # type: ignore[name-defined]  # as SB3VecEnv
    """Learning-curve rows, checkpoints every ``checkpoint_every`` steps, evaluations every ``eval_every``, a
    progress bar, and the stop a signal asks for. All of them happen only where a rollout starts: there the
    weights have learnt from every step counted (PPO trains after a rollout, SAC every ``train_freq`` steps),
    so a checkpoint holds the whole run (:meth:`Trainer.checkpoint`) and a run resumed from it continues as if
    never stopped. A resumed run takes back the random generators' states (and gSDE's noise) at its first
    rollout start, after Stable-Baselines3 has drawn its own."""

    def __init__(self, run: Trainer, bar):
        super().__init__()
        s = run.settings
        self.run, self.bar, self._next = run, bar, run.steps_done + s.checkpoint_every
        self._next_eval = run.steps_done + s.eval_every if s.eval_every else None
        self._stop = False

    def _on_rollout_start(self) -> None:
        self.run.take_back_randomness()
        done = self.num_timesteps
        evaluated = self._next_eval is not None and done >= self._next_eval
        if evaluated:
            self.run.evaluate(done)
            self._next_eval = done + self.run.settings.eval_every
        checkpointed = done >= self._next or evaluated
        if checkpointed:
            self.run.record(done)
            self.run.checkpoint(done)
            self._next = done + self.run.settings.checkpoint_every
        if self.run.stop_requested:  # no curve row here: the curve is that of a run never stopped
            if not checkpointed:
                self.run.checkpoint(done)
            self.run.stopped_at, self._stop = done, True

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.num_timesteps - self.bar.n)
        return not self._stop


class Trainer:
    """A resumable training run in ``out`` (see the module docstring)."""

    def __init__(self, settings: RLSettings, out: str | Path):
        self.settings, self.out = settings, Path(out)
        self.curve: list[dict] = []
        self.steps_done, self.wall_before = 0, 0.0
        self.evals: list[dict] = []  # in-run evaluations: steps, mean_m, std_m, peak_tension_N
        self._t0 = time.perf_counter()
        self.stop_requested = False  # a signal asked to stop where the next rollout starts
        self.stopped_at: int | None = None  # the step count where it stopped
        self.committed: dict | None = None  # the last checkpoint's metadata (on disk)
        self._randomness: dict | None = None  # a resumed run's random generators, taken back at its first rollout

    def _files(self) -> tuple[Path, Path, Path]:
        return self.out / "checkpoint.zip", self.out / "checkpoint_state.pkl", self.out / "replay_buffer.npz"

    def _load_or_start(self):
        env = make_env(self.settings)
        (ck, run_state, buffer), meta = self._files(), self.out / "checkpoint.json"
        state = open_checkpoint(meta, (ck, run_state, buffer))
        if state is not None:
            # settings a checkpoint predates take the values the run then had
            saved = {**_jsonable(RLSettings()), **PREDATED, **(state.get("settings") or {})}
            refuse_other_settings(self.out, saved, _jsonable(self.settings), RESUMABLE)
            whole = run_state.exists()  # a checkpoint of the whole run (else weights and counters only)
            model = getattr(sb3, self.settings.algo.upper()).load(str(ck), env=env, device="cpu", force_reset=not whole)
            self.curve, self.steps_done, self.wall_before = state["curve"], state["steps"], state["wall_s"]
            self.evals, self.committed = state.get("evals", []), state
            if whole:
                kept = _read_state(run_state)
                env.set_state(kept["env"])
                self._randomness = {"rng": kept["rng"], "sde": kept["sde"]}
                if buffer.exists():
                    _set_replay_buffer(model.replay_buffer, buffer)
            else:
                tqdm.write(f"{self.out}: a checkpoint of weights and counters only; the run goes on with new episodes")
                env.resume(**{k: state[k] for k in ("episodes", "commands", "replaced") if k in state})
            return model, env
        model = make_model(self.settings, env)
        if self.settings.init is not None:
            start_from(model, self.settings, env.env.unwrapped.robot)
        if self.settings.start_action == "nominal":
            start_at_nominal(model, env.env.unwrapped)
        return model, env

    def take_back_randomness(self) -> None:
        """At a resumed run's first rollout start: put back the random generators (PyTorch's, NumPy's, Python's,
        the action space's) and gSDE's exploration noise as the checkpoint had them there."""
        if self._randomness is None:
            return
        _set_randomness(self.model, self._randomness["rng"], self._randomness["sde"])
        self._randomness = None

    def mean_return(self) -> float:
        """Mean return [m] of the last 4 x envs finished episodes (NaN before the first)."""
        return _mean_return(self.env.episodes, self.settings.envs)

    def record(self, steps: int) -> None:
        ret = self.mean_return()
        self.curve.append({"steps": steps, "wall_s": round(self.wall(), 2), "episodes": len(self.env.episodes),
                           "mean_return_m": ret, "m_per_60s": ret / self.settings.episode_s * 60,
                           "safety_replaced": self.env.replaced / max(self.env.commands, 1),
                           "eval_m": self.evals[-1]["mean_m"] if self.evals and self.evals[-1]["steps"] == steps
                           else float("nan")})  # fmt: skip

    def wall(self) -> float:
        return self.wall_before + time.perf_counter() - self._t0

    def policy_info(self, steps: int) -> dict:
        """The ``policy.json`` of the current policy."""
        s = self.settings
        return {"kind": "rl", "algo": s.algo, "obs_mode": s.obs_mode, "robot": self.env.env.unwrapped.robot.name,
                "action_mode": "normalized", "steps": steps, "input_noise": s.noise, "trained_behind_safety": s.safety,
                "init": s.init, "history": s.history, "history_actions": s.history_actions}  # fmt: skip

    def save_policy(self, stem: str, steps: int) -> Path:
        return save_policy(self.model, self.out, stem, self.policy_info(steps))

    def evaluate(self, steps: int) -> dict:
        """Evaluate the current policy as ``rl eval`` does (see :class:`RLSettings`, ``eval_every``), keeping the
        best (:func:`evaluate_and_keep`)."""
        s = self.settings
        return evaluate_and_keep(self.model, self.policy_info(steps), self.out, self.evals, steps, robot=s.robot,
                                 episode_s=s.episode_s, trials=s.eval_trials, terrain=s.terrain, noise=s.noise,
                                 seed=s.seed + EVAL_SEED_OFFSET, safety=s.safety)  # fmt: skip

    def checkpoint(self, steps: int) -> None:
        """Commit the whole run where a rollout starts: the learner (weights, optimisers, counters, its last
        observation), SAC's replay buffer, the env's :meth:`SB3VecEnv.state` and the random generators."""
        meta = {"settings": _jsonable(self.settings), "steps": steps, "wall_s": self.wall(), "curve": self.curve,
                **self.env.counters(), "evals": self.evals}  # fmt: skip
        ck, run_state, buffer = self._files()
        kept = {"env": self.env.state(), "rng": _randomness(self.model), "sde": _sde_noise(self.model)}
        files = {ck: lambda tmp: self.model.save(str(tmp)), run_state: lambda tmp: _write_state(tmp, kept)}
        if getattr(self.model, "replay_buffer", None) is not None:
            files[buffer] = lambda tmp: _write_replay_buffer(self.model.replay_buffer, tmp)
        commit_checkpoint(self.out / "checkpoint.json", meta, files)
        self.committed = meta

    def _on_signal(self, signum, frame) -> None:
        """The first SIGINT or SIGTERM asks the run to stop where the next rollout starts, with a checkpoint
        there; the second stops it at once (:class:`KeyboardInterrupt`)."""
        if self.stop_requested:
            raise KeyboardInterrupt
        self.stop_requested = True
        rollout = getattr(self.model, "n_steps", 1) * self.model.n_envs  # PPO: n_steps per robot; SAC: one step
        tqdm.write(f"rl train: stopping where the next rollout starts (at most {rollout} steps away), with a "
                   "checkpoint there; signal again to stop at once and resume from the last checkpoint")  # fmt: skip

    def _stopped_at_once(self) -> dict:
        """The summary of a run stopped at once: what stands is the last checkpoint on disk (its policy is
        copied to ``policy.zip``); the steps after it are lost."""
        state = self.committed
        steps = 0 if state is None else int(state["steps"])
        summary = {"steps": steps, "wall_s": round(self.wall(), 1), "interrupted": True, "stopped": "at once",
                   "episodes": 0 if state is None else len(state["episodes"]),
                   "final_mean_return_m": _mean_return(state["episodes"] if state else [], self.settings.envs),
                   "policy": None}  # fmt: skip
        if state is not None:
            atomic_write(self.out / "policy.zip", lambda tmp: shutil.copyfile(self._files()[0], tmp))
            write_json(self.out / "policy.json", self.policy_info(steps))
            summary["policy"] = str(self.out / "policy.zip")
        write_json(self.out / "summary.json", summary, indent=2)
        return summary

    def run(self, progress: bool = True) -> dict:
        self.model, self.env = self._load_or_start()  # robot, terrain and checkpoint checked before anything is written
        self.out.mkdir(parents=True, exist_ok=True)
        write_json(self.out / "config.json", _jsonable(self.settings), indent=2)
        left = self.settings.steps - self.steps_done
        bar = tqdm(total=self.settings.steps, initial=self.steps_done, desc=f"rl {self.settings.algo}", unit="step",
                   disable=not progress, leave=False)  # fmt: skip
        # Ctrl-C and a kill (SIGTERM: a scheduler, `kill`) stop the run where the next rollout starts, whole
        main = threading.current_thread() is threading.main_thread()
        previous = {sig: signal.signal(sig, self._on_signal) for sig in (signal.SIGINT, signal.SIGTERM)} if main else {}
        try:
            if self.settings.eval_every and self.steps_done == 0 and not self.evals:
                self.evaluate(0)  # the starting policy (e.g. --init's) is the first candidate for best_policy.zip
                self.record(0)
            if left > 0:
                threads = torch.get_num_threads()
                torch.set_num_threads(TORCH_THREADS)
                try:
                    self.model.learn(left, callback=_Progress(self, bar), reset_num_timesteps=self.steps_done == 0)
                finally:
                    torch.set_num_threads(threads)
        except KeyboardInterrupt:
            return self._stopped_at_once()
        finally:
            bar.close()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        interrupted = self.stopped_at is not None
        steps = int(self.model.num_timesteps) if self.stopped_at is None else self.stopped_at
        s = self.settings
        if not interrupted:
            if s.eval_every and steps > self.steps_done and (not self.evals or self.evals[-1]["steps"] != steps):
                self.evaluate(steps)  # the trained end of the run (in-run evaluations are at rollout starts)
            if not self.curve or self.curve[-1]["steps"] != steps:
                self.record(steps)
            self.checkpoint(steps)
        self.save_policy("policy", steps)
        s = self.settings
        write_curve(self.curve, self.out, f"{s.algo.upper()}, {s.obs_mode} observation, {s.envs} robots", s.episode_s)
        summary = {"steps": steps, "wall_s": round(self.wall(), 1), "episodes": len(self.env.episodes),
                   "final_mean_return_m": self.mean_return(), "interrupted": interrupted,
                   "policy": str(self.out / "policy.zip")}  # fmt: skip
        if self.evals:
            best = max(self.evals, key=lambda e: e["mean_m"])
            summary["best_eval"] = best
            summary["best_policy"] = str(self.out / "best_policy.zip")
        write_json(self.out / "summary.json", summary, indent=2)
        return summary


def refuse_other_settings(out: Path, saved: dict, now: dict, resumable: tuple[str, ...]) -> None:
    """Refuse to resume the checkpoint in ``out`` of ``saved`` settings with ``now``'s, naming the settings that
    differ; those in ``resumable`` may change (a run may be extended or checkpointed more or less often)."""
    saved, now = (
        {k: v for k, v in saved.items() if k not in resumable},
        {k: v for k, v in now.items() if k not in resumable},
    )
    if saved != now:
        diff = sorted(k for k in set(saved) | set(now) if saved.get(k) != now.get(k))
        raise UserError(f"{out}: a checkpoint of other settings is there ({', '.join(diff)} differ); use another --out")


def save_policy(model, out: Path, stem: str, info: dict) -> Path:
    """Write ``model`` as ``out/stem.zip`` and ``info`` as ``out/stem.json`` (each through a temporary file)."""
    atomic_write(out / f"{stem}.zip", lambda tmp: model.save(str(tmp)))
    write_json(out / f"{stem}.json", info)
    return out / f"{stem}.zip"


def evaluate_and_keep(model, info: dict, out: Path, evals: list[dict], steps: int, *, robot: str, episode_s: float,
                      trials: int, terrain: str, noise: float, seed: int, safety: str | None) -> dict:  # fmt: skip
    """Evaluate ``model`` as ``rl eval`` does (:func:`~superball.control.evaluation.evaluate_policy`: ``trials`` of
    ``episode_s`` [s] from the ring faces, deterministic); keep it as ``out/best_policy.zip`` (+ ``.json``,
    ``best_eval.json``) if its mean distance beats every row of ``evals``, to which its row (steps, mean_m, std_m
    [m], peak_tension_N) is appended and returned."""
    path = save_policy(model, out, "eval_policy", info)
    res = evaluate_policy(
        path, robot, episode_s, trials, terrain=terrain, noise=noise, seed=seed, safety=safety, kind="rl"
    )
    row = {"steps": steps, "mean_m": res["mean_m"], "std_m": res["std_m"],
           "peak_tension_N": max(t["peak_tension_N"] for t in res["trials"])}  # fmt: skip
    best = all(row["mean_m"] > e["mean_m"] for e in evals)
    for ext in ("zip", "json"):
        if best:
            (out / f"eval_policy.{ext}").replace(out / f"best_policy.{ext}")
        else:
            (out / f"eval_policy.{ext}").unlink()
    if best:
        write_json(out / "best_eval.json", {**row, "trials": res["trials"]}, indent=2)
    evals.append(row)
    return row


def _mean_return(episodes, envs: int) -> float:
    """Mean return [m] of the last 4 x ``envs`` of ``episodes`` (return, length) (NaN for none)."""
    eps = list(episodes)[-4 * envs :]
    return float(np.mean([r for r, _ in eps])) if eps else float("nan")


def _randomness(model) -> dict:
    """The random generators a learner draws from: PyTorch's, NumPy's and Python's global ones, and its action
    space's (SAC's random warm-up actions)."""
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate(),
            "action_space": generator_state(model.action_space.np_random)}  # fmt: skip


def _sde_noise(model) -> dict | None:
    """gSDE's current exploration noise (the matrices drawn where the rollout started), None without gSDE."""
    dist = _sde_distribution(model)
    if dist is None or getattr(dist, "exploration_mat", None) is None:
        return None
    return {"exploration_mat": dist.exploration_mat.detach().clone(),
            "exploration_matrices": dist.exploration_matrices.detach().clone()}  # fmt: skip


def _sde_distribution(model):
    if not getattr(model, "use_sde", False):
        return None
    policy = model.actor if hasattr(model, "actor") else model.policy
    return policy.action_dist


def _set_randomness(model, rng: dict, sde: dict | None) -> None:
    torch.set_rng_state(rng["torch"])
    np.random.set_state(rng["numpy"])
    random.setstate(rng["python"])
    model.action_space.np_random.bit_generator.state = rng["action_space"]
    dist = _sde_distribution(model)
    if sde is not None and dist is not None:
        dist.exploration_mat, dist.exploration_matrices = sde["exploration_mat"], sde["exploration_matrices"]


def _write_state(path: Path, kept: dict) -> None:
    with open(path, "wb") as f:
        pickle.dump(kept, f, protocol=pickle.HIGHEST_PROTOCOL)


def _read_state(path: Path) -> dict:
    """A checkpoint's ``checkpoint_state.pkl`` (its SHA-256 checked by :func:`open_checkpoint`)."""
    try:
        with open(path, "rb") as f:
            kept = pickle.load(f)
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as e:
        raise UserError(f"{path}: unreadable ({type(e).__name__}: {e}); use another --out") from None
    if not (isinstance(kept, dict) and {"env", "rng", "sde"} <= set(kept)):
        raise UserError(f"{path}: not a run state (needs env, rng, sde); use another --out")
    return kept


#: a replay buffer's arrays a checkpoint keeps (the filled rows)
_BUFFER = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def _write_replay_buffer(buf, path: Path) -> None:
    """The filled rows of a Stable-Baselines3 ``ReplayBuffer`` and its position, as ``.npz``."""
    rows = buf.buffer_size if buf.full else buf.pos
    arrays = {k: getattr(buf, k)[:rows] for k in _BUFFER if getattr(buf, k, None) is not None}
    with open(path, "wb") as f:
        np.savez(f, pos=buf.pos, full=buf.full, **arrays)


def _set_replay_buffer(buf, path: Path) -> None:
    with np.load(path) as z:
        for k in _BUFFER:
            if k in z.files:
                rows = z[k]
                if rows.shape[1:] != getattr(buf, k).shape[1:] or len(rows) > len(getattr(buf, k)):
                    raise UserError(f"{path}: {k} of shape {rows.shape} does not fit this run's replay buffer")
                getattr(buf, k)[: len(rows)] = rows
        buf.pos, buf.full = int(z["pos"]), bool(z["full"])


def _jsonable(s: RLSettings) -> dict:
    """The settings as saved with a run: the randomisation as parameter -> [low, high]."""
    return json.loads(json.dumps({**asdict(s), "randomize": s.randomization()}))


def write_curve(curve: list[dict], out: Path, title: str, episode_s: float = 60.0) -> None:
    """Write ``curve`` (rows with ``steps``, ``m_per_60s`` and optionally ``eval_m`` [m]) as ``out/curve.csv``
    and ``out/curve.png``."""
    if not curve:
        return
    keys = list(dict.fromkeys(k for r in curve for k in r))  # rows of a resumed run may predate a column
    lines = [",".join(keys)] + [",".join(str(r.get(k, float("nan"))) for k in keys) for r in curve]
    write_text(out / "curve.csv", "\n".join(lines) + "\n")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    ax.plot([r["steps"] for r in curve], [r["m_per_60s"] for r in curve], marker="o", label="mean episode return")
    ev = [(r["steps"], r["eval_m"] / episode_s * 60) for r in curve if np.isfinite(r.get("eval_m", np.nan))]
    if ev:
        ax.plot(*zip(*ev), marker="s", label="evaluation (deterministic, ring faces)")
    for y, name in ((MDGPS_FULL_M, "MDGPS full (thesis)"), (MDGPS_LIMITED_M, "MDGPS limited (thesis)")):
        ax.axhline(y, ls="--", lw=1, color="gray")
        ax.text(0.01, y, name, va="bottom", fontsize=8, color="gray", transform=ax.get_yaxis_transform())
    ax.set(xlabel="environment steps (0.1 s each)", ylabel="forward progress [m per 60 s]",
           title=f"Learning curve: {title}")  # fmt: skip
    ax.legend(loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    atomic_write(out / "curve.png", lambda tmp: fig.savefig(tmp, format="png"))
    plt.close(fig)


def read_curve(path: str | Path) -> list[dict]:
    """The rows of a ``curve.csv``."""
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
