"""Landing studies (thesis ch. 3): drop tests, E-L cross-validation, orientation maps."""

import json
import math

import numpy as np
import pytest
from scipy import stats

from superball.cli import main
from superball.landing import drop as drop_module
from superball.landing import orientations as om
from superball.landing.drop import DropConfig, cfc_filter, drop_test
from superball.landing.xval import TARGETS, bottom_face_rotation, cross_validate
from superball.model import builtin


@pytest.fixture(scope="module")
def probe4():
    return builtin("probe", rod_length=4.0)


def test_cfc_filter_passes_low_and_cuts_high_frequencies():
    dt = 1e-4
    t = np.arange(0, 0.5, dt)
    gain = {}
    for f in (10.0, 100.0, 1000.0):
        y = cfc_filter(np.sin(2 * math.pi * f * t), dt, 60.0)
        mid = slice(len(t) // 4, 3 * len(t) // 4)
        gain[f] = np.abs(y[mid]).max()
    assert gain[10.0] == pytest.approx(1.0, abs=0.01)
    assert gain[100.0] == pytest.approx(1 / math.sqrt(2), abs=0.06)  # CFC 60: -3 dB at ~100 Hz
    assert gain[1000.0] < 0.01


def test_peak_g_decreases_with_rod_length_and_collisions_are_detected():
    rows = {L: drop_test(builtin("probe", rod_length=L), (35, 45)) for L in (1.5, 2.5, 4.0)}
    g = [rows[L].peak_g for L in (1.5, 2.5, 4.0)]
    assert all(np.isfinite(g)) and min(g) > 1.0
    assert g[0] > g[1] > g[2]
    # 1.5 m: a rod reaches the payload; 4 m: the cables stop it with room to spare
    assert rows[1.5].payload_contact.startswith("rod:") and not rows[1.5].safe and rows[1.5].rod_gap < 0
    assert rows[4.0].payload_contact is None and rows[4.0].rod_gap > 0.0 and rows[4.0].ground_gap > 0.0
    assert rows[4.0].peak_tension > 2000.0  # cables load up beyond their 2 kN pretension


def test_drop_momentum_balance(probe4):
    """While only the cables act on it, the payload's velocity change is the integral of its
    acceleration (MuJoCo's per-step qacc is the acceleration of the recorded state)."""
    cfg = DropConfig(cfc=0)
    r = drop_test(probe4, bottom_face_rotation(probe4)[0], cfg, record=True)
    s = r.series
    dv = s["vel"][-1, 2] - s["vel"][0, 2]
    assert np.sum(s["acc"][:-1, 2]) * cfg.physics_dt == pytest.approx(dv, rel=1e-6)
    # the payload stops and turns round (the run ends after the rebound)
    assert s["vel"][0, 2] == pytest.approx(-15.0) and s["vel"][-1, 2] > 0


@pytest.mark.slow
def test_cross_validation_meets_targets():
    r = cross_validate(builtin("probe", rod_length=2.0), speed=11.4)
    assert r.payload_contact is None and r.t_window == r.t_compression
    for key, limit in TARGETS.items():
        assert r.errors[key] <= limit, (key, r.errors[key])
    assert 5.0 < r.peaks["lagrange_g"] < 100.0
    assert r.el_error_estimate < 1e-6


def test_orientation_sampler_is_uniform_over_so3():
    q = om.sample_orientations(4000, seed=3)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0)
    d = om.landing_direction(q)
    # Archimedes: the height of a uniform point on the sphere is uniform in [-1, 1]
    assert stats.kstest(d[:, 2], "uniform", args=(-1, 2)).pvalue > 0.01
    assert stats.kstest(np.arctan2(d[:, 1], d[:, 0]), "uniform", args=(-math.pi, 2 * math.pi)).pvalue > 0.01
    # Haar measure: rotation angle theta has CDF (theta - sin theta) / pi
    theta = 2 * np.arccos(np.clip(np.abs(q[:, 0]), 0, 1))
    assert stats.kstest(theta, lambda x: (x - np.sin(x)) / math.pi).pvalue > 0.01
    # a non-uniform sampler fails the same test
    biased = np.abs(d[:, 2]) ** 0.7 * np.sign(d[:, 2])
    assert stats.kstest(biased, "uniform", args=(-1, 2)).pvalue < 1e-6
    np.testing.assert_array_equal(q, om.sample_orientations(4000, seed=3))


