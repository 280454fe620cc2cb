"""Every registered experiment at smoke size gives the numbers recorded before the code moved (bit for bit)."""

import json

import pytest

from golden_cases import CASES, GOLDEN, run_case


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if slow else n for n, (_, _, slow) in CASES.items()]
)
def test_smoke_run_reproduces_its_golden_summary(name, tmp_path):
    expected = json.loads((GOLDEN / f"{name}.json").read_text())
    assert run_case(name, tmp_path) == expected
