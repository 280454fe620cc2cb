"""Property-based fuzzing (hypothesis) of every file reader beyond robot files: sensor logs (MCAP), MDGPS policies,
gaits, safety databases and calibrations. The contract: a changed file is read correctly or refused with a
UserError naming it, never a traceback from inside a library, never a silent change (a log whose bytes changed
anywhere is refused: every byte is under a CRC)."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from superball.control.base import nominal_rest
from superball.control.gaits import StepSignals, load_policy, save_policy
from superball.control.policies import policy_controller
from superball.control.policy_files import MLP, arrays_digest
from superball.control.safety import build_database, load_database
from superball.errors import UserError
from superball.estimation.logs import load_calibration
from superball.io.runfolder import with_digest
from superball.io.sensor_log import IMU, UWB, SensorLogWriter, read_sensor_log
from superball.model import builtin

pytestmark = pytest.mark.slow
FUZZ = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
V1 = builtin("superball-v1")
SETUP = {"robot": "superball-v1", "modules": [f"n{k}" for k in range(12)], "n_anchors": 8,
         "anchors_nominal": np.zeros((8, 3)).tolist(), "anchors_measured": {"0": [0.0, 0.0, 1.0]},
         "sensor_offset": 0.1}  # fmt: skip
json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(-(10**40), 10**40), st.floats(), st.text(max_size=8)),
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)),
    max_leaves=12,
)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """One good file of every kind."""
    d = tmp_path_factory.mktemp("good")
    with SensorLogWriter(d / "log.mcap", SETUP, {"anchors": np.eye(8, 3).tolist()}) as w:
        for k in range(200):
            w.write(IMU, {"time": 0.01 * k, "acc": np.full((12, 3), 9.81).tolist()})
            if k % 10 == 0:
                w.write(UWB, {"time": 0.01 * k, "ranges": [[0.01 * k, 0, 12, 4.1]]})
    pol = MLP(12, 12, (8,))
    rng = np.random.default_rng(0)
    pol.params = [(rng.normal(size=(12, 8)), np.zeros(8)), (rng.normal(size=(8, 12)), np.zeros(12))]
    pol.save(d / "policy.npz", {"kind": "mdgps", "robot": V1.name, "obs_mode": "limited"})
    save_policy(
        d / "gait.json", StepSignals(tuple((float(r), float(r) - 0.05) for r in nominal_rest(V1)), 2.0), V1.name
    )
    build_database(V1, d / "db", rays=100, chunk=100, workers=1, progress=False)
    cal = {"schema": "superball.calibration/1", "anchors": np.eye(8, 3).tolist(),
           "anchor_offsets": np.zeros((12, 8)).tolist(), "robot_offsets": np.zeros((12, 12)).tolist()}  # fmt: skip
    (d / "cal.json").write_text(json.dumps(cal))
    return d


@FUZZ
@given(data=st.data())
def test_a_sensor_log_with_any_byte_changed_is_refused(files, tmp_path_factory, data):
    good = (files / "log.mcap").read_bytes()
    bad = bytearray(good)
    for pos in data.draw(st.lists(st.integers(0, len(bad) - 1), min_size=1, max_size=3, unique=True)):
        bad[pos] ^= data.draw(st.integers(1, 255))  # each position changed once: the file differs
    cut = data.draw(st.sampled_from([None, "cut", "append"]))
    blob = bytes(bad)
    if cut == "cut":
        blob = blob[: data.draw(st.integers(0, len(blob) - 1))]
    elif cut == "append":
        blob = blob + data.draw(st.binary(min_size=1, max_size=20))
    path = tmp_path_factory.mktemp("log") / "bad.mcap"
    path.write_bytes(blob)
    with pytest.raises(UserError, match="bad.mcap"):
        read_sensor_log(path)


@FUZZ
@given(key=st.sampled_from(["W0", "b0", "W1", "b1", "sigma", "meta"]), data=st.data())
def test_a_policy_with_a_changed_array_runs_or_is_refused(files, tmp_path_factory, key, data):
    with np.load(files / "policy.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    if key == "meta":
        meta = json.loads(str(arrays["meta"]))
        field = data.draw(st.sampled_from(["obs_dim", "act_dim", "hidden", "info"]))
        meta[field] = data.draw(json_values)
        arrays["meta"] = np.array(json.dumps(meta))
    else:
        shape = data.draw(st.lists(st.integers(0, 14), min_size=0, max_size=3))
        arrays[key] = np.asarray(data.draw(st.sampled_from([np.nan, 0.5, 1e300])), float) * np.ones(shape)
    if data.draw(st.booleans()):  # written consistently (its digest of the changed arrays): the checks behind it
        meta = json.loads(str(arrays["meta"]))
        if isinstance(meta, dict):
            meta["sha256"] = arrays_digest({k: v for k, v in arrays.items() if k != "meta"})
            arrays["meta"] = np.array(json.dumps(meta))
    path = tmp_path_factory.mktemp("pol") / "policy.npz"
    np.savez(path, **arrays)
    try:
        ctrl = policy_controller(path, V1, 0.0, 0, 0.0)
    except UserError as e:
        assert "policy.npz" in str(e)
        return
    from superball.physics.mujoco_sim import Simulator

    out = ctrl(0.0, Simulator(V1).reset(seed=0))
    assert out.shape == (12,) and np.isfinite(out).all()


@FUZZ
@given(field=st.sampled_from(["kind", "values", "period", "robot", "sha256"]), value=json_values, signed=st.booleans())
def test_a_gait_with_a_changed_field_loads_or_is_refused(files, tmp_path_factory, field, value, signed):
    d = json.loads((files / "gait.json").read_text())
    d[field] = value
    if signed:  # written consistently (its digest of the changed content): the checks behind it
        d = with_digest(d)
    path = tmp_path_factory.mktemp("gait") / "gait.json"
    path.write_text(json.dumps(d))
    try:
        pol = load_policy(path, V1)
    except UserError as e:
        assert "gait.json" in str(e)
        return
    assert np.isfinite(np.asarray(pol(0.5), float)).all()


@FUZZ
@given(field=st.sampled_from(["limit_N", "motors", "count", "files", "sha256", "robot"]), value=json_values)
def test_a_safety_database_with_a_changed_manifest_loads_or_is_refused(files, tmp_path_factory, field, value):
    db = tmp_path_factory.mktemp("db") / "db"
    shutil.copytree(files / "db", db)
    m = json.loads((db / "database.json").read_text())
    m[field] = value
    (db / "database.json").write_text(json.dumps(m))
    try:
        data, _ = load_database(db, V1)
    except UserError as e:
        assert str(db) in str(e)
        return
    assert np.isfinite(data).all() and data.shape[1] == 12


@FUZZ
@given(field=st.sampled_from(["schema", "anchors", "anchor_offsets", "robot_offsets"]), value=json_values)
def test_a_calibration_with_a_changed_field_loads_or_is_refused(files, tmp_path_factory, field, value):
    d = json.loads((files / "cal.json").read_text())
    d[field] = value
    path = tmp_path_factory.mktemp("cal") / "cal.json"
    path.write_text(json.dumps(d))
    try:
        cal = load_calibration(path, 12, 8)
    except UserError as e:
        assert "cal.json" in str(e)
        return
    assert np.isfinite(cal.anchors).all()


def test_the_good_files_read(files):
    assert read_sensor_log(files / "log.mcap").setup["n_anchors"] == 8
    assert policy_controller(files / "policy.npz", V1, 0.0, 0, 0.0) is not None
    load_policy(files / "gait.json", V1)
    load_database(files / "db", V1)
    load_calibration(files / "cal.json", 12, 8)
    assert Path(files / "log.mcap").stat().st_size > 0
