"""The wheel carries what the package loads at run time: the shipped policy, the controllers' data, the figure
style; it installs where the README says."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_wheel_holds_the_package_data(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", str(ROOT),
                    "-w", str(tmp_path)], check=True, timeout=600)  # fmt: skip
    (wheel,) = tmp_path.glob("superball-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for need in ("superball/control/data/policies/ppo-full-v1/policy.zip",
                 "superball/control/data/policies/ppo-full-v1/policy.json",
                 "superball/control/data/stepwise_v1.json", "superball/io/superball.mplstyle",
                 "superball/cli/__main__.py", "superball/experiments/reproduce_items.py"):  # fmt: skip
        assert need in names, f"{wheel.name} lacks {need}"
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, timeout=600)  # fmt: skip
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from superball.control.packaged import ARTEFACTS, resolve\n"
            "for name in ARTEFACTS:\n"
            "    p = resolve('packaged:' + name); assert str(p).startswith(sys.argv[1]) and p.exists(), p\n"
            "    assert p.is_file() or (p / 'database.json').is_file(), p")  # fmt: skip
    subprocess.run([sys.executable, "-c", code, str(target)], check=True, timeout=120)
