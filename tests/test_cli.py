"""Command line: robots table, MJCF export, a sim run folder, clear errors."""

import json

import mujoco
import pytest

from superball.cli import main
from superball.errors import UserError
from superball.io.mcap_log import read_metadata, read_states


def test_robots_table(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    assert "superball-v1-r1" in out and "probe-r1" in out and "998.0/2850.0" in out


def test_export_mjcf_compiles(tmp_path):
    path = tmp_path / "model.xml"
    assert main(["export-mjcf", "--robot", "superball-v1", "--terrain", "rocky:extent=5", "--out", str(tmp_path)]) == 0
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.nu == 24 and model.ntendon == 24 and model.nhfield == 1


def test_sim_run_folder(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["sim", "--duration", "6", "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["face_changes"] >= 2 and summary["distance_m"] > 0.8
    assert summary["peak_tension_N"] < 250.0
    states = read_states(out / "log.mcap")
    assert len(states) == 61 and states[-1]["time"] > 5.9
    assert read_metadata(out / "log.mcap")["robot"] == "superball-v1-r1"
    assert (out / "com_path.png").stat().st_size > 1000
    assert "distance" in capsys.readouterr().out


def test_errors_are_clear(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nnodes: {a: [0, 0, 0]}\nrods: []\ncables: []\n")
    assert main(["sim", "--robot", str(bad), "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "rods" in err
    assert main(["sim", "--terrain", "lava", "--out", str(tmp_path / "r")]) == 2
    assert "unknown terrain" in capsys.readouterr().err
    assert main(["sim", "--physics-dt", "0.03", "--out", str(tmp_path / "r")]) == 2
    assert "whole multiple" in capsys.readouterr().err
    assert main(["sim", "--robot", "nosuchbot", "--out", str(tmp_path / "r")]) == 2
    assert "unknown robot" in capsys.readouterr().err


def test_a_field_added_to_a_library_settings_class_is_an_option_with_its_default_shown():
    import argparse
    from dataclasses import dataclass

    from superball.cli.options import add_options, config_from
    from superball.learning.settings import RLSettings
    from superball.settings import opt

    @dataclass(frozen=True)
    class Extended(RLSettings):
        entropy_bonus: float = opt(0.01, "entropy bonus of the loss [1]", minimum=0)

    p = argparse.ArgumentParser()
    add_options(p, Extended)
    assert "entropy bonus of the loss [1] (default: 0.01)" in p.format_help()
    c = config_from(Extended, p.parse_args(["--entropy-bonus", "0.5", "--obs", "limited"]))
    assert (c.entropy_bonus, c.obs_mode) == (0.5, "limited")
    with pytest.raises(UserError, match="--entropy-bonus -1.0: must be >= 0"):
        config_from(Extended, p.parse_args(["--entropy-bonus", "-1"]))


def test_rl_commands_add_only_their_run_folder_to_the_library_settings():
    from dataclasses import fields

    from superball.experiments.configs import RlDistillConfig, RlTrainConfig
    from superball.learning.settings import DistillSettings, RLSettings

    for config, settings in ((RlTrainConfig, RLSettings), (RlDistillConfig, DistillSettings)):
        own = {f.name for f in fields(config)} - {f.name for f in fields(settings)}
        assert own == {"out", "quiet"}, (config.__name__, own)
        assert issubclass(config, settings)


def test_crater_and_coevolve_are_their_library_settings_and_a_negative_flag_turns_a_default_off():
    from dataclasses import fields

    from superball.cli.main import parser
    from superball.cli.options import config_from
    from superball.experiments.configs import CoevolveConfig, CraterStudyConfig
    from superball.learning.settings import CoevoConfig, CraterConfig

    for config, settings in ((CraterStudyConfig, CraterConfig), (CoevolveConfig, CoevoConfig)):
        own = {f.name for f in fields(config)} - {f.name for f in fields(settings)}
        assert own <= {"out", "quiet", "workers", "ray", "resume"}, (config.__name__, own)
    args = parser().parse_args(["coevolve", "--sampled-peak"])
    assert config_from(CoevolveConfig, args).exact_peak is False
    assert config_from(CoevolveConfig, parser().parse_args(["coevolve"])).exact_peak is True
    with pytest.raises(UserError, match="--replace 6: allowed 0..population/2 = 5"):
        CoevoConfig(replace=6)


def test_mdgps_train_is_its_library_settings_with_negative_and_repeatable_flags():
    from dataclasses import fields

    from superball.cli.main import parser
    from superball.cli.options import config_from
    from superball.experiments.configs import MdgpsTrainConfig
    from superball.learning.settings import TrainConfig

    own = {f.name for f in fields(MdgpsTrainConfig)} - {f.name for f in fields(TrainConfig)}
    assert own == {"out", "quiet", "resume"}
    c = config_from(MdgpsTrainConfig, parser().parse_args(["mdgps", "train"]))
    assert (c.sequential, c.clean_anchor, c.hidden, c.T) == (True, True, (64, 64, 64), 30)
    argv = ["mdgps", "train", "--independent", "--start-faces", "ring", "--no-clean-anchor", "--hidden", "8",
            "--hidden", "4", "--steps", "5", "--obs", "full"]  # fmt: skip
    c = config_from(MdgpsTrainConfig, parser().parse_args(argv))
    assert (c.sequential, c.start_faces, c.clean_anchor, c.hidden, c.T, c.obs_mode) == (False, "ring", False, (8, 4), 5,
                                                                                         "full")  # fmt: skip
    with pytest.raises(UserError, match="--hidden 0: must be >= 1"):
        config_from(MdgpsTrainConfig, parser().parse_args(["mdgps", "train", "--hidden", "0"]))


def test_record_and_landing_commands_are_their_library_settings_and_a_pair_takes_two_numbers(capsys):
    from dataclasses import fields

    from superball.cli.main import parser
    from superball.cli.options import config_from
    from superball.experiments.configs import DropOptions, LandingDropConfig, RecordConfig, RecordingConfig
    from superball.landing.settings import DropConfig

    assert {f.name for f in fields(RecordingConfig)} - {f.name for f in fields(RecordConfig)} == {
        "anchors", "out", "quiet"
    }  # fmt: skip
    probe = {"robot", "rod_length", "outer_pretension", "payload_pretension"}
    assert {f.name for f in fields(DropOptions)} - {f.name for f in fields(DropConfig)} == probe
    assert issubclass(LandingDropConfig, DropConfig)
    args = parser().parse_args(["record", "--start", "1.5", "-2", "--scenario", "calibration", "--failed-imu", "s0"])
    c = config_from(RecordingConfig, args)
    assert (c.start, c.duration, c.failed_imus, c.imu) == ((1.5, -2.0), 200.0, ("s0",), None)
    assert config_from(RecordingConfig, parser().parse_args(["record"])).duration == 30.0
    with pytest.raises(SystemExit):
        parser().parse_args(["record", "--start", "1.5"])
    assert "--start: expected 2 arguments" in capsys.readouterr().err
    assert "imu" not in vars(args)  # a field without opt() is not an option


def test_a_command_that_writes_no_summary_gets_one_in_its_run_folder(tmp_path):
    out = tmp_path / "rec"
    assert main(["record", "--scenario", "local", "--duration", "2", "--quiet", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_code"] == 0 and summary["wall_s"] > 0 and "local.mcap" in summary["files"]
    assert summary["command"].startswith("superball record --scenario local")
    assert json.loads((out / "config.json").read_text())["duration"] == 2.0
