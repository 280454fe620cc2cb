"""Gymnasium environment: checker, observation modes, reward = forward progress."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from superball.control import make_controller
from superball.envs import ENV_ID, ENV_ID_V1, SuperballRollEnv


@pytest.mark.parametrize("mode,dim", [("full", 36), ("limited", 12)])
def test_env_checker(mode, dim):
    env = SuperballRollEnv(obs_mode=mode)
    check_env(env, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (dim,)


def test_registered_and_time_limit():
    env = gym.make("superball.envs:" + ENV_ID)
    assert env.spec.max_episode_steps == 600
    env.close()


def test_limited_obs_is_gravity_along_bars_at_rest():
    env = SuperballRollEnv(obs_mode="limited")
    env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step(env.sim.nominal_rest)
    s = env.sim.state()
    rod = env.sim._node_rod
    idx = env.sim.robot.rod_node_index
    zaxis = s.node_pos[idx[rod, 1]] - s.node_pos[idx[rod, 0]]
    zaxis /= np.linalg.norm(zaxis, axis=1, keepdims=True)
    # an accelerometer at rest reads +g along the up direction, projected on its site z axis
    np.testing.assert_allclose(obs, 9.81 * zaxis[:, 2], atol=0.05)


def test_reward_is_forward_progress():
    from superball.control.flop import FlopSequence

    env = SuperballRollEnv(obs_mode="full")
    env.reset(seed=0)
    ctl = FlopSequence(env.sim.robot)
    x0 = env.sim.com()[0]
    total = 0.0
    for _ in range(80):
        _, r, term, trunc, _ = env.step(ctl(env.sim.time))
        total += r
        assert not term
    assert total == pytest.approx(env.sim.com()[0] - x0, abs=1e-9)
    assert total > 1.0


def test_ring_starts_and_the_distance_reward_sums_to_the_distance_from_the_start():
    env = SuperballRollEnv(obs_mode="full", ring_start=True, reward="distance")
    faces = {env.reset(seed=s)[1]["bottom_face"] for s in range(6)}
    assert faces <= set(env.robot.ring.faces) and len(faces) > 2  # drawn among the ring faces
    from superball.control.flop import FlopSequence

    env = SuperballRollEnv(obs_mode="full", reward="distance")  # the default face, from which the flop rolls
    env.reset(seed=3)
    ctl, start, total = FlopSequence(env.sim.robot), env.sim.com()[:2], 0.0
    for _ in range(80):
        total += env.step(ctl(env.sim.time))[1]
    assert total == pytest.approx(np.linalg.norm(env.sim.com()[:2] - start), abs=1e-9) and total > 1.0


def test_v1_actions_in_unit_box_map_onto_the_rest_length_range():

    env = gym.make("superball.envs:" + ENV_ID_V1).unwrapped
    lo, hi = env.sim.rest_limits
    assert env.action_space.low.min() == -1.0 and env.action_space.high.max() == 1.0
    np.testing.assert_allclose(env.targets(-np.ones(12)), lo)
    np.testing.assert_allclose(env.targets(np.ones(12)), hi)
    np.testing.assert_allclose(env.targets(np.zeros(12)), (lo + hi) / 2)
    t = lo + np.linspace(0.1, 0.9, 12) * (hi - lo)
    np.testing.assert_allclose(env.targets(env.action(t)), t, atol=1e-6)  # the round trip (float32)
    check_env(env, skip_render_check=True)


def test_v1_penalises_tension_above_the_safe_limit():

    env = gym.make("superball.envs:" + ENV_ID_V1, tension_penalty=0.01).unwrapped
    env.reset(seed=0)
    sines = make_controller("sines", env.sim.robot)  # pulls above 250 N (docs/usage.md table)
    steps = [env.step(env.action(sines(env.sim.time, None))) for _ in range(50)]
    excess = [info["tension_excess"] for *_, info in steps]
    assert max(excess) > 0 and sum(info["substeps_over_safe"] for *_, info in steps) > 0
    for *_, info in steps:
        assert info["tension_excess"] == max(0.0, info["peak_tension"] - 250.0)


def test_v1_observation_noise_from_the_shared_corruption_module():
    env = SuperballRollEnv(action_mode="normalized", input_noise=0.1, dropout=0.1)
    a, _ = env.reset(seed=3)
    b, _ = SuperballRollEnv(action_mode="normalized").reset(seed=3)
    assert not np.allclose(a, b)
    again, _ = env.reset(seed=3)
    np.testing.assert_array_equal(a, again)  # the same seed, the same noise


def test_headless_render_without_mujoco_gl_set():
    """In a fresh process with no display and no MUJOCO_GL, importing the env picks a headless back-end."""
    import os
    import subprocess
    import sys

    env = {
        k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY", "PYOPENGL_PLATFORM")
    }
    code = ("import gymnasium as gym, superball.envs as e; env = gym.make('superball.envs:' + e.ENV_ID_V1, "
            "render_mode='rgb_array'); env.reset(seed=0); f = env.render(); print(f.shape, f.dtype, int(f.std() > 0))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "(360, 480, 3) uint8 1" in out.stdout
