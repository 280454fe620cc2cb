"""The batched ``superball/Roll-v1`` (mujoco.batch) against single environments, bit for bit."""

import dataclasses

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit

from superball.envs import ENV_ID_V1, SuperballRollEnv, SuperballRollVecEnv
from superball.errors import UserError
from superball.model import builtin

ALL = {"mass_scale": (0.8, 1.2), "stiffness_scale": (0.9, 1.1), "cap_friction": (0.6, 1.2),
       "gravity_scale": (0.9, 1.1), "terrain_seed": (0, 100)}  # fmt: skip


@pytest.mark.parametrize("obs_mode, starts", [("full", {}), ("limited", {}),
                                              ("full", {"ring_start": True, "reward": "distance"})])  # fmt: skip
def test_vector_env_equals_sync_vector_env_bit_for_bit_through_autoreset(obs_mode, starts):
    kw = dict(obs_mode=obs_mode, input_noise=0.1, dropout=0.05, tension_penalty=0.01, max_episode_steps=12, **starts)
    vec = gym.make_vec("superball.envs:" + ENV_ID_V1, num_envs=3, **kw)
    assert isinstance(vec, SuperballRollVecEnv)
    sync = gym.vector.SyncVectorEnv([lambda: gym.make("superball.envs:" + ENV_ID_V1, **kw) for _ in range(3)])
    o1, _ = vec.reset(seed=5)
    o2, _ = sync.reset(seed=5)
    assert np.array_equal(o1, o2)
    rng = np.random.default_rng(0)
    truncated = 0
    for _ in range(27):  # two truncations and the next-step autoresets after them
        a = rng.uniform(-1.2, 1.2, vec.action_space.shape).astype(np.float32)
        r1, r2 = vec.step(a), sync.step(a)
        for x, y in zip(r1[:4], r2[:4]):
            assert np.array_equal(x, y)
        i1, i2 = r1[4], r2[4]
        assert np.array_equal(i1["peak_tension"][i1["_peak_tension"]],
                              i2["peak_tension"][i2["_peak_tension"]] if "peak_tension" in i2 else [])  # fmt: skip
        truncated += int(r1[3].sum())
    assert truncated == 6
    assert vec.observation_space.shape == (3, sync.single_observation_space.shape[0])


def test_randomised_sub_environments_equal_single_environments_with_their_parameters():
    vec = SuperballRollVecEnv(3, robot="superball-v2", terrain="rocky:roughness=0.03", obs_mode="limited",
                              random_start=True, randomize=ALL)  # fmt: skip
    o1, _ = vec.reset(seed=11)
    params = vec.params
    assert len({p.mass_scale for p in params}) == 3 and all(0 <= p.terrain_seed <= 100 for p in params)
    singles = [TimeLimit(SuperballRollEnv(**vec.single_kwargs(i)), 600) for i in range(3)]
    o2 = np.stack([e.reset(seed=11 + i)[0] for i, e in enumerate(singles)])
    assert np.array_equal(o1, o2)
    rng = np.random.default_rng(1)
    for _ in range(15):
        a = rng.uniform(-1, 1, vec.action_space.shape).astype(np.float32)
        r1 = vec.step(a)
        r2 = [e.step(a[i]) for i, e in enumerate(singles)]
        for k in range(4):
            assert np.array_equal(r1[k], np.stack([x[k] for x in r2]))
    # the same seed draws the same parameters; another seed others
    again = SuperballRollVecEnv(3, robot="superball-v2", terrain="rocky:roughness=0.03", randomize=ALL)
    again.reset(seed=11)
    assert again.params == params
    again.reset(seed=12)
    assert again.params[0] == params[1] and again.params[2] != params[2]


def test_vector_env_refuses_bad_settings():
    with pytest.raises(UserError, match="num_envs"):
        SuperballRollVecEnv(0)
    with pytest.raises(UserError, match="unknown parameter 'mass'"):
        SuperballRollVecEnv(2, randomize={"mass": (0.9, 1.1)})
    with pytest.raises(UserError, match="low <= high"):
        SuperballRollVecEnv(2, randomize={"mass_scale": (1.2, 0.8)})
    with pytest.raises(UserError, match="choose one"):
        SuperballRollVecEnv(2, random_start=True, ring_start=True)
    with pytest.raises(UserError, match="reward = 'speed'"):
        SuperballRollVecEnv(2, reward="speed")
    with pytest.raises(UserError, match="has no seed"):
        SuperballRollVecEnv(2, randomize={"terrain_seed": (0, 9)})
    env = SuperballRollVecEnv(2)
    env.reset(seed=0)
    with pytest.raises(UserError, match="shape"):
        env.step(np.zeros((3, 12), np.float32))


