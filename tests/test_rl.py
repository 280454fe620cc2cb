"""RL baselines (Stable-Baselines3): the SB3 adapter, training that learns, resume, the rl:FILE controller."""

import json
import os
import signal

import numpy as np
import pytest

from superball.cli import main
from superball.control import make_controller
from superball.envs import SuperballRollEnv
from superball.errors import UserError
from superball.learning.rl import RLSettings, Trainer, make_env, make_model
from superball.model import builtin
from superball.sensors.policy_input import normalized_targets, rest_limits


def test_normalized_targets_match_the_env_and_the_robot_limits():
    env = SuperballRollEnv(action_mode="normalized")
    a = np.linspace(-1, 1, 12).astype(np.float32)
    assert np.allclose(normalized_targets(a, rest_limits(builtin("superball-v1"))), env.targets(a), atol=1e-9)


def test_sb3_adapter_resets_same_step_and_reports_episodes():
    env = make_env(RLSettings(envs=3, episode_s=0.5, seed=1))
    obs = env.reset()
    assert obs.shape == (3, 36) and np.abs(obs).max() <= 1.0 + 1e-6
    for _ in range(5):
        env.step_async(np.zeros((3, 12), np.float32))
        obs, rew, done, infos = env.step_wait()
    assert done.all() and all("terminal_observation" in i and i["episode"]["l"] == 5 for i in infos)
    assert all(i["TimeLimit.truncated"] for i in infos) and len(env.episodes) == 3


def _stochastic_return(model, env, seed: int) -> float:
    """Mean episode return [m] of the policy's sampled actions from fixed starts and a fixed sampling seed."""
    import torch

    env.next_seed = seed
    torch.manual_seed(0)
    obs, total = env.reset(), 0.0
    for _ in range(env.env.unwrapped.max_episode_steps):
        action, _ = model.predict(obs, deterministic=False)
        env.step_async(action)
        obs, rew, _, _ = env.step_wait()
        total += float(rew.mean())
    return total


@pytest.mark.slow
def test_short_ppo_training_raises_the_mean_return_on_fixed_seeds():
    # the fastest thing to learn: keep the cables below the safe tension (the penalty is most of the return)
    s = RLSettings(algo="ppo", envs=8, episode_s=5.0, steps=16_384, noise=0.0, tension_penalty=0.0005, seed=3)
    env = make_env(s)
    model = make_model(s, env)
    before = np.mean([_stochastic_return(model, env, 1000 + 8 * k) for k in range(2)])
    model.learn(s.steps)
    after = np.mean([_stochastic_return(model, env, 1000 + 8 * k) for k in range(2)])
    assert after > before + 0.05, (before, after)  # m per 5 s episode; measured -1.66 -> -1.51


