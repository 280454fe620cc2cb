"""Gymnasium environment: checker, observation modes, reward = forward progress."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from superball.envs import ENV_ID, SuperballRollEnv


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
