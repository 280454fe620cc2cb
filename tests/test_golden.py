"""Every registered experiment at smoke size gives its recorded results: within the case's stated tolerance, then
bit for bit (see ``tests/golden_cases.py``)."""

import json

import pytest

from golden_cases import CASES, GOLDEN, TOLERANCE, differences, run_case


def test_every_case_states_its_tolerance():
    assert set(TOLERANCE) == set(CASES)


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if slow else n for n, (_, _, slow) in CASES.items()]
)
def test_smoke_run_reproduces_its_golden_results(name, tmp_path):
    expected = json.loads((GOLDEN / f"{name}.json").read_text())
    got = run_case(name, tmp_path)
    rtol, atol = TOLERANCE[name]
    beyond = differences(expected, got, rtol, atol)
    assert not beyond, f"{name}: beyond rtol {rtol:g}, atol {atol:g}:\n" + "\n".join(beyond)
    moved = differences(expected, got)
    assert not moved, f"{name}: within tolerance but not bit for bit (re-record if meant):\n" + "\n".join(moved)


def test_a_moved_key_is_named_with_its_change():
    expected = {"summary.json": {"distance_m": 1.0, "faces": [1, 2], "robot": "v1", "deep": {"rays": 10}}}
    got = {"summary.json": {"distance_m": 1.1, "faces": [1, 3], "robot": "v1", "deep": {"rays": 10, "x": 1}}}
    lines = differences(expected, got, 0.05, 0.0)
    assert ".summary.json.distance_m: 1.0 -> 1.1 (by 0.1, 0.1 relative)" in lines
    assert any(line.startswith(".summary.json.faces[1]: 2 -> 3") for line in lines)
    assert ".summary.json.deep.x: new key = 1" in lines
    assert differences(expected, got, 0.5, 1.0) == [".summary.json.deep.x: new key = 1"]
    assert differences({"f": {"sha256": "a", "content": [1.0]}}, {"f": {"sha256": "b", "content": [1.0]}}, 0.1) == []
    assert differences({"f": {"sha256": "a"}}, {"f": {"sha256": "b"}}) == ['.f.sha256: "a" -> "b"']
