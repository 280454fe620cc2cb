"""The dynamic safety filter (issue 29, item 2): predictions through mujoco.rollout, and the filter in closed loop."""

import dataclasses

import numpy as np
import pytest

from superball.control.episode import ring_starts, run_controller
from superball.control.registry import make_controller
from superball.control.safety import DynamicFilter
from superball.errors import UserError
from superball.physics.mujoco_sim import Simulator


@pytest.mark.parametrize("lag", [0.0, 0.1])
def test_the_prediction_is_the_plants_next_period(v1, lag):
    """From the plant's state, the filter's rollout of a command gives the plant's own motor-cable forces (to the
    constraint solver's warm start, which the state does not carry), and counts the substeps the plant's safe-limit
    record counts above 250 N; with lagged motors (``motor.lag``) too, from the speeds the state carries."""
    robot = dataclasses.replace(v1, cables=tuple(
        dataclasses.replace(c, motor=dataclasses.replace(c.motor, lag=lag)) if c.motor else c for c in v1.cables))  # fmt: skip
    sim = Simulator(robot)
    assert sim.lagged == (lag > 0)
    state = sim.reset(face=0)
    filt = DynamicFilter(None, sim, hold_periods=0)
    rng = np.random.default_rng(0)
    motors = [sim.model.actuator(v1.cables[k].name).id for k in sim.motor_index]
    over_predicted = 0
    for _ in range(20):
        target = sim.nominal_rest - rng.uniform(0.0, 0.4, 12)
        tension = filt.tensions(state, target[None])[0]  # (substeps, motors)
        over_predicted += int((tension > 250.0).any(axis=1).sum())
        sim.advance(target)
        np.testing.assert_allclose(tension[-1], -sim.data.actuator_force[motors], atol=1e-3)
        state = sim.state()
    assert over_predicted > 0 and sim.limits.substeps_over == over_predicted


def test_behind_the_filter_the_rolling_gait_keeps_its_cables_under_the_limit_far_more(v1):
    """The packaged rolling gait pulls some motor cable above 250 N in a third of the substeps; behind the filter,
    from the true state, in at most a fifth as many, and it still rolls (measured over these 10 s: 362 -> 13 of
    1 000 substeps, 4.07 -> 2.49 m)."""
    sim = Simulator(v1)
    start = ring_starts(sim, 1)[0]
    plain = run_controller(sim, make_controller("rolling:detect=state", v1), 10.0, start)
    filt = DynamicFilter(make_controller("rolling:detect=state", v1), sim)
    behind = run_controller(sim, filt, 10.0, start)
    assert plain.safe_limit["substeps_over"] > 200
    assert behind.safe_limit["substeps_over"] < plain.safe_limit["substeps_over"] / 5
    assert behind.distance > 1.0 and 0 < filt.replaced < filt.calls


def test_the_filter_refuses_bad_settings_and_open_loop_use(v1):
    sim = Simulator(v1)
    for kwargs, field in (({"margin": -1.0}, "margin"), ({"scales": (0.5, 1.0)}, "scales"),
                          ({"hold_periods": -1}, "hold_periods"), ({"search": -1}, "search")):  # fmt: skip
        with pytest.raises(UserError, match=field):
            DynamicFilter(None, sim, **kwargs)
    with pytest.raises(UserError, match="closed loop"):
        DynamicFilter(lambda t, s: sim.nominal_rest, sim)(0.0, None)


def test_the_search_sends_nothing_less_safe_and_only_runs_where_no_candidate_is_safe(v1):
    """Where a candidate is predicted safe the search does not run and the command sent is the same; where none is,
    the command sent with the search is predicted no less safe than without it (its candidates are a superset)."""
    sim = Simulator(v1)
    plain, searching = DynamicFilter(None, sim), DynamicFilter(None, sim, search=3, seed=1)
    state = sim.reset(face=0)
    rng = np.random.default_rng(2)
    unsafe = 0
    for _ in range(30):
        command = sim.nominal_rest - rng.uniform(0.0, 0.45, 12)  # far reels: often unsafe from the start
        before = plain.predicted_over
        a, _ = plain.filter(command, state)
        b, _ = searching.filter(command, state)
        ea, eb = plain.predict(state, np.stack([a, b]))
        if plain.predicted_over == before:  # a candidate was safe: no search
            assert np.array_equal(a, b) and ea <= 0
        else:
            unsafe += 1
            assert eb <= ea
        state = sim.step(a)
    assert unsafe > 0 and searching.searched == unsafe and 0 <= searching.found <= unsafe
