"""System identification: a fit recovers the parameters it was given, holds back what the recordings cannot
determine, says when the model lacks an effect, and refuses bad input with a clear message."""

import json
from dataclasses import replace

import numpy as np
import pytest

from superball.cli import main
from superball.control import make_controller
from superball.errors import UserError
from superball.io.sensor_log import ENCODERS, TRUTH, SensorLogWriter
from superball.model import builtin, get_robot, to_yaml
from superball.physics.mjcf import World, stable_physics_dt
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import Flat
from superball.sysid import Problem, apply, chunks, fit, identifiability, parse_params, read_recording, simulate

WORLD = World()


def _problem(robot, spec, truth, duration, controller="roll", seed=1, fitted=None):
    """A noise-free recording of the robot with ``spec`` at ``truth`` (stated: 1 mm, 2 mm/s), posed as a fit of
    ``fitted`` (default the same parameters) from its exact start states."""
    params = parse_params(spec, robot, WORLD)
    hw, world, terrain = apply(params, np.asarray(truth, float), robot, WORLD, Flat())
    rec = simulate(Simulator(hw, terrain, world), make_controller(controller, robot), duration, seed=seed)
    rec = replace(rec, position_std=np.full(rec.position_std.shape, 0.001))
    fit_params = params if fitted is None else parse_params(fitted, robot, WORLD)
    return Problem(robot, WORLD, Flat(), fit_params, (rec,), chunks((rec,), 1.0), velocity_std=0.002, fit_starts=False)


def test_placing_a_simulators_own_state_reproduces_its_motion(v1):
    a, b = Simulator(v1), Simulator(v1)
    state = a.reset(seed=0)
    roll = make_controller("roll", v1)
    for _ in range(30):
        state = a.step(roll(a.time, state))
    placed = b.place(state.node_pos, state.node_vel, state.rest_length[a.motor_index], a.time)
    assert np.allclose(placed.node_pos, state.node_pos, atol=1e-12)
    assert np.allclose(placed.node_vel, state.node_vel, atol=1e-12)
    for _ in range(10):  # only the spin about each rod's axis is unknown: the motions stay within 0.1 mm
        targets = roll(a.time, state)
        state, other = a.step(targets), b.step(targets)
        assert np.abs(other.node_pos - state.node_pos).max() < 1e-4
    with pytest.raises(UserError, match="node positions and velocities"):
        b.place(state.node_pos[:3], state.node_vel, state.rest_length[a.motor_index])


def test_a_fit_recovers_the_stiffness_damping_and_end_cap_mass_it_was_given(v1):
    """Stiffness +30 % (passive) and -30 % (actuated), damping x3, end caps holding 60 % of the mass instead of
    80 %: recovered from 15 s of rolling (noise-free positions, 1 s chunks)."""
    truth = [1.3, 0.7, 3.0, 0.6]
    problem = _problem(v1, "stiffness:passive,stiffness:actuated,damping,end_mass_fraction", truth, 15.0)
    res = fit(problem, workers=1)
    values = {p.name: p.value for p in res.params}
    assert all(p.status == "identified" for p in res.params), [(p.name, p.status) for p in res.params]
    # measured: 1.3008, 0.7008, 3.109, 0.618 (start states without the rods' spin bias damping and the cap share)
    tol = {"stiffness:passive": 0.01, "stiffness:actuated": 0.01, "damping": 0.2, "end_mass_fraction": 0.03}
    for (name, v), t in zip(values.items(), truth):
        assert abs(v - t) <= tol[name], (name, v, t)
    assert res.residual_rms_after < 0.1 * res.residual_rms_before and not res.lacks_effect


@pytest.mark.slow
def test_with_sensor_noise_the_intervals_hold_the_truth_and_the_end_cap_share_is_held_back(v1):
    """60 s of rolling seen with 5 mm position and 1 cm/s velocity noise per node, start states fitted: the
    stiffnesses and the damping come back with 95 % intervals that contain the truth; the end caps' share of the
    mass cannot be told from the noise and is held back (measured: 1.311, 0.7145, 2.991; share held)."""
    params = parse_params("stiffness:passive,stiffness:actuated,damping,end_mass_fraction", v1, WORLD)
    truth = np.array([1.3, 0.7, 3.0, 0.6])
    hw, world, terrain = apply(params, truth, v1, WORLD, Flat())
    rec = simulate(Simulator(hw, terrain, world), make_controller("roll", v1), 60.0, seed=1).with_noise(0.005, 0.01, 3)
    res = fit(Problem(v1, WORLD, Flat(), params, (rec,), chunks((rec,), 1.0), velocity_std=0.01), workers=2)
    for p, t in zip(res.params[:3], truth):
        assert p.status == "identified" and p.interval[0] <= t <= p.interval[1], (p.name, p.value, p.interval)
    assert res.params[3].status == "not identifiable" and not res.lacks_effect


