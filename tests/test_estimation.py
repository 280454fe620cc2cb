"""State estimation (issue 4): spring-mass process model, UKF, IMU/AHRS, sensor logs, the tracker."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from superball.errors import UserError
from superball.estimation.ukf import UKF, UKFParams, robust_cholesky
from superball.model import builtin
from superball.physics.mjcf import World
from superball.physics.mujoco_sim import Simulator
from superball.physics.springmass import SpringMass


def test_spring_mass_matches_mujoco_in_flight(v1):
    """Point masses + pull-only cables + rigid struts follow MuJoCo's rods for 0.5 s while motors move."""
    sim = Simulator(v1, world=World(physics_dt=0.001), control_dt=0.01)
    st = sim.reset(height=5.0, settle=False)
    sm = SpringMass(v1, dt=0.001, backend="numpy")
    X, V = st.node_pos.copy(), st.node_vel.copy()
    worst = 0.0
    for k in range(50):
        u = np.clip(0.2 * np.sin(2 * np.pi * np.arange(sim.n_motors) / 12 + 0.1 * k) + 0.2, 0, 0.4)
        st = sim.step(sim.nominal_rest - u)
        X, V = sm.simulate(X, V, st.rest_length, 0.01)
        worst = max(worst, float(np.abs(X - st.node_pos).max()))
    assert worst < 0.006  # observed 2.8 mm; the rods' mass is 80 % in the end caps, not 100 %
    assert np.abs(X - st.node_pos).max() > 0  # it did move independently
    # free fall of the centre of mass is exact: no external force but gravity
    assert X.mean(0)[2] == pytest.approx(st.node_pos.mean(0)[2], abs=3e-3)


def test_spring_mass_statics_and_ground(v1):
    """Dropped 0.3 m onto its face the net lands and stays there: struts at length, caps on the floor."""
    rest_pose = Simulator(v1).reset().node_pos
    sm = SpringMass(v1, backend="numpy")
    X, V = rest_pose + [0, 0, 0.3], np.zeros_like(rest_pose)
    X, V = sm.simulate(X, V, sm.rest, 4.0)
    assert np.linalg.norm(X.mean(0) - rest_pose.mean(0)) < 0.05  # observed 3 cm: no walking, no spin
    assert np.abs(V).max() < 0.3  # a little jiggle is left: the cables' damping is light
    X2, V2 = sm.simulate(rest_pose, np.zeros_like(rest_pose), sm.rest, 2.0)
    assert np.linalg.norm(X2 - rest_pose, axis=1).max() < 0.05 and np.abs(V2).max() < 0.05
    bars = v1.rod_node_index
    lengths = np.linalg.norm(X[bars[:, 1]] - X[bars[:, 0]], axis=1)
    assert np.allclose(lengths, sm.bar_length, atol=1e-9)
    assert X[:, 2].min() == pytest.approx(sm.cap_radius[0], abs=0.01)
    assert np.all(sm.tensions(X, sm.rest) >= 0)


def test_batched_propagation_equals_a_loop_and_backends_agree(v1):
    rng = np.random.default_rng(0)
    sm = SpringMass(v1, backend="jax")
    base = v1.node_positions - v1.node_positions.mean(0) + [0, 0, 0.8]
    X = base + rng.normal(0, 0.02, (9, 12, 3))
    V = rng.normal(0, 0.2, (9, 12, 3))
    rest = sm.rest_lengths(rng.uniform(0, 0.3, 12))
    Xb, Vb = sm.simulate(X, V, rest, 0.1)
    for k in range(len(X)):
        Xk, Vk = sm.simulate(X[k], V[k], rest, 0.1)
        assert np.abs(Xk - Xb[k]).max() < 1e-12 and np.abs(Vk - Vb[k]).max() < 1e-12
    Xn, _ = SpringMass(v1, backend="numpy").simulate(X, V, rest, 0.1)
    assert np.abs(Xn - Xb).max() < 1e-10  # JAX runs in 64 bit


