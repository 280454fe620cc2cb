"""Drop tests of a tensegrity probe onto a hard surface (thesis §3.4).

The probe starts in its design geometry (the pretensioned equilibrium it has in free fall), rotated
by the landing orientation, with its lowest point just touching the ground and every body moving
down at the impact speed: t = 0 is the instant of contact. MuJoCo then runs with a small step and
a stiff contact, recording at every physics step:

* the payload's acceleration. The headline number is the **G load**: the payload's specific force
  ``|a - g| / g0`` (what an accelerometer in the payload reads, 0 in free fall), low-pass filtered
  with an SAE J211 channel-frequency-class filter (CFC 60 by default: 4-pole phaseless Butterworth,
  -3 dB at 100 Hz, as used for crash-test whole-body accelerations). The acceleration itself is
  MuJoCo's ``qacc`` at each step (the exact model acceleration of that state, not a finite
  difference); the unfiltered peak and the kinematic deceleration ``|a| / g0`` are reported too;
* the largest cable tension;
* payload collisions: any MuJoCo contact of the payload with the ground or a rod ends the landing
  as unsafe, and the smallest gaps to the ground and to the rods are measured geometrically.

The run stops once the payload has moved up for ``after_rebound`` seconds (the first compression
is over) or after ``max_duration``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import mujoco
import numpy as np
from scipy.signal import filtfilt
from scipy.spatial.transform import Rotation

from superball.errors import UserError
from superball.landing.settings import DropConfig
from superball.model.structure import Tensegrity
from superball.parallel import ProcessCache
from superball.physics.mjcf import G, World
from superball.physics.mujoco_sim import SimulationUnstable, Simulator
from superball.physics.terrain import Flat

#: one compiled simulator per (robot, ground friction, world) in each process: a drop resets it entirely
#: (``mj_resetData`` and a new placement), so a reused simulator gives the drop of a fresh one, bit for bit
DROP_SIMULATORS = ProcessCache("drop-test simulators")


def drop_world(cfg: DropConfig) -> World:
    """The MuJoCo world of a drop: its gravity, step, integrator and contact."""
    return World(gravity_scale=cfg.gravity_scale, physics_dt=cfg.physics_dt, integrator=cfg.integrator,
                 contact_timeconst=cfg.contact_timeconst, contact_dampratio=cfg.contact_dampratio)  # fmt: skip


@dataclass
class DropResult:
    """Outcome of one drop (SI units; accelerations in G = multiples of 9.81 m/s^2).

    Attributes:
        peak_g: peak filtered G load (specific force) on the payload.
        peak_g_raw: the same, unfiltered.
        peak_decel_g: peak filtered kinematic acceleration magnitude |a| / g0.
        t_peak: time of ``peak_g`` after contact [s].
        peak_tension: largest cable tension [N].
        payload_contact: ``None``, ``"ground"`` or ``"rod:<name>"`` (first payload collision).
        contact_time: time of that collision [s] (None without one).
        ground_gap: smallest gap between payload surface and ground [m] (negative = penetration).
        rod_gap: smallest gap between payload surface and any rod (tube or end cap) [m].
        stroke: largest downward payload travel after contact [m].
        duration: simulated time [s].
        safe: ``peak_g < g_limit`` and no payload collision.
        note: why the run stopped early, if it did (only ever after a payload collision).
        peak_g_before_contact: peak filtered G load before the first payload collision (= ``peak_g``
            without one): what the cables alone imposed.
        series: time series (``t``, ``pos``, ``vel``, ``acc``, ``g_load``, ``g_load_raw``,
            ``tension_max``, ``nodes``) when recorded.
    """

    peak_g: float
    peak_g_raw: float
    peak_decel_g: float
    t_peak: float
    peak_tension: float
    payload_contact: str | None
    contact_time: float | None
    ground_gap: float
    rod_gap: float
    stroke: float
    duration: float
    safe: bool
    note: str | None = None
    peak_g_before_contact: float = 0.0
    series: dict = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("series")
        return {k: (float(v) if isinstance(v, np.floating) else v) for k, v in d.items()}


def cfc_filter(x: np.ndarray, dt: float, cfc: float) -> np.ndarray:
    """SAE J211-1 channel-frequency-class filter along axis 0 (2-pole Butterworth run forward and
    backward; -3 dB at about 1.67 x CFC). ``x``: samples at step ``dt`` [s]; ``cfc`` [Hz]."""
    if cfc <= 0:
        return np.asarray(x, float)
    wd = 2 * math.pi * cfc * 2.0775
    wa = math.sin(wd * dt / 2) / math.cos(wd * dt / 2)
    den = 1 + math.sqrt(2) * wa + wa * wa
    a0 = wa * wa / den
    b1 = -2 * (wa * wa - 1) / den
    b2 = (-1 + math.sqrt(2) * wa - wa * wa) / den
    return filtfilt([a0, 2 * a0, a0], [1.0, -b1, -b2], np.asarray(x, float), axis=0)


def _before(acc: np.ndarray, dt: float, cfc: float) -> float:
    """Peak filtered G load of a series cut at the payload collision (so the phaseless filter does not
    smear the collision spike backwards)."""
    if len(acc) < 16:
        return float(np.linalg.norm(acc, axis=1).max() / G)
    return float(np.linalg.norm(cfc_filter(acc, dt, cfc), axis=1).max() / G)


def orientation_matrix(orientation) -> np.ndarray:
    """(3, 3) rotation from a matrix, a scipy Rotation, a (w, x, y, z) quaternion, or
    ``(deg_x, deg_z)``: the thesis convention "35 deg about X then 45 deg about Z" (extrinsic)."""
    if isinstance(orientation, Rotation):
        return orientation.as_matrix()
    o = np.asarray(orientation, float)
    if o.shape == (3, 3):
        return o
    if o.shape == (4,):
        return Rotation.from_quat(o[[1, 2, 3, 0]]).as_matrix()
    if o.shape == (2,):
        return Rotation.from_euler("xz", o, degrees=True).as_matrix()
    raise UserError(f"orientation {orientation!r}: give a 3x3 matrix, a (w,x,y,z) quaternion or (deg_x, deg_z)")


def _segment_gap(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p (T, 3) to segments a-b (T, k, 3) -> (T, k)."""
    ab = b - a
    ap = p[:, None, :] - a
    s = np.clip(np.sum(ap * ab, -1) / np.sum(ab * ab, -1), 0.0, 1.0)
    return np.linalg.norm(ap - s[..., None] * ab, axis=-1)


