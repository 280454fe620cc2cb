"""Teacher-student distillation (DAgger) of an RL policy into one that reads other sensors.

A teacher policy of ``superball rl train`` that reads one observation (e.g. ``full``: motor positions and bar
angles) is imitated by a student that reads another (e.g. ``limited``: the 12 bar-axis accelerations) with
memory (``history``). This is the structure of the thesis's MDGPS (§6.3.3), whose local policies act on the full
state and whose global policy learns from them to act on the accelerometers alone; here the teacher is an RL
policy trained from scratch (no hand-engineered gait), and the student is trained by DAgger (Ross, Gordon and
Bagnell 2011):

1. iteration 0 rolls the teacher out, every later iteration the student (``envs`` robots, one episode each);
2. every state visited is labelled with the teacher's deterministic action on its own (noise-free) observation;
3. the labels of all iterations are pooled, and the student's mean action is fitted to them (least squares).

Behind a safety layer (``safety``) both run behind it; the labels are the teacher's commands before the layer,
as the student's outputs will be. The student is a Stable-Baselines3 PPO policy (gSDE), so it runs as
``rl:FILE``, in ``rl eval`` and ``table61 --policy-rl``, and ``rl train --init`` fine-tunes it.

A run folder holds ``config.json``, ``checkpoint.zip`` + ``checkpoint.json`` + ``dataset.npz`` (after every
iteration; the same command resumes), ``curve.csv`` / ``curve.png``, ``policy.zip`` + ``policy.json``,
``best_policy.zip`` (the best in-run evaluation, seed ``seed + EVAL_SEED_OFFSET``) and ``summary.json``.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from superball.choices import OBS_MODES, STARTS
from superball.control.policies import RLPolicyController
from superball.errors import UserError
from superball.extras import require
from superball.io.runfolder import commit_checkpoint, open_checkpoint, write_json
from superball.learning.rl import (
    EVAL_SEED_OFFSET,
    PREDATED,
    evaluate_and_keep,
    make_env,
    make_model,
    refuse_other_settings,
    save_policy,
    write_curve,
)
from superball.learning.settings import DistillSettings
from superball.model import get_robot
from superball.sensors.policy_input import PolicyInput, normalized_obs, rl_obs_scale

torch = require("torch", "rl")


#: Settings that may change when a run resumes.
RESUMABLE = ("iterations", "eval_trials")


class Teacher:
    """The teacher policy acting on ``n`` robots from their privileged (noise-free) observations (a teacher with
    history reads, as its past actions, the actions taken: its own in iteration 0, the student's after; as the
    motors received them, after the safety layer, if its ``history_actions`` is ``applied``)."""

    def __init__(self, path: str, robot, n: int):
        ctrl = RLPolicyController(path, robot)  # checks the files, the robot and the input size
        self.model, self.obs_mode = ctrl.model, ctrl.obs_mode
        self.scale = rl_obs_scale(robot, ctrl.obs_mode)
        self.input = PolicyInput(ctrl.input.n_obs, ctrl.input.n_act, ctrl.input.history, n)
        self.applied = ctrl.history_actions == "applied"

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions (n, n_motors) in [-1, 1] on the clean observations ``obs`` (n, d)."""
        a, _ = self.model.predict(self.input(normalized_obs(obs, self.scale)), deterministic=True)
        return np.clip(a, -1.0, 1.0).astype(np.float32)