def test_a_fit_recovers_the_routing_friction_of_the_actuated_cables(v1):
    """20 N of dry friction where the actuated cables run through the end caps (a model feature of the robot file,
    MuJoCo's tendon frictionloss), with damping x2 and actuated stiffness +20 %: recovered from 15 s of rolling,
    starting from no friction (on the parameter's lower bound)."""
    problem = _problem(v1, "routing_friction:actuated,damping,stiffness:actuated", [20.0, 2.0, 1.2], 15.0)
    res = fit(problem, workers=1)
    got = [p.value for p in res.params]
    # measured: 19.06 N, 1.936, 1.161
    assert abs(got[0] - 20.0) < 2.0 and abs(got[1] - 2.0) < 0.2 and abs(got[2] - 1.2) < 0.06, got
    assert res.residual_rms_after < 0.15 * res.residual_rms_before


def test_a_fit_recovers_a_50_ms_motor_lag(v1):
    """The "hardware" motors answer with a 50 ms first-order lag (the robot file's ``motor.lag``), the actuated cables
    are 20 % stiffer: recovered from 10 s of commands and positions, starting from an ideal motor (measured:
    0.0496 s, 1.205)."""
    problem = _problem(v1, "motor_lag,stiffness:actuated", [0.05, 1.2], 10.0)
    res = fit(problem, workers=1)
    lag, k = res.params
    assert lag.status == "identified" and abs(lag.value - 0.05) < 0.005 and lag.interval[0] <= 0.05 <= lag.interval[1]
    assert abs(k.value - 1.2) < 0.02


def test_what_a_robot_at_rest_cannot_show_is_held_and_named(v1):
    """Nothing slides or rolls under ``hold``: the friction parameters are not identifiable, are held at the
    model's values without an interval, and the report names the motion that would show them."""
    problem = _problem(v1, "friction,rolling_friction", [0.6, 0.08], 3.0, controller="hold")
    res = fit(problem, workers=1)
    for p in res.params:
        assert p.status == "not identifiable" and not p.confident and p.interval is None
        assert p.value == p.nominal and p.excitation
    assert res.params[0].as_dict()["excitation"].startswith("motions in which end caps slide")


def test_mass_stiffness_and_damping_scaled_together_are_confounded(v1):
    problem = _problem(v1, "stiffness,damping,mass", [1.2, 1.5, 1.1], 6.0)
    res = fit(problem, workers=1)
    mass = res.params[2]
    assert mass.status == "not identifiable" and set(mass.confounded) == {"stiffness", "damping"}
    assert "weigh the robot" in mass.excitation
    for p, ratio in zip(res.params[:2], (1.2 / 1.1, 1.5 / 1.1)):  # right only if the mass is: the true ratios
        assert p.status == "conditional" and p.confounded == ("mass",) and not p.confident
        assert abs(p.value - ratio) < 0.05 * ratio, (p.name, p.value, ratio)  # measured: 1.087, 1.341


def test_an_effect_the_fit_cannot_model_is_reported_not_hidden(v1):
    """The "hardware" has motors at half speed and 30 % more mass; fitting the ground friction alone cannot explain
    that: the report says the model lacks an effect, how much it leaves, and claims no confident value."""
    spec = "motor_speed,mass"
    params = parse_params(spec, v1, WORLD)
    hw, world, terrain = apply(params, np.array([0.5, 1.3]), v1, WORLD, Flat())
    rec = simulate(Simulator(hw, terrain, world), make_controller("roll", v1), 6.0, seed=1)
    rec = replace(rec, position_std=np.full(rec.position_std.shape, 0.005))
    problem = Problem(v1, WORLD, Flat(), parse_params("friction", v1, WORLD), (rec,), chunks((rec,), 1.0))
    res = fit(problem, workers=1)
    assert res.lacks_effect and res.chi2_after > 4
    assert all(not p.confident for p in res.params if p.status != "not identifiable")
    assert res.unexplained > 0.3, res.unexplained


