"""Cross-validation of MuJoCo against the Euler-Lagrange model at impact (thesis §3.3, Figs 3.4-3.6).

Both models start from the same state: the probe in its design geometry resting on an equilateral
face (symmetric, so the payload moves vertically), every body moving down at the impact speed,
t = 0 at contact. In the E-L model the three contact nodes are pinned at t = 0 (the thesis's set-up:
a plastic impulse stops them); in MuJoCo they meet the ground through the stiff soft-contact model.
The payload's vertical position, velocity and acceleration are compared over the compression phase
(until the payload stops), which is where the pinned-node model is meant to hold.

Expected differences, which the summary quantifies:
* MuJoCo stops the contact nodes over ~1-2 contact time constants instead of instantly, and the
  end-cap spheres roll a little on the ground where the E-L nodes are fixed points;
* once other parts of the structure reach the ground MuJoCo feels it and E-L does not;
* MuJoCo's semi-implicit Euler step is first order (E-L: RK4 / DOP853);
* accelerations by finite differences of velocity (NTRT's approach) add noise; we compare MuJoCo's
  exact per-step ``qacc`` and also show the finite-difference estimate.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from superball.landing.drop import DropConfig, drop_test
from superball.model.structure import Tensegrity
from superball.model.topology import EQUILATERAL, faces
from superball.physics.lagrange import LagrangeModel
from superball.physics.mjcf import G
from superball.physics.mujoco_sim import Simulator
from superball.thesis import XVAL_SPEED

TARGETS = {"position": 0.01, "velocity": 0.02, "peak_acceleration": 0.10}


@dataclass
class XvalResult:
    """Payload trajectories of both models and their differences over the compression phase.

    Attributes:
        t: common sample times [s], shape (T,).
        mujoco, lagrange: dicts with ``z`` [m], ``vz`` [m/s], ``az`` [m/s^2], each (T,);
            MuJoCo also ``az_fd`` (finite differences of vz).
        t_compression: end of the compression phase (E-L payload velocity reaches zero) [s].
        diameter: structure diameter (largest node distance) [m].
        errors: ``position`` (max |dz| / diameter), ``velocity`` (max |dvz| / impact speed),
            ``peak_acceleration`` (relative difference of the peak upward accelerations),
            ``peak_acceleration_fd`` (the same with finite-difference MuJoCo accelerations),
            ``rms_acceleration`` (RMS |daz| / E-L peak), each over the compression phase.
        first_extra_contact: time [s] at which MuJoCo first touches the ground with anything other
            than the three pinned caps (None if not during the compression phase).
        t_window: end of the compared window [s]: the compression phase, cut short at the first
            MuJoCo event the E-L model does not have (extra ground contact, payload collision).
        payload_contact, payload_contact_time: first payload collision in MuJoCo, if any.
        el_stroke: payload travel until it stops in the E-L model [m] (which has no collisions).
        el_min_ground_gap: lowest payload surface height above the ground in the E-L run [m];
            negative = the cables alone cannot stop the payload before the ground.
        el_stop_time: when the E-L payload stops [s] (None: not within the simulated time).
        peaks: ``mujoco_g``/``lagrange_g`` peak upward accelerations [G].
        el_error_estimate: RK4 step-doubling estimate of the E-L position error [m].
    """

    t: np.ndarray
    mujoco: dict
    lagrange: dict
    t_compression: float
    diameter: float
    errors: dict
    first_extra_contact: float | None
    peaks: dict
    t_window: float = 0.0
    payload_contact: str | None = None
    payload_contact_time: float | None = None
    el_stroke: float = 0.0
    el_min_ground_gap: float = 0.0
    el_stop_time: float | None = None
    el_error_estimate: float | None = None
    settings: dict = field(default_factory=dict)

    def passed(self) -> dict[str, bool]:
        return {k: self.errors[k] <= v for k, v in TARGETS.items()}


def bottom_face_rotation(robot: Tensegrity) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Rotation that puts an equilateral face down (flat) and that face's node indices."""
    sim = Simulator(robot)
    face = next(f for f in faces(robot) if f.kind == EQUILATERAL)
    return sim.face_rotation(face.index), face.nodes


