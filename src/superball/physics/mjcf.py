"""Compile a :class:`~superball.model.Tensegrity` to MuJoCo MJCF (XML text).

Modelling choices (measured defaults, see DESIGN.md):
- each rod is a free body (z axis along the rod) with an explicit inertia from the description,
  a capsule tube and two spherical end caps; the caps carry the ground contact with
  ``condim=6`` and rolling friction, so that caps do not roll freely under a pivoting strut;
- every cable is a spatial tendon between node sites, driven by a ``general`` actuator whose
  force is ``k (L0 - l) - c dl/dt`` clamped to ``[-T_max, 0]``: pull-only, with damping only
  while the cable pulls; a cable's routing friction is the tendon's ``frictionloss``;
- a motor is the same actuator with integrator dynamics: its activation is the rest length,
  its control the rest-length rate, so the cable-speed limit (``ctrlrange``) and the stroke
  (``actrange``) are enforced inside the engine.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import mujoco
import numpy as np

from superball.errors import UserError
from superball.model.structure import Tensegrity
from superball.physics.terrain import Crater, Flat, Rocky, Slope, Terrain

G = 9.81
#: Force bound of a passive cable [N]; large enough never to bind.
PASSIVE_FORCE_LIMIT = 1e7


#: Substeps per control period tried by :func:`stable_physics_dt`, fewest first (round step sizes).
SUBSTEP_CHOICES = (10, 20, 25, 40, 50, 80, 100, 200, 250, 400, 500, 800, 1000, 2000, 2500, 4000, 5000, 10000)


def stable_physics_dt(robot: Tensegrity, control_dt: float = 0.1, courant: float = 1.0) -> float:
    """The largest round physics step [s] dividing ``control_dt`` with ``omega_max * dt <= courant``.

    ``omega_max`` [rad/s] bounds the fastest cable vibration (Gershgorin): at each end cap, twice the sum
    of the stiffnesses of its cables over the cap's effective mass (``1/m_eff = 1/m + (L/2)^2 / I`` of its
    rod); at each payload, the same with the payload's mass. Explicit (semi-implicit Euler) integration
    diverges beyond ``omega dt = 2``; ``courant = 1`` keeps a margin. SUPERball v1 gets 10 ms.
    """
    names = list(robot.node_names) + [p.name for p in robot.payloads]
    k_sum = dict.fromkeys(names, 0.0)
    for c in robot.cables:
        for e in c.ends:
            k_sum[e] += c.stiffness
    mass = {}
    for rod in robot.rods:
        length = robot.rod_length(rod)
        transverse, _ = rod.inertia(length)
        m_eff = 1.0 / (1.0 / rod.mass + (length / 2) ** 2 / transverse)
        for n in rod.nodes:
            mass[n] = m_eff
    mass.update({p.name: p.mass for p in robot.payloads})
    omega = max(math.sqrt(2.0 * k_sum[n] / mass[n]) for n in names if k_sum[n] > 0)
    for substeps in SUBSTEP_CHOICES:
        if omega * control_dt / substeps <= courant:
            return control_dt / substeps
    return control_dt / SUBSTEP_CHOICES[-1]


def default_world(robot: Tensegrity) -> World:
    """The :class:`World` a robot runs in when none is given: the defaults, with the robot's stable physics step at
    the 10 Hz control rate (:func:`stable_physics_dt`; 10 ms for SUPERball v1, 5 ms for v2)."""
    return World(physics_dt=stable_physics_dt(robot))


@dataclass(frozen=True)
class World:
    """World and numerical settings.

    Attributes:
        gravity_scale: multiple of Earth gravity 9.81 m/s^2 (Table 6.1: 0.1, 0.5, 2).
        physics_dt: physics step [s] (default 10 ms, v1's stable step; a simulator given no world takes its robot's,
            :func:`default_world`; use <= 0.5 ms for 15 m/s landings).
        integrator: MuJoCo integrator name (``implicitfast``, ``Euler``, ``RK4``, ``implicit``).
        contact_timeconst: contact spring time constant [s] (soft foam caps); >= 2 physics_dt.
        contact_dampratio: contact damping ratio.
        rolling_friction: rolling friction of the end caps [m] (torque per normal force).
        cap_friction: sliding friction coefficient of the end caps. MuJoCo uses the larger of the
            two geoms' coefficients, so a terrain's ``friction`` below this has no effect.
        torsional_friction: torsional friction of the end caps [m].
        rod_angular_damping: damping of the rods' free joints [N m s/rad].
        rod_terrain_contact: whether the rod tubes (not only the end caps) collide with the
            terrain. Tube-heightfield collisions cost ~35 % of the speed on rocky ground.
        accelerometer: what an end-cap accelerometer reports at each control step: ``"mean"`` (the
            mean specific force over the control period, i.e. read through an anti-aliasing
            low-pass filter, as the MPU6000's digital low-pass filter does when set at or below the
            5 Hz Nyquist frequency of 10 Hz reads) or ``"last"`` (the last physics substep, which
            aliases the impact spikes of rolling into the 10 Hz readings).
    """

    gravity_scale: float = 1.0
    physics_dt: float = 0.01
    integrator: str = "Euler"
    contact_timeconst: float = 0.02
    contact_dampratio: float = 1.0
    rolling_friction: float = 0.04
    cap_friction: float = 1.0
    torsional_friction: float = 0.01
    rod_angular_damping: float = 0.01
    rod_terrain_contact: bool = True
    accelerometer: str = "mean"


ACCELEROMETER_MODELS = ("mean", "last")


@dataclass(frozen=True)
class Variant:
    """Robot variants used by Table 6.1.

    Attributes:
        mass_scale: multiplies every rod and payload mass ("heavy robot").
        dead_motors: cable name -> ``"held"`` (locked at its reset position), ``"passive"``
            (locked at the nominal rest length: an ordinary passive spring-cable) or ``"slack"``
            (free-wheeling motor: the cable pays out and carries no tension).
        failed_end_caps: end caps (node names) whose MTR is dead: their motor is ``"passive"``
            and their sensors are flagged as failed for the sensor models.
        motor_speed: multiplies every motor's cable speed limit (the actuators' ``ctrlrange``), e.g. 0.8
            for motors 20 % slower than rated.
    """

    mass_scale: float = 1.0
    dead_motors: dict = field(default_factory=dict)
    failed_end_caps: tuple[str, ...] = ()
    motor_speed: float = 1.0

    def __post_init__(self):
        for name in ("mass_scale", "motor_speed"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise UserError(f"Variant.{name} = {v!r}: must be a finite number > 0")

    def motor_modes(self, robot: Tensegrity) -> dict[str, str]:
        """Cable name -> dead mode for every dead motor, validated against ``robot``."""
        motors = {c.name: c for c in robot.motors}
        modes = {}
        for name, mode in self.dead_motors.items():
            if name not in motors:
                raise UserError(f"dead_motors: {name!r} is not an actuated cable; choose from {sorted(motors)}")
            if mode not in ("held", "passive", "slack"):
                raise UserError(f"dead_motors[{name!r}] = {mode!r}: allowed 'held', 'passive', 'slack'")
            modes[name] = mode
        for node in self.failed_end_caps:
            if node not in robot.node_names:
                raise UserError(f"failed_end_caps: {node!r} is not a node; choose from {list(robot.node_names)}")
            for c in robot.motors:
                if c.drive.node == node:
                    modes.setdefault(c.name, "passive")
        return modes


def _fmt(v) -> str:
    return " ".join(f"{x:.10g}" for x in np.atleast_1d(v))


def rod_frame_quat(direction: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) rotating +z onto ``direction`` (3,) by the shortest arc."""
    d = direction / np.linalg.norm(direction)
    if d[2] < -1 + 1e-12:
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([1.0 + d[2], -d[1], d[0], 0.0])
    return q / np.linalg.norm(q)