def test_identifiability_holds_back_one_of_two_columns_the_data_cannot_tell_apart():
    params = parse_params("stiffness:passive,stiffness:actuated,damping", builtin("superball-v1"), WORLD)
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(200, 1)), rng.normal(size=(200, 1))
    J = np.hstack([a, 2 * a, b])  # the first two only ever act together
    an = identifiability(J, params)
    assert an.identifiable.tolist().count(False) == 1 and an.identifiable[2]
    held = int(np.flatnonzero(~an.identifiable)[0])
    assert an.partners[held] == (params[1 - held].name,)


@pytest.mark.parametrize(
    "spec, message",
    [
        ("stiffnes", "unknown parameter 'stiffnes'"),
        ("stiffness:c99", "'c99' is not a cable"),
        ("friction:c0", "takes no target"),
        ("rest_offset", "needs a cable"),
        ("damping=3:1", "finite LOW < HIGH"),
        ("damping=2:5", "outside the bounds"),
        ("stiffness,stiffness:c0", "overlaps"),
        ("damping,damping", "given twice"),
        ("", "name at least one"),
    ],
)
def test_bad_parameter_specs_are_refused_with_the_reason(v1, spec, message):
    with pytest.raises(UserError, match=message):
        parse_params(spec, v1, WORLD)


def test_sysid_runs_on_a_run_log_and_writes_a_robot_every_command_reads(tmp_path, capsys):
    assert main(["sim", "--duration", "3", "--seed", "1", "--out", str(tmp_path / "a"), "--quiet"]) == 0
    assert main(["sim", "--duration", "3", "--seed", "2", "--out", str(tmp_path / "b"), "--quiet"]) == 0
    out = tmp_path / "fit"
    argv = ["sysid", str(tmp_path / "a" / "log.mcap"), "--held-out", str(tmp_path / "b" / "log.mcap"),
            "--params", "damping,friction", "--workers", "1", "--max-iter", "3", "--out", str(out), "--quiet"]  # fmt: skip
    assert main(argv) == 0
    report = json.loads((out / "report.json").read_text())
    assert [p["name"] for p in report["fit"]["params"]] == ["damping", "friction"]
    assert report["held_out"]["chunks"] == 3 and report["log_kinds"] == ["run log"]
    robot = get_robot(str(out / "robot.yaml"))
    assert robot.name == builtin("superball-v1").name + "-identified" and robot.ring == builtin("superball-v1").ring
    page = (out / "report.html").read_text()
    assert "data:image/png;base64," in page and "http" not in page.replace("http-equiv", "")
    for name in ("params.png", "residuals.png", "heldout.png", "world.json"):
        assert (out / name).stat().st_size > 0
    assert "held out: RMS error" in capsys.readouterr().out
    assert main(["sysid", str(tmp_path / "a" / "log.mcap"), "--params", "dampin", "--out", str(out)]) == 2
    assert "unknown parameter 'dampin'" in capsys.readouterr().err
    assert main(["sysid", str(tmp_path / "nothing.mcap"), "--out", str(out)]) == 2


def _sensor_log(path, robot, times, with_encoders=True, encoders_from=0):
    setup = {"robot": robot.name, "modules": list(robot.node_names), "n_anchors": 0, "anchors_nominal": [],
             "sensor_offset": 0.1}  # fmt: skip
    with SensorLogWriter(path, setup) as w:
        for t in times:
            w.write(TRUTH, {"time": t, "node_pos": robot.node_positions.tolist(), "node_vel": [[0.0] * 3] * 12,
                            "com": [0.0] * 3, "bottom_face": 0})  # fmt: skip
            if with_encoders and t >= times[encoders_from]:
                w.write(ENCODERS, {"time": t, "motor_position": [0.0] * 12})