def test_madgwick_takes_an_empty_recording_and_refuses_an_unknown_backend():
    from superball.errors import UserError
    from superball.sensors.imu import madgwick

    empty = np.zeros((0, 12, 3))
    for backend in ("numpy", "jax"):
        assert madgwick(np.zeros(0), empty, empty, empty, backend=backend).shape == (0, 12, 4)
    with pytest.raises(UserError, match="backend = 'cuda': allowed jax, numpy"):
        madgwick(np.zeros(1), np.ones((1, 12, 3)), np.ones((1, 12, 3)), np.ones((1, 12, 3)), backend="cuda")


def test_models_of_the_same_constants_share_one_compiled_propagation(v1):
    """A filter made anew per run compiles once per process: models of equal constants share the jitted
    function, and each model of other constants (stiffer cables, another step, other ground) gets its own, which
    gives what the NumPy backend gives for that model."""
    from superball.physics.springmass import Ground

    a, b = SpringMass(v1, backend="jax"), SpringMass(v1, backend="jax")
    assert a._jax_fn() is b._jax_fn()
    rng = np.random.default_rng(2)
    X = v1.node_positions - v1.node_positions.mean(0) + [0, 0, 0.8] + rng.normal(0, 0.02, (5, 12, 3))
    V = rng.normal(0, 0.2, (5, 12, 3))
    for kw in ({"robot": v1.scaled_stiffness(1.5)}, {"dt": 0.004}, {"ground": Ground(friction=0.3)}):
        other = SpringMass(**{"robot": v1, **kw}, backend="jax")
        assert other.constants_key() != a.constants_key() and other._jax_fn() is not a._jax_fn()
        rest = other.rest_lengths(rng.uniform(0, 0.3, 12))
        ref = SpringMass(**{"robot": v1, **kw}, backend="numpy").simulate(X, V, rest, 0.1)[0]
        assert np.abs(other.simulate(X, V, rest, 0.1)[0] - ref).max() < 1e-10


def test_ukf_equals_the_linear_kalman_filter():
    rng = np.random.default_rng(1)
    L, m = 6, 3
    A = np.eye(L) + 0.05 * rng.normal(size=(L, L))
    H = rng.normal(size=(m, L))
    Q, R = 0.01 * np.eye(L), np.full(m, 0.1)
    x, P = rng.normal(size=L), np.eye(L)
    ukf = UKF(x, P, Q, UKFParams())  # the thesis's alpha = 0.0139: mean weight ~ -2.6e4 here
    for _ in range(30):
        z = rng.normal(size=m)
        x, P = A @ x, A @ P @ A.T + Q
        S = H @ P @ H.T + np.diag(R)
        K = P @ H.T @ np.linalg.inv(S)
        x, P = x + K @ (z - H @ x), P - K @ S @ K.T
        ukf.predict(lambda X: X @ A.T)
        ukf.update(z, lambda X: X @ H.T, R)
    assert np.abs(ukf.x - x).max() < 1e-8
    assert np.abs(ukf.P - P).max() < 1e-10


def test_ukf_gates_an_outlier_and_handles_a_changing_measurement_size():
    ukf = UKF(np.zeros(2), np.eye(2) * 0.01, np.eye(2) * 1e-4)
    used = ukf.update(np.array([0.05, 5.0, 0.02]), lambda X: X[:, [0, 0, 1]], np.full(3, 0.01**2), gate=4.0)
    assert used.tolist() == [True, False, True]
    assert abs(ukf.x[0] - 0.05) < 0.01  # the 5 m outlier did not pull it
    used = ukf.update(np.array([0.03]), lambda X: X[:, [1]], np.array([1e-4]), gate=4.0)
    assert used.tolist() == [True]
    bad = np.array([[1.0, 1.0], [1.0, 1.0 - 1e-9]])  # lost definiteness
    Lc = robust_cholesky(bad)
    assert np.allclose(Lc @ Lc.T, bad, atol=1e-6)