def _terrain_xml(world_el: ET.Element, asset: ET.Element, terrain: Terrain) -> None:
    fr = f"{terrain.friction:g} 0 0"
    common: dict[str, str] = {"name": "terrain", "friction": fr, "material": "ground", "condim": "3"}
    if isinstance(terrain, Flat):
        ET.SubElement(world_el, "geom", {"type": "plane", "size": "0 0 0.05", **common})
    elif isinstance(terrain, Slope):
        a = math.radians(terrain.angle)
        quat = _fmt([math.cos(-a / 2), 0, math.sin(-a / 2), 0])
        ET.SubElement(world_el, "geom", {"type": "plane", "size": "0 0 0.05", "quat": quat, **common})
    elif isinstance(terrain, (Rocky, Crater)):
        h = terrain.heights()
        lo, hi = float(h.min()), float(h.max())
        span = max(hi - lo, 1e-6)
        rows = (h - lo) / span
        ET.SubElement(
            asset,
            "hfield",
            name="terrain",
            nrow=str(rows.shape[0]),
            ncol=str(rows.shape[1]),
            size=_fmt([terrain.extent, terrain.extent, span, 0.5]),
            elevation=_fmt(rows[::-1].ravel()),  # MJCF lists rows from +y to -y
        )
        ET.SubElement(world_el, "geom", {"type": "hfield", "hfield": "terrain", "pos": _fmt([0, 0, lo]), **common})
        # beyond the patch: a plane just under its lowest point (the edge of the modelled world)
        ET.SubElement(
            world_el, "geom", name="terrain_outside", type="plane", size="0 0 0.05", pos=_fmt([0, 0, lo - 1e-3]),
            friction=fr, material="ground", condim="3", rgba="0.5 0.5 0.5 0",
        )  # fmt: skip
    else:  # pragma: no cover - exhaustive
        raise TypeError(f"unknown terrain {terrain!r}")


