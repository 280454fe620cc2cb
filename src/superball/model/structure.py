"""Tensegrity description: nodes, rods, cables, motors, payloads (SI units, frozen).

One description feeds every backend (MuJoCo, the spring-net, the Euler-Lagrange model).
All quantities are SI: metres, kilograms, seconds, newtons. Derived quantities (rod length,
inertia, cable rest length from pretension) are properties, never stored defaults.
"""

from __future__ import annotations

import math
import reprlib
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from superball.errors import UnknownName, UserError

_SHORT = reprlib.Repr()
_SHORT.maxlevel, _SHORT.maxdict, _SHORT.maxlist, _SHORT.maxtuple, _SHORT.maxset = 3, 4, 6, 6, 4
_SHORT.maxstring, _SHORT.maxother, _SHORT.maxlong = 60, 60, 40


def short(value: object) -> str:
    """``repr(value)`` cut to a readable length (nested and long values abbreviated with ``...``)."""
    text = _SHORT.repr(value)
    return text if len(text) <= 160 else text[:150] + "..."


class TensegrityError(UserError):
    """A tensegrity description is invalid.

    The message names the source (file), the field and the value (cut to a readable length), and
    says what is allowed.
    """

    def __init__(self, source: str, fieldname: str, value: object, allowed: str):
        self.source, self.field, self.value, self.allowed = source, fieldname, value, allowed
        super().__init__(f"{source}: {fieldname} = {short(value)}: {allowed}")


@dataclass(frozen=True)
class Motor:
    """A motor that changes a cable's rest length by reeling cable on a spool (§4.1.4).

    Attributes:
        max_speed: largest rate of change of the rest length [m/s] (v1: 0.2, NTRT value).
        stroke: largest retraction below the nominal rest length [m] (v1: 0.40, A.1.2).
        extension: largest pay-out above the nominal rest length [m] (v1: 0).
        max_tension: stall tension of motor+gearbox [N]; the cable force is clamped here
            (v1: 3.5 N m peak gearbox torque / 9 mm spool radius = 389 N).
        safe_tension: tension that controllers must stay under [N] (v1: 250 N, §6.3.3).
        node: name of the end cap that carries the motor.
        lag: time constant of the motor's response [s]: its cable speed follows the commanded one as a
            first-order lag (v1: 0, an ideal motor). Modelled by the one-by-one simulator only.
    """

    max_speed: float
    stroke: float
    max_tension: float
    node: str
    extension: float = 0.0
    safe_tension: float = math.inf
    lag: float = 0.0


@dataclass(frozen=True)
class Rod:
    """A rigid strut between two nodes.

    Attributes:
        name: unique name.
        nodes: names of the two end nodes.
        mass: total mass [kg].
        end_mass_fraction: fraction of ``mass`` carried by the two end caps together
            (the rest is a uniform tube). SUPERball v1 carries most of it in the MTRs.
        radius: tube radius [m] (collision and axial inertia).
        cap_radius: radius of the spherical end-cap contact [m] (v1: 40 mm, §4.1.5).
        sensor_offset: distance of the sensor site in from each end [m] (v1 UWB: 0.1, §5.1.2).
    """

    name: str
    nodes: tuple[str, str]
    mass: float
    end_mass_fraction: float = 0.0
    radius: float = 0.0175
    cap_radius: float = 0.04
    sensor_offset: float = 0.1

    @property
    def cap_mass(self) -> float:
        """Mass of one end cap [kg]."""
        return 0.5 * self.mass * self.end_mass_fraction

    @property
    def tube_mass(self) -> float:
        """Mass of the tube between the caps [kg]."""
        return self.mass * (1.0 - self.end_mass_fraction)

    def inertia(self, length: float) -> tuple[float, float]:
        """(transverse, axial) principal moments about the rod centre [kg m^2].

        Tube = thin-walled cylinder of radius ``radius``; caps = solid spheres of radius
        ``cap_radius`` centred on the rod ends.
        """
        mt, mc, r, rc = self.tube_mass, self.cap_mass, self.radius, self.cap_radius
        transverse = mt * (length**2 / 12 + r**2 / 2) + 2 * mc * ((length / 2) ** 2 + 0.4 * rc**2)
        axial = mt * r**2 + 2 * mc * 0.4 * rc**2
        return transverse, axial