def drop_test(robot: Tensegrity, orientation=(35.0, 45.0), config: DropConfig | None = None,
              record: bool = False) -> DropResult:  # fmt: skip
    """Drop ``robot`` (which must carry a payload) and measure the landing (module docstring).

    Args:
        robot: a probe with at least one payload (the first one is measured).
        orientation: landing orientation of the design geometry (see `orientation_matrix`).
        config: drop settings (default 15 m/s onto hard ground).
        record: keep the full time series in ``result.series``.
    """
    cfg = config or DropConfig()
    if not robot.payloads:
        raise UserError(f"{robot.name} ({robot.source}): drop tests need a payload; this robot has none")
    rot = orientation_matrix(orientation)
    world = drop_world(cfg)
    sim = DROP_SIMULATORS.get((robot, cfg.friction, world),
                              lambda: Simulator(robot, Flat(cfg.friction), world, control_dt=cfg.physics_dt))  # fmt: skip
    sim.reset(orientation=rot, velocity=(0.0, 0.0, -cfg.speed), height=0.0, settle=False)
    m, d = sim.model, sim.data
    pay = robot.payloads[0]
    vadr = int(sim.payload_dofs[0])
    pay_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{pay.name}_geom")
    body_name = {b: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(m.nbody)}
    terrain = sim.terrain_geoms
    n_max = int(round(cfg.max_duration / cfg.physics_dt))
    n_after = max(1, int(round(cfg.after_rebound / cfg.physics_dt)))
    pos: Any = []  # per step; stacked into arrays once the drop ends
    vel: Any = []
    acc: Any = []
    tmax: list[float] = []
    nodes: list[np.ndarray] = []
    contact, contact_time = None, None
    up_since, note = None, None
    acc_lin = d.qacc[vadr : vadr + 3]
    pay_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, pay.name)
    for i in range(n_max):
        # after mj_step, everything computed by its forward pass (positions, qacc, forces, contacts)
        # belongs to the state at t = i dt; qpos/qvel have moved on to t = (i + 1) dt
        vel.append(d.qvel[vadr : vadr + 3].copy())
        mujoco.mj_step(m, d)
        pos.append(d.xpos[pay_body].copy())
        acc.append(acc_lin.copy())
        tmax.append(-float(d.actuator_force.min()))
        nodes.append(d.site_xpos[sim.node_sites].copy())
        if contact is None and d.ncon:
            g1, g2 = d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon]
            hit = np.flatnonzero((g1 == pay_geom) | (g2 == pay_geom))
            if hit.size:
                other = int(g1[hit[0]] + g2[hit[0]] - pay_geom)
                contact = "ground" if other in terrain else f"rod:{body_name[m.geom_bodyid[other]]}"
                contact_time = i * cfg.physics_dt
        if i % 64 == 0:
            try:
                sim.check_stable()
            except SimulationUnstable as e:
                if contact is None:
                    raise
                # the landing has already failed; what follows the collision (e.g. a rod pinched between
                # payload and ground and expelled) does not change the verdict
                note = f"stopped {i * cfg.physics_dt * 1e3:.1f} ms after contact, after the payload collision: {e}"
                n_keep = max(1, i - 64)
                del pos[n_keep:], acc[n_keep:], vel[n_keep:], tmax[n_keep:], nodes[n_keep:]
                break
        if vel[-1][2] > 0:
            up_since = i if up_since is None else up_since
            if i - up_since >= n_after:
                break
        else:
            up_since = None
    if note is None:
        sim.check_stable()
    dt = cfg.physics_dt
    acc, pos, vel = np.array(acc), np.array(pos), np.array(vel)
    t = np.arange(len(acc)) * dt
    g_vec = np.array([0.0, 0.0, -G * cfg.gravity_scale])
    # before contact the payload was in free fall: pad with that state so the filter starts cleanly
    pad = int(round(0.05 / dt))
    acc_pad = np.vstack([np.repeat(acc[:1], pad, axis=0), acc])
    g_load = np.linalg.norm(cfc_filter(acc_pad - g_vec, dt, cfg.cfc), axis=1)[pad:] / G
    g_raw = np.linalg.norm(acc - g_vec, axis=1) / G
    decel = np.linalg.norm(cfc_filter(acc_pad, dt, cfg.cfc), axis=1)[pad:] / G
    nodes_arr = np.array(nodes)
    idx = robot.rod_node_index
    tube = _segment_gap(pos, nodes_arr[:, idx[:, 0]], nodes_arr[:, idx[:, 1]])
    tube -= np.array([r.radius for r in robot.rods])
    caps = robot.cap_radii
    cap_gap = np.linalg.norm(nodes_arr - pos[:, None, :], axis=-1) - caps
    rod_gap = float(min(tube.min(), cap_gap.min()) - pay.radius) if len(tube) else math.inf
    ground_gap = float((pos[:, 2] - pay.radius).min())
    k = int(np.argmax(g_load))
    k_hit = None if contact_time is None else max(1, int(round(contact_time / dt)))
    peak = float(g_load[k])
    result = DropResult(
        peak_g=peak, peak_g_raw=float(g_raw.max()), peak_decel_g=float(decel.max()), t_peak=float(t[k]),
        peak_tension=float(max(tmax)), payload_contact=contact, contact_time=contact_time, ground_gap=ground_gap,
        rod_gap=rod_gap, stroke=float(pos[0, 2] - pos[:, 2].min()), duration=float(len(acc) * dt),
        safe=bool(peak < cfg.g_limit and contact is None), note=note,
        peak_g_before_contact=_before(acc_pad[: pad + k_hit] - g_vec, dt, cfg.cfc) if k_hit else peak,
    )  # fmt: skip
    if record:
        result.series = dict(t=t, pos=pos, vel=vel, acc=acc, g_load=g_load, g_load_raw=g_raw,
                             tension_max=np.array(tmax), nodes=nodes_arr)  # fmt: skip
    return result