def test_an_unstable_sub_environment_terminates_alone():
    env = SuperballRollVecEnv(2, world=None, max_episode_steps=50)
    env.reset(seed=0)
    env.batch.qvel[1, :] = 1e4  # a blow-up in simulation 1 only
    obs, rew, term, trunc, info = env.step(np.zeros((2, 12), np.float32))
    assert term.tolist() == [False, True] and rew[1] == 0.0
    assert info["unstable"][0] is None and "non-finite" in info["unstable"][1]
    obs, rew, term, trunc, info = env.step(np.zeros((2, 12), np.float32))  # next-step autoreset of 1
    assert not term.any() and rew[1] == 0.0


def test_batch_energy_equals_the_simulators_after_a_reset_following_steps():
    env = SuperballRollVecEnv(2, robot="superball-v2", randomize={"mass_scale": (0.7, 1.3)})
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.full(env.action_space.shape, 0.5, np.float32))
    env.reset(seed=4)  # the batch holds the old episode's cable lengths until the new state is loaded
    batch = env.batch
    mine = batch.mechanical_energy()
    theirs = []
    for s in batch.sims:  # each simulator sits at its reset state; its derived fields made current
        mujoco.mj_forward(s.model, s.data)
        theirs.append(s.mechanical_energy())
    assert np.allclose(mine, theirs, rtol=1e-9, atol=0)


def test_safety_wrappers_pass_safe_actions_bit_for_bit_and_make_the_others_safe(v1, tmp_path):
    from superball.control.safety import build_database
    from superball.envs import SafeAction, SafeActions

    build_database(v1, tmp_path / "db", rays=100, chunk=100, workers=1, progress=False)
    vec = SafeActions(SuperballRollVecEnv(3), f"ray:{tmp_path / 'db'}")
    single = SafeAction(SuperballRollEnv(action_mode="normalized"), f"ray:{tmp_path / 'db'}")
    rng = np.random.default_rng(2)
    a = np.vstack([np.zeros(12), rng.uniform(-1, 1, (2, 12))]).astype(np.float32)  # mid-stroke, then two random
    a[1] = -1.0  # every motor fully retracted: far beyond the safe tension
    safe, replaced, shift = vec.safety(a)
    model = vec.safety.layer.model
    assert model.is_safe(model.nominal - vec.unwrapped.targets(safe)).all()
    assert replaced[1] and np.array_equal(safe[~replaced], a[~replaced]) and np.all(shift[~replaced] == 0)
    want = np.abs(vec.unwrapped.targets(safe) - vec.unwrapped.targets(a)).sum(axis=1)
    assert np.allclose(shift, want, atol=1e-6) and shift[1] > 0.1  # L1 between commanded and safe rest lengths [m]
    s1, r1, _ = single.safety(a[1:2])
    assert np.array_equal(s1[0], safe[1]) and r1[0]
    vec.reset(seed=0)
    raw = SuperballRollVecEnv(3)
    raw.reset(seed=0)
    out_safe, out_raw = vec.step(a), raw.step(safe)  # the wrapper changes the actions and nothing else
    for x, y in zip(out_safe[:4], out_raw[:4]):
        assert np.array_equal(x, y)
    assert out_safe[4]["safety_replaced"].tolist() == replaced.tolist()
    paying = SafeActions(SuperballRollVecEnv(3), f"ray:{tmp_path / 'db'}", shift_penalty=0.5)
    paying.reset(seed=0)
    assert np.array_equal(paying.step(a)[1], out_raw[1] - 0.5 * shift)  # the reward pays for the intervention
    with pytest.raises(UserError, match="shift_penalty = -1"):
        SafeAction(SuperballRollEnv(action_mode="normalized"), f"ray:{tmp_path / 'db'}", shift_penalty=-1)


