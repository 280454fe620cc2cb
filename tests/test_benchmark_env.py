"""The benchmark ``superball/Table61-v1`` and the SB3 adapter, used as an outside project would (issue 29, item 3):
only public names, Gymnasium's ``make_vec`` and Stable-Baselines3's own PPO and ``evaluate_policy``."""

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402

import superball.envs  # noqa: E402,F401  (registers the ids)
from superball.envs import BENCHMARK_ID, HELD_OUT_SEEDS  # noqa: E402
from superball.learning.rl import SB3VecEnv  # noqa: E402


def test_the_benchmark_is_table_61s_protocol_by_default():
    """10 % input noise, the distance reward, 60 s episodes, random starts (no two worlds start alike),
    observations about [-1, 1], one thread per world; the limited set is the accelerometers alone."""
    env = gym.make(BENCHMARK_ID)
    assert env.spec.max_episode_steps == 600
    base = env.unwrapped
    assert base.noise.noise == pytest.approx(0.1) and base.reward == "distance" and base.random_start
    assert base.normalize_obs and np.abs(env.observation_space.low).max() <= 1.0 + 1e-6
    venv = gym.make_vec(BENCHMARK_ID, num_envs=4, vectorization_mode="vector_entry_point")
    assert venv.unwrapped.batch.nthread == 1 and venv.unwrapped.max_episode_steps == 600
    obs, info = venv.reset(seed=0)
    assert np.abs(obs).max() <= 1.0 + 1e-6
    assert len({tuple(np.round(o, 3)) for o in obs}) == 4  # four different starts
    limited = gym.make_vec(BENCHMARK_ID, num_envs=2, vectorization_mode="vector_entry_point", obs_mode="limited")
    assert limited.single_observation_space.shape == (12,)  # one bar-axis accelerometer reading per end cap


def test_an_outside_training_loop_trains_on_the_benchmark_and_evaluates_on_its_held_out_starts():
    train = SB3VecEnv(gym.make_vec(BENCHMARK_ID, num_envs=2, vectorization_mode="vector_entry_point"), seed=0)
    assert np.abs(train.observation_space.low).max() <= 1.0 + 1e-6  # not normalised twice
    model = PPO("MlpPolicy", train, n_steps=32, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(64)
    assert train.next_seed < HELD_OUT_SEEDS[0]
    held_out = SB3VecEnv(gym.make_vec(BENCHMARK_ID, num_envs=2, vectorization_mode="vector_entry_point"),
                         seed=HELD_OUT_SEEDS[0])  # fmt: skip
    mean, std = evaluate_policy(model, held_out, n_eval_episodes=2, deterministic=True)
    assert np.isfinite(mean) and np.isfinite(std) and len(held_out.episodes) == 2
    assert all(length == 600 for _, length in held_out.episodes)