@dataclass(frozen=True)
class Cable:
    """A pull-only spring-cable between two attachment points (nodes or payload bodies).

    Exactly one of ``rest_length`` and ``pretension`` is given; the other is derived from the
    description's geometry (``Tensegrity.cable_rest_length``).

    Attributes:
        name: unique name.
        ends: names of the two attachment points (node names or payload names).
        stiffness: spring constant [N/m] (v1: 998 passive, 2850 actuated, §4.1.1).
        damping: damping coefficient [N s/m], acting only while the cable pulls.
        rest_length: nominal rest length [m], or None.
        pretension: tension at the description's geometry [N], or None (v1: ~100 N, A.1.2).
        motor: the motor that actuates the cable, or None for a passive cable.
        routing_friction: dry (Coulomb) friction where the cable runs through its end caps [N] (App. A.1.1,
            Fig. A.1): a force along the cable, up to this size, opposing its change of length, so the cable
            pulls harder while it is stretched than while it shortens (hysteresis). The MuJoCo model only (the
            tendon's ``frictionloss``); the spring-net statics and the Euler-Lagrange model leave it out. v1: 0.
    """

    name: str
    ends: tuple[str, str]
    stiffness: float
    damping: float = 0.0
    rest_length: float | None = None
    pretension: float | None = None
    motor: Motor | None = None
    routing_friction: float = 0.0

    @property
    def actuated(self) -> bool:
        return self.motor is not None

    @property
    def drive(self) -> Motor:
        """The motor of an actuated cable (``Tensegrity.motors`` are those); a passive cable has none."""
        if self.motor is None:
            raise ValueError(f"cable {self.name} is passive: it has no motor")
        return self.motor


@dataclass(frozen=True)
class Payload:
    """A rigid payload body (a solid sphere), e.g. the 70 kg science package of the probe (§3.3).

    Attributes:
        name: unique name.
        mass: mass [kg].
        radius: collision radius [m].
        position: position in the description frame [m], shape (3,).
    """

    name: str
    mass: float
    radius: float
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def inertia(self) -> float:
        """Principal moment of a solid sphere [kg m^2]."""
        return 0.4 * self.mass * self.radius**2


@dataclass(frozen=True)
class RingPattern:
    """The ring actuation pattern of a SUPERball-style icosahedron (§6.1.1, Fig. 6.3): what it rolls along.

    Attributes:
        faces: the ring faces in rolling order (face indices of
            :func:`superball.model.topology.faces`); ``faces[k]`` rolls onto ``faces[k + 1]``.
        flank: the two opposite, fully actuated faces.
        cables: for each ring face, the name of its one actuated side (same length as ``faces``).
    """

    faces: tuple[int, ...]
    flank: tuple[int, ...]
    cables: tuple[str, ...]

    def __post_init__(self):
        if len(self.cables) != len(self.faces):
            raise UserError(f"ring pattern: {len(self.faces)} ring faces but {len(self.cables)} ring cables")


@dataclass(frozen=True)
class ParametricForm:
    """The parametric form a robot was built from: ``kind`` (``icosahedron`` or ``probe``, the YAML key)
    and its parameters as written in that key (SI)."""

    kind: str
    params: dict


