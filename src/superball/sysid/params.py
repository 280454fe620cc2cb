"""The named, bounded parameters a system identification fits, and how a vector of their values becomes a robot
and a world (new objects, the nominal ones untouched).

A parameter spec is a comma-separated list of ``NAME[:TARGET][=LOW:HIGH]``:

==========================  =====================================================  ==========  ===============
name                        what it changes                                        unit        default bounds
==========================  =====================================================  ==========  ===============
``stiffness``               every cable's stiffness, as a multiple (rest lengths     1           0.3 : 3
                            kept); ``:passive``, ``:actuated``, ``:CABLE``, ``:*``
                            (one per cable)
``damping``                 every cable's damping, as a multiple; targets as above   1           0.1 : 10
``rest_offset``             a cable's rest length, added [m]; ``:CABLE`` or ``:*``   m           -0.05 : 0.05
``routing_friction``        dry friction of a cable's routing through the end caps   N           0 : 50
                            (the robot file's ``routing_friction``); targets as
                            for stiffness
``motor_speed``             every motor's cable speed limit, as a multiple           1           0.2 : 2
``motor_lag``               every motor's first-order response time (``motor.lag``)  s           0 : 0.3
``mass``                    every rod's mass, as a multiple                          1           0.5 : 2
``end_mass_fraction``       share of each rod's mass in its two end caps             1           0.2 : 0.95
``friction``                sliding friction, end caps on the ground                 1           0.1 : 2
``rolling_friction``        rolling friction of the end caps                         m           0 : 0.2
``contact_timeconst``       ground contact time constant                             s           0.02 : 0.1
==========================  =====================================================  ==========  ===============

Robot parameters (stiffness, damping, rest offsets, motor speed, masses) are written into the identified robot
file; the ground parameters (friction, rolling friction, contact time constant) are :class:`World` settings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from superball.errors import UserError
from superball.model.structure import Tensegrity
from superball.physics.mjcf import World
from superball.physics.terrain import Terrain


@dataclass(frozen=True)
class Kind:
    """One kind of parameter: its unit, whether it scales the model's value (a multiple, nominal 1) or is an
    absolute value, its default bounds, what it needs as target, and where it lives (robot or world)."""

    unit: str
    low: float
    high: float
    targets: str  # "none", "group" (passive/actuated/cable/*) or "cable" (cable/*)
    scale: bool = False
    world: bool = False
    #: the finite-difference step of its Jacobian column, as a share of its span: larger where the effect is
    #: smooth only at larger scales (dry friction) or flat near the model's value (a lag below one physics step)
    fd_step: float = 2e-3
    #: the excitation a log needs for this parameter to show (said when it cannot be determined)
    excitation: str = ""


KINDS: dict[str, Kind] = {
    "stiffness": Kind("1", 0.3, 3.0, "group", scale=True,
                      excitation="motions that stretch the cables: fast retractions, drops, flops onto a new face"),
    "damping": Kind("1", 0.1, 10.0, "group", scale=True,
                    excitation="fast cable motions: quick retract-and-release steps, impacts after a flop"),
    "rest_offset": Kind("m", -0.05, 0.05, "cable",
                        excitation="poses in which that cable carries load (it is taut)"),
    "routing_friction": Kind("N", 0.0, 50.0, "group", fd_step=2e-2,
                             excitation="cables that lengthen and shorten under load: motors reeling in and out"),
    "motor_lag": Kind("s", 0.0, 0.3, "none", fd_step=0.1,
                      excitation="commands that start and stop the motors often (steps of the rest-length targets), "
                                 "in a run log that records the commands"),
    "motor_speed": Kind("1", 0.2, 2.0, "none", scale=True,
                        excitation="commands that move the motors at full speed (steps larger than speed x 0.1 s)"),
    "mass": Kind("1", 0.5, 2.0, "none", scale=True,
                 excitation="a force scale: weigh the robot, or hold every stiffness or damping at a measured value "
                            "(masses, stiffnesses and dampings scaled alike move the robot alike)"),
    "end_mass_fraction": Kind("1", 0.2, 0.95, "none",
                              excitation="rotations of the rods: flops and rolls onto new faces"),
    "friction": Kind("1", 0.1, 2.0, "none", world=True, fd_step=2e-2,
                     excitation="motions in which end caps slide on the ground (a gait whose contact caps stick "
                                "shows nothing of it): fast flops that drag the caps, or a slope"),
    "rolling_friction": Kind("m", 0.0, 0.2, "none", world=True, fd_step=2e-2,
                             excitation="motions in which end caps roll on the ground while loaded: rolling gaits"),
    "contact_timeconst": Kind("s", 0.02, 0.1, "none", world=True,
                              excitation="impacts: flops onto a new face, drops"),
}  # fmt: skip


@dataclass(frozen=True)
class Parameter:
    """One fitted parameter.

    Attributes:
        name: as written in reports, e.g. ``stiffness:actuated``, ``rest_offset:c3``, ``friction``.
        kind: the key of :data:`KINDS`.
        target: ``""``, ``passive``, ``actuated`` or a cable name.
        nominal: the model's value (1 for a multiple) in the parameter's unit.
        low, high: the bounds of the fit.
    """

    name: str
    kind: str
    target: str
    nominal: float
    low: float
    high: float

    @property
    def unit(self) -> str:
        return KINDS[self.kind].unit

    @property
    def span(self) -> float:
        return self.high - self.low

    @property
    def excitation(self) -> str:
        return KINDS[self.kind].excitation

    @property
    def fd_step(self) -> float:
        """The finite-difference step of its Jacobian column [its unit]."""
        return KINDS[self.kind].fd_step * self.span


def _bounds(item: str, kind: Kind, text: str) -> tuple[float, float]:
    if not text:
        return kind.low, kind.high
    lo, colon, hi = text.partition(":")
    try:
        low, high = float(lo), float(hi)
    except ValueError:
        low = high = math.nan
    if not colon or not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise UserError(f"--params {item!r}: bounds must be LOW:HIGH with finite LOW < HIGH, e.g. "
                        f"{item.partition('=')[0]}={kind.low:g}:{kind.high:g}")  # fmt: skip
    if kind.scale and low <= 0:
        raise UserError(f"--params {item!r}: a multiple's bounds must be > 0")
    return low, high


def _nominal(kind: str, target: str, robot: Tensegrity, world: World) -> float:
    if kind == "routing_friction":
        probe = Parameter("", kind, target, 0.0, 0.0, 1.0)
        return float(np.mean([c.routing_friction for c in robot.cables if applies_to(probe, c)]))
    if kind == "end_mass_fraction":
        return float(np.mean([r.end_mass_fraction for r in robot.rods]))
    if kind == "motor_lag":
        return float(np.mean([c.drive.lag for c in robot.motors])) if robot.motors else 0.0
    if kind == "friction":
        return world.cap_friction
    if kind == "rolling_friction":
        return world.rolling_friction
    if kind == "contact_timeconst":
        return world.contact_timeconst
    return 1.0 if KINDS[kind].scale else 0.0


def parse_params(spec: str, robot: Tensegrity, world: World) -> tuple[Parameter, ...]:
    """The parameters of a ``--params`` spec (see the module docstring) for ``robot`` in ``world``.

    Raises:
        UserError: an unknown name or target, bad bounds, a parameter given twice, or a nominal value outside
            its bounds.
    """
    cables = {c.name: c for c in robot.cables}
    out: list[Parameter] = []
    for item in filter(None, (s.strip() for s in str(spec).split(","))):
        head, _, bounds = item.partition("=")
        name, colon, target = head.partition(":")
        kind = KINDS.get(name.strip())
        if kind is None:
            raise UserError(f"--params {item!r}: unknown parameter {name!r}; allowed {', '.join(KINDS)}")
        target = target.strip()
        low, high = _bounds(item, kind, bounds.strip())
        if kind.targets == "none" and colon:
            raise UserError(f"--params {item!r}: {name} takes no target (it is one value for the whole robot)")
        if kind.targets == "cable" and not target:
            raise UserError(f"--params {item!r}: {name} needs a cable, e.g. {name}:{robot.cables[0].name} or {name}:*")
        groups = ("passive", "actuated") if kind.targets == "group" else ()
        if target == "*":
            names = [c.name for c in robot.cables]
        elif target and target not in groups and target not in cables:
            allowed = ", ".join([*groups, "*", *list(cables)[:6], "..."])
            raise UserError(f"--params {item!r}: {target!r} is not a cable of {robot.name}; allowed {allowed}")
        else:
            names = [target]
        for t in names:
            nominal = _nominal(name, t, robot, world)
            if not low <= nominal <= high:
                raise UserError(f"--params {item!r}: the model's value {nominal:g} lies outside the bounds "
                                f"{low:g}:{high:g}; the bounds must contain it")  # fmt: skip
            out.append(Parameter(f"{name}:{t}" if t else name, name, t, nominal, low, high))
    if not out:
        raise UserError(f"--params {spec!r}: name at least one parameter; allowed {', '.join(KINDS)}")
    seen: set[str] = set()
    for p in out:
        if p.name in seen:
            raise UserError(f"--params {spec!r}: {p.name} is given twice")
        seen.add(p.name)
    _check_overlap(spec, out)
    return tuple(out)


def _check_overlap(spec: str, params: list[Parameter]) -> None:
    """A cable's stiffness or damping may be fitted once: by the shared multiple, its group's or its own."""
    for kind in ("stiffness", "damping", "routing_friction"):
        targets = [p.target for p in params if p.kind == kind]
        if "" in targets and len(targets) > 1:
            raise UserError(f"--params {spec!r}: {kind} (every cable) overlaps {kind}:{targets[-1]}; give one or "
                            "the other")  # fmt: skip


def applies_to(p: Parameter, cable) -> bool:
    """Whether the per-cable parameter ``p`` (stiffness, damping, routing friction: every cable, a group or one)
    acts on ``cable``."""
    if p.target == "":
        return True
    if p.target == "passive":
        return not cable.actuated
    if p.target == "actuated":
        return cable.actuated
    return p.target == cable.name


def apply(params: tuple[Parameter, ...], values: np.ndarray, robot: Tensegrity, world: World,
          terrain: Terrain) -> tuple[Tensegrity, World, Terrain]:  # fmt: skip
    """The robot, world and terrain with the parameters set to ``values`` (one per parameter, in their units).

    Stiffness multiples keep each cable's rest length (the pretension scales with them); a rest offset adds to
    the cable's nominal rest length; friction sets both the end caps' and the terrain's coefficient (MuJoCo uses
    the larger of the two).
    """
    v = np.asarray(values, float)
    if v.shape != (len(params),):
        raise ValueError(f"{len(params)} parameter values needed, got shape {v.shape}")
    cables = []
    for c in robot.cables:
        k, damp, rest = c.stiffness, c.damping, robot.cable_rest_length(c)
        motor, routing = c.motor, c.routing_friction
        for p, x in zip(params, v):
            if p.kind == "routing_friction" and applies_to(p, c):
                routing = float(x)
            elif p.kind == "stiffness" and applies_to(p, c):
                k *= x
            elif p.kind == "damping" and applies_to(p, c):
                damp *= x
            elif p.kind == "rest_offset" and p.target == c.name:
                rest += x
            elif p.kind == "motor_speed" and motor is not None:
                motor = replace(motor, max_speed=motor.max_speed * x)
            elif p.kind == "motor_lag" and motor is not None:
                motor = replace(motor, lag=float(x))
        cables.append(
            replace(
                c, stiffness=k, damping=damp, rest_length=rest, pretension=None, motor=motor, routing_friction=routing
            )
        )
    rods = list(robot.rods)
    w, terr = world, terrain
    for p, x in zip(params, v):
        if p.kind == "mass":
            rods = [replace(r, mass=r.mass * x) for r in rods]
        elif p.kind == "end_mass_fraction":
            rods = [replace(r, end_mass_fraction=float(x)) for r in rods]
        elif p.kind == "friction":
            w, terr = replace(w, cap_friction=float(x)), replace(terr, friction=float(x))
        elif p.kind == "rolling_friction":
            w = replace(w, rolling_friction=float(x))
        elif p.kind == "contact_timeconst":
            w = replace(w, contact_timeconst=float(x))
    return replace(robot, cables=tuple(cables), rods=tuple(rods), form=None), w, terr