def test_bad_sensor_logs_are_refused_naming_the_channel(tmp_path, v1):
    _sensor_log(tmp_path / "ok.mcap", v1, np.arange(10) * 0.1)
    rec = read_recording(tmp_path / "ok.mcap", v1, 0.005)
    assert rec.kind == "sensor log (truth)" and rec.motor_position.shape == (10, 12) and rec.targets is None
    _sensor_log(tmp_path / "jump.mcap", v1, [0.0, 0.1, 0.2, 0.3, 1.3, 1.4, 1.5])
    with pytest.raises(UserError, match=r"/truth/state: the clock jumps from 0.3000 s to 1.3000 s"):
        read_recording(tmp_path / "jump.mcap", v1, 0.005)
    _sensor_log(tmp_path / "late.mcap", v1, np.arange(10) * 0.1, encoders_from=3)  # the radios start first
    rec = read_recording(tmp_path / "late.mcap", v1, 0.005)
    assert rec.kind == "sensor log (truth; 3 states outside the encoders' span left out)" and len(rec.time) == 7
    _sensor_log(tmp_path / "short.mcap", v1, np.arange(10) * 0.1, encoders_from=8)
    with pytest.raises(UserError, match=r"/sensors/encoders covers 0.80-0.90 s but /truth/state 0.00-0.90 s"):
        read_recording(tmp_path / "short.mcap", v1, 0.005)
    _sensor_log(tmp_path / "noenc.mcap", v1, np.arange(10) * 0.1, with_encoders=False)
    with pytest.raises(UserError, match="channel /sensors/encoders is missing"):
        read_recording(tmp_path / "noenc.mcap", v1, 0.005)
    with pytest.raises(UserError, match=r"field 'node_pos' has shape \(12, 3\) per message; this robot needs"):
        read_recording(tmp_path / "ok.mcap", get_robot(_prism(tmp_path)), 0.005)


def _prism(tmp_path):
    from pathlib import Path

    path = tmp_path / "prism.yaml"
    path.write_text((Path(__file__).parent.parent / "examples" / "prism-3bar.yaml").read_text())
    return str(path)


def test_the_identified_robot_file_round_trips(v1, tmp_path):
    params = parse_params("stiffness:actuated,rest_offset:c1,motor_speed,end_mass_fraction,routing_friction:c1,"
                          "motor_lag", v1, WORLD)  # fmt: skip
    robot, _, _ = apply(params, np.array([1.2, 0.01, 0.8, 0.7, 12.5, 0.04]), v1, WORLD, Flat())
    (tmp_path / "r.yaml").write_text(to_yaml(robot))
    back = get_robot(str(tmp_path / "r.yaml"))
    c1 = next(c for c in back.cables if c.name == "c1")
    assert c1.rest_length == pytest.approx(v1.cable_rest_length(v1.cables[1]) + 0.01) and c1.routing_friction == 12.5
    assert all(c.routing_friction == 0 for c in back.cables if c.name != "c1")
    assert back.motors[0].stiffness == pytest.approx(1.2 * v1.motors[0].stiffness)
    assert back.motors[0].drive.max_speed == pytest.approx(0.8 * v1.motors[0].drive.max_speed)
    assert all(r.end_mass_fraction == 0.7 for r in back.rods) and stable_physics_dt(back) > 0
    assert all(c.drive.lag == 0.04 for c in back.motors)


def test_the_plan_picks_the_motion_that_shows_the_damping_and_names_what_none_shows(tmp_path, capsys):
    """A robot at rest shows nothing of the cables' damping; fast sine waves on every motor show it. Friction of the
    end caps shows in neither (no cap slides), and the plan says what motion it needs."""
    out = tmp_path / "plan"
    assert main(["sysid-plan", "--params", "damping,friction", "--candidates", "hold;sines:amplitude=0.1,frequency=3",
                 "--duration", "4", "--workers", "2", "--quiet", "--out", str(out)]) == 0  # fmt: skip
    plan = json.loads((out / "plan.json").read_text())
    rows = {r["controller"]: r for r in plan["candidates"]}
    assert plan["best"] == "sines:amplitude=0.1,frequency=3" and rows[plan["best"]]["identifiable"] == ["damping"]
    assert rows["hold"]["identifiable"] == [] and all(r["safe"] for r in rows.values())
    err = capsys.readouterr().out
    assert "friction: no candidate determines it; it needs motions in which end caps slide" in err
    assert "record it: superball sim --robot superball-v1 --terrain flat --controller 'sines:amplitude=0.1," in err
    assert main(["sysid-plan", "--candidates", "hold;nonsense", "--out", str(tmp_path / "bad")]) == 2
    assert "--candidates: unknown controller 'nonsense'" in capsys.readouterr().err and not (tmp_path / "bad").exists()
