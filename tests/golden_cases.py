"""Smoke-size runs of every registered experiment, and their recorded ("golden") results.

Each case is a study of the registry (:data:`superball.experiments.registry.STUDIES`) at its smoke size (plus
two closed-loop controllers through ``superball sim``). Its result files are reduced to what they say:

- a JSON file to all its values, every key kept except the exact names in :data:`VOLATILE` (wall times, paths,
  worker counts: what differs between two runs of the same command);
- ``model.xml`` to its elements, attributes and numbers; an MCAP sensor log to its setup, truth and, per
  channel, the message count and each numeric field's count, mean, min and max; both also to their SHA-256.

Two checks per case (``tests/test_golden.py``): every number within the case's stated tolerance
(:data:`TOLERANCE`, relative and absolute, chosen for how far a dependency bump may move that kind of result),
strings, booleans and the key set exactly; then bit-exactness against the recording, since every path here is
meant to be deterministic on one machine. A failure names each key that moved and by how much.
``python tests/golden_cases.py --record NAME...`` records cases anew (only when a result is meant to change, and
say why in the commit); ``python tests/golden_cases.py NAME...`` runs them and prints what moved.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from superball.experiments.registry import STUDIES

GOLDEN = Path(__file__).parent / "golden"

#: name -> (command and options without --out, result files, slow) of every study with a smoke run ...
CASES = {e.name: ((*e.command, *e.smoke), e.results, e.slow) for e in STUDIES}
#: ... and of the closed-loop controllers through ``superball sim``
CASES["sim-stepwise"] = (("sim", "--controller", "stepwise", "--duration", "6", "--quiet"), ("summary.json",), False)
CASES["sim-rolling"] = (("sim", "--controller", "rolling:detect=state", "--duration", "6", "--quiet"),
                        ("summary.json",), False)  # fmt: skip

#: the keys (exact names, at any depth) that are not results: they differ between two runs of one command
VOLATILE = frozenset({
    "wall_s", "wall_time_s", "build_wall_s", "phase_s", "wall_per_message_ms", "configurations_per_s",
    "real_time_factor", "workers", "ray", "log", "path", "out", "git", "date", "version",
})  # fmt: skip

#: (relative, absolute) tolerance of every number of a case, by the kind of result
_IMPACT = (1e-3, 1e-6)  # short impacts and drops: smooth in the parameters, well conditioned
_ROLLING = (0.05, 1e-3)  # seconds of contact-rich rolling: chaotic, a solver change moves trajectories
_STATICS = (1e-6, 1e-9)  # spring-net statics and generated text: linear algebra to round-off
_SENSING = (0.02, 1e-6)  # sensor models and estimators over a few seconds of rolling
TOLERANCE = {
    "export-mjcf": _STATICS, "safety-build": _STATICS,
    "landing-xval": _IMPACT, "landing-drop": _IMPACT, "landing-rods": _IMPACT, "landing-orientations": _IMPACT,
    "sim": _ROLLING, "sim-stepwise": _ROLLING, "sim-rolling": _ROLLING, "stepwise": _ROLLING, "rolling": _ROLLING,
    "steer": _ROLLING, "crater": _ROLLING, "coevolve": _ROLLING, "table61": _ROLLING, "mdgps-train": _ROLLING,
    "faces-train": _SENSING, "record": _SENSING, "estimation-study": _SENSING,
}  # fmt: skip


def reduce(obj, tmp: str = "\0"):
    """The values of a result: the :data:`VOLATILE` keys dropped, the run's temporary folder written as
    ``{tmp}``, non-finite floats as their repr; floats kept exact."""
    if isinstance(obj, dict):
        return {k: reduce(v, tmp) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [reduce(v, tmp) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return repr(obj)
    if isinstance(obj, str):
        return obj.replace(tmp, "{tmp}")
    return obj


def _number(text: str):
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def reduce_xml(text: str) -> list:
    """An XML document as nested ``[tag, {attribute: value or [numbers]}, children]``."""

    def node(e):
        attrs = {}
        for k, v in sorted(e.attrib.items()):
            nums = [_number(t) for t in v.split()]
            attrs[k] = nums if nums and all(n is not None for n in nums) else v
        return [e.tag, attrs, [node(c) for c in e]]

    return node(ET.fromstring(text))


def reduce_sensor_log(path: Path, tmp: str) -> dict:
    """A sensor log's setup and truth, and per channel its message count and each numeric field's statistics."""
    import numpy as np

    from superball.io.sensor_log import read_sensor_log

    log = read_sensor_log(path)
    channels = {}
    for topic, msgs in sorted(log.messages.items()):
        stats = {"messages": len(msgs)}
        for name in sorted({k for m in msgs for k in m}):
            try:
                a = np.concatenate([np.ravel(np.asarray(m[name], dtype=float)) for m in msgs if name in m])
            except (TypeError, ValueError):
                continue
            a = a[np.isfinite(a)]
            if a.size:
                stats[name] = {"count": int(a.size), "mean": float(a.mean()), "min": float(a.min()),
                               "max": float(a.max())}  # fmt: skip
        channels[topic] = stats
    return {"setup": reduce(log.setup, tmp), "truth": reduce(log.truth, tmp), "channels": channels}


def result(out: Path, name: str, tmp: Path) -> object:
    """One result file of a run folder reduced to what must not change (see the module's docstring)."""
    path = out / name
    if path.suffix == ".json":
        return reduce(json.loads(path.read_text()), str(tmp))
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    if path.suffix == ".xml":
        return {"sha256": digest, "content": reduce_xml(path.read_text().replace(str(tmp), "{tmp}"))}
    if path.suffix == ".mcap":
        return {"sha256": digest, "content": reduce_sensor_log(path, str(tmp))}
    return {"sha256": digest}


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def differences(expected, got, rtol: float = 0.0, atol: float = 0.0, where: str = "") -> list[str]:
    """Every place where ``got`` differs from ``expected`` by more than ``atol + rtol * |expected|`` (numbers) or
    at all (keys, strings, booleans, lengths, digests (keys ending in ``sha256``) with tolerance 0), as
    ``key: expected -> got (by how much)``."""
    if isinstance(expected, dict) and isinstance(got, dict):
        out = [f"{where}.{k}: missing" for k in expected if k not in got]
        out += [f"{where}.{k}: new key = {short(got[k])}" for k in got if k not in expected]
        for k in expected:
            if k in got and not (k.endswith("sha256") and rtol + atol > 0):  # digests: bit-exactness only
                out += differences(expected[k], got[k], rtol, atol, f"{where}.{k}")
        return out
    if isinstance(expected, list) and isinstance(got, list):
        if len(expected) != len(got):
            return [f"{where}: {len(expected)} items -> {len(got)}"]
        return [
            d for k, (e, g) in enumerate(zip(expected, got)) for d in differences(e, g, rtol, atol, f"{where}[{k}]")
        ]
    if _is_number(expected) and _is_number(got):
        delta = abs(got - expected)
        if delta > atol + rtol * abs(expected):
            rel = f", {delta / abs(expected):.3g} relative" if expected else ""
            return [f"{where}: {expected!r} -> {got!r} (by {delta:.3g}{rel})"]
        return []
    return [] if expected == got and type(expected) is type(got) else [f"{where}: {short(expected)} -> {short(got)}"]


def short(v) -> str:
    text = json.dumps(v)
    return text if len(text) <= 80 else text[:77] + "..."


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
            path = GOLDEN / f"{n}.json"
            moved = differences(json.loads(path.read_text()), got) if path.exists() else ["(no recording)"]
            if "--record" in sys.argv:
                path.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
            print(n, "recorded" if "--record" in sys.argv else "ran", f"{time.perf_counter() - t0:.1f} s;",
                  f"{len(moved)} values differ from the recording" if moved else "as recorded", flush=True)  # fmt: skip
            for line in moved[:40]:
                print("  ", line)
