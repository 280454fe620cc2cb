"""Reinforcement-learning baselines: Stable-Baselines3 PPO and SAC on the batched ``superball/Roll-v1``.

Stable-Baselines3 (PyTorch, CPU; ``pip install 'superball[rl]'``) because it is the maintained reference
implementation of both algorithms that tensegrity RL work uses, with checkpoints that resume exactly.
The batched environment (:class:`superball.envs.SuperballRollVecEnv`) is adapted to SB3's ``VecEnv``
(SB3's same-step autoreset, ``terminal_observation``, ``TimeLimit.truncated``); observations are
normalised to about [-1, 1] with fixed scales (:func:`~superball.sensors.policy_input.rl_obs_scale`), so a
policy needs no running statistics and runs as the ``rl:FILE`` controller.

Ctrl-C or a SIGTERM stops a run with its checkpoint and policy saved. A run folder holds ``config.json``, ``checkpoint.zip`` (+ ``checkpoint.json``: steps, wall time, the
curve so far), ``curve.csv`` / ``curve.png`` (learning curve), ``policy.zip`` + ``policy.json`` (the
deployable policy) and ``summary.json``; with in-run evaluations (``eval_every``) also ``best_policy.zip`` +
``best_policy.json`` and ``best_eval.json``, the policy of the best evaluation so far.
"""

from __future__ import annotations

import copy
import csv
import json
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
from superball.sensors.policy_input import (
    HISTORY_ACTIONS_BEFORE,
    PolicyInput,
    check_history_actions,
    normalized_action,
    rl_obs_scale,
)
from superball.thesis import MDGPS_FULL_M, MDGPS_LIMITED_M

sb3 = require("stable_baselines3", "rl")
vec_env = require("stable_baselines3.common.vec_env", "rl")
callbacks = require("stable_baselines3.common.callbacks", "rl")
torch = require("torch", "rl")

#: Settings that may change when a run resumes.
#: fewest environment steps between two marks an interrupt may go back to (:meth:`Trainer.mark`)
MARK_EVERY = 256
RESUMABLE = ("steps", "checkpoint_every", "eval_every", "eval_trials")
#: The in-run evaluations start on ``seed + EVAL_SEED_OFFSET``, apart from ``rl eval``'s default seed, so that a
#: policy chosen on them can be checked on trials that did not choose it.
EVAL_SEED_OFFSET = 10_000
#: What a run did before a setting existed, where that is not the setting's default.
PREDATED = {"history_actions": HISTORY_ACTIONS_BEFORE}