def test_the_stop_layer_in_the_batched_env_equals_single_envs_behind_it_bit_for_bit(v1, tmp_path):
    """``stop:DIR`` behind the batched env (warm-started batched checks of all robots) and behind each single
    env give the same steps, bit for bit, through a pull-in that the layer stops."""
    from superball.control.safety import build_database
    from superball.envs import SafeAction, SafeActions

    build_database(v1, tmp_path / "db", rays=100, chunk=100, workers=1, progress=False)
    spec = f"stop:{tmp_path / 'db'}"
    vec = SafeActions(SuperballRollVecEnv(2), spec)
    singles = [SafeAction(TimeLimit(SuperballRollEnv(**vec.unwrapped.single_kwargs(i)), 600), spec) for i in range(2)]
    o1, _ = vec.reset(seed=5)
    o2 = np.stack([e.reset(seed=5 + i)[0] for i, e in enumerate(singles)])
    assert np.array_equal(o1, o2)
    replaced = 0
    for _ in range(12):
        a = np.full((2, 12), -1.0, np.float32)  # every cable reeled in at full speed
        a[1, ::3] = 1.0
        r1 = vec.step(a)
        r2 = [e.step(a[i]) for i, e in enumerate(singles)]
        for j in range(4):
            assert np.array_equal(r1[j], np.stack([x[j] for x in r2]))
        assert r1[4]["safety_replaced"].tolist() == [x[4]["safety_replaced"] for x in r2]
        replaced += int(r1[4]["safety_replaced"].sum())
    assert replaced > 0


def test_static_tension_penalty_charges_the_layers_exact_check_of_the_reached_configuration(v1):
    from superball.control.safety import SafetyModel
    from superball.envs import StaticTensionPenalty

    plain, charged = SuperballRollVecEnv(2), StaticTensionPenalty(SuperballRollVecEnv(2), penalty=0.01)
    plain.reset(seed=3), charged.reset(seed=3)
    model = SafetyModel(v1, statics="free")  # the penalty's check: free-floating
    a = np.stack([np.ones(12), -np.ones(12)]).astype(np.float32)  # every motor paying out; every one pulling in
    for _ in range(10):  # 0.2 m of travel: pulled in, the static tension passes the 250 N limit
        r0, (_, r1, _, _, info) = plain.step(a)[1], charged.step(a)
        cold = model.max_tension(np.clip(charged.unwrapped.motor_position, model.lo, model.hi))[0]
        assert np.allclose(info["static_tension"], cold, atol=1e-2)  # warm-started = cold-started solve [N]
        assert np.allclose(r0 - r1, 0.01 * np.maximum(cold - model.limit, 0.0), atol=1e-4)
    assert r1[1] < r0[1] and info["static_tension"][1] > model.limit > info["static_tension"][0]


def test_the_randomizable_names_are_the_fields_of_simparams():
    from dataclasses import fields

    from superball.choices import RANDOMIZABLE
    from superball.envs import SimParams

    assert RANDOMIZABLE == tuple(f.name for f in fields(SimParams))


def test_a_robot_with_lagged_motors_steps_in_the_batch_as_alone():
    """``motor.lag`` (e.g. an identified robot's) in the batched env: each sub-environment equals a single one."""
    v1 = builtin("superball-v1")
    lagged = dataclasses.replace(v1, cables=tuple(
        dataclasses.replace(c, motor=dataclasses.replace(c.motor, lag=0.1)) if c.motor else c for c in v1.cables))  # fmt: skip
    vec = SuperballRollVecEnv(2, robot=lagged)
    singles = [TimeLimit(SuperballRollEnv(**vec.single_kwargs(i)), 600) for i in range(2)]
    o1, _ = vec.reset(seed=4)
    assert np.array_equal(o1, np.stack([e.reset(seed=4 + i)[0] for i, e in enumerate(singles)]))
    rng = np.random.default_rng(2)
    for _ in range(12):
        a = rng.uniform(-1, 1, vec.action_space.shape).astype(np.float32)
        r1, r2 = vec.step(a), [e.step(a[i]) for i, e in enumerate(singles)]
        for k in range(4):
            assert np.array_equal(r1[k], np.stack([x[k] for x in r2]))