def test_triad_and_madgwick_recover_a_static_orientation():
    from superball.sensors.imu import madgwick, triad

    R = Rotation.from_euler("xyz", [30, -20, 70], degrees=True)
    field = np.array([22.5, 0.0, -42.5])
    acc, mag = R.inv().apply([0, 0, 9.81]), R.inv().apply(field)
    q = triad(acc, mag)
    assert np.allclose(Rotation.from_quat(q[[1, 2, 3, 0]]).as_matrix(), R.as_matrix(), atol=1e-9)
    T = 200
    t = np.arange(T) * 0.01
    rng = np.random.default_rng(0)
    Q = madgwick(t, np.tile(acc, (T, 1, 1)) + rng.normal(0, 0.04, (T, 1, 3)), rng.normal(0, 0.005, (T, 1, 3)),
                 np.tile(mag, (T, 1, 1)) + rng.normal(0, 0.5, (T, 1, 3)))  # fmt: skip
    est = Rotation.from_quat(Q[-1, 0, [1, 2, 3, 0]])
    assert (est * R.inv()).magnitude() < np.radians(2)


def _madgwick_by_ahrs(t, acc, gyro, mag, gain=0.1, q0=None):
    """The reference: each IMU through ahrs's own Madgwick filter, sample by sample."""
    from ahrs.filters import Madgwick

    from superball.sensors.imu import triad

    T, n, _ = acc.shape
    out = np.full((T, n, 4), np.nan)
    for i in range(n):
        ok = np.isfinite(acc[:, i]).all(1) & np.isfinite(gyro[:, i]).all(1) & np.isfinite(mag[:, i]).all(1)
        if not ok.any():
            continue
        filt, first = Madgwick(gain=gain, frequency=100.0), int(np.argmax(ok))
        q, last = triad(acc[first, i], mag[first, i]) if q0 is None else q0[i], t[first]
        for k in range(first, T):
            if ok[k]:
                g, dt = (gyro[k, i] if np.any(gyro[k, i]) else np.full(3, 1e-12)), max(t[k] - last, 1e-4)
                if np.any(mag[k, i]):
                    q = filt.updateMARG(q, g, acc[k, i], mag[k, i], dt=dt)
                else:  # updateMARG would fall back to this update without passing dt on (it uses 1 / frequency)
                    q = filt.updateIMU(q, g, acc[k, i], dt=dt)
                last = t[k]
            out[k, i] = q
    return out


@pytest.mark.parametrize("backend", ["numpy", "jax"])
def test_the_vectorised_madgwick_equals_ahrs_and_so_do_the_bar_axes(backend):
    """12 turning IMUs over 3 s at an uneven 100 Hz, with lost readings (one IMU never reads, one starts late, 5 % of
    the samples lost), gyro readings of exactly zero and a magnetometer reading exactly zero (ahrs's IMU-only
    update): from a start off the measurements the vectorised filter gives ahrs's quaternions to 1e-9, and the
    strut axes those of ahrs's direction cosine matrices. From the default TRIAD start, whose first gradient is
    round-off that ahrs normalises into an arbitrary step of gain x dt = 1e-5, the two stay within that step."""
    from ahrs import Quaternion

    from superball.sensors.imu import bar_axes, madgwick, triad

    rng = np.random.default_rng(7)
    T, n = 300, 12
    t = np.cumsum(rng.uniform(0.008, 0.012, T))
    spin = rng.normal(0, 1.5, (n, 3))  # rad/s
    R = [Rotation.from_rotvec(spin * tk) for tk in t]  # each IMU turning at its own constant rate
    field = np.array([22.5, 0.0, -42.5])
    acc = np.stack([r.inv().apply([0, 0, 9.81]) for r in R]) + rng.normal(0, 0.3, (T, n, 3))
    mag = np.stack([r.inv().apply(field) for r in R]) + rng.normal(0, 0.5, (T, n, 3))
    gyro = np.broadcast_to(spin, (T, n, 3)) + rng.normal(0, 0.01, (T, n, 3))
    acc[:, 3], gyro[:40, 5] = np.nan, np.nan  # IMU 3 never reads; IMU 5's gyro starts 0.4 s late
    acc[rng.random((T, n)) < 0.05] = np.nan
    gyro[10, 1], gyro[11, 2] = 0.0, 0.0
    mag[20, 4] = 0.0
    first = np.argmax(np.isfinite(acc).all(2) & np.isfinite(gyro).all(2), axis=0)
    q0 = np.array([triad(acc[first[i], i], mag[first[i], i]) if i != 3 else [1.0, 0, 0, 0] for i in range(n)])
    q0 += rng.normal(0, 0.05, q0.shape)  # off the measurements: a well-defined gradient from the first step
    ours, theirs = madgwick(t, acc, gyro, mag, q0=q0, backend=backend), _madgwick_by_ahrs(t, acc, gyro, mag, q0=q0)
    assert np.array_equal(np.isnan(ours), np.isnan(theirs)) and np.isnan(ours[:, 3]).all()
    assert np.nanmax(np.abs(ours - theirs)) < 1e-9
    bars = np.array([[2 * r, 2 * r + 1] for r in range(6)])
    for k in (0, 150, T - 1):
        z = np.full((n, 3), np.nan)
        for i in np.flatnonzero(np.isfinite(ours[k]).all(1)):
            z[i] = Quaternion(ours[k, i]).to_DCM()[:, 2]
        ref = np.nanmean(z[bars], axis=1)
        assert np.allclose(bar_axes(ours[k], bars), ref / np.linalg.norm(ref, axis=1, keepdims=True), atol=1e-12)
    triad_ours, triad_theirs = madgwick(t, acc, gyro, mag, backend=backend), _madgwick_by_ahrs(t, acc, gyro, mag)
    assert np.nanmax(np.abs(triad_ours - triad_theirs)) < 0.1 * 1e-4  # gain x the first step's 0.1 ms


