"""Teacher-student distillation (DAgger): the student recovers the teacher it was given; runs resume."""

import json

import numpy as np
import pytest

from superball.cli import main
from superball.control import make_controller
from superball.envs import SuperballRollVecEnv
from superball.errors import UserError
from superball.learning.distill import Distiller, DistillSettings, Teacher
from superball.learning.rl import RLSettings, Trainer
from superball.model import builtin
from superball.sensors.policy_input import normalized_obs


@pytest.fixture(scope="module")
def teacher(tmp_path_factory):
    """A full-observation PPO policy whose mean action is a definite function of the state: its output layer's
    weights are scaled up, so that its actions spread over [-1, 1] (a fresh policy's are all near 0)."""
    import torch

    out = tmp_path_factory.mktemp("teacher")
    s = RLSettings(envs=2, steps=32, episode_s=1.0, checkpoint_every=32, exploration="gsde", seed=1)
    trainer = Trainer(s, out)
    trainer.run(progress=False)
    with torch.no_grad():
        trainer.model.policy.action_net.weight.mul_(60.0)
    trainer.save_policy("policy", 32)
    return str(out / "policy.zip")


@pytest.mark.slow
def test_a_student_with_the_teachers_sensors_recovers_the_teacher(teacher, tmp_path):
    """The truth given is the teacher; a student that reads the same observation must learn its actions: the fit
    error falls to a small share of the labels' variance and, on episodes of other seeds, the student's actions
    lie far closer to the teacher's than a fresh policy's do."""
    s = DistillSettings(teacher=teacher, obs_mode="full", history=0, iterations=3, envs=4, episode_s=3.0, noise=0.0,
                        epochs=60, batch_size=64, eval_trials=1, seed=2)  # fmt: skip
    summary = Distiller(s, tmp_path / "run").run(progress=False)
    assert summary["iterations"] == 3 and summary["samples"] == 3 * 4 * 30
    with np.load(tmp_path / "run" / "dataset.npz") as d:
        label_var = float(np.var(d["y"]))
    curve = json.loads((tmp_path / "run" / "checkpoint.json").read_text())["curve"]
    assert label_var > 0.1 and curve[-1]["fit_mse"] < 0.01 * label_var, (label_var, curve[-1]["fit_mse"])
    env = SuperballRollVecEnv(2, obs_mode="full", random_start=True, privileged_obs="full")
    obs, _ = env.reset(seed=99)
    teach = Teacher(teacher, builtin("superball-v1"), 2)
    student = make_controller(f"rl:{tmp_path / 'run' / 'policy.zip'}", builtin("superball-v1"))
    errors, fresh = [], []
    for _ in range(15):
        a = teach(env.privileged_observation)
        x = normalized_obs(env.privileged_observation, student.scale)
        errors.append(np.abs(student.model.predict(x, deterministic=True)[0] - a).mean())
        fresh.append(np.abs(a).mean())  # a fresh policy's actions are ~0
        obs, *_ = env.step(a)
    # measured: fit error 0.0005 against a label variance of 0.70; 0.039 against 0.90 on the other seeds
    assert np.mean(errors) < 0.15 * np.mean(fresh), (np.mean(errors), np.mean(fresh))


