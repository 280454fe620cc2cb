"""Smoke-size runs of every registered experiment, and their recorded ("golden") summaries.

Each case is a study of the registry (:data:`superball.experiments.registry.STUDIES`) at its smoke size; its result files are reduced to their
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

from superball.experiments.registry import STUDIES

GOLDEN = Path(__file__).parent / "golden"

#: name -> (command and options without --out, result files, slow) of every study with a smoke run ...
CASES = {e.name: ((*e.command, *e.smoke), e.results, e.slow) for e in STUDIES}
#: ... and of the closed-loop controllers through ``superball sim``
CASES["sim-stepwise"] = (("sim", "--controller", "stepwise", "--duration", "6", "--quiet"), ("summary.json",), False)
CASES["sim-rolling"] = (("sim", "--controller", "rolling:detect=state", "--duration", "6", "--quiet"),
                        ("summary.json",), False)  # fmt: skip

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
    """One result file of a run folder reduced to what must not change (other than JSON: its SHA-256)."""
    path = out / name
    if path.suffix == ".json":
        return reduce(json.loads(path.read_text()), str(tmp))
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_case(name: str, tmp: Path) -> dict:
    """Run case ``name`` into ``tmp``; return {result file: reduced content}."""
    from superball.cli import main

    argv, files, _ = CASES[name]
    out = tmp / name
    code = main([*argv, "--out", str(out)])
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
