"""Smoke-size runs of every registered experiment, and their recorded ("golden") summaries.

Each case is the command line of one study at smoke size; its result files are reduced to their
numbers (wall times, paths and worker counts dropped) and compared with ``tests/golden/NAME.json``,
recorded before the code was moved into its floors. ``python tests/golden_cases.py --record NAME...``
records them anew (only when a result is meant to change, and say why in the commit).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path

GOLDEN = Path(__file__).parent / "golden"

# name -> (argv with {out} for the run folder, result files to compare, slow)
CASES: dict[str, tuple[list[str], list[str], bool]] = {
    "export-mjcf": (["export-mjcf", "--terrain", "rocky:extent=5", "--out", "{out}"], ["model.xml"], False),
    "sim-roll": (["sim", "--duration", "4", "--seed", "1", "--out", "{out}", "--quiet"], ["summary.json"], False),
    "sim-stepwise": (
        ["sim", "--controller", "stepwise", "--duration", "6", "--out", "{out}", "--quiet"],
        ["summary.json"],
        False,
    ),
    "sim-rolling": (
        ["sim", "--controller", "rolling:detect=state", "--duration", "6", "--out", "{out}", "--quiet"],
        ["summary.json"],
        False,
    ),
    "landing-xval": (["landing", "xval", "--out", "{out}"], ["summary.json"], False),
    "landing-drop": (["landing", "drop", "--out", "{out}"], ["summary.json"], False),
    "landing-rods": (["landing", "rods", "--lengths", "1.5,2.5", "--out", "{out}", "--quiet"], ["summary.json"], False),
    "landing-orientations": (
        [
            "landing",
            "orientations",
            "--count",
            "4",
            "--rod-length",
            "1.5",
            "--workers",
            "2",
            "--out",
            "{out}",
            "--quiet",
        ],
        ["summary.json"],
        False,
    ),
    "faces-train": (["faces", "train", "--samples", "3", "--out", "{out}", "--quiet"], ["summary.json"], False),
    "stepwise": (["stepwise", "--duration", "8", "--out", "{out}", "--quiet"], ["summary.json"], False),
    "rolling": (
        ["rolling", "--duration", "6", "--detect", "state", "--out", "{out}", "--quiet"],
        ["summary.json"],
        False,
    ),
    "steer": (["steer", "--duration", "8", "--out", "{out}", "--quiet"], ["summary.json"], True),
    "crater": (
        [
            "crater",
            "--gen0",
            "4",
            "--perturbations",
            "1",
            "--compare",
            "2",
            "--cma-popsize",
            "0",
            "--duration",
            "4",
            "--workers",
            "2",
            "--out",
            "{out}",
            "--quiet",
        ],
        ["summary.json"],
        True,
    ),  # fmt: skip
    "coevolve": (
        [
            "coevolve",
            "--generations",
            "1",
            "--population",
            "2",
            "--replace",
            "1",
            "--evaluations",
            "2",
            "--duration",
            "4",
            "--workers",
            "2",
            "--out",
            "{out}",
            "--quiet",
        ],
        ["summary.json"],
        True,
    ),  # fmt: skip
    "table61": (
        [
            "table61",
            "--conditions",
            "normal,rocky",
            "--controllers",
            "stepwise",
            "--trials",
            "1",
            "--duration",
            "5",
            "--workers",
            "2",
            "--out",
            "{out}",
            "--quiet",
        ],
        ["table61.json"],
        True,
    ),  # fmt: skip
    "safety-build": (
        ["safety", "build", "--rays", "200", "--chunk", "100", "--workers", "2", "--out", "{out}", "--quiet"],
        ["database.json"],
        False,
    ),
    "record": (["record", "--duration", "4", "--out", "{out}/global.mcap", "--quiet"], ["global.mcap.sha"], False),
    "estimation-study": (
        [
            "estimation-study",
            "--calibration-duration",
            "40",
            "--local-duration",
            "5",
            "--global-duration",
            "5",
            "--out",
            "{out}",
            "--quiet",
        ],
        ["summary.json"],
        True,
    ),  # fmt: skip
    "mdgps-train": (
        [
            "mdgps",
            "train",
            "--conditions",
            "2",
            "--steps",
            "5",
            "--samples",
            "3",
            "--iterations",
            "1",
            "--epochs",
            "3",
            "--out",
            "{out}",
            "--quiet",
        ],
        ["state.json"],
        True,
    ),  # fmt: skip
}

DROP_KEYS = ("wall", "workers", "ray", "path", "log", "out", "elapsed", "per_message_ms", "real_time_factor",
             "seconds", "time_per", "git", "date", "version", "phase_s", "per_s")  # fmt: skip


def _dropped(key: str) -> bool:
    k = key.lower()
    return any(d in k for d in DROP_KEYS)


def reduce(obj, tmp: str = "\0"):
    """The numbers of a result: dict keys naming wall times, paths or workers dropped, the run's temporary
    folder written as ``{tmp}``; floats kept exact."""
    if isinstance(obj, dict):
        return {k: reduce(v, tmp) for k, v in obj.items() if not _dropped(k)}
    if isinstance(obj, list):
        return [reduce(v, tmp) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    if isinstance(obj, str):
        return obj.replace(tmp, "{tmp}")
    return obj


def result(out: Path, name: str, tmp: Path) -> object:
    """One result file of a run folder reduced to what must not change."""
    if name.endswith(".sha"):
        return hashlib.sha256((out / name[:-4]).read_bytes()).hexdigest()
    path = out / name
    if path.suffix == ".json":
        return reduce(json.loads(path.read_text()), str(tmp))
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_case(name: str, tmp: Path) -> dict:
    """Run case ``name`` into ``tmp``; return {result file: reduced content}."""
    from superball.cli import main

    argv, files, _ = CASES[name]
    out = tmp / name
    out.mkdir(parents=True, exist_ok=True)
    code = main([a.replace("{out}", str(out)) for a in argv])
    assert code == 0, f"{name}: exit {code}"
    return {f: result(out, f, tmp) for f in files}


if __name__ == "__main__":
    import tempfile
    import time

    names = [a for a in sys.argv[1:] if not a.startswith("--")] or list(CASES)
    GOLDEN.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as d:
        for n in names:
            t0 = time.perf_counter()
            got = run_case(n, Path(d))
            if "--record" in sys.argv:
                (GOLDEN / f"{n}.json").write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
            print(n, "recorded" if "--record" in sys.argv else "ran", f"{time.perf_counter() - t0:.1f} s", flush=True)