def model_spec(robot: Tensegrity, terrain: Terrain | None = None, world: World | None = None,
               variant: Variant | None = None) -> mujoco.MjSpec:  # fmt: skip
    """The MuJoCo model of ``robot`` on ``terrain`` as an ``MjSpec``: the nominal model of the description
    (:func:`nominal_mjcf`; a heavy robot is the description with its masses scaled), with the motor variants
    edited into its actuators: a dead motor's cable speed (``ctrlrange``) is zero and a slack one's force
    (``forcerange``) too; ``motor_speed`` scales every other motor's speed. Compile it with ``spec.compile()``."""
    terrain, world, variant = terrain or Flat(), world or default_world(robot), variant or Variant()
    if variant.mass_scale != 1.0:
        robot = robot.scaled_mass(variant.mass_scale)
    spec = mujoco.MjSpec.from_string(nominal_mjcf(robot, terrain, world))
    modes = variant.motor_modes(robot)
    for c in robot.motors:
        act = spec.actuator(c.name)
        mode = modes.get(c.name)
        if mode:
            act.ctrlrange = np.array([-0.0, 0.0])
            if mode == "slack":
                act.forcerange = np.array([-0.0, 0.0])
        elif variant.motor_speed != 1.0:
            act.ctrlrange = act.ctrlrange * variant.motor_speed
    return spec


def build_mjcf(robot: Tensegrity, terrain: Terrain | None = None, world: World | None = None,
               variant: Variant | None = None) -> str:  # fmt: skip
    """MJCF text of ``robot`` on ``terrain``: the nominal model's (:func:`nominal_mjcf`), or with a motor variant
    MuJoCo's own XML of :func:`model_spec` (what the simulator compiles)."""
    terrain, world, variant = terrain or Flat(), world or default_world(robot), variant or Variant()
    if not variant.motor_modes(robot) and variant.motor_speed == 1.0:
        return nominal_mjcf(robot.scaled_mass(variant.mass_scale) if variant.mass_scale != 1.0 else robot,
                            terrain, world)  # fmt: skip
    return model_spec(robot, terrain, world, variant).to_xml()