@pytest.mark.slow
def test_a_limited_student_with_memory_resumes_and_runs_as_a_controller(teacher, tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["rl", "distill", teacher, "--iterations", "1", "--envs", "2", "--episode", "1", "--epochs", "2",
            "--eval-trials", "1", "--history", "2", "--out", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    assert main([*argv[:3], "--iterations", "2", *argv[5:]]) == 0  # one more iteration on the pooled labels
    state = json.loads((out / "checkpoint.json").read_text())
    assert state["iteration"] == 2 and [r["samples"] for r in state["curve"]] == [20, 40]
    with np.load(out / "dataset.npz") as d:
        assert d["x"].shape == (40, 12 * 3 + 12 * 2) and d["y"].shape == (40, 12)
    info = json.loads((out / "policy.json").read_text())
    assert info["obs_mode"] == "limited" and info["history"] == 2 and info["distilled_from"] == teacher
    assert main([*argv[:-3], "--noise", "0.2", *argv[-3:]]) == 2  # other settings in the same folder: refused
    assert "other settings is there (noise differ)" in capsys.readouterr().err
    from superball.physics.mujoco_sim import Simulator

    sim = Simulator(builtin("superball-v1"))
    ctl = make_controller(f"rl:{out / 'best_policy.zip'}", builtin("superball-v1"))
    lo, hi = sim.rest_limits
    targets = ctl(0.0, sim.reset(seed=0))
    assert targets.shape == (12,) and np.all(targets >= lo - 1e-9) and np.all(targets <= hi + 1e-9)
    assert not list(out.glob("*.tmp*")) and not list(out.glob("eval_policy.*"))


def test_bad_distillation_input_is_refused_by_name_and_writes_nothing(teacher, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["rl", "distill", str(tmp_path / "none.zip"), "--out", str(out), "--quiet"]) == 2
    assert "none" in capsys.readouterr().err and not out.exists()
    assert main(["rl", "distill", teacher, "--iterations", "0", "--out", str(out), "--quiet"]) == 2
    assert "--iterations 0" in capsys.readouterr().err and not out.exists()
    with pytest.raises(UserError, match="teacher: name the policy.zip"):
        Distiller(DistillSettings(), out)
    with pytest.raises(UserError, match="privileged_obs = 'x'"):
        SuperballRollVecEnv(1, privileged_obs="x")


def test_a_teacher_with_memory_behind_the_layer_labels_as_it_acted_in_training(v1, tmp_path):
    """A teacher with history behind a safety layer remembers the commands the motors received (``applied``), as
    its training env fed them: its labels along a distillation rollout equal the actions of the same policy driving
    the training env (``make_env``) from the same starts, while the layer cuts its commands."""
    import torch

    from superball.control.safety import build_database
    from superball.learning.rl import make_env

    build_database(v1, tmp_path / "db", rays=100, chunk=100, workers=1, progress=False)
    safety = f"reach:{tmp_path / 'db'}"
    trainer = Trainer(RLSettings(envs=2, steps=32, episode_s=1.0, checkpoint_every=32, exploration="gsde", seed=1,
                                 history=2, safety=safety), tmp_path / "teacher")  # fmt: skip
    trainer.run(progress=False)
    with torch.no_grad():
        trainer.model.policy.action_net.weight.mul_(60.0)  # actions over [-1, 1]: pulls the layer must cut
    trainer.save_policy("policy", 32)
    s = DistillSettings(teacher=str(tmp_path / "teacher" / "policy.zip"), obs_mode="full", history=2, envs=2,
                        episode_s=1.0, noise=0.0, safety=safety, seed=4)  # fmt: skip
    teacher = Teacher(s.teacher, v1, s.envs)
    assert teacher.applied and teacher.input.history == 2
    env = make_env(s.student(), privileged_obs="full")
    _, labels, _ = Distiller(s, tmp_path / "run").rollout(teacher, env, None, by_teacher=True)
    again = make_env(s.student())  # the training env of the teacher's settings: its input amended by the layer
    x, acted, cut = again.reset(), [], False
    for _ in range(10):
        a = np.clip(trainer.model.predict(x, deterministic=True)[0], -1, 1).astype(np.float32)
        acted.append(a)
        again.step_async(a)
        x, *_ = again.step_wait()
        cut |= not np.allclose(again.sent, a)
    assert cut  # the layer changed some command, so remembering the outputs instead would differ
    assert np.allclose(labels, np.concatenate(acted), atol=1e-5)


@pytest.mark.slow
def test_an_interrupted_distillation_resumes_to_the_uninterrupted_result(teacher, tmp_path, monkeypatch):
    """Interrupted in the middle of its second fit (Ctrl-C; SIGTERM is handled alike), the run goes back to its last
    checkpoint; resumed, it ends with the same student weights, dataset and curve as a run never interrupted."""
    import torch

    import superball.learning.distill as distill

    s = DistillSettings(teacher=teacher, obs_mode="limited", history=2, iterations=2, envs=2, episode_s=1.0,
                        epochs=3, eval_trials=1, seed=4)  # fmt: skip
    Distiller(s, tmp_path / "whole").run(progress=False)
    real_fit, calls = distill.fit, {"n": 0}

    def fit(*a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real_fit(*a, **k)

    monkeypatch.setattr(distill, "fit", fit)
    cut = Distiller(s, tmp_path / "cut").run(progress=False)
    assert cut["interrupted"] and cut["iterations"] == 1
    monkeypatch.setattr(distill, "fit", real_fit)
    assert Distiller(s, tmp_path / "cut").run(progress=False)["iterations"] == 2
    from stable_baselines3 import PPO

    a, b = (PPO.load(tmp_path / r / "policy.zip", device="cpu").policy.state_dict() for r in ("whole", "cut"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    with np.load(tmp_path / "whole" / "dataset.npz") as x, np.load(tmp_path / "cut" / "dataset.npz") as y:
        assert np.array_equal(x["x"], y["x"]) and np.array_equal(x["y"], y["y"])
    curves = [json.loads((tmp_path / r / "checkpoint.json").read_text())["curve"] for r in ("whole", "cut")]
    assert [{k: v for k, v in row.items() if k != "wall_s"} for row in curves[0]] == [
        {k: v for k, v in row.items() if k != "wall_s"} for row in curves[1]
    ]


@pytest.mark.slow
def test_a_killed_distillation_resumes_to_the_uninterrupted_result(teacher, tmp_path):
    """SIGKILL (nothing handled, nothing flushed) once the first checkpoint is on disk, at whatever moment the run
    is in: the same command resumes and ends with the weights and dataset of a run never killed."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import torch
    from stable_baselines3 import PPO

    argv = ["rl", "distill", teacher, "--iterations", "3", "--envs", "2", "--episode", "1", "--epochs", "3",
            "--eval-trials", "1", "--history", "2", "--seed", "5", "--quiet"]  # fmt: skip
    assert main([*argv, "--out", str(tmp_path / "whole")]) == 0
    cut = tmp_path / "cut"
    proc = subprocess.Popen([sys.executable, "-m", "superball.cli.main", *argv, "--out", str(cut)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    deadline = time.time() + 120
    while not (cut / "checkpoint.json").exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL  # killed mid-run, with iterations left to do
    assert json.loads((cut / "checkpoint.json").read_text())["iteration"] < 3
    assert main([*argv, "--out", str(cut)]) == 0
    a, b = (PPO.load(tmp_path / r / "policy.zip", device="cpu").policy.state_dict() for r in ("whole", "cut"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    with np.load(tmp_path / "whole" / "dataset.npz") as x, np.load(cut / "dataset.npz") as y:
        assert np.array_equal(x["x"], y["x"])
