"""Bad options, unstable physics, safe-limit records, corrupt files: each refused or reported, never silent."""

import json

import numpy as np
import pytest
import yaml

from superball.cli import main
from superball.errors import UserError
from superball.model import builtin, load_robot
from superball.physics.mjcf import Variant, World
from superball.physics.mujoco_sim import SimulationUnstable, Simulator
from superball.settings import option_name

BAD_OPTIONS = [
    (["landing", "drop", "--rod-length", "-1"], "--rod-length"),
    (["landing", "drop", "--rod-length", "0"], "--rod-length"),
    (["landing", "drop", "--physics-dt", "0"], "--physics-dt"),
    (["sim", "--gravity-scale", "-1"], "--gravity-scale"),
    (["sim", "--gravity-scale", "nan"], "--gravity-scale"),
    (["sim", "--duration", "-5"], "--duration"),
    (["sim", "--duration", "1e308"], "--duration"),
    (["sim", "--mass-scale", "0"], "--mass-scale"),
    (["sim", "--yaw", "north"], "--yaw"),
    (["sim", "--controller", "sines:amplitude=abc"], "amplitude"),
    (["sim", "--controller", "roll:amount=abc"], "amount"),
    (["table61", "--trials", "0"], "--trials"),
    (["rolling", "--search", "--workers", "0"], "--workers"),
    (["coevolve", "--workers", "-2"], "--workers"),
    (["estimate", "some.mcap", "--gate", "nan", "--calibration", "truth"], "--gate"),
    (["record", "--rejection", "0.95"], "--rejection"),
    (["mdgps", "reality-gap", "policy.npz", "--packet-loss", "1.5"], "--packet-loss"),
    (["landing", "orientations", "--count", "0"], "--count"),
    (["landing", "orientations", "--count", "1000000000000"], "--count"),  # work without bound
    (["safety", "build", "--rays", "1000000000000"], "--rays"),
    (["sim", "--physics-dt", "1e-9"], "--physics-dt"),
    (["landing", "drop", "--speed", "1500"], "--speed"),
    (["landing", "xval", "--el-dt", "1e-9"], "--el-dt"),
]


@pytest.mark.parametrize("argv, option", BAD_OPTIONS, ids=[" ".join(a) for a, _ in BAD_OPTIONS])
def test_bad_options_refused_before_anything_is_written(tmp_path, capsys, argv, option):
    out = tmp_path / "run"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and option in err and "Traceback" not in err
    assert not out.exists()


def test_a_blow_up_is_caught_by_the_energy_balance():
    """The probe's 44 kN/m cables at a 4 ms step (omega dt 2.2): the energy grows while every body stays below the
    speed limit."""
    sim = Simulator(builtin("probe"), world=World(physics_dt=0.004))
    with pytest.raises(SimulationUnstable, match="mechanical energy grew"):
        sim.reset()


def test_a_healthy_run_stays_inside_the_energy_balance(v1):
    sim = Simulator(v1)
    state = sim.reset()
    for k in range(100):
        targets = sim.nominal_rest - 0.3 * (np.sin(0.3 * k + np.arange(sim.n_motors)) > 0)
        state = sim.step(targets)
        assert sim.energy_excess() < 0.1
    assert np.isfinite(state.node_pos).all()