def test_imu_array_reads_gravity_and_the_field_at_rest(v1):
    from superball.sensors.imu import ImuArray, ImuModel

    sim = Simulator(v1)
    sim.reset()
    sim.step()
    sim.state()
    imu = ImuArray(sim, ImuModel(acc_sigma=0, acc_bias=0, gyro_sigma=0, gyro_bias=0, mag_sigma=0, mag_bias=0),
                   failed=("n3",))  # fmt: skip
    r = imu.read()
    R = imu.orientation()
    world_acc = np.einsum("nij,nj->ni", R, r["acc"])
    ok = np.arange(12) != 3
    assert np.allclose(world_acc[ok], [0, 0, 9.81], atol=0.3)  # at rest: specific force = +g up
    assert np.allclose(np.einsum("nij,nj->ni", R, r["mag"])[ok], [22.5, 0, -42.5], atol=1e-6)
    assert np.isnan(r["acc"][3]).all()
    with pytest.raises(ValueError, match="not end caps"):
        ImuArray(sim, failed=("n99",))


def _small_log(path):
    from superball.io.sensor_log import IMU, UWB, SensorLogWriter

    setup = {"robot": "superball-v1", "modules": [f"n{i}" for i in range(12)], "n_anchors": 2,
             "anchors_nominal": [[0, 0, 1], [1, 0, 1]], "sensor_offset": 0.1}  # fmt: skip
    msgs = [
        (
            IMU,
            {
                "time": 0.01,
                "acc": [[0.0, 0.0, 9.81]] * 11 + [[np.nan] * 3],
                "gyro": [[0.0] * 3] * 12,
                "mag": [[22.5, 0.0, -42.5]] * 12,
            },
        ),  # fmt: skip
        (UWB, {"time": 0.1, "ranges": [[0.05, 0, 12, 4.1], [0.06, 3, 1, 5.25]]}),
    ]
    with SensorLogWriter(path, setup, {"anchors": [[0, 0, 1], [1, 0, 1]]}) as w:
        for topic, m in msgs:
            w.write(topic, m)
    return setup, msgs


