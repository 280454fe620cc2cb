"""The Controller contract: every spec of the controller registry and every wrapper passes the checker, and
look-alikes that implement part of the Protocol are refused instead of being wrapped."""

from pathlib import Path

import numpy as np
import pytest

from superball.control.base import FunctionController, as_controller, check_controller, nominal_rest
from superball.control.gaits import StepSignals, save_policy
from superball.control.policy_files import MLP
from superball.control.registry import REGISTRY, make_controller
from superball.control.safety import SAFETY_MODES, build_database, safe_wrapper
from superball.experiments.reality_gap import Link
from superball.physics.mujoco_sim import Simulator

POLICIES = Path(__file__).resolve().parents[1] / "docs" / "notes" / "issue-18" / "policies"


def _spec_files(name: str, robot, tmp: Path) -> str:
    """A spec of registry entry ``name``, with a file for those that read one."""
    if name == "gait":
        rest = nominal_rest(robot)
        values = tuple(tuple(float(r - d) for d in (0.0, 0.1, 0.05)) for r in rest)
        return f"gait:{save_policy(tmp / 'gait.json', StepSignals(values, 3.0), robot.name)}"
    if name == "policy":
        obs = 12  # limited: one bar-axis acceleration per end cap
        pol = MLP(obs, len(robot.motors), (8,))
        rng = np.random.default_rng(0)
        pol.params = [(rng.normal(size=(obs, 8)) * 0.1, np.zeros(8)), (rng.normal(size=(8, pol.act_dim)) * 0.01,
                                                                       np.zeros(pol.act_dim))]  # fmt: skip
        pol.save(tmp / "policy.npz", {"kind": "mdgps", "robot": robot.name, "obs_mode": "limited"})
        return f"policy:{tmp / 'policy.npz'}"
    if name == "rl":
        return f"rl:{POLICIES / 'limited-history8' / 'policy.zip'}"
    if name == "rolling":  # the true bottom face: the same controller without training a face classifier
        return "rolling:detect=state"
    return name


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_every_registered_controller_passes_the_checker(name, v1, tmp_path):
    if name == "rl":
        pytest.importorskip("stable_baselines3")
    sim = Simulator(v1)
    controller = make_controller(_spec_files(name, v1, tmp_path), v1)
    check_controller(controller, v1, sim.reset(seed=0))


def test_wrappers_pass_the_checker(v1):
    sim = Simulator(v1)
    state = sim.reset(seed=0)
    rest = nominal_rest(v1)
    check_controller(FunctionController(lambda t, s: rest - 0.01 * t), v1, state)
    link = Link(make_controller("rolling:detect=state", v1), rest, lag_steps=1, loss=0.3, seed=4)
    check_controller(link, v1, state)
    assert as_controller(link) is link  # the episode runner resets the link and the controller inside it


@pytest.mark.parametrize("mode", SAFETY_MODES)
def test_the_safety_layer_passes_the_checker_in_every_mode(mode, v1, tmp_path):
    build_database(v1, tmp_path / "db", rays=100, chunk=100, workers=1, progress=False)
    spec = str(tmp_path / "db") if mode == "nearest" else f"{mode}:{tmp_path / 'db'}"
    for inner in ("roll", "rolling:detect=state"):  # open loop and closed loop behind the layer
        safe = safe_wrapper(make_controller(inner, v1), v1, spec)
        check_controller(safe, v1, Simulator(v1).reset(seed=0))
        assert safe.open_loop is False  # reach and stop read the motors' positions from the state


def test_look_alikes_are_refused_not_wrapped(v1):
    class HalfController:  # reset and __call__ but no open_loop: wrapping it would drop its reset
        def reset(self, seed=None):
            pass

        def __call__(self, t, state):
            return np.zeros(12)

    with pytest.raises(TypeError, match="HalfController implements part of the Controller protocol .* lacks open_loop"):
        as_controller(HalfController())
    assert isinstance(as_controller(lambda t, s: np.zeros(12)), FunctionController)


def test_the_checker_finds_what_is_broken(v1):
    sim = Simulator(v1)
    state = sim.reset(seed=0)
    rest = nominal_rest(v1)

    class Forgetful:  # reset does not clear its counter
        open_loop = False

        def __init__(self):
            self.k = 0

        def reset(self, seed=None):
            pass

        def __call__(self, t, state):
            self.k += 1
            return rest - 0.001 * self.k

    class Shared(Forgetful):  # hands out the same array every call
        def __call__(self, t, state):
            return rest

    class Peeking(FunctionController):  # claims open loop but reads the state
        open_loop = True

    with pytest.raises(AssertionError, match="reset misses state"):
        check_controller(Forgetful(), v1, state)
    with pytest.raises(AssertionError, match="returned an array it returned before"):
        check_controller(Shared(), v1, state)
    with pytest.raises(AssertionError, match="expected \\(12,\\)"):
        check_controller(FunctionController(lambda t, s: np.zeros(3)), v1, state)
    with pytest.raises(AssertionError, match="open_loop is True but the targets depend on the state"):
        check_controller(Peeking(lambda t, s: rest if s is None else rest - 0.01), v1, state)
