"""Artefacts shipped with the package, loaded by name: ``packaged:NAME`` wherever a policy file is asked for.

Each :class:`Artefact` is versioned with the robot model it was trained on (``-v1``: ``superball-v1``; a new
robot version gets new artefacts, old ones stay) and records the result it reached, with the command that
measures it and the tolerance within which ``tests/test_reproduce.py`` holds it.

=====================  ===============================================================================
``ppo-full-v1``        PPO (Stable-Baselines3), full observation (motor positions + bar angles from the
                       accelerometers), trained behind the ``reach`` safety layer with 10 % input noise
=====================  ===============================================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from superball.errors import UnknownName

PREFIX = "packaged:"


@dataclass(frozen=True)
class Artefact:
    """One shipped file.

    Attributes:
        name: its name after ``packaged:``.
        file: its path inside ``superball/control/data``.
        robot: the robot model it belongs to.
        what: one line for the docs.
        command: the command (``{path}`` = this artefact's spec) whose result is recorded.
        recorded: that result's key in the command's JSON output and its value [m per trial].
        tolerance: the relative tolerance the test holds it to (the trial-to-trial spread over few trials).
    """

    name: str
    file: str
    robot: str
    what: str
    command: str
    recorded: tuple[str, float]
    tolerance: float


ARTEFACTS: dict[str, Artefact] = {
    a.name: a
    for a in (
        Artefact("ppo-full-v1", "policies/ppo-full-v1/policy.zip", "superball-v1",
                 "PPO, full observation, trained behind the reach safety layer, 10 % input noise",
                 "rl eval {path} --trials 2 --duration 20 --seed 0", ("mean_m", 9.69), 0.1),
    )
}  # fmt: skip


def is_packaged(spec: str | Path) -> bool:
    return str(spec).startswith(PREFIX)


def resolve(spec: str | Path) -> Path:
    """The file of ``spec``: ``packaged:NAME`` -> the shipped file; anything else is a path, returned as one.

    Raises:
        UnknownName: for a ``packaged:`` name that is not shipped, naming those that are.
    """
    if not is_packaged(spec):
        return Path(spec)
    name = str(spec)[len(PREFIX) :]
    if name not in ARTEFACTS:
        raise UnknownName(f"{spec}: no such packaged artefact; allowed: "
                          + ", ".join(PREFIX + n for n in ARTEFACTS))  # fmt: skip
    return Path(str(resources.files("superball.control") / "data" / ARTEFACTS[name].file))


def default_folder(spec: str | Path) -> Path:
    """Where a command writes next to a policy by default: the policy's folder, or for a packaged one (which lives
    inside the installed package) ``runs/NAME``."""
    return Path("runs") / str(spec)[len(PREFIX) :] if is_packaged(spec) else Path(spec).parent
