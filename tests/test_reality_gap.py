"""Reality-gap check: the lossy, late command link, the perturbed robot, the policy's sensor channel,
and the policy behind the safety layer."""

import json

import numpy as np
import pytest

from superball.experiments.reality_gap import Link, Perturbation, _simulator, run_reality_gap


def test_link_delays_commands_by_whole_periods_and_holds_lost_ones():
    initial = np.zeros(12)
    link = Link(lambda t, s: np.full(12, t + 1.0), initial, lag_steps=2, loss=0.0, seed=0)
    out = [link(float(t), None) for t in range(5)]
    assert np.array_equal(out[0], initial) and np.array_equal(out[1], initial)
    assert [o[0] for o in out[2:]] == [1.0, 2.0, 3.0]  # the command of period t arrives at t + 2
    lossy = Link(lambda t, s: np.full(12, t + 1.0), initial, lag_steps=0, loss=0.3, seed=1)
    prev = lossy(0.0, None)
    held = 0
    for t in range(1, 400):
        u = lossy(float(t), None)
        fresh = u == t + 1.0
        assert np.array_equal(u[~fresh], prev[~fresh])  # a lost command: the motor keeps its last target
        held += int((~fresh).sum())
        prev = u
    assert lossy.lost / lossy.sent == pytest.approx(0.3, abs=0.03)
    lossy.reset()
    assert lossy.lost == lossy.sent == 0 and np.array_equal(lossy.last, initial)


def test_perturbation_changes_the_robot_and_rejects_bad_values(v1):
    nominal, sim = _simulator(v1, None), _simulator(v1, Perturbation(friction=0.5, mass_scale=1.2, motor_speed=0.5))
    np.testing.assert_allclose(sim.max_speed, 0.5 * nominal.max_speed)
    assert sim.model.body_mass.sum() == pytest.approx(1.2 * nominal.model.body_mass.sum(), rel=1e-6)
    caps = [g for g in range(sim.model.ngeom) if sim.model.geom_friction[g, 2] > 0]  # caps have rolling friction
    assert caps and np.allclose(sim.model.geom_friction[caps, 0], 0.5)
    for bad in (dict(packet_loss=1.0), dict(mass_scale=0.0), dict(lag=-0.1), dict(friction=float("nan"))):
        with pytest.raises(ValueError, match="perturbation"):
            Perturbation(**bad)


@pytest.mark.slow
def test_policy_behind_the_safety_layer_on_the_perturbed_robot(v1, tmp_path):
    from superball.control.policies import load_policy_controller
    from superball.control.safety import SafeController, SafetyModel, build_database
    from superball.learning.mdgps.global_policy import MLPPolicy

    build_database(v1, tmp_path / "db", rays=200, chunk=100, workers=1, progress=False)
    pol = MLPPolicy(12, 12, (8, 8, 8), seed=0)
    pol.params = [(W, b + (0.3 if i == len(pol.params) - 1 else 0.0)) for i, (W, b) in enumerate(pol.params)]
    path = pol.save(tmp_path / "policy.npz", info={"kind": "mdgps", "robot": v1.name, "obs_mode": "limited"})
    ctrl = load_policy_controller(path, v1, safety=tmp_path / "db")
    assert isinstance(ctrl, SafeController)
    sim = _simulator(v1, None)
    state = sim.reset()
    model = SafetyModel(v1)
    for _ in range(5):
        u = ctrl(sim.time, state)
        assert model.is_safe(model.nominal - u)[0]
        state = sim.step(u)
    # the sensor channel: a lost reading holds its last value
    noisy = load_policy_controller(path, v1, noise=0.0, dropout=0.5, seed=3)
    noisy(0.0, state)
    first = noisy.corrupt.last.copy()
    noisy(0.1, sim.step(sim.nominal_rest - 0.1))
    assert 0 < int((noisy.corrupt.last == first).sum()) < len(first)
    with pytest.raises(ValueError, match="dropout"):
        load_policy_controller(path, v1, dropout=1.0)
    s = run_reality_gap(path, tmp_path / "gap", trials=1, duration=1.0, safety=tmp_path / "db", workers=1,
                        progress=False)  # fmt: skip
    assert set(s["results"]) == {"policy", "open_loop", "stepwise", "policy_nominal"}
    assert all(len(r["distances_m"]) == 1 for r in s["results"].values())
    saved = json.loads((tmp_path / "gap" / "reality_gap.json").read_text())
    assert saved["perturbation"]["packet_loss"] == 0.1 and (tmp_path / "gap" / "reality_gap_paths.png").exists()
    with pytest.raises(FileNotFoundError, match="no such file"):
        run_reality_gap(tmp_path / "none.npz", tmp_path / "gap2", progress=False)
    # Table 6.1 with the policy behind the safety layer, and its Fig. 6.11
    from superball.experiments.table61 import run_table

    t = run_table(tmp_path / "t61", ["mdgps_limited_6"], ["normal"], trials=1, duration=1.0, workers=1, progress=False,
                  policies={"mdgps_limited_6": path}, safety=tmp_path / "db")  # fmt: skip
    cell = t["table"]["normal"]["mdgps_limited_6"]
    assert cell["trials"] == 1 and cell["peak_tension_N"] > 0 and t["safety"] == str(tmp_path / "db")
    assert (tmp_path / "t61" / "fig6_11_mdgps_limited_6.png").exists()
    assert "behind the safety layer" in (tmp_path / "t61" / "table61.md").read_text()
    # normal conditions are the thesis's training conditions: the policy's inputs carry 10 % noise
    (line,) = (tmp_path / "t61" / "trials.jsonl").read_text().splitlines()
    assert json.loads(line)["key"].endswith("|noise0.1")
    from superball.experiments.table61 import CONDITIONS, TrialSpec, run_trial

    assert [c for c, v in CONDITIONS.items() if v.input_noise != 0.1] == ["input noise 0 %", "input noise 20 %"]
    runs = {
        c: run_trial(TrialSpec(c, "mdgps_limited_6", 0, 1.0, policy=str(path))) for c in ("normal", "input noise 0 %")
    }
    assert runs["normal"]["distance_m"] != runs["input noise 0 %"]["distance_m"]
    # resuming the folder with another policy in the column runs it anew instead of reusing trials
    pol.params = [(W, b + (0.1 if i == len(pol.params) - 1 else 0.0)) for i, (W, b) in enumerate(pol.params)]
    other = pol.save(tmp_path / "policy.npz", info={"kind": "mdgps", "robot": v1.name, "obs_mode": "limited"})
    t2 = run_table(tmp_path / "t61", ["mdgps_limited_6"], ["normal"], trials=1, duration=1.0, workers=1,
                   progress=False, policies={"mdgps_limited_6": other}, safety=tmp_path / "db")  # fmt: skip
    lines = (tmp_path / "t61" / "trials.jsonl").read_text().splitlines()
    assert len(lines) == 2 and t2["table"]["normal"]["mdgps_limited_6"]["trials"] == 1
    with pytest.raises(ValueError, match="not a safety database"):
        run_table(
            tmp_path / "t61", ["mdgps_limited_6"], ["normal"], policies={"mdgps_limited_6": path}, safety=tmp_path
        )


