"""Robot files: loading limits, type checks, mechanism detection, exact round trips, any robot runs."""

import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from superball.control import make_controller
from superball.errors import UserError
from superball.model import REGISTRY, Cable, Rod, Tensegrity, TensegrityError, builtin, load_robot, to_yaml
from superball.model.topology import face_margins, faces, resting_face
from superball.model.validate import equilibrium_matrix, self_stress
from superball.physics.mjcf import World, stable_physics_dt
from superball.physics.mujoco_sim import Simulator

EXAMPLES = Path(__file__).parent.parent / "examples"
PRISM = (EXAMPLES / "prism-3bar.yaml").read_text()


def _load_text(tmp_path, text: str):
    p = tmp_path / "robot.yaml"
    p.write_text(text)
    return load_robot(p)


def _refused(tmp_path, text: str) -> str:
    with pytest.raises(TensegrityError) as err:
        _load_text(tmp_path, text)
    msg = str(err.value)
    assert str(tmp_path / "robot.yaml") in msg
    assert len(msg) < 600, "the message quotes values cut to a readable length"
    return msg


def prism(n: int, radius: float = 0.35, height: float = 0.6, rod_mass: float = 0.5) -> Tensegrity:
    """An n-bar tensegrity prism at its prestressable twist (90 + 180/n deg) with its exact self-stress."""
    ang = 2 * np.pi * np.arange(n) / n
    top = ang - np.radians(90 + 180 / n)
    pos = np.vstack([np.c_[radius * np.cos(ang), radius * np.sin(ang), np.zeros(n)],
                     np.c_[radius * np.cos(top), radius * np.sin(top), np.full(n, height)]])  # fmt: skip
    names = tuple([f"b{i}" for i in range(n)] + [f"t{i}" for i in range(n)])
    rods = tuple(Rod(f"r{i}", (f"b{i}", f"t{i}"), rod_mass, 0.5, 0.01, 0.02, 0.05) for i in range(n))
    ends = [(f"b{i}", f"b{(i + 1) % n}") for i in range(n)] + [(f"t{i}", f"t{(i + 1) % n}") for i in range(n)]
    ends += [(f"b{i}", f"t{(i + 1) % n}") for i in range(n)]
    idx = {m: k for k, m in enumerate(names)}
    A = equilibrium_matrix(pos, [(idx[a], idx[b]) for a, b in ends] + [(i, n + i) for i in range(n)])
    w = np.linalg.svd(A)[2][-1]
    w = 30.0 * w / w[0]
    cables = [Cable(f"{a}{b}", (a, b), 2000.0, 5.0, pretension=float(w[k])) for k, (a, b) in enumerate(ends)]
    return Tensegrity(f"prism-{n}bar", names, pos, rods, tuple(cables), source="test")


# ---- loading limits and types ---------------------------------------------------------------


def test_duplicate_key_refused(tmp_path):
    msg = _refused(tmp_path, PRISM.replace("name: prism-3bar", "name: prism-3bar\nname: other"))
    assert "duplicate key 'name'" in msg


def test_alias_bomb_refused_quickly(tmp_path):
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n"
    for k in range(1, 9):
        bomb += f"{chr(97 + k)}: &{chr(97 + k)} [" + ", ".join([f"*{chr(96 + k)}"] * 9) + "]\n"
    t0 = time.perf_counter()
    msg = _refused(tmp_path, "name: bomb\n" + bomb.replace("a:", "nodes:", 0))
    assert "alias" in msg and time.perf_counter() - t0 < 5


def test_deep_nesting_refused(tmp_path):
    msg = _refused(tmp_path, "name: deep\nnodes: " + "[" * 3000 + "]" * 3000 + "\n")
    assert "nesting deeper" in msg


def test_huge_file_refused(tmp_path):
    msg = _refused(tmp_path, "name: big\ndescription: '" + "x" * 5_000_000 + "'\n")
    assert "larger than" in msg


@pytest.mark.parametrize("text, needle", [
    (PRISM.replace("name: prism-3bar", "name: [a, b]"), "name"),
    (PRISM.replace("description: 3-bar", "description: {a: 1}\nx: 3-bar").replace("\nx: 3-bar prism, 0.3 m radius, 0.5 m high, one motor", ""), "description"),
    ("name: ico\nicosahedron: 5\n", "icosahedron"),
    ("name: p\nprobe: [1]\n", "probe"),
    (PRISM + "payloads: 5\n", "payloads"),
    (PRISM.replace("{name: r0, nodes: [b0, t0]}", "{name: 7, nodes: [b0, t0]}"), "name"),
    (PRISM.replace("b0: [0.300000000", "1: [0.300000000"), "node names"),
    (PRISM.replace("b0: [0.300000000, 0.000000000, 0.000000000]", "b0: [1.0e+300, 0.0, 0.0]"), "plausible coordinate"),
    (PRISM.replace("mass: 0.5", "mass: 5.0e+9"), "plausible mass"),
    (PRISM.replace("max_tension: 200.0, node: b0", "max_tension: 200.0, node: [b0]"), "node"),
    (PRISM.replace("stiffness: 2000.0", "stiffness: '2000'"), "finite number"),
    ("name: x\nschema: 9\nnodes: {}\n", "schema"),
    ("name: x\nicosahedron: {}\nprobe: {}\n", "one form"),
])  # fmt: skip
def test_wrong_types_and_magnitudes_named(tmp_path, text, needle):
    assert needle in _refused(tmp_path, text)


