"""Batched closed-loop episodes (``control.episode.run_batch``) against one-by-one ``run_controller``, bit for bit."""

import dataclasses

import numpy as np
import pytest

from superball.control.base import FunctionController
from superball.control.episode import ring_starts, run_batch, run_controller
from superball.control.evaluation import evaluate
from superball.control.rolling import RollingController, load_rolling
from superball.control.stepwise import StepwiseController, load_configs, load_timing
from superball.errors import UserError
from superball.estimation.faces import default_classifier
from superball.model import builtin
from superball.physics.mjcf import Variant, World
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import terrain_from_spec


def same(a, b) -> None:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y, f"{f.name}: {x!r} != {y!r}"


def controllers(robot, k: int):
    """A closed-loop mix: the stepwise controller, the face-triggered rolling gait, and a state-feedback function
    that reads the accelerometers and the centre of mass."""
    if k % 3 == 0:
        return StepwiseController(robot, load_configs(None, robot), default_classifier(robot), **load_timing(), seed=k)
    if k % 3 == 1:
        return RollingController(robot, load_rolling(None, robot), default_classifier(robot), seed=k)
    nominal = Simulator(robot).nominal_rest

    def feedback(t, state):
        lean = np.tanh(state.imu_acc[: len(nominal), 2] / 9.81 + state.com[0])
        return nominal - 0.15 * (1 + np.sin(2 * t + lean))

    return FunctionController(feedback)


@pytest.mark.parametrize("terrain", ["flat", "rocky:roughness=0.05,feature_size=0.5,seed=0"])
def test_a_batch_of_episodes_is_each_episode_alone_bit_for_bit(terrain):
    robot = builtin("superball-v1")

    def sim(k):  # the worlds differ in parameters: gravity and mass
        return Simulator(robot, terrain_from_spec(terrain), World(gravity_scale=(1.0, 0.5, 2.0, 1.0)[k]),
                         Variant(mass_scale=(1.0, 1.0, 1.0, 2.0)[k]))  # fmt: skip

    resets = ring_starts(sim(0), 4, seed=3)
    batched = run_batch([sim(k) for k in range(4)], [controllers(robot, k) for k in range(4)], 4.0, resets, nthread=2)
    for k in range(4):
        alone = run_controller(sim(k), controllers(robot, k), 4.0, resets[k])
        same(batched[k], alone)
    assert any(r.safe_limit.get("substeps_over") for r in batched)  # the records compared were not all empty
    assert any(len(r.faces) > 1 for r in batched)


def test_an_unstable_episode_stops_alone_with_the_same_error():
    probe = builtin("probe")
    world = World(physics_dt=0.02)  # far too coarse for the probe's stiff payload cables
    resets = [{"velocity": (0, 0, -15.0), "height": 0.01}, {"height": 0.5}]
    sims = [Simulator(probe, world=world, control_dt=0.1) for _ in range(2)]
    batched = run_batch(sims, [lambda t, s: None, lambda t, s: None], 2.0, resets, nthread=1)
    alone = run_controller(Simulator(probe, world=world, control_dt=0.1), lambda t, s: None, 2.0, resets[0])
    assert alone.error is not None and "smaller step" in alone.error
    same(batched[0], alone)


def test_batch_inputs_are_checked():
    robot = builtin("superball-v1")
    sim = Simulator(robot)
    with pytest.raises(UserError, match="one of each per episode"):
        run_batch([sim], [], 1.0, [None])
    shared = controllers(robot, 2)
    with pytest.raises(UserError, match="same controller object"):
        run_batch([sim, sim.twin()], [shared, shared], 1.0, [None, None])
    with pytest.raises(UserError, match="same simulator"):
        run_batch([sim, sim], [controllers(robot, 2), controllers(robot, 2)], 1.0, [None, None])


def test_one_controller_for_every_trial_is_evaluated_one_by_one():
    """``controller_for`` returning one object (reset before each trial) gives what it gave before, not a mix."""
    robot = builtin("superball-v1")
    sim, shared = Simulator(robot), controllers(robot, 0)
    got = evaluate(sim, lambda k: shared, 2.0, 3, batch=True)
    alone = [run_controller(sim, shared, 2.0, r) for r in ring_starts(sim, 3)]
    assert [t["distance_m"] for t in got["trials"]] == [r.distance for r in alone]


def test_the_evaluation_side_by_side_is_the_evaluation_one_by_one():
    """Table 6.1's protocol through ``evaluate``: the same dict, trial for trial, either way."""
    robot = builtin("superball-v1")
    sim = Simulator(robot, terrain_from_spec("rocky:roughness=0.05,feature_size=0.5,seed=0"))
    runs = [
        evaluate(sim, lambda k: controllers(robot, k), 3.0, 5, seed=2, batch=side, nthread=2) for side in (True, False)
    ]
    assert runs[0] == runs[1]
    assert {t["faces"] for t in runs[0]["trials"]} != {0}


def test_lagged_motors_in_a_batch_are_the_simulators_lagged_motors():
    """Motor lags of 0.05 and 0.2 s beside a robot without one, in one batch: each episode as alone."""
    v1 = builtin("superball-v1")

    def lagged(tau):
        return dataclasses.replace(v1, cables=tuple(
            dataclasses.replace(c, motor=dataclasses.replace(c.motor, lag=tau)) if c.motor else c for c in v1.cables))  # fmt: skip

    robots = [lagged(0.05), v1, lagged(0.2)]
    resets = ring_starts(Simulator(v1), 3, seed=1)
    batched = run_batch([Simulator(r) for r in robots], [controllers(r, 2) for r in robots], 3.0, resets, nthread=2)
    for k, r in enumerate(robots):
        same(batched[k], run_controller(Simulator(r), controllers(r, 2), 3.0, resets[k]))
    assert batched[0].distance != batched[1].distance  # the lag changed the motion