class SB3VecEnv(vec_env.VecEnv):  # type: ignore[name-defined]  # SB3, imported through require() for a clear error
    """:class:`SuperballRollVecEnv` (or a wrapper of it, e.g. :class:`superball.envs.SafeActions`) as
    Stable-Baselines3's ``VecEnv``, observations normalised.

    Episode statistics go into ``info["episode"]`` (``r`` return, ``l`` length, ``t`` wall time) at each
    episode end, as SB3's ``Monitor`` writes them, and into :attr:`episodes` (return, length, distance [m]).
    :attr:`sent` holds the actions (num_envs, n_motors) the motors received at the last step (behind a safety layer
    its output, else the actions given); with ``applied`` the input's past actions are those.
    """

    def __init__(self, env, seed: int, history: int = 0, applied: bool = True):
        self.env = env
        space = env.single_observation_space
        self.centre, self.half = rl_obs_scale(env.unwrapped.robot, env.unwrapped.obs_mode)
        low = ((space.low - self.centre) / self.half).astype(np.float32)
        high = ((space.high - self.centre) / self.half).astype(np.float32)
        self.input = PolicyInput(len(low), env.single_action_space.shape[0], history, env.num_envs)
        obs_space = type(space)(*self.input.bounds(low, high), dtype=np.float32)
        super().__init__(env.num_envs, obs_space, env.single_action_space)
        self.next_seed, self.pending, self.sent, self.applied = seed, None, None, applied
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

    def _norm(self, obs):
        return ((obs - self.centre) / self.half).astype(np.float32)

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
    progress bar. Rows, checkpoints and evaluations happen only where a rollout starts: there the weights have
    learnt from every step counted (PPO trains after a rollout, SAC every ``train_freq`` steps), so a
    checkpoint never counts a step it has not learnt from, and each start is marked for an interrupt to go
    back to (:meth:`Trainer.mark`)."""

    def __init__(self, run: Trainer, bar):
        super().__init__()
        s = run.settings
        self.run, self.bar, self._next = run, bar, run.steps_done + s.checkpoint_every
        self._next_eval = run.steps_done + s.eval_every if s.eval_every else None

    def _on_rollout_start(self) -> None:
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
        # SAC starts a rollout every step; a copy of its weights takes 1.8 ms against a 9.3 ms step of 32 robots
        if checkpointed or self.run.marked_at is None or done - self.run.marked_at >= MARK_EVERY:
            self.run.mark()

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.num_timesteps - self.bar.n)
        return True


class Trainer:
    """A resumable training run in ``out`` (see the module docstring)."""

    def __init__(self, settings: RLSettings, out: str | Path):
        self.settings, self.out = settings, Path(out)
        self.curve: list[dict] = []
        self.steps_done, self.wall_before = 0, 0.0
        self.evals: list[dict] = []  # in-run evaluations: steps, mean_m, std_m, peak_tension_N
        self._t0 = time.perf_counter()
        self._mark: tuple | None = None  # the run where the current rollout started (mark)

    def _load_or_start(self):
        env = make_env(self.settings)
        ck, meta = self.out / "checkpoint.zip", self.out / "checkpoint.json"
        state = open_checkpoint(meta, (ck,))
        if state is not None:
            # settings a checkpoint predates take the values the run then had
            saved = {**_jsonable(RLSettings()), **PREDATED, **(state.get("settings") or {})}
            refuse_other_settings(self.out, saved, _jsonable(self.settings), RESUMABLE)
            model = getattr(sb3, self.settings.algo.upper()).load(str(ck), env=env, device="cpu")
            self.curve, self.steps_done, self.wall_before = state["curve"], state["steps"], state["wall_s"]
            self.evals = state.get("evals", [])
            env.resume(**{k: state[k] for k in ("episodes", "commands", "replaced") if k in state})
            return model, env
        model = make_model(self.settings, env)
        if self.settings.init is not None:
            start_from(model, self.settings, env.env.unwrapped.robot)
        if self.settings.start_action == "nominal":
            start_at_nominal(model, env.env.unwrapped)
        return model, env

    @property
    def marked_at(self) -> int | None:
        """The step count of the last :meth:`mark` (None before the first)."""
        return None if self._mark is None else self._mark[1]

    def mark(self) -> None:
        """Remember the run as it is where a rollout starts (weights and optimisers, step count, the env's
        counters, the curve and evaluations so far): what an interrupt goes back to. Marks are at least
        :data:`MARK_EVERY` steps apart (every PPO rollout; every few SAC steps), and at every checkpoint."""
        m = self.model
        self._mark = (copy.deepcopy(m.get_parameters()), m.num_timesteps, m._n_updates, self.env.counters(),
                      len(self.curve), len(self.evals))  # fmt: skip

    def back_to_mark(self) -> None:
        """Undo what happened since the last :meth:`mark` (a rollout cut short, a training pass cut in the
        middle): the checkpoint an interrupt writes then holds only steps the weights have learnt from."""
        if self._mark is None:
            return
        params, steps, updates, counters, n_curve, n_evals = self._mark
        self.model.set_parameters(params, exact_match=True, device="cpu")
        self.model.num_timesteps, self.model._n_updates = steps, updates
        self.env.resume(**counters)
        del self.curve[n_curve:], self.evals[n_evals:]

    def record(self, steps: int) -> None:
        eps = self.env.episodes[-4 * self.settings.envs :]
        ret = float(np.mean([r for r, _ in eps])) if eps else float("nan")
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
        meta = {"settings": _jsonable(self.settings), "steps": steps, "wall_s": self.wall(), "curve": self.curve,
                **self.env.counters(), "evals": self.evals}  # fmt: skip
        commit_checkpoint(
            self.out / "checkpoint.json", meta, {self.out / "checkpoint.zip": lambda tmp: self.model.save(str(tmp))}
        )

    def run(self, progress: bool = True) -> dict:
        self.model, self.env = self._load_or_start()  # robot, terrain and checkpoint checked before anything is written
        self.out.mkdir(parents=True, exist_ok=True)
        write_json(self.out / "config.json", _jsonable(self.settings), indent=2)
        left = self.settings.steps - self.steps_done
        bar = tqdm(total=self.settings.steps, initial=self.steps_done, desc=f"rl {self.settings.algo}", unit="step",
                   disable=not progress, leave=False)  # fmt: skip
        interrupted = False
        # a kill (SIGTERM: a scheduler, `kill`) stops the run as Ctrl-C does: checkpoint and policy saved
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGTERM, _interrupt) if main else None
        try:
            if self.settings.eval_every and self.steps_done == 0 and not self.evals:
                self.evaluate(0)  # the starting policy (e.g. --init's) is the first candidate for best_policy.zip
                self.record(0)
            if left > 0:
                self.model.learn(left, callback=_Progress(self, bar), reset_num_timesteps=self.steps_done == 0)
        except KeyboardInterrupt:
            interrupted = True
            self.back_to_mark()
        finally:
            bar.close()
            if main:
                signal.signal(signal.SIGTERM, previous)
        steps = int(self.model.num_timesteps)
        s = self.settings
        if (
            s.eval_every
            and not interrupted
            and steps > self.steps_done
            and (not self.evals or self.evals[-1]["steps"] != steps)
        ):
            self.evaluate(steps)  # the trained end of the run (in-run evaluations are at rollout starts)
        if not self.curve or self.curve[-1]["steps"] != steps:
            self.record(steps)
        self.checkpoint(steps)
        self.save_policy("policy", steps)
        s = self.settings
        write_curve(self.curve, self.out, f"{s.algo.upper()}, {s.obs_mode} observation, {s.envs} robots", s.episode_s)
        summary = {"steps": steps, "wall_s": round(self.wall(), 1), "episodes": len(self.env.episodes),
                   "final_mean_return_m": self.curve[-1]["mean_return_m"], "interrupted": interrupted,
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


def _interrupt(signum, frame):
    raise KeyboardInterrupt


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
