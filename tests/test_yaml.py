"""User YAML descriptions: the examples load, round trip, and every bad-input class is named."""

from pathlib import Path

import numpy as np
import pytest

from superball.model import TensegrityError, builtin, load_robot, to_yaml

EXAMPLES = Path(__file__).parent.parent / "examples"
PRISM = (EXAMPLES / "prism-3bar.yaml").read_text()


def test_examples_load():
    prism = load_robot(EXAMPLES / "prism-3bar.yaml")
    assert len(prism.rods) == 3 and len(prism.cables) == 9 and len(prism.motors) == 1
    big = load_robot(EXAMPLES / "superball-long-struts.yaml")
    assert big.rod_length(big.rods[0]) == pytest.approx(2.0)
    assert len(big.motors) == 12 and big.ring is not None


def test_round_trip(tmp_path, v1):
    path = tmp_path / "v1.yaml"
    path.write_text(to_yaml(v1))
    back = load_robot(path)
    assert back.total_mass == pytest.approx(v1.total_mass)
    np.testing.assert_allclose(back.node_positions, v1.node_positions, atol=1e-8)
    for a, b in zip(back.cables, v1.cables):
        assert back.cable_rest_length(a) == pytest.approx(v1.cable_rest_length(b), abs=1e-9)
        assert a.stiffness == b.stiffness and a.actuated == b.actuated


def _write(tmp_path, text, name="bad.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


BAD = {
    "unknown_key": (PRISM.replace("name: prism-3bar", "name: prism-3bar\ncolour: red"), "colour"),
    "missing_node": (PRISM.replace("ends: [b0, b1]", "ends: [b0, zz]"), "zz"),
    "zero_length_rod": (PRISM.replace("t0: [-0.259807621, 0.150000000, 0.500000000]", "t0: [0.3, 0.0, 0.0]"), "length"),
    "negative_stiffness": (PRISM.replace("stiffness: 2000.0", "stiffness: -5"), "stiffness"),
    "nan_stiffness": (PRISM.replace("stiffness: 2000.0", "stiffness: .nan"), "stiffness"),
    "unstable_no_pretension": (PRISM.replace("pretension: 30.0", "pretension: 0.0").replace(
        "pretension: 52.356", "pretension: 0.0"), "unstable"),
    "rod_key_typo": (PRISM.replace("{name: r0, nodes: [b0, t0]}", "{name: r0, nodes: [b0, t0], mas: 3}"), "mas"),
    "bad_position": (PRISM.replace("b0: [0.300000000, 0.000000000, 0.000000000]", "b0: [0.3, 0]"), "nodes.b0"),
    "empty": ("", "empty"),
    "not_yaml": ("name: [unclosed", "YAML"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_files_name_file_field_value(tmp_path, case):
    text, needle = BAD[case]
    path = _write(tmp_path, text)
    with pytest.raises(TensegrityError) as err:
        load_robot(path)
    msg = str(err.value)
    assert str(path) in msg and needle in msg, msg


def test_unconnected_structure(tmp_path):
    # a second prism-free rod with its own cable: two separate parts
    text = PRISM.replace("nodes:\n", "nodes:\n  x0: [2, 0, 0]\n  x1: [3, 0, 0]\n  x2: [2, 1, 0]\n  x3: [3, 1, 0]\n")
    text = text.replace("rods:\n", "rods:\n  - {name: rx, nodes: [x0, x1]}\n  - {name: ry, nodes: [x2, x3]}\n")
    text += "  - {name: xa, ends: [x0, x2], pretension: 5}\n  - {name: xb, ends: [x1, x3], pretension: 5}\n"
    with pytest.raises(TensegrityError, match="not connected"):
        load_robot(_write(tmp_path, text))


def test_missing_file():
    with pytest.raises(TensegrityError, match="cannot be read"):
        load_robot("/nonexistent/robot.yaml")


def test_bad_icosahedron_param(tmp_path):
    p = _write(tmp_path, "name: x\nicosahedron: {rod_length: 0}\n")
    with pytest.raises(TensegrityError, match="rod_length"):
        load_robot(p)
    p = _write(tmp_path, "name: x\nicosahedron: {rod_lenght: 2}\n")
    with pytest.raises(TensegrityError, match="rod_lenght"):
        load_robot(p)


def test_builtin_yaml_is_what_robots_prints(v1):
    assert "superball-v1-r1" in to_yaml(builtin("superball-v1"))
