"""Artefacts shipped with the package, loaded by name: ``packaged:NAME`` wherever a policy file or a safety database
is asked for.

Each :class:`Artefact` is versioned with the robot model it was trained on (``-v1``: ``superball-v1``; a new
robot version gets new artefacts, old ones stay) and records the result it reached, with the command that
measures it and the tolerance within which ``tests/test_reproduce.py`` holds it.

=========================  ===========================================================================
``ppo-full-v1``            PPO (Stable-Baselines3), full observation (motor positions + bar angles from the
                           accelerometers), trained behind the ``reach`` safety layer with 10 % input noise
``mdgps-full-v1``          MDGPS global policy, full observation, six chained ring faces, trained behind the
                           ``ray`` layer of ``safety-free-v1``'s check with 10 % input noise and drop-out
``mdgps-limited-v1``       the same with the limited observation (the 12 bar-axis accelerations)
``mdgps-limited-1-v1``     limited observation, one initial state (Table 6.1's "limited 1" column)
``gait-coevolved-v2``      the best open-loop step gait of ``superball coevolve`` (100 generations, seed 0) for
                           superball-v2, replayed from its start
``safety-free-v1``         a safe-action database of the thesis's check: free-floating static tensions below
                           250 N (``superball safety build --statics free --rays 5000``)
=========================  ===========================================================================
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
        command: the command (``{path}`` = this artefact's spec) whose result is recorded; it writes ``output``
            into its ``--out``. None for a safety database, whose test checks its entries instead.
        recorded: that result's key in ``output`` and its value [m per trial].
        tolerance: the relative tolerance the test holds it to (the trial-to-trial spread over few trials).
        needs: the modules the command imports beyond the core (the extra they come with).
        output: the JSON file of the command's ``--out`` that holds the result.
    """

    name: str
    file: str
    robot: str
    what: str
    command: str | None
    recorded: tuple[str, float] | None
    tolerance: float
    needs: tuple[str, ...] = ()
    output: str = "eval.json"


#: the recorded check of a shipped MDGPS policy: Table 6.1's protocol behind the shipped database's ray layer
MDGPS_EVAL = "mdgps eval {path} --trials 2 --duration 20 --seed 0 --safety ray:packaged:safety-free-v1"


def _mdgps(name: str, what: str, mean_m: float) -> Artefact:
    return Artefact(name, f"policies/{name}/policy.npz", "superball-v1", what, MDGPS_EVAL, ("mean_m", mean_m), 0.1)


ARTEFACTS: dict[str, Artefact] = {
    a.name: a
    for a in (
        Artefact("ppo-full-v1", "policies/ppo-full-v1/policy.zip", "superball-v1",
                 "PPO, full observation, trained behind the reach safety layer, 10 % input noise",
                 "rl eval {path} --trials 2 --duration 20 --seed 0", ("mean_m", 9.69), 0.1,
                 ("torch", "stable_baselines3")),
        _mdgps("mdgps-full-v1", "MDGPS, full observation, 6 ring-face starts, trained behind the ray layer of the "
               "thesis's check", 8.78),
        _mdgps("mdgps-limited-v1", "MDGPS, limited observation (12 bar-axis accelerations), 6 ring-face starts, "
               "behind the ray layer", 8.11),
        _mdgps("mdgps-limited-1-v1", "MDGPS, limited observation, one initial state (Table 6.1's limited 1), "
               "behind the ray layer", 8.68),
        Artefact("gait-coevolved-v2", "policies/gait-coevolved-v2/best_gait.json", "superball-v2",
                 "the best open-loop step gait of a 100-generation co-evolution (superball coevolve, seed 0)",
                 "sim --robot superball-v2 --controller gait:{path} --duration 60", ("distance_m", 47.57), 0.1,
                 output="summary.json"),
        Artefact("safety-free-v1", "safety/free-v1", "superball-v1",
                 "safe-action database, the thesis's free-floating check, static tensions < 250 N", None, None, 0.0),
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
