"""UWB self-calibration: recover known anchors and offsets from synthetic ranges and from recorded runs."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from superball.estimation.calibration import RangeData, align, calibrate
from superball.model import builtin
from superball.sensors.uwb import default_anchors


def _synthetic(T, noise, drop, seed=0, pair_offsets=False):
    robot = builtin("superball-v1")
    rng = np.random.default_rng(seed)
    idx = robot.rod_node_index
    P0 = robot.node_positions - robot.node_positions.mean(axis=0)
    S0 = P0.copy()  # sensor sites 0.1 m in from the strut ends
    for a, b in idx:
        u = (P0[b] - P0[a]) / np.linalg.norm(P0[b] - P0[a])
        S0[a], S0[b] = P0[a] + 0.1 * u, P0[b] - 0.1 * u
    centres = np.column_stack([rng.uniform(-4, 4, T), rng.uniform(-4, 4, T), np.full(T, 0.75)])
    rots = Rotation.random(T, random_state=seed + 1)
    P = np.array([rots[t].apply(S0) + centres[t] for t in range(T)])
    anchors = default_anchors()
    if pair_offsets:
        Off = rng.normal(3.8, 0.1, (12, 8))
    else:  # o_ja = d_j + d_a: one antenna delay per device
        Off = rng.normal(1.9, 0.07, 12)[:, None] + rng.normal(1.9, 0.07, 8)[None, :]
    m = np.linalg.norm(anchors[None, None] - P[:, :, None], axis=3) + Off[None] + rng.normal(0, noise, (T, 12, 8))
    m[rng.random(m.shape) < drop] = np.nan
    bl = np.array([np.linalg.norm(S0[a] - S0[b]) for a, b in idx])
    return RangeData(m, idx, bl), anchors, Off, P, rng


def test_noise_free_calibration_is_exact():
    data, anchors, Off, P, rng = _synthetic(40, 0.0, 0.0)
    cal = calibrate(data, anchors + rng.normal(0, 0.1, anchors.shape), loss="linear")
    assert align(cal.anchors, anchors)[1] < 1e-6
    assert np.abs(cal.offsets - Off).max() < 1e-6
    assert cal.residual_rms < 1e-6


def test_pair_offset_model_recovers_free_offsets():
    data, anchors, Off, P, rng = _synthetic(40, 0.0, 0.0, seed=2, pair_offsets=True)
    cal = calibrate(data, anchors + rng.normal(0, 0.1, anchors.shape), loss="linear", offsets="pair")
    assert align(cal.anchors, anchors)[1] < 1e-6
    assert np.abs(cal.offsets - Off).max() < 1e-6
    with pytest.raises(ValueError, match="offsets = 'x'"):
        calibrate(data, anchors, offsets="x")


def test_calibration_recovers_anchors_and_offsets_from_noisy_ranges():
    data, anchors, Off, P, rng = _synthetic(100, 0.03, 0.0, seed=3)
    cal = calibrate(data, anchors + rng.normal(0, 0.5, anchors.shape))
    assert align(cal.anchors, anchors)[1] < 0.05  # issue target: <= 5 cm after rigid alignment
    assert np.sqrt(np.mean((cal.offsets - Off) ** 2)) < 0.05
    assert cal.residual_rms == pytest.approx(0.03, abs=0.01)  # down to the range noise


def test_degenerate_constellation_is_reported():
    data, anchors, Off, P, rng = _synthetic(20, 0.03, 0.0)
    flat = anchors.copy()
    flat[:, 2] = 1.0
    with pytest.warns(UserWarning, match="coplanar"):
        calibrate(data, flat, max_nfev=2)
    with pytest.raises(ValueError, match="anchors0 must be"):
        calibrate(data, anchors[:5])


def test_rigid_fit_places_the_robot_from_its_ranges():
    from superball.estimation.calibration import rigid_fit

    data, anchors, Off, P, rng = _synthetic(20, 0.0, 0.5, seed=4)
    body = P[0] - P[0].mean(axis=0)  # the synthetic robot is rigid
    X = rigid_fit(anchors, data.m - Off[None], body)
    assert np.sqrt(np.mean(np.sum((X - P) ** 2, axis=2))) < 1e-3  # half the ranges missing


def test_module_ranges_fix_the_delay_split():
    """With module-to-module ranges (o_jk = d_j + d_k) each device's antenna delay is recovered, not only
    the module-anchor sums."""
    robot = builtin("superball-v1")
    data, anchors, _, P, rng = _synthetic(40, 0.0, 0.0, seed=3)
    d_mod, d_anc = rng.normal(1.9, 0.07, 12), rng.normal(1.9, 0.07, 8)
    m = np.linalg.norm(anchors[None, None] - P[:, :, None], axis=3) + d_mod[None, :, None] + d_anc[None, None, :]
    m[np.isnan(data.m)] = np.nan
    mm = np.linalg.norm(P[:, :, None] - P[:, None, :], axis=3) + d_mod[None, :, None] + d_mod[None, None, :]
    mm[:, np.arange(12), np.arange(12)] = np.nan
    assert robot.n_nodes == 12
    cal = calibrate(RangeData(m, data.bars, data.bar_lengths, mm=mm), anchors + rng.normal(0, 0.1, anchors.shape),
                    loss="linear")  # fmt: skip
    _, rms = align(cal.anchors, anchors)
    assert rms < 1e-5
    np.testing.assert_allclose(cal.offsets, d_mod[:, None] + d_anc[None, :], atol=1e-5)


def _recorded(tmp_path, duration, hardware_seed):
    from superball.estimation.logs import calibrate_log
    from superball.experiments.record import RecordConfig, record
    from superball.io.sensor_log import read_sensor_log

    cfg = RecordConfig(scenario="calibration", duration=duration, seed=100 + hardware_seed, hardware_seed=hardware_seed)
    record(tmp_path / "cal.mcap", cfg, progress=False)
    log = read_sensor_log(tmp_path / "cal.mcap", topics=["/sensors/uwb"])
    return calibrate_log(log, builtin("superball-v1"))


@pytest.mark.slow
@pytest.mark.parametrize("hardware_seed", range(20))
def test_self_calibration_converges_for_every_hardware_seed(tmp_path, hardware_seed):
    """200 s recordings (3 cm noise, 50 % rejection) of 20 anchor layouts and device sets: every anchor within
    5 cm of the truth with the three tape-measured anchors, and the fit says it is trustworthy."""
    cal = _recorded(tmp_path, 200.0, hardware_seed)
    assert cal["truth"]["anchor_max_aligned_m"] <= 0.05
    assert cal["trustworthy"] and not cal["warnings"]


@pytest.mark.slow
def test_a_recording_too_short_to_calibrate_says_so(tmp_path):
    """20 s of motion leave the far anchors undetermined: the fit is flagged, not reported as a success."""
    cal = _recorded(tmp_path, 20.0, 13)
    assert not cal["trustworthy"]
    assert any("poorly determined" in w for w in cal["warnings"])


@pytest.mark.parametrize("error", [0.0, 0.3, 1.0])
def test_a_wrong_hand_measured_anchor_makes_the_fit_untrustworthy(error):
    """Three tape-measured anchors fix the frame; one of them misread by ``error`` metres bends the held fit
    (its residuals stay near the noise: the offsets absorb it), so the self-check refits with them free and
    compares: 0.3 m and 1 m are caught and named, correct measurements pass."""
    data, anchors, _, _, rng = _synthetic(60, 0.03, 0.2, seed=4)
    measured = {k: anchors[k].copy() for k in (0, 1, 2)}
    measured[1][0] += error
    cal = calibrate(data, anchors + rng.normal(0, 0.3, anchors.shape), measured=measured)
    contradiction = [w for w in cal.warnings if w.startswith("the hand-measured anchors contradict")]
    if error == 0.0:
        assert not contradiction and align(cal.anchors, anchors)[1] < 0.05
    else:
        assert contradiction and "anchor 1 is" in contradiction[0] and not cal.trustworthy


@pytest.mark.slow
def test_a_calibration_that_misses_the_logs_truth_is_untrustworthy(tmp_path):
    """With a simulated log's truth at hand, the vs-truth check decides too: the same fit against a truth with
    one anchor moved 0.3 m is more than 5 cm RMS off, and is flagged."""
    from superball.estimation.logs import calibrate_log
    from superball.experiments.record import RecordConfig, record
    from superball.io.sensor_log import read_sensor_log

    record(tmp_path / "cal.mcap", RecordConfig(scenario="calibration", seed=101, hardware_seed=1), progress=False)
    log = read_sensor_log(tmp_path / "cal.mcap", topics=["/sensors/uwb"])
    good = calibrate_log(log, builtin("superball-v1"))
    assert good["trustworthy"], good["warnings"]
    moved = np.asarray(log.truth["anchors"], float)
    moved[5, 0] += 0.3
    log.truth = {**log.truth, "anchors": moved.tolist()}
    bad = calibrate_log(log, builtin("superball-v1"))
    assert bad["truth"]["anchor_rms_aligned_m"] > 0.05 and not bad["trustworthy"]
    assert any(w.startswith("against the log's truth") for w in bad["warnings"])
