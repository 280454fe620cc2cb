"""Built-in robots with versioned names (REFERENCE §1; thesis Tables 3.1, 4.1, 7.2, A.1.2).

Names are ``<robot>-r<revision>``; the bare robot name (``superball-v1``) resolves to the newest
revision. Old revisions stay registered so that results made with them keep reproducing.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from superball.errors import UnknownName, UserError
from superball.model.structure import (
    Cable,
    Motor,
    ParametricForm,
    Payload,
    RingPattern,
    Rod,
    Tensegrity,
    TensegrityError,
)
from superball.model.topology import icosahedron_geometry, v1_actuation_pattern
from superball.model.validate import rod_forces, validate

NODE_NAMES = tuple(f"n{i}" for i in range(12))


@dataclass(frozen=True)
class IcosahedronParams:
    """Parameters of a 6-strut icosahedron robot (SI units).

    Attributes:
        rod_length: strut length [m].
        rod_mass: mass of one strut including its two end caps [kg].
        end_mass_fraction: share of the strut mass in the two end caps.
        passive_stiffness / actuated_stiffness: spring constants [N/m].
        damping: cable damping [N s/m] (not given in the thesis; ~15 % of critical for one cap).
        pretension: tension of every outer cable in the design geometry [N].
        motor_speed: max cable speed [m/s]; stroke / extension: retraction / pay-out limits [m].
        max_tension: motor stall tension, force clamp [N]; safe_tension: controller limit [N].
    """

    rod_length: float = 1.7
    rod_mass: float = 3.5
    end_mass_fraction: float = 0.8
    passive_stiffness: float = 998.0
    actuated_stiffness: float = 2850.0
    damping: float = 10.0
    pretension: float = 100.0
    motor_speed: float = 0.2
    stroke: float = 0.4
    extension: float = 0.0
    max_tension: float = 3.5 / 0.009
    safe_tension: float = 250.0
    rod_radius: float = 0.0175
    cap_radius: float = 0.04

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            zero_ok = f.name in ("extension", "damping", "end_mass_fraction", "stroke")
            if not (math.isfinite(v) and (v >= 0 if zero_ok else v > 0)):
                need = ">= 0" if zero_ok else "> 0"
                raise TensegrityError("icosahedron", f.name, v, f"must be a finite number {need}")
        if self.end_mass_fraction > 1:
            raise TensegrityError("icosahedron", "end_mass_fraction", self.end_mass_fraction, "must be in [0, 1]")


def icosahedron(name: str, p: IcosahedronParams, actuated: str, description: str) -> Tensegrity:
    """The 6-strut icosahedron of parameters ``p`` (the built-ins and the parametric YAML form build it);
    ``actuated``: which cables carry a motor."""
    pos, rods, cables = icosahedron_geometry(p.rod_length)
    rod_objs = tuple(
        Rod(f"rod{k}", (NODE_NAMES[i], NODE_NAMES[j]), p.rod_mass, p.end_mass_fraction, p.rod_radius, p.cap_radius)
        for k, (i, j) in enumerate(rods)
    )
    passive = tuple(
        Cable(f"c{k}", (NODE_NAMES[i], NODE_NAMES[j]), p.passive_stiffness, p.damping, pretension=p.pretension)
        for k, (i, j) in enumerate(cables)
    )
    base = Tensegrity(name, NODE_NAMES, pos, rod_objs, passive, description=description)
    pattern = v1_actuation_pattern(base)
    ring = RingPattern(pattern.ring, pattern.flank, tuple(f"c{k}" for k in pattern.ring_cable))
    form = ParametricForm("icosahedron", {**dataclasses.asdict(p), "actuation": actuated})
    if actuated == "v1":
        motor_node = pattern.motor_node
    else:  # every cable actuated, motor at the lower-numbered end
        motor_node = {k: i for k, (i, _) in enumerate(cables)}
    out = []
    for k, c in enumerate(passive):
        if k in motor_node:
            m = Motor(p.motor_speed, p.stroke, p.max_tension, NODE_NAMES[motor_node[k]], p.extension, p.safe_tension)
            c = Cable(c.name, c.ends, p.actuated_stiffness, p.damping, pretension=p.pretension, motor=m)
        out.append(c)
    return validate(
        Tensegrity(name, NODE_NAMES, pos, rod_objs, tuple(out), description=description, ring=ring, form=form)
    )


def superball_v1_r1() -> Tensegrity:
    """SUPERball v1 as built (2015): 1.7 m, 21 kg, 12 motors in the §6.1.1 pattern."""
    return icosahedron("superball-v1-r1", IcosahedronParams(), "v1", "SUPERball v1, 12 actuators (§4, A.1.2)")


def superball_v2_r1() -> Tensegrity:
    """SUPERball v2 (planned, Table 7.2; NTRT v2 model values): 1.8 m, 30 kg, 24 motors."""
    p = IcosahedronParams(
        rod_length=1.8,
        rod_mass=5.0,
        passive_stiffness=4000.0,
        actuated_stiffness=4000.0,
        damping=20.0,
        pretension=380.0,
        motor_speed=1.2,
        stroke=0.6,
        extension=0.9,
        max_tension=1500.0,
        safe_tension=1500.0,
    )
    return icosahedron("superball-v2-r1", p, "all", "SUPERball v2, 24 actuators (Table 7.2)")


def probe_r1(
    rod_length: float = 1.5, outer_pretension: float = 2000.0, payload_pretension: float = 500.0
) -> Tensegrity:
    """Landing probe (§3.3-3.5): 6 x 5 kg uniform rods, 70 kg payload on 12 payload cables.

    Outer cables 44 kN/m, payload cables 10 kN/m (thesis). The pretensions are not in the thesis;
    the parallel-strut separation is solved so that the design geometry is an exact equilibrium
    with the chosen pretensions (without payload cables it is L/2).

    Args:
        rod_length: strut length [m] (study variable; 1.5 m baseline, 4 m for the orientation map).
        outer_pretension: tension of each outer cable [N].
        payload_pretension: tension of each payload cable [N].
    """
    ratio = _probe_separation(rod_length, outer_pretension, payload_pretension)
    pos, rods, cables = icosahedron_geometry(rod_length, ratio)
    rod_objs = tuple(
        Rod(f"rod{k}", (NODE_NAMES[i], NODE_NAMES[j]), 5.0, 0.0, 0.025, 0.05, 0.1) for k, (i, j) in enumerate(rods)
    )
    outer = [
        Cable(f"c{k}", (NODE_NAMES[i], NODE_NAMES[j]), 44e3, 200.0, pretension=outer_pretension)
        for k, (i, j) in enumerate(cables)
    ]
    pay = [Cable(f"p{i}", ("payload", NODE_NAMES[i]), 10e3, 100.0, pretension=payload_pretension) for i in range(12)]
    payload = Payload("payload", 70.0, 0.15)
    name = f"probe-r1(L={rod_length:g})"
    desc = f"landing probe, {rod_length:g} m rods, 70 kg payload (§3.3)"
    form = ParametricForm(
        "probe",
        {"rod_length": rod_length, "outer_pretension": outer_pretension, "payload_pretension": payload_pretension},
    )
    return validate(
        Tensegrity(name, NODE_NAMES, pos, rod_objs, tuple(outer + pay), (payload,), description=desc, form=form)
    )


def _probe_separation(length: float, outer: float, payload: float) -> float:
    """Parallel-strut separation / L at which outer and payload pretensions are in equilibrium."""

    def residual(ratio: float) -> float:
        pos, rods, cables = icosahedron_geometry(length, ratio)
        pos_all = np.vstack([pos, np.zeros((1, 3))])
        members = list(cables) + [(12, i) for i in range(12)]
        forces = np.array([outer] * len(cables) + [payload] * 12)
        f_rod = rod_forces(pos_all, members, forces, rods)
        res = np.zeros((13, 3))
        for (a, b), f in zip(members + list(rods), np.concatenate([forces, f_rod])):
            n = (pos_all[b] - pos_all[a]) / np.linalg.norm(pos_all[b] - pos_all[a])
            res[a] += f * n
            res[b] -= f * n
        return float(np.abs(res[:12]).max())

    return float(minimize_scalar(residual, bounds=(0.2, 0.9), method="bounded", options={"xatol": 1e-10}).x)


@dataclass(frozen=True)
class RobotEntry:
    name: str
    build: Callable[..., Tensegrity]
    summary: str


REGISTRY: dict[str, RobotEntry] = {
    e.name: e
    for e in (
        RobotEntry("superball-v1-r1", superball_v1_r1, "SUPERball v1 as built: 1.7 m, 21 kg, 12 motors"),
        RobotEntry("superball-v2-r1", superball_v2_r1, "SUPERball v2 (planned): 1.8 m, 30 kg, 24 motors"),
        RobotEntry("probe-r1", probe_r1, "landing probe: 5 kg rods + 70 kg payload, rod length a parameter"),
    )
}


def resolve_name(name: str) -> str:
    """Canonical versioned name for ``name`` (a bare name gives the newest revision)."""
    if name in REGISTRY:
        return name
    revs = sorted((n for n in REGISTRY if n.rsplit("-r", 1)[0] == name), key=lambda n: int(n.rsplit("-r", 1)[1]))
    if not revs:
        raise UnknownName(f"unknown robot {name!r}; built-ins: {', '.join(sorted(REGISTRY))} (or a YAML file)")
    return revs[-1]


def builtin(name: str, **params) -> Tensegrity:
    """Build a built-in robot by (versioned or bare) name, e.g. ``builtin("probe", rod_length=4.0)``."""
    entry = REGISTRY[resolve_name(name)]
    allowed = set(inspect.signature(entry.build).parameters)
    unknown = sorted(set(params) - allowed)
    if unknown:
        what = ", ".join(sorted(allowed)) or "none"
        raise UserError(f"robot {entry.name} has no parameter {unknown[0]!r}; its parameters: {what}")
    return entry.build(**params)