@pytest.mark.slow
def test_training_checkpoints_resumes_and_writes_a_policy_the_controller_runs(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["rl", "train", "--steps", "256", "--envs", "4", "--episode", "2", "--checkpoint-every", "128",
            "--seed", "0", "--out", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    first = json.loads((out / "summary.json").read_text())
    assert first["steps"] == 256 and (out / "curve.png").stat().st_size > 0
    assert main([*argv[:-3], "--noise", "0.2", *argv[-3:]]) == 2  # other settings in the same folder: refused
    assert "other settings is there (noise differ)" in capsys.readouterr().err
    assert main([*argv[:3], "384", *argv[4:]]) == 0  # more steps: the run goes on from its checkpoint
    assert json.loads((out / "summary.json").read_text())["steps"] == 512  # in whole PPO rollouts of 4 x 64 steps
    ctl = make_controller(f"rl:{out / 'policy.zip'}", builtin("superball-v1"))
    from superball.physics.mujoco_sim import Simulator

    sim = Simulator(builtin("superball-v1"))
    targets = ctl(0.0, sim.reset(seed=0))
    lo, hi = sim.rest_limits
    assert targets.shape == (12,) and np.all(targets >= lo - 1e-9) and np.all(targets <= hi + 1e-9)
    table = tmp_path / "t61"
    argv = ["table61", "--controllers", "rl", "--policy-rl", str(out / "policy.zip"), "--conditions", "normal",
            "--trials", "1", "--duration", "2", "--workers", "1", "--out", str(table), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    cell = json.loads((table / "table61.json").read_text())["table"]["normal"]["rl"]
    assert cell["trials"] == 1 and np.isfinite(cell["mean_m"]) and cell["thesis_m"] is None
    ev = tmp_path / "eval"
    assert main(["rl", "eval", str(out / "policy.zip"), "--trials", "2", "--duration", "1.5", "--video",
                 "--out", str(ev)]) == 0  # fmt: skip
    import imageio.v2 as imageio

    with imageio.get_reader(str(ev / "video.mp4")) as video:  # the first trial, one frame per 0.1 s step
        assert video.count_frames() == 15 and video.get_data(0).shape == (480, 640, 3)
    res = json.loads((ev / "eval.json").read_text())
    d = [t["distance_m"] for t in res["trials"]]
    assert len(d) == 2 and not list(ev.glob("*.tmp*"))
    assert np.isclose(res["median_m"], np.median(d)) and np.isclose(res["se_m"], np.std(d) / np.sqrt(2))


def test_gsde_exploration_trains_and_its_policy_runs_deterministically(tmp_path):
    s = RLSettings(envs=2, steps=32, episode_s=1.0, checkpoint_every=32, exploration="gsde", seed=2)
    model = make_model(s, make_env(s))
    assert model.use_sde and model.sde_sample_freq == 4
    Trainer(s, tmp_path / "run").run(progress=False)
    ctl = make_controller(f"rl:{tmp_path / 'run' / 'policy.zip'}", builtin("superball-v1"))
    from superball.physics.mujoco_sim import Simulator

    state = Simulator(builtin("superball-v1")).reset(seed=0)
    assert np.array_equal(ctl(0.0, state), ctl(0.0, state))  # the deployed policy is the mean, no noise
    with pytest.raises(UserError, match="--exploration 'ou': allowed gaussian, gsde"):
        RLSettings(exploration="ou")  # refused when the settings are made, before any work
    # --init: a new run starts from these weights; a policy of another kind is refused by name
    from superball.learning.rl import start_from

    init = str(tmp_path / "run" / "policy.zip")
    again = RLSettings(envs=2, steps=32, episode_s=1.0, exploration="gsde", seed=5, init=init)
    fresh = make_model(again, make_env(again))
    start_from(fresh, again, builtin("superball-v1"))
    want = ctl.model.policy.state_dict()
    assert all(np.array_equal(v.numpy(), want[k].numpy()) for k, v in fresh.policy.state_dict().items())
    with pytest.raises(UserError, match="other exploration"):
        start_from(make_model(s, make_env(s)), RLSettings(envs=2, init=init), builtin("superball-v1"))
    with pytest.raises(UserError, match="its obs_mode is 'full'"):
        start_from(None, RLSettings(envs=2, obs_mode="limited", init=init), builtin("superball-v1"))


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_a_fresh_policy_started_at_nominal_commands_the_nominal_rest_lengths(algo):
    """``start_action="nominal"``: the fresh policy's deterministic action is the robot at rest (every motor
    at 0, statically safe), where SB3's own initialisation commands mid-stroke; with ``init`` it is refused."""
    from superball.control.safety import SafetyModel
    from superball.learning.rl import start_at_nominal

    s = RLSettings(algo=algo, envs=2, steps=32, episode_s=1.0, exploration="gsde")
    env = make_env(s)
    obs = env.reset()
    mid = make_model(s, env).predict(obs, deterministic=True)[0]
    model = make_model(s, env)
    target = start_at_nominal(model, env.env.unwrapped)
    at_rest = model.predict(obs, deterministic=True)[0]
    venv = env.env.unwrapped
    model_safety = SafetyModel(venv.robot)
    rest = venv.targets(at_rest)
    assert np.abs(model_safety.nominal - rest).max() < (0.01 if algo == "ppo" else 0.03)  # [m]
    assert model_safety.is_safe(model_safety.nominal - rest).all()
    assert not model_safety.is_safe(model_safety.nominal - venv.targets(mid)).any()  # mid-stroke is beyond the limit
    assert np.allclose(target, 1.0)  # v1's nominal lengths are the motors' fully paid-out end
    with pytest.raises(UserError, match="start_action = 'nominal' with init"):
        make_env(RLSettings(envs=2, start_action="nominal", init="x/policy.zip"))
    with pytest.raises(UserError, match="--start-action 'zero': allowed mid, nominal"):
        RLSettings(envs=2, start_action="zero")


def test_broken_rl_policy_files_are_clear_errors(tmp_path):
    robot = builtin("superball-v1")
    with pytest.raises(UserError, match="expected the policy.zip"):
        make_controller(f"rl:{tmp_path / 'policy.npz'}", robot)
    with pytest.raises(UserError, match="metadata"):
        make_controller(f"rl:{tmp_path / 'none.zip'}", robot)
    (tmp_path / "p.json").write_text(json.dumps({"algo": "ppo", "obs_mode": "full", "robot": robot.name}))
    (tmp_path / "p.zip").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(UserError, match="not a Stable-Baselines3 PPO file"):
        make_controller(f"rl:{tmp_path / 'p.zip'}", robot)
    (tmp_path / "p.json").write_text(json.dumps({"algo": "dqn", "obs_mode": "full"}))
    with pytest.raises(UserError, match="'algo' = 'dqn'"):
        make_controller(f"rl:{tmp_path / 'p.zip'}", robot)


def test_bad_training_input_writes_no_run_folder(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["rl", "train", "--terrain", "lava", "--out", str(out), "--quiet"]) == 2
    assert main(["rl", "train", "--robot", str(tmp_path / "missing.yaml"), "--out", str(out), "--quiet"]) == 2
    assert "unknown terrain 'lava'" in capsys.readouterr().err and not out.exists()


def test_randomize_spec_reaches_each_training_robot_and_bad_specs_are_refused(tmp_path, capsys):
    from superball.envs import parse_randomize

    spec = parse_randomize("gravity_scale=0.1:1, mass_scale=0.9:1.1")
    assert spec == {"gravity_scale": (0.1, 1.0), "mass_scale": (0.9, 1.1)} and parse_randomize("") is None
    env = make_env(RLSettings(envs=4, episode_s=0.5, seed=5, randomize="gravity_scale=0.1:1, mass_scale=0.9:1.1"))
    env.reset()
    inner = env.env.unwrapped
    g = np.array([-s.model.opt.gravity[2] / 9.81 for s in inner.batch.sims])
    assert np.all((g >= 0.1) & (g <= 1.0)) and len(set(np.round(g, 9))) == 4  # one draw per robot, in range
    assert all(0.9 <= p.mass_scale <= 1.1 for p in inner.params)
    out = tmp_path / "run"
    for bad, says in [("gravity=0.1:1", "unknown parameter 'gravity'"), ("gravity_scale=0.5", "NAME=LOW:HIGH"),
                      ("gravity_scale=1:0.1", "low <= high"), ("mass_scale=a:b", "must be numbers"),
                      ("mass_scale=1:1,mass_scale=1:2", "given twice")]:  # fmt: skip
        assert main(["rl", "train", "--randomize", bad, "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "--randomize" in err and says in err, err
    assert not out.exists()


@pytest.mark.slow
def test_training_behind_the_safety_layer_counts_the_replaced_commands(v1, tmp_path):
    from superball.control.safety import build_database

    build_database(v1, tmp_path / "db", rays=100, chunk=100, workers=1, progress=False)
    s = RLSettings(envs=4, steps=64, episode_s=1.0, checkpoint_every=64, safety=f"ray:{tmp_path / 'db'}")
    summary = Trainer(s, tmp_path / "run").run(progress=False)
    curve = json.loads((tmp_path / "run" / "checkpoint.json").read_text())["curve"]
    assert summary["steps"] == 64 and 0.0 < curve[-1]["safety_replaced"] <= 1.0  # a fresh policy is often unsafe
    meta = json.loads((tmp_path / "run" / "policy.json").read_text())
    assert meta["trained_behind_safety"] == s.safety


@pytest.mark.slow
def test_a_killed_run_saves_its_policy_and_checkpoint(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "superball.cli.main", "rl", "train", "--steps", "1000000", "--envs", "2",
           "--episode", "2", "--checkpoint-every", "1000000", "--out", str(out), "--quiet"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not (out / "config.json").exists() and time.time() < deadline:  # written once training starts
        time.sleep(0.2)
    time.sleep(3)
    proc.send_signal(signal.SIGTERM)
    stdout, _ = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "interrupted" in stdout
    summary = json.loads((out / "summary.json").read_text())
    state = json.loads((out / "checkpoint.json").read_text())
    # back to where its rollout started (2 robots x 1024 steps): only steps the weights learnt from count
    assert summary["interrupted"] and summary["steps"] == state["steps"] < 1_000_000 and state["steps"] % 2048 == 0
    assert (out / "policy.zip").stat().st_size > 0


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_the_learning_rate_setting_reaches_the_optimiser(algo):
    s = RLSettings(algo=algo, envs=2, steps=32, episode_s=1.0, learning_rate=2.5e-5)
    model = make_model(s, make_env(s))
    optimisers = [model.policy.optimizer] if algo == "ppo" else [model.actor.optimizer, model.critic.optimizer]
    assert all(g["lr"] == 2.5e-5 for o in optimisers for g in o.param_groups)


@pytest.mark.slow
def test_in_run_evaluations_keep_the_best_policy_and_a_run_resumes_with_them(tmp_path):
    """``eval_every``: the starting policy, then at the first rollout start after every ``eval_every`` steps (where the
    weights have learnt from them) and at the end, the policy is evaluated as ``rl eval`` does; ``best_policy.zip`` is
    the one of the best evaluation, and evaluating it again gives that number."""
    from superball.control.evaluation import evaluate_policy
    from superball.learning.rl import EVAL_SEED_OFFSET

    out = tmp_path / "run"
    s = RLSettings(envs=2, steps=128, episode_s=1.0, checkpoint_every=64, eval_every=64, eval_trials=2, seed=4,
                   learning_rate=3e-3)  # fmt: skip
    first = Trainer(s, out).run(progress=False)
    evals = json.loads((out / "checkpoint.json").read_text())["evals"]
    assert [e["steps"] for e in evals] == [0, 128]  # one PPO rollout of 2 x 64 steps
    best = max(evals, key=lambda e: e["mean_m"])
    assert first["best_eval"] == best and json.loads((out / "best_eval.json").read_text())["mean_m"] == best["mean_m"]
    again = evaluate_policy(out / "best_policy.zip", s.robot, s.episode_s, 2, noise=s.noise, seed=s.seed + EVAL_SEED_OFFSET,
                            kind="rl")  # fmt: skip
    assert again["mean_m"] == best["mean_m"]
    assert json.loads((out / "best_policy.json").read_text())["steps"] == best["steps"]
    assert not list(out.glob("eval_policy.*")) and not list(out.glob("*.tmp*"))
    curve = (out / "curve.csv").read_text().splitlines()
    assert curve[0].endswith(",eval_m") and len(curve) == 3  # steps 0, 128
    # a checkpoint written before a setting existed resumes with its default (the value the run had)
    meta = json.loads((out / "checkpoint.json").read_text())
    del meta["settings"]["learning_rate"], meta["settings"]["eval_trials"], meta["settings"]["history_actions"]
    (out / "checkpoint.json").write_text(json.dumps(meta))
    with pytest.raises(UserError, match="history_actions, learning_rate differ"):  # a run before history_actions
        Trainer(RLSettings(**{**s.__dict__, "steps": 256}), out).run(progress=False)  # read the policy's outputs
    resumed = Trainer(RLSettings(**{**s.__dict__, "steps": 256, "learning_rate": 3e-4, "history_actions": "policy"}),
                      out).run(progress=False)  # fmt: skip
    steps = [e["steps"] for e in json.loads((out / "checkpoint.json").read_text())["evals"]]
    assert resumed["steps"] == 256 and steps == [0, 128, 256]  # one more PPO rollout of 2 x 64 steps


def test_policy_input_with_history_holds_the_past_observations_and_actions_in_order():
    from superball.sensors.policy_input import PolicyInput

    pi = PolicyInput(2, 1, history=2, n=2)
    o = [np.full((2, 2), k + 1.0) for k in range(3)]
    a = [np.full((2, 1), -0.1 * (k + 1)) for k in range(2)]
    assert pi.size == 8 and np.array_equal(pi(o[0])[0], [1, 1, 0, 0, 0, 0, 0, 0])
    pi.acted(a[0])
    assert np.allclose(pi(o[1])[0], [2, 2, 1, 1, 0, 0, -0.1, 0])
    pi.acted(a[1])
    assert np.allclose(pi(o[2])[1], [3, 3, 2, 2, 1, 1, -0.2, -0.1])  # newest first
    pi.reset(np.array([True, False]))
    x = pi(o[2])
    assert np.array_equal(x[0], [3, 3, 0, 0, 0, 0, 0, 0]) and np.allclose(x[1], [3, 3, 2, 2, 1, 1, -0.2, -0.1])
    lo, hi = pi.bounds(np.array([0.5, -1.0]), np.array([1.0, 1.0]))
    assert lo[0] == 0.5 and lo[2] == 0.0 and np.all(lo[6:] == -1) and np.all(hi[6:] == 1)  # zeros before a start
    assert np.array_equal(PolicyInput(2, 1, n=2)(o[0]), o[0])  # no history: the observation alone
    pi.acted(np.full((2, 1), 0.3))
    pi.amend(np.array([[0.5], [-2.0]]))  # what the motors received instead; clipped to the action range
    assert np.allclose(pi(o[0])[:, 6:], [[0.5, 0.0], [-1.0, -0.2]])
    with pytest.raises(UserError, match="history = -1"):
        PolicyInput(2, 1, history=-1)


def test_training_and_the_deployed_controller_build_the_same_history_inputs(tmp_path):
    s = RLSettings(envs=2, obs_mode="limited", history=2, episode_s=0.3, noise=0.0, steps=32, checkpoint_every=32)
    env = make_env(s)
    x = env.reset()
    assert x.shape == (2, 12 * 3 + 12 * 2) and env.observation_space.contains(x[0])
    acts = [np.full((2, 12), v, np.float32) for v in (0.5, -0.25, 0.75)]
    env.step_async(acts[0])
    x1, _, _, _ = env.step_wait()
    assert np.array_equal(x1[:, 12:24], x[:, :12]) and np.array_equal(x1[:, 36:48], acts[0])
    env.step_async(acts[1])
    env.step_wait()
    env.step_async(acts[2])
    x3, _, done, infos = env.step_wait()
    assert done.all()  # 3 steps of 0.1 s; the terminal input has the episode's past, the next one none
    assert np.array_equal(infos[0]["terminal_observation"][36:48], acts[2][0])
    assert not x3[:, 12:].any()
    Trainer(s, tmp_path / "run").run(progress=False)
    ctl = make_controller(f"rl:{tmp_path / 'run' / 'policy.zip'}", builtin("superball-v1"))
    from superball.physics.mujoco_sim import Simulator

    sim = Simulator(builtin("superball-v1"))
    state = sim.reset(seed=0)
    ctl.reset()
    first = ctl(0.0, state)
    assert ctl.input.history == 2 and np.allclose(normalized_targets(ctl.input.past_act[0, 0], sim.rest_limits), first)
    ctl(0.1, state)
    assert np.array_equal(ctl.input.past_obs[0, 1], ctl.input.past_obs[0, 0])  # the same state read twice
    meta = tmp_path / "run" / "policy.json"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), "history": 1}))
    with pytest.raises(UserError, match=r"with history 1"):
        make_controller(f"rl:{tmp_path / 'run' / 'policy.zip'}", builtin("superball-v1"))


def test_behind_the_layer_the_history_holds_the_commands_the_motors_received(v1, tmp_path):
    """``history_actions``: with ``applied`` the past actions a policy reads are those the safety layer sent (here
    ``reach``'s cut of a full pull-in to one period of motor travel), in training and in the deployed controller;
    with ``policy``, and for a policy file without the field, they are the policy's own outputs."""
    from superball.control.policies import load_rl_controller
    from superball.control.safety import build_database
    from superball.physics.mujoco_sim import Simulator
    from superball.sensors.policy_input import normalized_action

    build_database(v1, tmp_path / "db", rays=100, chunk=100, workers=1, progress=False)
    pull = np.full((2, 12), -1.0, np.float32)  # every motor fully in: far beyond one period of travel
    rows = {}
    for mode in ("applied", "policy"):
        env = make_env(RLSettings(envs=2, obs_mode="limited", history=2, episode_s=1.0, noise=0.0, history_actions=mode,
                                  safety=f"reach:{tmp_path / 'db'}"))  # fmt: skip
        env.reset()
        env.step_async(pull)
        x, _, _, _ = env.step_wait()
        rows[mode] = x[:, 36:48]
        assert not np.allclose(env.sent, pull)  # the layer cut the command
    assert np.array_equal(rows["applied"], env.sent) and np.array_equal(rows["policy"], pull)

    run = tmp_path / "run"
    Trainer(RLSettings(envs=2, obs_mode="limited", history=2, episode_s=0.3, steps=32, checkpoint_every=32), run).run(
        progress=False
    )
    assert json.loads((run / "policy.json").read_text())["history_actions"] == "applied"
    sim = Simulator(v1)
    for field, applied in (("applied", True), (None, False)):
        if field is None:  # a policy written before the field existed read its own outputs
            meta = json.loads((run / "policy.json").read_text())
            del meta["history_actions"]
            (run / "policy.json").write_text(json.dumps(meta))
        layer = load_rl_controller(run / "policy.zip", v1, safety=f"reach:{tmp_path / 'db'}")
        layer.reset()
        sent = layer(0.0, sim.reset(seed=0))  # a fresh policy's mid-stroke command, cut to one period of travel
        remembered = layer.controller.input.past_act[0, 0]
        assert np.allclose(remembered, normalized_action(sent, sim.rest_limits), atol=1e-6) == applied


def _weights(out, algo: str) -> dict:
    import stable_baselines3 as sb3

    model = getattr(sb3, algo.upper()).load(out / "policy.zip", device="cpu")
    return {k: v.clone() for k, v in model.policy.state_dict().items()}


def _curve(out) -> list[dict]:
    """The learning curve of the run in ``out`` without its wall times."""
    rows = json.loads((out / "checkpoint.json").read_text())["curve"]
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def _signalled_then_resumed(out, settings, at: tuple[int, ...], monkeypatch) -> dict:
    """Train ``settings`` into ``out``, sent SIGINT (the handler SIGTERM shares) by the process itself during the
    vector-env steps ``at`` (one: stop where the next rollout starts; two in a row: stop at once), then resume with
    the same settings to the end; the stopped run's summary, the final summary, weights, curve and episodes."""
    from superball.learning.rl import SB3VecEnv

    calls = {"n": 0}
    original = SB3VecEnv.step_wait

    def step_wait(self):
        calls["n"] += 1
        if calls["n"] in at:
            os.kill(os.getpid(), signal.SIGINT)
        return original(self)

    monkeypatch.setattr(SB3VecEnv, "step_wait", step_wait)
    stopped = Trainer(settings, out).run(progress=False)
    monkeypatch.setattr(SB3VecEnv, "step_wait", original)
    assert stopped["interrupted"] and calls["n"] < settings.steps // settings.envs
    done = Trainer(settings, out).run(progress=False)
    episodes = json.loads((out / "checkpoint.json").read_text())["episodes"]
    return {"stopped": stopped, "summary": done, "weights": _weights(out, settings.algo), "curve": _curve(out),
            "episodes": episodes}  # fmt: skip


def _never_stopped(out, settings) -> dict:
    done = Trainer(settings, out).run(progress=False)
    episodes = json.loads((out / "checkpoint.json").read_text())["episodes"]
    return {"summary": done, "weights": _weights(out, settings.algo), "curve": _curve(out), "episodes": episodes}


def _assert_same_run(a: dict, b: dict) -> None:
    assert a["summary"]["steps"] == b["summary"]["steps"] and not b["summary"]["interrupted"]
    assert a["weights"].keys() == b["weights"].keys()
    assert all(torch_equal(a["weights"][k], b["weights"][k]) for k in a["weights"])
    assert a["curve"] == b["curve"] and a["episodes"] == b["episodes"]


#: sensor noise, a policy input with history and randomised masses: every random stream of the env is in play
_EVERY_STREAM = dict(envs=32, episode_s=5.0, seed=3, noise=0.1, history=2, randomize="mass_scale=0.9:1.1")


def test_a_run_stopped_by_a_signal_resumes_to_the_run_never_stopped(tmp_path, monkeypatch):
    """PPO, 32 robots, two rollouts of 2 048 steps: a SIGINT during the first rollout stops the run where the
    second starts, with a checkpoint of the whole run there; resumed, it ends with the weights, learning curve and
    episodes of a run never stopped, bit for bit."""
    s = RLSettings(steps=4096, checkpoint_every=4096, **_EVERY_STREAM)
    ref = _never_stopped(tmp_path / "ref", s)
    r = _signalled_then_resumed(tmp_path / "run", s, (10,), monkeypatch)
    assert r["stopped"]["steps"] == 2048 and "stopped" not in r["stopped"]  # where the second rollout starts
    _assert_same_run(ref, r)


@pytest.mark.slow
@pytest.mark.parametrize("algo, exploration", [("ppo", "gsde"), ("sac", "gaussian"), ("sac", "gsde")])
@pytest.mark.parametrize("at", [(70,), (70, 71)], ids=["next-rollout", "at-once"])
def test_every_learner_stopped_by_a_signal_resumes_to_the_run_never_stopped(tmp_path, monkeypatch, algo, exploration,
                                                                          at):  # fmt: skip
    """PPO with gSDE (its exploration noise drawn where a rollout starts) and SAC (replay buffer, random warm-up
    actions until 2 000 steps, then four gradient steps per env step; with and without gSDE), stopped by one signal
    where the next rollout starts or by two at once (back to the last checkpoint, the steps since done again):
    resumed, each ends with the weights, curve and episodes of a run never stopped."""
    steps, every = (6144, 2048) if algo == "ppo" else (2400, 400)
    s = RLSettings(algo=algo, exploration=exploration, steps=steps, checkpoint_every=every, **_EVERY_STREAM)
    ref = _never_stopped(tmp_path / "ref", s)
    r = _signalled_then_resumed(tmp_path / "run", s, at, monkeypatch)
    assert (r["stopped"].get("stopped") == "at once") == (len(at) == 2)
    _assert_same_run(ref, r)


@pytest.mark.slow
def test_a_killed_run_resumes_to_the_run_never_stopped(tmp_path):
    """`superball rl train` SIGKILLed once its first checkpoint is committed (nothing handled, nothing flushed):
    the same command resumes from that checkpoint to the weights, curve and episodes of a run never stopped."""
    import subprocess
    import sys
    import time

    def run_of(folder) -> dict:
        episodes = json.loads((folder / "checkpoint.json").read_text())["episodes"]
        return {"summary": json.loads((folder / "summary.json").read_text()), "weights": _weights(folder, "ppo"),
                "curve": _curve(folder), "episodes": episodes}  # fmt: skip

    argv = [sys.executable, "-m", "superball.cli.main", "rl", "train", "--steps", "6144", "--checkpoint-every", "2048",
            "--envs", "32", "--episode", "5", "--seed", "3", "--noise", "0.1", "--history", "2",
            "--randomize", "mass_scale=0.9:1.1", "--quiet", "--out"]  # fmt: skip
    # the run never stopped also in a process of its own: PyTorch's thread count (which this test process may
    # have had set by others, e.g. OMP_NUM_THREADS) moves float32 sums
    whole = subprocess.run([*argv, str(tmp_path / "ref")], capture_output=True, text=True, timeout=600)
    assert whole.returncode == 0, whole.stderr
    ref = run_of(tmp_path / "ref")
    out = tmp_path / "run"
    cmd = [*argv, str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while not (out / "checkpoint.json").exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.kill()
    proc.communicate(timeout=60)
    assert json.loads((out / "checkpoint.json").read_text())["steps"] < 6144, "killed too late to test a resume"
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    _assert_same_run(ref, run_of(out))


def torch_equal(x, y) -> bool:
    import torch

    return bool(torch.equal(x, y))