def cross_validate(robot: Tensegrity, speed: float = XVAL_SPEED, duration: float | None = None,
                   physics_dt: float = 5e-5, el_dt: float = 5e-5, contact_timeconst: float = 2e-4,
                   gravity_scale: float = 1.0) -> XvalResult:  # fmt: skip
    """Run both models from the same impact state and compare the payload (module docstring).

    Args:
        robot: probe with a payload.
        speed: impact speed [m/s].
        duration: compared time span [s] (default: up to the end of the compression phase + 20 %).
        physics_dt: MuJoCo step [s].
        el_dt: E-L RK4 step [s].
        contact_timeconst: MuJoCo contact time constant [s] (hard ground).
        gravity_scale: multiple of 9.81 m/s^2 in both models.
    """
    rot, contact_nodes = bottom_face_rotation(robot)
    cfg = DropConfig(speed=speed, physics_dt=physics_dt, contact_timeconst=contact_timeconst, cfc=0,
                     gravity_scale=gravity_scale, max_duration=duration or 0.6,
                     after_rebound=0.0 if duration is None else 10.0)  # fmt: skip
    mj = drop_test(robot, rot, cfg, record=True)
    s = mj.series
    # the same initial state in the E-L model: MuJoCo's nodes at t = 0, all moving at -speed
    nodes0 = s["nodes"][0]
    el = LagrangeModel(robot, gravity=np.array([0.0, 0.0, -G * gravity_scale]))
    v = np.zeros_like(nodes0)
    v[:, 2] = -speed
    y0 = el.state_from_nodes(nodes0, v, s["pos"][:1], np.array([[0.0, 0.0, -speed]]))
    y0 = el.pin(y0, list(contact_nodes))
    el_dt_used = physics_dt / max(1, round(physics_dt / el_dt))
    t_stop = _el_stop_time(el, y0, 4 * el_dt_used, max_t=cfg.max_duration)  # coarse pass: when the payload stops
    t_end = max(float(s["t"][-1]), (t_stop or cfg.max_duration) * 1.2)
    traj = el.integrate(y0, t_end, dt=el_dt_used, record_dt=physics_dt, estimate_error=True)
    ez_all, ev_all, _ = (a[:, 2] for a in traj.payload())
    k_stop = np.flatnonzero(ev_all >= 0.0)
    el_stops = bool(k_stop.size)
    k_e = int(k_stop[0]) if el_stops else len(ev_all) - 1
    el_stroke = float(ez_all[0] - ez_all[k_e])
    el_min_gap = float(ez_all[: k_e + 1].min() - robot.payloads[0].radius)
    n = min(len(traj.t), len(s["t"]))
    t = s["t"][:n]
    ez, ev, ea = (a[:n, 2] for a in traj.payload())
    mz, mv, ma = s["pos"][:n, 2], s["vel"][:n, 2], s["acc"][:n, 2]
    ma_fd = np.gradient(mv, t)
    k_c = min(k_e, n - 1)  # end of the compression phase (or of the MuJoCo data)
    extra = _first_extra_contact(robot, s["nodes"][: k_c + 1], contact_nodes, t[: k_c + 1])
    events = [e for e in (extra, mj.contact_time) if e is not None and e < t[k_c]]
    k_w = max(1, int(np.searchsorted(t, min(events))) - 1) if events else k_c  # comparison window end
    if duration is None:
        n = min(n, int(k_c * 1.2) + 1)
        t, ez, ev, ea, mz, mv, ma, ma_fd = (a[:n] for a in (t, ez, ev, ea, mz, mv, ma, ma_fd))
    c = slice(0, k_w + 1)
    diameter = float(max(np.linalg.norm(a - b) for a in nodes0 for b in nodes0))
    peak_el, peak_mj, peak_fd = ea[c].max(), ma[c].max(), ma_fd[c].max()
    errors = {
        "position": float(np.abs(mz[c] - ez[c]).max() / diameter),
        "velocity": float(np.abs(mv[c] - ev[c]).max() / speed),
        "peak_acceleration": float(abs(peak_mj - peak_el) / peak_el),
        "peak_acceleration_fd": float(abs(peak_fd - peak_el) / peak_el),
        "rms_acceleration": float(np.sqrt(np.mean((ma[c] - ea[c]) ** 2)) / peak_el),
    }
    return XvalResult(
        t=t, mujoco=dict(z=mz, vz=mv, az=ma, az_fd=ma_fd), lagrange=dict(z=ez, vz=ev, az=ea),
        t_compression=float(t[min(k_c, len(t) - 1)]), t_window=float(t[k_w]), payload_contact=mj.payload_contact,
        payload_contact_time=mj.contact_time, diameter=diameter, errors=errors, first_extra_contact=extra,
        peaks=dict(mujoco_g=float(peak_mj / G), lagrange_g=float(peak_el / G), mujoco_fd_g=float(peak_fd / G)),
        el_error_estimate=traj.error_estimate, el_stroke=el_stroke, el_min_ground_gap=el_min_gap,
        el_stop_time=float(traj.t[k_e]) if el_stops else None,
        settings=dict(speed=speed, physics_dt=physics_dt, el_dt=el_dt_used, contact_timeconst=contact_timeconst,
                      gravity_scale=gravity_scale, pinned=[robot.node_names[i] for i in contact_nodes]),
    )  # fmt: skip


def _el_stop_time(el: LagrangeModel, y0: np.ndarray, dt: float, max_t: float, chunk: float = 0.02) -> float | None:
    """First time the E-L payload's vertical velocity reaches zero (coarse RK4 pass), or None."""
    y, t = y0, 0.0
    while t < max_t:
        tr = el.integrate(y, chunk, dt=dt)
        vz = tr.payload()[1][:, 2]
        hit = np.flatnonzero(vz >= 0.0)
        if hit.size:
            return t + float(tr.t[hit[0]])
        y, t = tr.y[-1], t + chunk
    return None


def _first_extra_contact(robot, nodes, pinned, t) -> float | None:
    """First time a non-pinned end cap reaches the ground in the MuJoCo run."""
    cap = robot.cap_radii
    free = np.setdiff1d(np.arange(robot.n_nodes), pinned)
    low = nodes[:, free, 2] - cap[free]
    hit = np.flatnonzero((low <= 1e-3).any(axis=1))
    return float(t[hit[0]]) if hit.size else None