def test_sensor_log_round_trips_through_mcap(tmp_path):
    from superball.io.sensor_log import IMU, UWB, read_sensor_log

    setup, msgs = _small_log(tmp_path / "a.mcap")
    log = read_sensor_log(tmp_path / "a.mcap")
    assert {k: log.setup[k] for k in setup} == setup
    assert log.truth == {"anchors": [[0, 0, 1], [1, 0, 1]]}
    assert log.topic(UWB) == [msgs[1][1]]
    acc = log.array(IMU, "acc")[0]
    assert np.isnan(acc[11]).all() and np.array_equal(acc[:11], np.array(msgs[0][1]["acc"][:11]))


def test_corrupt_truncated_or_foreign_logs_give_a_clear_error(tmp_path):
    from superball.io.mcap_log import RunLog
    from superball.io.sensor_log import read_sensor_log

    _small_log(tmp_path / "a.mcap")
    data = (tmp_path / "a.mcap").read_bytes()
    (tmp_path / "trunc.mcap").write_bytes(data[: len(data) // 2])
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    for name in ("trunc.mcap", "junk.mcap"):
        with pytest.raises(ValueError, match=name):
            read_sensor_log(tmp_path / name)
    sim = Simulator(builtin("superball-v1"))
    with RunLog(tmp_path / "run.mcap", sim) as rl:
        rl.write(sim.reset())
    with pytest.raises(ValueError, match="not a superball sensor log"):
        read_sensor_log(tmp_path / "run.mcap")
    with pytest.raises(UserError, match="no such sensor log"):
        read_sensor_log(tmp_path / "missing.mcap")


@pytest.fixture(scope="module")
def global_log(tmp_path_factory):
    from superball.experiments.record import RecordConfig, record

    path = tmp_path_factory.mktemp("est") / "global.mcap"
    s = record(path, RecordConfig(duration=12.0, seed=4), progress=False)
    assert s["face_changes"] >= 4 and s["uwb_messages"] == 119
    # broadcast at 15 Hz: 228 scheduled measurements per cycle, about half rejected
    assert 0.4 < s["ranges"] / (180 * 228) < 0.6
    return path


@pytest.mark.slow
def test_ukf_tracks_a_rolling_robot_with_the_true_calibration(global_log, v1):
    from superball.estimation.logs import truth_calibration
    from superball.estimation.tracker import FilterSettings
    from superball.experiments.estimation_study import run_filter
    from superball.io.sensor_log import read_sensor_log

    log = read_sensor_log(global_log)
    est, ev = run_filter(log, v1, truth_calibration(log), FilterSettings())
    assert ev["endcap_rmse_m"] < 0.06 and ev["com_error_mean_m"] < 0.05  # observed 4-5 cm and 2-3 cm
    assert ev["bottom_face_correct"] > 0.85
    assert est["gated"].sum() > 0  # late NLOS packets are gated
    # a poor start (design shape 1.5 m away): the divergence monitor restarts the filter, which converges
    tr = log.array("/truth/state", "node_pos")[0].mean(0) + [1.5, 0, 0]
    st = FilterSettings(init="design", init_position=tuple(tr), init_std=2.0)
    est, ev = run_filter(log, v1, truth_calibration(log), st)
    assert ev["converge_s"] < 6.0 and ev["endcap_rmse_m"] < 0.06
    # wrong offsets (all equal) are worse than calibrated ones
    _, ev_c = run_filter(log, v1, truth_calibration(log), FilterSettings(constant_offsets=True))
    assert ev_c["endcap_rmse_m"] > ev["endcap_rmse_m"]


def test_a_log_that_opens_without_ranges_is_filtered_from_its_first_range(global_log, v1, tmp_path):
    """A robot's log may open with IMU and encoders before the radios range (the runtime's does): the filter starts
    at the first message with ranges, as the runtime's estimator node does, not from an empty first message."""
    from superball.estimation.logs import truth_calibration
    from superball.estimation.tracker import FilterSettings
    from superball.experiments.estimation_study import run_filter
    from superball.io.sensor_log import ENCODERS, IMU, TRUTH, UWB, SensorLogWriter, read_sensor_log

    log = read_sensor_log(global_log)
    late = tmp_path / "late.mcap"
    with SensorLogWriter(late, log.setup, log.truth) as w:
        for topic in (IMU, ENCODERS, TRUTH, UWB):
            for k, msg in enumerate(log.topic(topic)):
                w.write(topic, {**msg, "ranges": []} if topic == UWB and k < 20 else msg)
    est, ev = run_filter(read_sensor_log(late), v1, truth_calibration(log), FilterSettings(use_imu=False))
    assert est["time"][0] == pytest.approx(log.topic(UWB)[20]["time"]) and len(est["time"]) == 119 - 20
    assert ev["endcap_rmse_m"] < 0.06  # as from the full log
    with pytest.raises(UserError, match="no ranges in its 119 /sensors/uwb messages"):
        with SensorLogWriter(late, log.setup, log.truth) as w:
            for topic in (ENCODERS, UWB):
                for msg in log.topic(topic):
                    w.write(topic, {**msg, "ranges": []} if topic == UWB else msg)
        run_filter(read_sensor_log(late), v1, truth_calibration(log), FilterSettings(use_imu=False))


def test_ranges_stamped_a_few_ms_apart_are_one_cycle():
    """Each radio stamps its own reports: a cycle's stamps spread a few ms (the runtime's: 3 ms median), cycles are
    >= 60 ms apart. One UKF update per cycle (per reporter, a runtime log's filter was lost in 1 of 6 runs: 118 cm)."""
    from superball.estimation.tracker import CYCLE_GAP, cycles

    rows = np.array([[0.100, 0, 12, 3.0], [0.103, 1, 12, 3.1], [0.111, 2, 13, 2.9], [0.166, 0, 12, 3.0],
                     [0.1665, 3, 14, 2.0]])  # fmt: skip
    groups, times = cycles(rows)
    assert [len(g) for g in groups] == [3, 2] and times == [0.111, 0.1665]
    assert np.array_equal(np.concatenate(groups), rows)
    assert cycles(np.zeros((0, 4))) == ([], [])
    same = np.array([[0.2, 0, 12, 3.0], [0.2, 1, 13, 3.0], [0.2 + 3 * CYCLE_GAP, 0, 12, 3.0]])
    assert [len(g) for g in cycles(same)[0]] == [2, 1]  # a recorded log's cycles (one stamp each) stay as they were


def test_estimate_cli_writes_mcap_and_reports_bad_input(global_log, tmp_path, capsys):
    from superball.cli import main
    from superball.io.sensor_log import ESTIMATE, read_sensor_log

    out = tmp_path / "est"
    assert main(["estimate", str(global_log), "--calibration", "truth", "--out", str(out), "--quiet"]) == 0
    est = read_sensor_log(out / "estimate.mcap")
    assert len(est.topic(ESTIMATE)) == 119 and (out / "global.png").exists()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["accuracy"]["endcap_rmse_m"] < 0.06
    (tmp_path / "bad.json").write_text("{}")
    assert main(["estimate", str(global_log), "--calibration", str(tmp_path / "bad.json"), "--quiet"]) == 2
    assert "field 'schema'" in capsys.readouterr().err
    assert main(["estimate", str(tmp_path / "none.mcap"), "--calibration", "truth"]) == 2
    assert main(["record", "--rejection", "2", "--out", str(tmp_path / "r.mcap")]) == 2
    assert "--rejection 2.0: must be <= 0.9" in capsys.readouterr().err


@pytest.mark.slow
def test_self_calibration_from_a_recorded_run(tmp_path, v1):
    """400 samples of a 200 s recording (sigma 3 cm, 50 % rejection): anchors within 5 cm (issue target)."""
    from superball.estimation.logs import calibrate_log
    from superball.experiments.record import RecordConfig, record
    from superball.io.sensor_log import read_sensor_log

    record(tmp_path / "cal.mcap", RecordConfig(scenario="calibration", duration=200.0, seed=1), progress=False)
    log = read_sensor_log(tmp_path / "cal.mcap", topics=["/sensors/uwb"])
    cal = calibrate_log(log, v1)
    assert cal["samples"] == 400
    assert cal["truth"]["anchor_rms_aligned_m"] < 0.05
    assert cal["truth"]["anchor_offset_rms_m"] < 0.05