def nominal_mjcf(robot: Tensegrity, terrain: Terrain | None = None, world: World | None = None) -> str:
    """MJCF text of ``robot`` in its design geometry on ``terrain``, every motor as the description gives it.

    Body and site names: ``rod<k>`` bodies, node sites ``<node>``, sensor sites
    ``<node>_sensor``, cap geoms ``<node>_cap``; tendons and actuators carry the cable names.
    """
    terrain, world = terrain or Flat(), world or default_world(robot)
    root = ET.Element("mujoco", model=robot.name)
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    g = -G * world.gravity_scale
    ET.SubElement(
        root, "option", timestep=f"{world.physics_dt:g}", integrator=world.integrator, cone="elliptic",
        impratio="10", gravity=f"0 0 {g:g}",
    )  # fmt: skip
    vis = ET.SubElement(root, "visual")
    ET.SubElement(vis, "global", offwidth="1280", offheight="720")
    ET.SubElement(vis, "map", znear="0.01")
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "geom", solref=f"{world.contact_timeconst:g} {world.contact_dampratio:g}")
    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "texture", name="grid", type="2d", builtin="checker", rgb1=".35 .4 .45",
                  rgb2=".25 .3 .35", width="512", height="512")  # fmt: skip
    ET.SubElement(asset, "material", name="ground", texture="grid", texrepeat="20 20", reflectance="0.1")
    wb = ET.SubElement(root, "worldbody")
    ET.SubElement(wb, "light", pos="0 0 10", dir="0 0 -1", directional="true")
    _terrain_xml(wb, asset, terrain)
    cap_friction = f"{world.cap_friction:g} {world.torsional_friction:g} {world.rolling_friction:g}"
    # collision bits: terrain 1; caps and payload 3 (everything); tubes 3, or 2 to skip the terrain
    tube_bits = "3" if world.rod_terrain_contact else "2"
    for rod in robot.rods:
        ia, ib = (robot.node_index(n) for n in rod.nodes)
        pa, pb = robot.node_positions[ia], robot.node_positions[ib]
        length = float(np.linalg.norm(pb - pa))
        h = length / 2
        body = ET.SubElement(wb, "body", name=rod.name, pos=_fmt((pa + pb) / 2), quat=_fmt(rod_frame_quat(pb - pa)))
        ET.SubElement(body, "joint", name=rod.name, type="free", damping=f"{world.rod_angular_damping:g}")
        it, iax = rod.inertia(length)
        ET.SubElement(body, "inertial", pos="0 0 0", mass=f"{rod.mass:.10g}", diaginertia=_fmt([it, it, iax]))
        ET.SubElement(body, "geom", name=f"{rod.name}_tube", type="capsule", fromto=_fmt([0, 0, -h, 0, 0, h]),
                      size=f"{rod.radius:g}", rgba="0.75 0.75 0.8 1", condim="3", friction="0.5 0 0",
                      contype=tube_bits, conaffinity=tube_bits)  # fmt: skip
        for node, z in ((rod.nodes[0], -h), (rod.nodes[1], h)):
            s = 1.0 if z > 0 else -1.0
            ET.SubElement(body, "geom", name=f"{node}_cap", type="sphere", pos=_fmt([0, 0, z]),
                          size=f"{rod.cap_radius:g}", rgba="0.9 0.45 0.1 1", condim="6",
                          friction=cap_friction, contype="3", conaffinity="3")  # fmt: skip
            ET.SubElement(body, "site", name=node, pos=_fmt([0, 0, z]), size="0.01")
            ET.SubElement(body, "site", name=f"{node}_sensor", pos=_fmt([0, 0, z - s * rod.sensor_offset]), size="0.01")
    for p in robot.payloads:
        body = ET.SubElement(wb, "body", name=p.name, pos=_fmt(p.position))
        ET.SubElement(body, "freejoint", name=p.name)
        ET.SubElement(body, "inertial", pos="0 0 0", mass=f"{p.mass:.10g}", diaginertia=_fmt([p.inertia] * 3))
        ET.SubElement(body, "geom", name=f"{p.name}_geom", type="sphere", size=f"{p.radius:g}",
                      rgba="0.2 0.6 0.9 1", contype="3", conaffinity="3")  # fmt: skip
        ET.SubElement(body, "site", name=p.name, pos="0 0 0", size="0.01")
    tendon = ET.SubElement(root, "tendon")
    act = ET.SubElement(root, "actuator")
    for c in robot.cables:
        sp = ET.SubElement(tendon, "spatial", name=c.name, width="0.006",
                           rgba="0.1 0.8 0.2 1" if c.actuated else "0.9 0.9 0.2 1")  # fmt: skip
        if c.routing_friction > 0:  # dry friction of the routing through the end caps, along the cable
            sp.set("frictionloss", f"{c.routing_friction:.10g}")
        for e in c.ends:
            ET.SubElement(sp, "site", site=e)
        k, damp, rest = c.stiffness, c.damping, robot.cable_rest_length(c)
        # every cable: activation = rest length [m], control = rest-length rate [m/s]
        if c.actuated:
            m = c.drive
            speed = m.max_speed
            lo, hi = rest - m.stroke, rest + m.extension
            limit = m.max_tension
        else:
            speed, lo, hi, limit = 0.0, rest, rest, PASSIVE_FORCE_LIMIT
        ET.SubElement(
            act, "general", name=c.name, tendon=c.name, dyntype="integrator", biastype="affine", gainprm=f"{k:.10g}",
            biasprm=_fmt([0, -k, -damp]), ctrlrange=_fmt([-speed, speed]), actrange=_fmt([lo, hi]),
            forcerange=_fmt([-limit, 0]),
        )  # fmt: skip
    sensor = ET.SubElement(root, "sensor")
    for node in robot.node_names:
        ET.SubElement(sensor, "accelerometer", name=f"{node}_acc", site=f"{node}_sensor")
        ET.SubElement(sensor, "gyro", name=f"{node}_gyro", site=f"{node}_sensor")
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")