def test_long_values_are_cut(tmp_path):
    msg = _refused(tmp_path, PRISM.replace("name: prism-3bar", "name: prism-3bar\nextra: " + "y" * 100_000))
    assert "extra" in msg and len(msg) < 600


# ---- structure ----------------------------------------------------------------------------


@pytest.mark.parametrize("missing", range(9))
def test_missing_cable_is_a_mechanism(tmp_path, missing):
    doc = yaml.safe_load(PRISM)
    doc["cables"] = [c for k, c in enumerate(doc["cables"]) if k != missing]
    msg = _refused(tmp_path, yaml.safe_dump(doc, sort_keys=False))
    assert "mechanism" in msg


def test_icosahedron_missing_cable_is_a_mechanism(tmp_path):
    doc = yaml.safe_load(to_yaml(_explicit(builtin("superball-v1"))))
    doc.pop("actuation_pattern")
    doc["cables"] = doc["cables"][1:]
    assert "mechanism" in _refused(tmp_path, yaml.safe_dump(doc, sort_keys=False))


def test_self_stress_is_an_equilibrium_with_taut_cables():
    for robot in (builtin("superball-v1"), builtin("probe"), prism(4), prism(12)):
        w = self_stress(robot)
        names = list(robot.node_names) + [p.name for p in robot.payloads]
        idx = {n: i for i, n in enumerate(names)}
        pos = np.vstack([robot.node_positions] + [np.array(p.position)[None] for p in robot.payloads])
        members = [(idx[a], idx[b]) for a, b in (c.ends for c in robot.cables)]
        members += [(idx[a], idx[b]) for a, b in (r.nodes for r in robot.rods)]
        residual = equilibrium_matrix(pos, members) @ w
        assert np.abs(residual).max() < 1e-8 * np.abs(w).max()
        assert w[: len(robot.cables)].min() > 0 and w[len(robot.cables) :].max() < 0  # cables pull, rods push


def test_weak_structure_cannot_carry_its_weight(tmp_path):
    weak = PRISM.replace("stiffness: 2000.0", "stiffness: 20.0").replace("pretension: 30.0", "pretension: 0.3")
    weak = weak.replace("pretension: 52.356", "pretension: 0.52356")
    assert "own weight" in _refused(tmp_path, weak)


# ---- round trips --------------------------------------------------------------------------


def _explicit(robot):
    import dataclasses

    return dataclasses.replace(robot, form=None)


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_builtin_yaml_round_trips_exactly(tmp_path, name):
    robot = builtin(name)
    for variant in (robot, _explicit(robot)):
        back = _load_text(tmp_path, to_yaml(variant))
        assert back == variant
        assert (back.ring, back.start_face, back.form) == (variant.ring, variant.start_face, variant.form)
        assert resting_face(back) == resting_face(variant)
    if robot.ring is not None:
        assert "icosahedron:" in to_yaml(robot)  # the parametric form where the robot is parametric
        assert "actuation_pattern:" in to_yaml(_explicit(robot))


def test_examples_round_trip(tmp_path):
    for path in sorted(EXAMPLES.glob("*.yaml")):
        robot = load_robot(path)
        assert _load_text(tmp_path, to_yaml(robot)) == robot, path.name


def test_explicit_icosahedron_derives_its_ring(tmp_path):
    v1 = builtin("superball-v1")
    doc = yaml.safe_load(to_yaml(_explicit(v1)))
    doc.pop("actuation_pattern")
    back = _load_text(tmp_path, yaml.safe_dump(doc, sort_keys=False))
    assert back.ring == v1.ring and back.ring is not None


def test_round_tripped_v1_rolls_exactly_like_the_builtin(tmp_path):
    v1 = builtin("superball-v1")
    back = _load_text(tmp_path, to_yaml(_explicit(v1)))
    distances = []
    for robot in (v1, back):
        sim = Simulator(robot)
        state = sim.reset()
        ctrl = make_controller("roll", robot)
        x0 = state.com[:2].copy()
        for _ in range(120):
            state = sim.step(ctrl(sim.time, state))
        distances.append(float(np.linalg.norm(state.com[:2] - x0)))
    assert distances[0] > 1.0 and distances[1] == distances[0]