def fit(model, x: np.ndarray, y: np.ndarray, epochs: int, batch_size: int, learning_rate: float, seed: int) -> float:
    """Fit the mean action of SB3 ``model``'s policy to ``y`` (N, n_motors) on inputs ``x`` (N, d) by Adam on the
    mean squared error; returns the error over all of ``x`` after the fit."""
    policy = model.policy
    params = [p for name, p in policy.named_parameters() if "value" not in name and name != "log_std"]
    opt = torch.optim.Adam(params, lr=learning_rate)
    gen = torch.Generator().manual_seed(seed)
    xt, yt = torch.as_tensor(x), torch.as_tensor(y)

    def mean_action(xb):
        return policy.get_distribution(xb).distribution.mean

    policy.set_training_mode(True)
    for _ in range(epochs):
        for idx in torch.randperm(len(xt), generator=gen).split(batch_size):
            loss = torch.mean((mean_action(xt[idx]) - yt[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
    policy.set_training_mode(False)
    with torch.no_grad():
        return float(np.mean([torch.mean((mean_action(xb) - yb) ** 2).item() for xb, yb in
                              zip(xt.split(8192), yt.split(8192))]))  # fmt: skip


class Distiller:
    """A resumable distillation run in ``out`` (see the module docstring)."""

    def __init__(self, settings: DistillSettings, out: str | Path):
        s = settings
        if not s.teacher:
            raise UserError("teacher: name the policy.zip of an rl train run to distil")
        if s.obs_mode not in OBS_MODES:
            raise UserError(f"obs_mode = {s.obs_mode!r}: allowed {', '.join(OBS_MODES)}")
        if s.starts not in STARTS:
            raise UserError(f"starts = {s.starts!r}: allowed {', '.join(STARTS)}")
        for name in ("iterations", "envs", "epochs", "batch_size", "eval_trials"):
            if not (isinstance(getattr(s, name), int) and getattr(s, name) >= 1):
                raise UserError(f"{name} = {getattr(s, name)!r}: must be a whole number >= 1")
        self.settings, self.out = settings, Path(out)
        self.curve: list[dict] = []
        self.evals: list[dict] = []
        self.iteration, self.wall_before = 0, 0.0
        self.x: np.ndarray | None = None  # every label so far: inputs and the teacher's actions
        self.y: np.ndarray | None = None
        self._t0 = time.perf_counter()

    def _setup(self):
        s = self.settings
        robot = get_robot(s.robot)
        teacher = Teacher(s.teacher, robot, s.envs)
        env = make_env(s.student(), privileged_obs=teacher.obs_mode)
        model = make_model(s.student(), env)
        self.robot_name = robot.name
        ck, meta = self.out / "checkpoint.zip", self.out / "checkpoint.json"
        state = open_checkpoint(meta, (ck, self.out / "dataset.npz"))
        if state is not None:
            refuse_other_settings(
                self.out, {**_jsonable(DistillSettings()), **PREDATED, **state["settings"]}, _jsonable(s), RESUMABLE
            )
            model.set_parameters(str(ck), exact_match=True, device="cpu")
            with np.load(self.out / "dataset.npz") as d:
                self.x, self.y = d["x"], d["y"]
            self.iteration, self.wall_before = state["iteration"], state["wall_s"]
            self.curve, self.evals = state["curve"], state["evals"]
            env.resume(next_seed=state["next_seed"])
        return teacher, env, model

    def wall(self) -> float:
        return self.wall_before + time.perf_counter() - self._t0

    def rollout(self, teacher: Teacher, env, model, by_teacher: bool) -> tuple[np.ndarray, np.ndarray, float]:
        """One episode of every robot, driven by the teacher or the student: (student inputs (N, d), teacher
        labels (N, n_motors), mean distance per episode [m])."""
        raw = env.env.unwrapped
        x = env.reset()
        teacher.input.reset()
        xs, ys = [], []
        start = len(env.episodes)
        for _ in range(raw.max_episode_steps):
            label = teacher(raw.privileged_observation)
            xs.append(x)
            ys.append(label)
            act = label if by_teacher else np.clip(model.predict(x, deterministic=True)[0], -1, 1).astype(np.float32)
            teacher.input.acted(act)
            env.step_async(act)
            x, _, done, _ = env.step_wait()
            if teacher.applied:
                teacher.input.amend(env.sent)
            teacher.input.reset(done)
        eps = env.episodes[start:]
        return np.concatenate(xs), np.concatenate(ys), float(np.mean([r for r, _ in eps])) if eps else float("nan")

    def policy_info(self) -> dict:
        s = self.settings
        return {"kind": "rl", "algo": "ppo", "obs_mode": s.obs_mode, "robot": self.robot_name,
                "action_mode": "normalized", "steps": self.iteration * s.envs * round(s.episode_s / 0.1),
                "input_noise": s.noise, "trained_behind_safety": s.safety, "init": None, "history": s.history,
                "history_actions": s.history_actions,
                "distilled_from": s.teacher, "iterations": self.iteration}  # fmt: skip

    def checkpoint(self, model, env) -> None:
        assert self.x is not None and self.y is not None, "a checkpoint follows a fit"
        x, y = self.x, self.y
        meta = {"settings": _jsonable(self.settings), "iteration": self.iteration, "wall_s": self.wall(),
                "curve": self.curve, "evals": self.evals, "next_seed": env.next_seed}  # fmt: skip
        commit_checkpoint(self.out / "checkpoint.json", meta, {
            self.out / "dataset.npz": lambda tmp: np.savez(tmp, x=x, y=y),
            self.out / "checkpoint.zip": lambda tmp: model.save(str(tmp))})  # fmt: skip

    def run(self, progress: bool = True) -> dict:
        s = self.settings
        teacher, env, model = self._setup()  # files, robot and checkpoint checked before anything is written
        self.out.mkdir(parents=True, exist_ok=True)
        write_json(self.out / "config.json", _jsonable(s), indent=2)
        bar = tqdm(total=s.iterations, initial=self.iteration, desc="distil", unit="iteration", disable=not progress,
                   leave=False)  # fmt: skip
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGTERM, _interrupt) if main else None
        interrupted = False
        try:
            while self.iteration < s.iterations:
                x, y, dist = self.rollout(teacher, env, model, by_teacher=self.iteration == 0)
                self.x = x if self.x is None else np.concatenate([self.x, x])
                self.y = y if self.y is None else np.concatenate([self.y, y])
                mse = fit(model, self.x, self.y, s.epochs, s.batch_size, s.learning_rate, s.seed + self.iteration)
                self.iteration += 1
                steps = self.policy_info()["steps"]
                row = evaluate_and_keep(model, self.policy_info(), self.out, self.evals, steps, robot=s.robot,
                                        episode_s=s.episode_s, trials=s.eval_trials, terrain=s.terrain, noise=s.noise,
                                        seed=s.seed + EVAL_SEED_OFFSET, safety=s.safety)  # fmt: skip
                self.curve.append({"steps": steps, "wall_s": round(self.wall(), 2), "iteration": self.iteration,
                                   "samples": len(self.x), "fit_mse": mse, "mean_return_m": dist,
                                   "m_per_60s": dist / s.episode_s * 60, "eval_m": row["mean_m"]})  # fmt: skip
                self.checkpoint(model, env)
                bar.update(1)
        except KeyboardInterrupt:  # back to the last checkpoint: its student, counters, curve and evaluations
            interrupted = True
            state = open_checkpoint(
                self.out / "checkpoint.json", (self.out / "checkpoint.zip", self.out / "dataset.npz")
            )
            if state is not None:
                model.set_parameters(str(self.out / "checkpoint.zip"), exact_match=True, device="cpu")
                self.iteration, self.curve, self.evals = state["iteration"], state["curve"], state["evals"]
            else:
                self.iteration, self.curve, self.evals = 0, [], []
        finally:
            bar.close()
            if main:
                signal.signal(signal.SIGTERM, previous)
        save_policy(model, self.out, "policy", self.policy_info())
        write_curve(self.curve, self.out, f"DAgger student, {s.obs_mode} observation, history {s.history}", s.episode_s)
        samples = self.curve[-1]["samples"] if self.curve else 0  # those of the whole iterations
        summary = {"iterations": self.iteration, "samples": samples,
                   "wall_s": round(self.wall(), 1), "interrupted": interrupted, "policy": str(self.out / "policy.zip")}  # fmt: skip
        if self.evals:
            summary["best_eval"] = max(self.evals, key=lambda e: e["mean_m"])
            summary["best_policy"] = str(self.out / "best_policy.zip")
        write_json(self.out / "summary.json", summary, indent=2)
        return summary


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _jsonable(s: DistillSettings) -> dict:
    return json.loads(json.dumps(asdict(s)))
