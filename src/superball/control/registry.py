"""One registry of controller specs ``NAME[:key=value,...]`` and the one place they are parsed.

=============  =====================================================================================
``hold``       every motor at its nominal rest length
``flop``       one flop: ``cable=NAME`` (default the first ring cable), ``amount`` [m], ``start`` [s]
``roll``       open-loop flops along the v1 ring: ``amount`` [m], ``move_time`` [s], ``relax_time`` [s],
               ``start`` (ring index)
``sines``      sine waves on every motor: ``amplitude`` [m], ``frequency`` [Hz]
``stepwise``   the stepwise controller of §6.2: ``move_time``, ``relax_time``, ``wait_time`` [s],
               ``steer`` [m], ``steer_face``, ``seed``
``rolling``    the face-triggered rolling gait: ``seed``, ``configs=FILE``, ``detect=classifier|state``
``gait:FILE``  a saved open-loop gait (``best_gait.json`` of coevolve, ``best_policy.json`` of crater)
``policy:FILE`` a learned MDGPS policy (``policy.npz`` of ``superball mdgps train``, or ``packaged:NAME``)
``rl:FILE``     a Stable-Baselines3 policy (``policy.zip`` of ``superball rl train``, or ``packaged:NAME``)
=============  =====================================================================================
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from superball.control.base import Controller
from superball.control.flop import FlopSequence, Hold, SineWaves, SingleFlop
from superball.control.gaits import load_policy
from superball.control.policies import load_policy_controller, load_rl_controller
from superball.control.rolling import RollingController, load_rolling
from superball.control.stepwise import StepwiseController, load_configs, load_timing
from superball.errors import UnknownName, UserError
from superball.estimation.faces import default_classifier
from superball.model.structure import Tensegrity
from superball.model.topology import require_ring
from superball.specs import number, one_of, parse_options, split_spec

#: Typed, bounded spec fields: a retraction or amplitude [m], a time [s], a period [s] (> 0), an index or seed.
_LENGTH = number(minimum=0, maximum=10)
_TIME = number(minimum=0, maximum=1e6)
_PERIOD = number(above=0, maximum=1e6)
_INDEX = number(int, minimum=0)


@dataclass(frozen=True)
class Entry:
    """A registered controller: its typed options (None: the spec is ``NAME:FILE``) and its builder."""

    options: dict[str, Callable[[str], object]] | None
    build: Callable[..., Controller]
    summary: str
    ring: bool = False  #: needs the robot's ring actuation pattern (roll, stepwise, rolling)


def _flop(robot: Tensegrity, **kw) -> Controller:
    if "cable" not in kw:
        if robot.ring is None:
            raise UserError(f"controller flop on {robot.name}: give cable=NAME (the robot has no ring pattern)")
        kw["cable"] = robot.ring.cables[0]
    return SingleFlop(robot, **kw)


def _stepwise(robot: Tensegrity, **kw) -> Controller:
    """The closed-loop stepwise controller with the packaged configurations and a freshly trained classifier."""

    return StepwiseController(robot, load_configs(None, robot), default_classifier(robot), **{**load_timing(), **kw})


def _rolling(robot: Tensegrity, configs: str | None = None, detect: str = "classifier", **kw) -> Controller:
    """The face-triggered rolling controller (packaged or given configurations, a freshly trained classifier)."""

    table = load_rolling(configs, robot, detect)
    return RollingController(robot, table, default_classifier(robot) if detect == "classifier" else None, **kw)


def _gait(robot: Tensegrity, path: str) -> Controller:
    return load_policy(path, robot)


def _policy(robot: Tensegrity, path: str) -> Controller:
    return load_policy_controller(path, robot)


def _rl(robot: Tensegrity, path: str) -> Controller:
    return load_rl_controller(path, robot)


REGISTRY: dict[str, Entry] = {
    "hold": Entry({}, lambda robot: Hold(robot), "every motor at its nominal rest length"),
    "flop": Entry({"cable": str, "amount": _LENGTH, "start": _TIME, "duration": _PERIOD}, _flop, "one flop"),
    "roll": Entry({"amount": _LENGTH, "move_time": _PERIOD, "relax_time": _TIME, "start": _INDEX},
                  lambda robot, **kw: FlopSequence(robot, **kw), "open-loop flops along the v1 ring", ring=True),
    "sines": Entry({"amplitude": _LENGTH, "frequency": number(above=0, maximum=100)},
                   lambda robot, **kw: SineWaves(robot, **kw), "sine waves on every motor"),
    "stepwise": Entry({"move_time": _PERIOD, "relax_time": _TIME, "wait_time": _PERIOD, "steer": number(),
                       "steer_face": _INDEX, "seed": _INDEX}, _stepwise, "the stepwise controller of §6.2", ring=True),
    "rolling": Entry({"seed": _INDEX, "configs": str, "detect": one_of("classifier", "state")}, _rolling,
                     "the face-triggered rolling gait", ring=True),
    "gait": Entry(None, _gait, "a saved open-loop gait file (coevolve, crater)"),
    "policy": Entry(None, _policy, "a learned MDGPS policy file"),
    "rl": Entry(None, _rl, "a Stable-Baselines3 policy of superball rl train (policy.zip)"),
}  # fmt: skip


def make_controller(spec: str, robot: Tensegrity) -> Controller:
    """Build the controller of ``spec`` (see the module docstring) for ``robot``.

    Raises:
        UserError: an unknown name, option or value, or a file spec without its file.
    """
    name, args = split_spec(spec)
    if name not in REGISTRY:
        raise UnknownName(f"unknown controller {name!r} in {spec!r}; choose one of {', '.join(REGISTRY)}")
    entry = REGISTRY[name]
    if entry.ring:
        require_ring(robot, f"controller {name}")
    if entry.options is None:
        if not args:
            raise UserError(f"controller {name} needs a file: {name}:PATH ({entry.summary})")
        return entry.build(robot, args)
    kwargs = parse_options("controller", spec, args, entry.options)
    strokes = [c.drive.stroke + c.drive.extension for c in robot.motors]
    for key in ("amount", "amplitude"):
        if key in kwargs and strokes and kwargs[key] > max(strokes):
            raise UserError(f"controller {spec!r}: {key} = {kwargs[key]:g} m is more than the motors' stroke "
                            f"({max(strokes):g} m) on {robot.name}")  # fmt: skip
    try:
        return entry.build(robot, **kwargs)
    except TypeError as e:  # a builder that refuses a combination of options
        raise UserError(f"controller {spec!r}: {e}") from None