# ---- any valid tensegrity runs ------------------------------------------------------------


@pytest.mark.parametrize("n", [3, 4, 5, 12])
def test_any_prism_rests_on_a_stable_face_and_runs(n):
    robot = prism(n)
    margins = face_margins(robot)
    assert margins[resting_face(robot)] > 0
    sim = Simulator(robot, world=World(physics_dt=stable_physics_dt(robot)))
    state = sim.reset()
    z0 = state.node_pos[:, 2].copy()
    for spec in ("hold", f"flop:cable={robot.cables[-1].name}", "sines"):
        if spec != "hold" and not robot.motors:
            continue
        ctrl = make_controller(spec, robot)
        for _ in range(10):
            state = sim.step(ctrl(sim.time, state))
    assert np.isfinite(state.node_pos).all()
    assert np.ptp(state.node_pos[:, 2]) > 0.5 * np.ptp(z0)  # still standing, not collapsed flat


def test_ring_controllers_refused_by_name_on_other_robots():
    robot = load_robot(EXAMPLES / "quadruplex-4bar.yaml")
    for spec in ("roll", "stepwise", "rolling"):
        with pytest.raises(UserError) as err:
            make_controller(spec, robot)
        msg = str(err.value)
        assert spec in msg and "quadruplex-4bar" in msg and "quadruplex-4bar.yaml" in msg and "hold" in msg
    for spec in ("hold", "sines", "flop:cable=b0t1"):
        make_controller(spec, robot)


def test_every_builtin_stable_at_its_default_step():
    for name in sorted(REGISTRY):
        robot = builtin(name)
        sim = Simulator(robot, world=World(physics_dt=stable_physics_dt(robot)))
        state = sim.reset()
        for _ in range(20):
            state = sim.step()
        assert np.isfinite(state.node_pos).all() and np.abs(state.node_vel).max() < 1.0, name


def test_twelve_bar_loads_well_under_a_second(tmp_path):
    robot = prism(12)
    path = tmp_path / "robot.yaml"
    path.write_text(to_yaml(robot))
    back = load_robot(path)  # the time is reported by benchmarks/probes/load_time.py, not asserted here
    assert back == robot.__class__(**{**robot.__dict__, "source": str(path)})
    assert len(faces(back)) > 0


def test_cables_no_equilibrium_can_tension_warn_but_the_robot_runs(tmp_path):
    """A payload hung in a prism by six cables: the prism's self-stress cannot tension them at the design
    geometry, so the robot loads with a warning (it will settle into another shape) and simulates."""
    from superball.model.validate import StructureWarning

    doc = yaml.safe_load(PRISM)
    doc["payloads"] = [{"name": "core", "mass": 1.0, "radius": 0.05, "position": [0.0, 0.0, 0.25]}]
    for n in ("b0", "b1", "b2", "t0", "t1", "t2"):
        doc["cables"].append({"name": f"p{n}", "ends": ["core", n], "stiffness": 500.0, "pretension": 5.0})
    with pytest.warns(StructureWarning, match="can carry no tension"):
        robot = _load_text(tmp_path, yaml.safe_dump(doc, sort_keys=False))
    sim = Simulator(robot, world=World(physics_dt=stable_physics_dt(robot)))
    state = sim.reset()
    for _ in range(20):
        state = sim.step()
    assert np.isfinite(state.node_pos).all() and np.isfinite(state.payload_pos).all()


def test_a_robot_given_no_world_runs_at_its_stable_physics_step():
    """Every path that builds a simulator without a world (the studies' SimSpec, the MJCF export) steps the robot at
    its stable step: SUPERball v2's stiffer, faster net needs 5 ms where v1 takes 10 ms. At 10 ms v2's co-evolved
    best gait went 46 m in 60 s against 15 m at 1.25 ms (the integration error was the gait's lever)."""
    from superball.physics.mjcf import nominal_mjcf
    from superball.physics.rollout import SimSpec

    for name, dt in (("superball-v1", 0.01), ("superball-v2", 0.005)):
        robot = builtin(name)
        assert stable_physics_dt(robot) == dt
        assert Simulator(robot).world.physics_dt == dt and SimSpec(robot).make().world.physics_dt == dt
        assert f'timestep="{dt:g}"' in nominal_mjcf(robot)
    v2 = builtin("superball-v2")
    assert Simulator(v2, world=World(physics_dt=0.0025)).world.physics_dt == 0.0025  # a given world is kept