@dataclass(frozen=True, eq=False)
class Tensegrity:
    """A complete tensegrity description.

    Attributes:
        name: robot name, e.g. ``"superball-v1"``.
        node_names: names of the rod-end nodes, shape (n,).
        node_positions: node positions of the (unloaded) design geometry [m], shape (n, 3).
        rods: the struts.
        cables: the spring-cables (outer network and payload cables).
        payloads: rigid payload bodies.
        source: where the description came from (a file path or ``"built-in"``), for errors.
        description: one-line human description.
        ring: the ring actuation pattern it rolls with (:class:`RingPattern`), or None.
        start_face: the face index it rests on when none is given, or None (derived: see
            :func:`superball.model.topology.resting_face`).
        form: the parametric form it was built from (:class:`ParametricForm`), or None; its YAML is
            that form.

    Two descriptions are equal when every field but ``source`` is (positions compared exactly).
    """

    name: str
    node_names: tuple[str, ...]
    node_positions: np.ndarray
    rods: tuple[Rod, ...]
    cables: tuple[Cable, ...]
    payloads: tuple[Payload, ...] = ()
    source: str = "built-in"
    description: str = ""
    ring: RingPattern | None = None
    start_face: int | None = None
    form: ParametricForm | None = None

    def __post_init__(self):
        pos = np.array(self.node_positions, dtype=float)
        pos.setflags(write=False)
        object.__setattr__(self, "node_positions", pos)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Tensegrity):
            return NotImplemented
        keys = ("name", "node_names", "rods", "cables", "payloads", "description", "ring", "start_face", "form")
        same = all(getattr(self, k) == getattr(other, k) for k in keys)
        return same and np.array_equal(self.node_positions, other.node_positions)

    # ---- lookups -------------------------------------------------------------------
    def node_index(self, name: str) -> int:
        return self.node_names.index(name)

    @property
    def n_nodes(self) -> int:
        return len(self.node_names)

    @property
    def motors(self) -> tuple[Cable, ...]:
        """The actuated cables, in description order (this is the action order)."""
        return tuple(c for c in self.cables if c.actuated)

    @property
    def safe_limit(self) -> float:
        """The controller tension limit [N]: the smallest finite motor ``safe_tension``, each capped by its
        stall tension ``max_tension`` (§6.3.3: v1 250 N, v2 1500 N); inf when no motor has a safe tension.

        This is the one place the limit is derived: the safety layer, the searches, the run summaries and
        the logs read it from here.
        """
        limits = [
            min(c.drive.safe_tension, c.drive.max_tension) for c in self.motors if math.isfinite(c.drive.safe_tension)
        ]
        return float(min(limits)) if limits else math.inf

    @cached_property
    def rod_node_index(self) -> np.ndarray:
        """(n_rods, 2) node indices of each rod's ends (read-only: computed once)."""
        idx = np.array([[self.node_index(a), self.node_index(b)] for a, b in (r.nodes for r in self.rods)], dtype=int)
        idx.setflags(write=False)
        return idx.reshape(-1, 2)

    @cached_property
    def other_end(self) -> np.ndarray:
        """(n_nodes,) each node's other end on its rod (-1 for a node that ends no rod; read-only)."""
        idx = self.rod_node_index
        other = np.full(self.n_nodes, -1)
        other[idx[:, 0]], other[idx[:, 1]] = idx[:, 1], idx[:, 0]
        other.setflags(write=False)
        return other

    @property
    def cap_radii(self) -> np.ndarray:
        """End-cap radius at each node [m], shape (n_nodes,) (0 for a node that ends no rod)."""
        out = np.zeros(self.n_nodes)
        for rod in self.rods:
            for n in rod.nodes:
                out[self.node_index(n)] = rod.cap_radius
        return out

    def rod_length(self, rod: Rod) -> float:
        """Length of ``rod`` in the design geometry [m]."""
        a, b = (self.node_positions[self.node_index(n)] for n in rod.nodes)
        return float(np.linalg.norm(b - a))

    def point_position(self, name: str) -> np.ndarray:
        """Position of a node or payload attachment point [m], shape (3,)."""
        if name in self.node_names:
            return self.node_positions[self.node_index(name)]
        for p in self.payloads:
            if p.name == name:
                return np.array(p.position, dtype=float)
        raise UnknownName(f"{self.source}: {name!r} is neither a node nor a payload of {self.name}")

    def cable_length(self, cable: Cable) -> float:
        """Length of ``cable`` in the design geometry [m]."""
        a, b = (self.point_position(e) for e in cable.ends)
        return float(np.linalg.norm(b - a))

    def cable_rest_length(self, cable: Cable) -> float:
        """Nominal rest length [m]: given, or design length minus pretension / stiffness."""
        if cable.rest_length is not None:
            return cable.rest_length
        return self.cable_length(cable) - (cable.pretension or 0.0) / cable.stiffness

    def cable_pretension(self, cable: Cable) -> float:
        """Tension of ``cable`` in the design geometry [N] (0 when slack)."""
        return max(0.0, cable.stiffness * (self.cable_length(cable) - self.cable_rest_length(cable)))

    @property
    def total_mass(self) -> float:
        """Rods plus payloads [kg]."""
        return sum(r.mass for r in self.rods) + sum(p.mass for p in self.payloads)

    # ---- derived variants (returned as new objects) -----------------------------------
    def scaled_mass(self, factor: float) -> Tensegrity:
        """The same robot with every rod and payload mass multiplied by ``factor``."""
        rods = tuple(replace(r, mass=r.mass * factor) for r in self.rods)
        pays = tuple(replace(p, mass=p.mass * factor) for p in self.payloads)
        return replace(self, rods=rods, payloads=pays, name=f"{self.name}*mass{factor:g}", form=None)  # not the form

    def scaled_stiffness(self, factor: float) -> Tensegrity:
        """The same robot with every cable's stiffness multiplied by ``factor`` at unchanged rest lengths
        (so the pretensions scale with it)."""
        cables = tuple(replace(c, stiffness=c.stiffness * factor, rest_length=self.cable_rest_length(c), pretension=None)
                       for c in self.cables)  # fmt: skip
        return replace(self, cables=cables, name=f"{self.name}*stiffness{factor:g}", form=None)
