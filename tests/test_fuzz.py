"""Property-based fuzzing (hypothesis) of robot files, spec strings and numeric options: bad input is refused
with a one-line error (exit 2), never a traceback, and no summary is written with a non-finite number."""

import json
import math
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from superball.cli import main
from superball.cli.main import parser
from superball.cli.options import config_from
from superball.control import make_controller
from superball.errors import UserError
from superball.experiments.configs import SimConfig
from superball.model import TensegrityError, builtin, load_robot
from superball.physics.terrain import terrain_from_spec

EXAMPLES = Path(__file__).parent.parent / "examples"
PRISM = yaml.safe_load((EXAMPLES / "prism-3bar.yaml").read_text())
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12), st.lists(st.integers(), max_size=4), st.dictionaries(st.text(max_size=4), st.integers(), max_size=3),
)  # fmt: skip


def _paths(doc, prefix=()):
    """Every (path) to a leaf or container of a YAML document."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, (*prefix, i))


PATHS = [p for p in _paths(PRISM) if p]


def _set(doc, path, value):
    d = json.loads(json.dumps(doc))
    target = d
    for k in path[:-1]:
        target = target[k]
    target[path[-1]] = value
    return d


@FAST
@given(path=st.sampled_from(PATHS), value=scalars)
def test_mutated_robot_files_load_or_are_refused_cleanly(tmp_path_factory, path, value):
    p = tmp_path_factory.mktemp("fuzz") / "robot.yaml"
    p.write_text(yaml.safe_dump(_set(PRISM, path, value)))
    try:
        robot = load_robot(p)
    except TensegrityError as e:
        assert str(p) in str(e) and len(str(e)) < 800
        return
    assert all(math.isfinite(x) for x in robot.node_positions.ravel())


@FAST
@given(text=st.text(max_size=300))
def test_arbitrary_text_as_a_robot_file_is_refused_cleanly(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("fuzz") / "robot.yaml"
    p.write_text(text)
    with pytest.raises(TensegrityError):
        load_robot(p)


values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=8), st.integers().map(str)
)
names = st.sampled_from(["hold", "flop", "roll", "sines", "gait", "policy", "nope", ""])
keys = st.sampled_from(["amount", "cable", "start", "duration", "amplitude", "frequency", "move_time", "x", ""])


def _spec(name: str, items: list) -> str:
    return name + (":" + ",".join(f"{k}={v}" for k, v in items) if items else "")


def _builds_or_refuses(build, spec: str) -> None:
    try:
        build(spec)
    except UserError:
        pass


@FAST
@given(name=names, items=st.lists(st.tuples(keys, values), max_size=3))
def test_controller_specs_build_or_are_refused_cleanly(name, items):
    _builds_or_refuses(lambda spec: make_controller(spec, builtin("superball-v1")), _spec(name, items))


terrains = st.sampled_from(["flat", "uphill", "downhill", "slope", "rocky", "crater", "lava", ""])
tkeys = st.sampled_from(["angle", "roughness", "feature_size", "seed", "extent", "radius", "depth", "wall_angle", "q"])


@FAST
@given(name=terrains, items=st.lists(st.tuples(tkeys, values), max_size=3))
def test_terrain_specs_build_or_are_refused_cleanly(name, items):
    _builds_or_refuses(terrain_from_spec, _spec(name, items))


numbers = st.one_of(st.sampled_from(["0", "-1", "-0", "nan", "inf", "-inf", "1e308", "abc", "", "1e-300"]),
                    st.floats(allow_nan=True, allow_infinity=True).map(repr))  # fmt: skip
SIM_OPTIONS = ["--duration", "--gravity-scale", "--physics-dt", "--mass-scale", "--yaw", "--seed"]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(option=st.sampled_from(SIM_OPTIONS), value=numbers)
def test_sim_numeric_options_never_traceback_nor_write_nan(tmp_path_factory, capsys, option, value):
    out = tmp_path_factory.mktemp("sim") / "run"
    argv = ["sim", "--controller", "hold", "--duration", "0.5", option, value, "--out", str(out), "--quiet"]
    if _costly(argv):  # a valid duration of days or a nanosecond step: accepted, too long to run here
        return
    try:
        code = main(argv)
    except SystemExit as e:  # argparse: a value its type refuses
        code = e.code
    assert code in (0, 2, 3), (argv, code)
    if code == 0:
        summary = json.loads((out / "summary.json").read_text())
        numbers_in = [v for v in _leaves(summary) if isinstance(v, float)]
        assert all(math.isfinite(v) for v in numbers_in), summary
    else:
        err = capsys.readouterr().err
        assert "Traceback" not in err


def _costly(argv) -> bool:
    """Whether ``argv`` parses into a valid sim config of more than 2 s or with a step below 0.1 ms (it
    is accepted with finite values; running it would take minutes)."""
    try:
        args = parser().parse_args(argv)
        cfg = config_from(SimConfig, args)
    except (SystemExit, UserError):
        return False
    costly = cfg.duration > 2.0 or (cfg.physics_dt is not None and cfg.physics_dt < 1e-4)
    if costly:
        assert math.isfinite(cfg.duration) and (cfg.physics_dt is None or math.isfinite(cfg.physics_dt))
    return costly


def _leaves(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _leaves(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _leaves(v)
    else:
        yield obj