def test_orientation_map_resumes_without_recomputing(tmp_path, monkeypatch, probe4):
    full = om.orientation_map(probe4, n=8, seed=1, workers=1, out=tmp_path / "a", progress=False)
    # interrupted run: 3 finished lines and a torn fourth line
    lines = (tmp_path / "a" / "results.jsonl").read_text().splitlines()
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "study.json").write_text((tmp_path / "a" / "study.json").read_text())
    (tmp_path / "b" / "results.jsonl").write_text("\n".join(lines[:3]) + "\n" + lines[3][:25])
    calls = []
    real = om._drop_task

    def counting(*a):
        calls.append(a[1])
        return real(*a)

    monkeypatch.setattr(om, "_drop_task", counting)
    resumed = om.orientation_map(probe4, n=8, seed=1, workers=1, out=tmp_path / "b", progress=False)
    assert len(calls) == 5
    assert [r["peak_g"] for r in resumed.rows] == [r["peak_g"] for r in full.rows]
    assert resumed.summary()["safe_fraction"] == full.summary()["safe_fraction"]
    # a larger count extends the map (orientation i is the same at any count); a different study is refused
    calls.clear()
    more = om.orientation_map(probe4, n=9, seed=1, workers=1, out=tmp_path / "b", progress=False)
    assert len(calls) == 1 and [r["peak_g"] for r in more.rows[:8]] == [r["peak_g"] for r in full.rows]
    with pytest.raises(ValueError, match="different study"):
        om.orientation_map(probe4, n=9, seed=2, workers=1, out=tmp_path / "b", progress=False)
    rec = json.loads((tmp_path / "b" / "study.json").read_text())
    (tmp_path / "b" / "study.json").write_text(json.dumps({**rec, "count": 9}))  # a record that named its count
    assert len(om.orientation_map(probe4, n=9, seed=1, workers=1, out=tmp_path / "b", progress=False).rows) == 9


def test_cli_rods_and_orientations(tmp_path, capsys):
    assert main(["landing", "rods", "--lengths", "1.5,4", "--quiet", "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "thesis 21.4 G" in out
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["shortest_safe_rod_m"] == 4.0 and (tmp_path / "r" / "rods.png").stat().st_size > 10_000
    args = ["landing", "orientations", "--count", "6", "--workers", "2", "--quiet", "--out", str(tmp_path / "o")]
    assert main(args) == 0
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["orientations"] == 6 and 0.0 <= s["safe_fraction"] <= 1.0
    assert (tmp_path / "o" / "orientation_map.png").exists() and (tmp_path / "o" / "results.csv").exists()


def test_cli_bad_input_is_named(capsys):
    assert main(["landing", "drop", "--orientation", "north", "--out", "/tmp/unused-superball"]) == 2
    assert "--orientation 'north'" in capsys.readouterr().err
    assert main(["landing", "drop", "--physics-dt", "0.01", "--out", "/tmp/unused-superball"]) == 2
    assert "--physics-dt 0.01: must be <= 0.001" in capsys.readouterr().err
    assert main(["landing", "drop", "--contact-timeconst", "1e-4", "--out", "/tmp/unused-superball"]) == 2
    assert "--contact-timeconst 0.0001: must be >= 2 x --physics-dt" in capsys.readouterr().err
    assert main(["landing", "drop", "--robot", "superball-v1", "--out", "/tmp/unused-superball"]) == 2
    assert "need a payload" in capsys.readouterr().err
    assert main(["landing", "rods", "--lengths", "1.5,abc", "--out", "/tmp/unused-superball"]) == 2
    assert "--lengths '1.5,abc'" in capsys.readouterr().err
    assert main(["landing", "orientations", "--count", "0", "--out", "/tmp/unused-superball-o"]) == 2
    assert "--count 0: must be >= 1" in capsys.readouterr().err


@pytest.mark.slow
def test_models_agree_on_whether_the_cables_can_stop_the_payload():
    """15 m/s face down: at 1.5 m the E-L payload would pass the ground and MuJoCo's hits something;
    at 2.5 m the E-L payload stops above the ground and MuJoCo's landing has no collision."""
    short = cross_validate(builtin("probe", rod_length=1.5), speed=15.0)
    assert short.el_min_ground_gap < 0 and short.payload_contact is not None
    long = cross_validate(builtin("probe", rod_length=2.5), speed=15.0)
    assert long.el_min_ground_gap > 0 and long.payload_contact is None


def test_landing_feature_classification(probe4):
    from scipy.spatial.transform import Rotation

    rot, _ = bottom_face_rotation(probe4)
    assert om.first_contact_kind(probe4, Rotation.from_matrix(rot).as_quat()[[3, 0, 1, 2]]) == "face:equilateral"
    # node 0 straight down: a vertex landing
    v = probe4.node_positions[0] - probe4.node_positions.mean(axis=0)
    r, _ = Rotation.align_vectors([[0, 0, -1]], [v])
    assert om.first_contact_kind(probe4, r.as_quat()[[3, 0, 1, 2]]) == "vertex"


def test_a_drop_on_a_reused_simulator_is_the_drop_of_a_fresh_one():
    """Drops reuse one compiled simulator per (robot, friction, world) in a process; after another drop it gives,
    bit for bit, the series of a drop on a freshly built one."""
    robot, cfg = builtin("probe", rod_length=1.5), DropConfig(max_duration=0.05)
    first = drop_module.drop_test(robot, (35.0, 45.0), cfg, record=True)
    drop_module.drop_test(robot, (10.0, 80.0), cfg)
    again = drop_module.drop_test(robot, (35.0, 45.0), cfg, record=True)
    drop_module.DROP_SIMULATORS.items.clear()
    fresh = drop_module.drop_test(robot, (35.0, 45.0), cfg, record=True)
    for k in first.series:
        np.testing.assert_array_equal(again.series[k], first.series[k])
        np.testing.assert_array_equal(fresh.series[k], first.series[k])