def test_a_model_identified_at_the_truth_is_the_perturbed_robot_bit_for_bit(v1):
    from superball.control import make_controller
    from superball.control.episode import run_controller
    from superball.experiments.reality_gap import Model

    p = Perturbation(friction=0.6, rolling_friction=0.07, mass_scale=1.2, motor_speed=0.7)
    truth = Model("identified", "friction,rolling_friction,mass,motor_speed", (0.6, 0.07, 1.2, 0.7))
    paths = [run_controller(sim, make_controller("rolling", v1), 4.0, {"seed": 1, "face": v1.ring.faces[0]}).path
             for sim in (_simulator(v1, p), truth.simulator(v1), Model("nominal").simulator(v1), _simulator(v1, None))]  # fmt: skip
    assert np.array_equal(paths[0], paths[1]) and np.array_equal(paths[2], paths[3])
    assert not np.allclose(paths[0], paths[2], atol=1e-2)  # the perturbation shows in 4 s


def test_identify_fits_runs_on_the_perturbed_robot_and_predicts_with_both_models(v1, tmp_path):
    from superball.learning.mdgps.global_policy import MLPPolicy

    pol = MLPPolicy(12, 12, (8, 8, 8), seed=0)
    pol.params = [(W, b + (0.3 if i == len(pol.params) - 1 else 0.0)) for i, (W, b) in enumerate(pol.params)]
    path = pol.save(tmp_path / "policy.npz", info={"kind": "mdgps", "robot": v1.name, "obs_mode": "limited"})
    # only the mass differs from the model (a perturbation's defaults change friction and motor speed too)
    p = Perturbation(friction=1.0, rolling_friction=0.04, mass_scale=1.3, motor_speed=1.0, lag=0.0, packet_loss=0.0,
                     sensor_noise=0.0)  # fmt: skip
    kw = dict(trials=1, duration=2.0, perturbation=p, controllers=["policy"], workers=1, progress=False,
              identify="mass", identify_logs=1, identify_duration=3.0)  # fmt: skip
    s = run_reality_gap(path, tmp_path / "gap", **kw)
    assert set(s["results"]) == {"policy", "policy@nominal", "policy@identified"}
    ident = s["identification"]
    (mass,) = ident["fit"]["params"]
    assert mass["name"] == "mass" and mass["value"] == pytest.approx(1.3, rel=0.02)  # the truth it was given
    assert mass["confident"] and mass["interval95"][0] <= 1.3 <= mass["interval95"][1]
    assert set(ident["gap"]) == {"nominal", "identified"}
    assert (tmp_path / "gap" / "identified_robot.yaml").exists()
    stamp = (tmp_path / "gap" / "identify.json").stat().st_mtime_ns
    again = run_reality_gap(path, tmp_path / "gap", **kw)  # the same settings: the identification is reused
    assert (tmp_path / "gap" / "identify.json").stat().st_mtime_ns == stamp
    assert again["identification"]["values"] == ident["values"]
    with pytest.raises(ValueError, match="must include policy"):
        run_reality_gap(path, tmp_path / "gap3", **{**kw, "controllers": ["stepwise"]})
    with pytest.raises(ValueError, match="nope"):
        run_reality_gap(path, tmp_path / "gap4", **{**kw, "identify": "nope"})