def test_safe_limit_exceedances_are_recorded_and_warned(tmp_path, capsys):
    out = tmp_path / "sines"
    assert main(["sim", "--controller", "sines", "--duration", "5", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())["safe_limit"]
    assert s["limit_N"] == 250.0 and s["substeps_over"] > 0 and s["largest_N"] > 250.0
    assert 0 <= s["first_at_s"] <= s["largest_at_s"] <= 5.0 and s["largest_cable"].startswith("c")
    assert "safe tension" in capsys.readouterr().err
    out = tmp_path / "hold"
    assert main(["sim", "--controller", "hold", "--duration", "3", "--out", str(out), "--quiet"]) == 0
    assert json.loads((out / "summary.json").read_text())["safe_limit"]["substeps_over"] == 0


def test_a_flipped_bit_in_a_sensor_log_is_refused_and_leaves_outputs_alone(tmp_path, capsys):
    log = tmp_path / "local.mcap"
    assert main(["record", "--scenario", "local", "--duration", "3", "--out", str(tmp_path), "--quiet"]) == 0
    data = bytearray(log.read_bytes())
    previous = tmp_path / "bad.calibration.json"
    previous.write_text('{"kept": true}')
    hits = 0
    for pos in range(len(data) // 5, len(data) * 4 // 5, len(data) // 7):
        bad = bytearray(data)
        bad[pos] ^= 0x04
        (tmp_path / "bad.mcap").write_bytes(bad)
        assert main(["calibrate", str(tmp_path / "bad.mcap"), "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert "bad.mcap" in err and "Traceback" not in err
        hits += "corrupt" in err
    assert hits >= 1
    assert previous.read_text() == '{"kept": true}'


def test_truncated_policy_file_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "policy.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    assert main(["sim", "--controller", f"policy:{bad}", "--duration", "1", "--out", str(tmp_path / "r")]) == 2
    assert "policy.npz" in capsys.readouterr().err
    gait = tmp_path / "gait.json"
    gait.write_text('{"kind": "sine_clusters", "nominal": [')
    assert main(["sim", "--controller", f"gait:{gait}", "--duration", "1", "--out", str(tmp_path / "r")]) == 2
    assert "gait.json" in capsys.readouterr().err


def test_robots_yaml_command_loads_back_as_the_same_robot(tmp_path, capsys):
    for name in ("superball-v1", "superball-v2", "probe"):
        assert main(["robots", "--yaml", name]) == 0
        path = tmp_path / f"{name}.yaml"
        path.write_text(capsys.readouterr().out)
        assert load_robot(path) == builtin(name)
        assert yaml.safe_load(path.read_text())["schema"] == 1


def test_unknown_robot_parameters_are_refused():
    with pytest.raises(UserError):
        builtin("superball-v1", rod_length=2.0)


def _numeric_options():
    """(command, positional placeholders, option) for every numeric option of every command."""
    from dataclasses import fields

    from superball.cli.options import _base_type
    from superball.experiments.registry import ENTRIES

    for e in ENTRIES:
        cls = e.config
        positional = ["placeholder.mcap" for f in fields(cls) if f.metadata.get("positional")]
        has_out = any(f.name == "out" for f in fields(cls))
        for f in fields(cls):
            if _base_type(f.type) in ("int", "float") and not f.metadata.get("positional"):
                yield list(e.command), positional, option_name(f), has_out


NUMERIC = list(_numeric_options())


@pytest.mark.parametrize("value", ["nan", *(pytest.param(v, marks=pytest.mark.slow) for v in ("inf", "-1e308", "abc"))])
def test_every_numeric_option_refuses_non_numbers_and_non_finite(tmp_path, capsys, value):
    assert len(NUMERIC) > 100
    for command, positional, option, has_out in NUMERIC:
        out = tmp_path / "run"
        try:
            code = main([*command, *positional, option, value, *(["--out", str(out)] if has_out else [])])
        except SystemExit as e:  # argparse refused a value its type cannot read
            code = e.code
        err = capsys.readouterr().err
        assert code == 2, (command, option, value)
        assert option in err and "Traceback" not in err, (command, option, err)
        assert not out.exists()


def _metadata_value_at(data: bytes, text: bytes) -> int:
    pos = data.find(text)
    assert pos > 0, text  # the setup is stored outside the compressed chunks
    return pos


def test_sensor_log_integrity_covers_metadata_summary_and_the_end(tmp_path):
    """One changed byte in the setup metadata (outside the chunks), in the summary section, bytes appended after
    the footer, a cut, a log written without a data CRC, a FIFO: each refused by name, none read as valid."""
    import os
    import struct

    from mcap.writer import Writer

    from superball.io.sensor_log import read_sensor_log

    log = tmp_path / "local.mcap"
    assert main(["record", "--scenario", "local", "--duration", "2", "--out", str(tmp_path), "--quiet"]) == 0
    data = log.read_bytes()
    read_sensor_log(log)  # the good log reads
    cases = {}
    bad = bytearray(data)
    pos = _metadata_value_at(data, b"anchors_measured")
    pos = data.index(b".", pos) + 1  # the first decimal digit of a hand-measured anchor coordinate
    bad[pos] = ord("9") if bad[pos] != ord("9") else ord("8")
    cases["metadata.mcap"] = (bytes(bad), "corrupt")
    summary_start = struct.unpack("<Q", data[-8 - 20 : -8 - 12])[0]
    bad = bytearray(data)
    bad[summary_start + 20] ^= 0x01
    cases["summary.mcap"] = (bytes(bad), "summary")
    cases["appended.mcap"] = (data + b"\x00garbage", "appended")
    cases["cut.mcap"] = (data[: len(data) - 100], "truncated")
    for name, (content, why) in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(UserError, match=why) as e:
            read_sensor_log(tmp_path / name)
        assert name in str(e.value)
    with open(tmp_path / "nocrc.mcap", "wb") as fh:  # an MCAP writer's defaults: no data-section CRC
        w = Writer(fh)
        w.start()
        w.add_metadata("superball.sensors", {"schema": '"superball.sensors/1"'})
        w.finish()
    with pytest.raises(UserError, match="data-section CRC"):
        read_sensor_log(tmp_path / "nocrc.mcap")
    os.mkfifo(tmp_path / "fifo.mcap")
    with pytest.raises(UserError, match="FIFO"):
        read_sensor_log(tmp_path / "fifo.mcap")


def test_a_log_whose_writing_fails_leaves_no_file(tmp_path):
    from superball.io.sensor_log import UWB, SensorLogWriter

    setup = {"robot": "superball-v1", "modules": [], "n_anchors": 0, "anchors_nominal": [], "sensor_offset": 0.1}
    path = tmp_path / "torn.mcap"
    with pytest.raises(OSError), SensorLogWriter(path, setup) as w:
        w.write(UWB, {"time": 0.0, "ranges": []})
        raise OSError(28, "No space left on device")
    assert not path.exists() and not list(tmp_path.iterdir())


def test_safety_build_samples_exactly_the_rays_asked_for(v1, tmp_path):
    from superball.control.safety import build_database

    manifest = build_database(v1, tmp_path / "db", rays=150, chunk=100, workers=1, progress=False)
    assert manifest["rays"] == 150 and len(manifest["files"]) == 2


def test_a_robot_with_too_many_parts_is_refused_before_the_structural_checks(tmp_path):
    import time

    from superball.model.validate import MAX_COUNTS

    n = MAX_COUNTS["rods"] + 1
    nodes = {f"a{i}": [float(i), 0.0, 0.0] for i in range(n)} | {f"b{i}": [float(i), 1.0, 1.0] for i in range(n)}
    doc = {"name": "huge", "nodes": nodes,
           "rods": [{"name": f"r{i}", "nodes": [f"a{i}", f"b{i}"], "mass": 1.0} for i in range(n)],
           "cables": [{"name": f"c{i}", "ends": [f"a{i}", f"b{(i + 1) % n}"], "stiffness": 1000.0, "damping": 1.0,
                       "rest_length": 1.0} for i in range(n)]}  # fmt: skip
    path = tmp_path / "huge.yaml"
    path.write_text(yaml.safe_dump(doc))
    t0 = time.perf_counter()
    with pytest.raises(UserError, match="rods = '251 entries': at most 250"):
        load_robot(path)
    assert time.perf_counter() - t0 < 10


def test_a_second_run_into_a_busy_folder_is_refused_naming_the_first(tmp_path, capsys):
    from superball.io.runfolder import run_lock

    out = tmp_path / "run"
    with run_lock(out, "superball sim --duration 100"):  # the first run, still writing
        assert main(["sim", "--duration", "1", "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "another run is writing" in err and "superball sim --duration 100" in err and "Traceback" not in err
        assert not (out / "summary.json").exists()
    assert main(["sim", "--duration", "1", "--out", str(out), "--quiet"]) == 0  # free once it ended


def test_ordinary_mistakes_are_one_line_errors_and_leave_nothing(tmp_path, capsys):
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    cases = [
        (["sim", "--duration", "1", "--out", str(a_file)], "a folder is needed"),
        (["sim", "--duration", "1", "--out", "/dev/null"], "a folder is needed"),
        (["estimate", str(tmp_path / "none.mcap"), "--calibration", "truth", "--out", str(tmp_path / "e")], "no such"),
        (["simm"], "did you mean 'sim'"),
        (["sim", "--duraton", "3"], "did you mean --duration"),
        (["sim", "--integrator", "eular"], "did you mean 'Euler'"),
    ]
    for argv, message in cases:
        try:
            code = main(argv)
        except SystemExit as e:  # argparse
            code = e.code
        err = capsys.readouterr().err
        assert code == 2 and message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "e").exists()  # a refused run leaves no folder behind


def _prism_text(**swap) -> str:
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "examples" / "prism-3bar.yaml").read_text()
    for old, new in swap.items():
        assert old in text
        text = text.replace(old, new)
    return text


def test_what_a_file_may_say_but_a_robot_cannot_do_is_refused_or_reported(tmp_path, v1):
    """A motor whose stall tension is below its cable's pretension is refused; pretensions out of equilibrium
    are reported (the robot deforms as it settles); a mass scale beyond the plausible masses is refused; a gait
    whose rest lengths leave the motors' travel is refused."""
    weak = tmp_path / "weak.yaml"
    weak.write_text(_prism_text(**{"max_tension: 200.0": "max_tension: 40.0"}))
    with pytest.raises(UserError, match=r"max_tension = 40.*below the cable's own pretension 52.36 N"):
        load_robot(weak)
    skew = tmp_path / "skew.yaml"
    skew.write_text(
        _prism_text(
            **{"{name: b1t0, ends: [b1, t0], pretension: 52.356}": "{name: b1t0, ends: [b1, t0], pretension: 80.0}"}
        )
    )
    with pytest.warns(UserWarning, match="not in equilibrium.*cable"):
        load_robot(skew)
    with pytest.raises(UserError, match="--mass-scale"):
        Simulator(v1, variant=Variant(mass_scale=1e12))
    from superball.control.base import nominal_rest
    from superball.control.gaits import StepSignals, load_policy, save_policy

    rest = nominal_rest(v1)
    far = tuple((float(r), float(r) - 5.0) for r in rest)  # 5 m in: beyond any motor's stroke
    path = save_policy(tmp_path / "gait.json", StepSignals(far, 2.0), v1.name)
    with pytest.raises(UserError, match=r"values\[0\] = .* rest length must stay within"):
        load_policy(path, v1)


def _damaged_files(tmp_path, v1) -> dict[str, str]:
    """controller spec or ``--safety`` folder -> the damaged or foreign file it names."""
    import shutil
    import zipfile
    from pathlib import Path

    from superball.control.base import nominal_rest
    from superball.control.gaits import StepSignals, save_policy
    from superball.control.policy_files import MLP
    from superball.control.safety import build_database

    out = {}
    rl = Path(__file__).resolve().parents[1] / "docs" / "notes" / "issue-18" / "policies" / "limited-history8"
    with zipfile.ZipFile(rl / "policy.zip") as zin, zipfile.ZipFile(tmp_path / "nodata.zip", "w") as zout:
        for item in zin.infolist():
            if item.filename != "data":
                zout.writestr(item, zin.read(item.filename))
    shutil.copy(rl / "policy.json", tmp_path / "nodata.json")
    out["rl:" + str(tmp_path / "nodata.zip")] = "lacks data"
    rng = np.random.default_rng(0)
    for name, obs in (("mdgps.npz", 12), ("wide.npz", 20)):
        pol = MLP(obs, 12, (8,))
        pol.params = [(rng.normal(size=(obs, 8)), np.zeros(8)), (rng.normal(size=(8, 12)), np.zeros(12))]
        pol.save(tmp_path / name, {"kind": "mdgps", "robot": v1.name, "obs_mode": "limited"})
    huge = MLP(12, 12, (8,))
    huge.params = [(rng.normal(size=(12, 8)), np.full(8, 1e300)), (rng.normal(size=(8, 12)), np.zeros(12))]
    huge.save(tmp_path / "huge.npz", {"kind": "mdgps", "robot": v1.name, "obs_mode": "limited"})
    out["policy:" + str(tmp_path / "huge.npz")] = "not finite on the observation range"  # found by the fuzzing
    out["rl:" + str(tmp_path / "mdgps.npz")] = "expected the policy.zip"
    out["policy:" + str(tmp_path / "wide.npz")] = "maps 20 inputs"
    gait = save_policy(
        tmp_path / "gait.json", StepSignals(tuple((float(r), float(r) - 0.05) for r in nominal_rest(v1)), 2.0), v1.name
    )
    for field, value, why in (("period", "fast", "'period' = 'fast'"), ("values", [["x"]], "'values' must be")):
        d = json.loads(gait.read_text())
        d[field] = value
        (tmp_path / f"gait-{field}.json").write_text(json.dumps(d))
        out["gait:" + str(tmp_path / f"gait-{field}.json")] = why
    build_database(v1, tmp_path / "db", rays=200, chunk=100, workers=1, progress=False)

    def database(name, change, why):
        shutil.copytree(tmp_path / "db", tmp_path / name)
        m = json.loads((tmp_path / name / "database.json").read_text())
        change(tmp_path / name, m)
        (tmp_path / name / "database.json").write_text(json.dumps(m))
        out["safety:" + str(tmp_path / name)] = why

    database("text-limit", lambda p, m: m.update(limit_N="250 N"), "'limit_N' = '250 N'")
    database("reordered", lambda p, m: m.update(motors=m["motors"][::-1]), "in order")
    database("count", lambda p, m: m.update(count=m["count"] + 5), "says")
    database("statics", lambda p, m: m.update(statics="floor"), "'statics' = 'floor'")
    database("gravity", lambda p, m: m.update(gravity_m_s2=-9.81), "'gravity_m_s2' = -9.81")

    def nan(p, m):
        a = np.load(p / m["files"][0])
        a[0, 0] = np.nan
        np.save(p / m["files"][0], a)

    database("nan", nan, "SHA-256")
    return out


def test_damaged_or_foreign_files_are_one_line_errors(tmp_path, capsys, v1):
    pytest.importorskip("stable_baselines3")
    for spec, why in _damaged_files(tmp_path, v1).items():
        argv = ["sim", "--duration", "1", "--quiet", "--out", str(tmp_path / "run")]
        argv += ["--controller", "roll", "--safety", spec[7:]] if spec.startswith("safety:") else ["--controller", spec]
        assert main(argv) == 2, spec
        err = capsys.readouterr().err
        assert why in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, (spec, err)
    assert not (tmp_path / "run").exists()


def test_a_checkpoint_killed_at_any_moment_reopens_whole(tmp_path, monkeypatch):
    """commit_checkpoint writes data as NAME.next, commits by replacing the metadata, then renames: a kill before the
    commit reopens the previous checkpoint, one after it the new one; a changed data file is refused."""
    import os

    from superball.io.runfolder import commit_checkpoint, open_checkpoint

    meta, data = tmp_path / "checkpoint.json", tmp_path / "weights.bin"
    commit_checkpoint(meta, {"step": 1}, {data: lambda p: p.write_bytes(b"one")})
    assert open_checkpoint(meta, (data,))["step"] == 1 and data.read_bytes() == b"one"

    def killed_before_commit(p, obj, indent=1):
        raise KeyboardInterrupt  # the data is written as .next, the metadata not yet replaced

    monkeypatch.setattr("superball.io.runfolder.write_json", killed_before_commit)
    with pytest.raises(KeyboardInterrupt):
        commit_checkpoint(meta, {"step": 2}, {data: lambda p: p.write_bytes(b"two")})
    monkeypatch.undo()
    assert open_checkpoint(meta, (data,))["step"] == 1 and data.read_bytes() == b"one"
    assert not (tmp_path / "weights.next.bin").exists()

    real_replace = os.replace

    def killed_after_commit(src, dst):
        if str(src).endswith("weights.next.bin"):
            raise KeyboardInterrupt  # committed, not yet renamed
        return real_replace(src, dst)

    monkeypatch.setattr("superball.io.runfolder.os.replace", killed_after_commit)
    with pytest.raises(KeyboardInterrupt):
        commit_checkpoint(meta, {"step": 3}, {data: lambda p: p.write_bytes(b"three")})
    monkeypatch.undo()
    assert open_checkpoint(meta, (data,))["step"] == 3 and data.read_bytes() == b"three"
    data.write_bytes(b"changed")
    with pytest.raises(UserError, match="does not match the checkpoint"):
        open_checkpoint(meta, (data,))


def test_an_untrustworthy_calibration_is_named_when_it_is_used(tmp_path):
    from superball.estimation.logs import load_calibration

    cal = {"schema": "superball.calibration/1", "anchors": np.eye(8, 3).tolist(), "trustworthy": False,
           "anchor_offsets": np.zeros((12, 8)).tolist(), "robot_offsets": np.zeros((12, 12)).tolist(),
           "warnings": ["the hand-measured anchors contradict the ranges: anchor 1 is 57 cm from ..."]}  # fmt: skip
    (tmp_path / "cal.json").write_text(json.dumps(cal))
    with pytest.warns(UserWarning, match="not trustworthy when it was fitted.*anchor 1 is 57 cm"):
        load_calibration(tmp_path / "cal.json", 12, 8)


def test_a_full_disk_is_one_line_and_leaves_no_torn_file(tmp_path, capsys, monkeypatch):
    import errno

    from superball.io.mcap_log import RunLog

    def full(self, *a, **k):
        raise OSError(errno.ENOSPC, "No space left on device", str(self.path))

    monkeypatch.setattr(RunLog, "write", full)
    out = tmp_path / "run"
    assert main(["sim", "--duration", "2", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "no space left on the device" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (out / "log.mcap").exists() and not list(out.glob(".*.tmp")) and not (out / "summary.json").exists()


def test_a_missing_opengl_back_end_is_one_line(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    env = {**{k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}, "MUJOCO_GL": "osmesa"}
    probe = subprocess.run([sys.executable, "-c", "import mujoco"], env=env, capture_output=True)
    if probe.returncode == 0:
        pytest.skip("OSMesa is installed here: the failure cannot be produced")
    exe = str(Path(sys.executable).parent / "superball")  # the installed command
    r = subprocess.run([exe, "sim", "--video", "--duration", "1", "--out", str(tmp_path / "run")], env=env,
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2 and "MUJOCO_GL=osmesa" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_a_number_changed_after_writing_is_found_in_policies_gaits_and_calibrations(tmp_path, v1):
    """Each file carries the SHA-256 of its content: one number edited and the file written again consistently
    (valid JSON, a valid .npz whose zip CRCs match) is refused naming the file; one written before files carried a
    digest (no field) still loads."""
    from superball.control.base import nominal_rest
    from superball.control.gaits import StepSignals, load_policy, save_policy
    from superball.control.policy_files import MLP
    from superball.estimation.logs import load_calibration, save_calibration

    gait = save_policy(
        tmp_path / "gait.json", StepSignals(tuple((r, r - 0.05) for r in nominal_rest(v1)), 2.0), v1.name
    )
    cal = tmp_path / "cal.json"
    save_calibration({"schema": "superball.calibration/1", "anchors": np.eye(8, 3).tolist(),
                      "anchor_offsets": np.zeros((12, 8)).tolist(), "robot_offsets": np.zeros((12, 12)).tolist()}, cal)  # fmt: skip
    pol = MLP(12, 12, (8,))
    pol.params = [(np.ones((12, 8)), np.zeros(8)), (np.ones((8, 12)), np.zeros(12))]
    npz = pol.save(tmp_path / "policy.npz", {"kind": "mdgps", "robot": v1.name, "obs_mode": "limited"})
    load_policy(gait, v1), load_calibration(cal, 12, 8), MLP.load(npz)  # as written: they load

    d = json.loads(gait.read_text())
    d["values"][0][1] += 0.01  # 1 cm more rest length in one motor's second step: still a valid gait
    gait.write_text(json.dumps(d))
    with pytest.raises(UserError, match="gait.json: its content does not match its sha256"):
        load_policy(gait, v1)
    del d["sha256"]
    gait.write_text(json.dumps(d))
    assert load_policy(gait, v1).values[0][1] == pytest.approx(nominal_rest(v1)[0] - 0.04)

    c = json.loads(cal.read_text())
    c["anchors"][2][1] = 1.0  # an anchor moved 1 m
    cal.write_text(json.dumps(c))
    with pytest.raises(UserError, match="cal.json: its content does not match its sha256"):
        load_calibration(cal, 12, 8)

    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["W1"] = arrays["W1"] * 1.01
    np.savez(npz, **arrays)
    with pytest.raises(UserError, match="policy.npz: its arrays do not match its sha256"):
        MLP.load(npz)
