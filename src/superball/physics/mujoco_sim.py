"""MuJoCo simulator of a tensegrity: reset, step at the control rate, full state.

The control rate is given in seconds at the API (default 10 Hz, §6.3.3); the number of physics
substeps is derived once and checked. An unstable simulation raises :class:`SimulationUnstable`
with advice instead of returning numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from superball.errors import UserError
from superball.model.net import Net
from superball.model.structure import Tensegrity, TensegrityError
from superball.model.topology import face_normals, faces, resting_face, stable_faces
from superball.model.validate import validate
from superball.physics import extract
from superball.physics.mjcf import (
    ACCELEROMETER_MODELS,
    Variant,
    World,
    default_world,
    model_spec,
    rod_frame_quat,
)
from superball.physics.terrain import Flat, Terrain

#: Any body moving faster than this [m/s] (beyond the initial speed) means the integration blew up.
SPEED_LIMIT = 100.0  # m/s of any body centre, beyond the initial speed: a sure sign of blow-up
SPIN_LIMIT = 5000.0  # rad/s (a thin rod may legitimately spin fast about its own axis)
_BADQACC = int(mujoco.mjtWarning.mjWARN_BADQACC)
_NO_CONTACTS = np.zeros((0, 2), int)  # the contact geom pairs of a state without contacts
#: Mechanical energy may exceed its start value plus the most the motors could have injected by this share
#: of the robot's energy scale (kinetic + cable + the work of lifting it by its own size) before the
#: integration counts as unstable: contact and integration error stay far below it, a blow-up far above.
ENERGY_MARGIN = 0.5
#: The energy balance is checked every this many control periods.
ENERGY_EVERY = 5


@dataclass
class SafeLimitRecord:
    """Safe-limit exceedances of the motor cables over every physics substep since the last reset.

    Attributes:
        limit_N: the smallest safe tension of the motors [N] (None: no motor has one).
        substeps_over: physics substeps in which some motor cable pulled above its safe tension.
        largest_N: the largest tension of a motor cable above its safe tension [N] (None: never above).
        largest_at_s: when it happened [s]; largest_cable: which cable.
        first_at_s: the first exceedance [s] (None: never).
    """

    limit_N: float | None = None
    substeps_over: int = 0
    largest_N: float | None = None
    largest_at_s: float | None = None
    largest_cable: str | None = None
    first_at_s: float | None = None

    def as_dict(self) -> dict:
        return dict(self.__dict__)

    def holds(self, tension: float) -> bool:
        """Whether a period with exceedances whose largest motor tension is ``tension`` [N] leaves the first and
        the largest exceedance as they are (then only :attr:`substeps_over` grows)."""
        return self.first_at_s is not None and self.largest_N is not None and tension <= self.largest_N

    @staticmethod
    def merge(records) -> dict:
        """One summary of several runs' records (records, their dicts, or merged summaries): runs, runs over,
        total substeps over, the largest tension and its cable."""
        rs = [r if isinstance(r, dict) else r.as_dict() for r in records if r]
        over = [r for r in rs if r.get("largest_N") is not None]
        top = max(over, key=lambda r: r["largest_N"], default={})
        limits = [r["limit_N"] for r in rs if r.get("limit_N") is not None]
        return {"limit_N": min(limits) if limits else None, "substeps_over": sum(r.get("substeps_over", 0) for r in rs),
                "runs_over": sum(r.get("runs_over", 1) for r in over), "runs": sum(r.get("runs", 1) for r in rs),
                "largest_N": top.get("largest_N"), "largest_cable": top.get("largest_cable")}  # fmt: skip

    @staticmethod
    def warning(record: dict, what: str) -> str | None:
        """A one-line warning when ``record`` (:meth:`as_dict` or :meth:`merge`) has exceedances, else None."""
        if not record or not record.get("substeps_over"):
            return None
        runs = f" in {record['runs_over']} of {record['runs']} runs" if "runs" in record else ""
        when = f" at t = {record['largest_at_s']:.2f} s" if record.get("largest_at_s") is not None else ""
        return (f"warning: {what}: motor cables pulled above their safe tension ({record['limit_N']:g} N) in "
                f"{record['substeps_over']} physics substeps{runs}; largest {record['largest_N']:.0f} N on "
                f"{record['largest_cable']}{when}")  # fmt: skip


class SimulationUnstable(RuntimeError):
    """The physics integration diverged; the message says when, why and what to change."""


def substeps(control_dt: float, physics_dt: float) -> int:
    """Physics steps per control step; ``control_dt`` must be a whole multiple of ``physics_dt``."""
    if not (control_dt > 0 and physics_dt > 0 and math.isfinite(control_dt) and math.isfinite(physics_dt)):
        raise UserError(f"control_dt = {control_dt} s and physics_dt = {physics_dt} s must be finite and > 0")
    n = round(control_dt / physics_dt)
    if n < 1 or abs(n * physics_dt - control_dt) > 1e-9 * control_dt:
        raise UserError(
            f"control_dt = {control_dt} s is not a whole multiple of physics_dt = {physics_dt} s; "
            f"choose e.g. physics_dt = {control_dt / max(1, math.ceil(control_dt / physics_dt)):.6g} s"
        )
    return n


SNAPSHOT_STATE = mujoco.mjtState.mjSTATE_INTEGRATION  #: what a snapshot holds: everything integration reads


@dataclass(frozen=True)
class Snapshot:
    """A simulation's full state, to continue from it exactly.

    Attributes:
        mjstate: MuJoCo's integration state (:func:`mujoco.mj_getState` with ``mjSTATE_INTEGRATION``: MuJoCo
            time, qpos, qvel, act (the cables' rest lengths [m]), the solver's warm start, ctrl, applied forces).
        time: the simulator's time since its reset [s].
        acc_mean: when the accelerometers average over the control period, their mean reading of the last
            period [m/s^2], (3 n_caps,); else None.
    """

    mjstate: np.ndarray
    time: float
    acc_mean: np.ndarray | None = None

    def arrays(self) -> dict[str, np.ndarray]:
        """The snapshot as named arrays (for an ``.npz`` file); :meth:`from_arrays` reads them back."""
        out = {"mjstate": self.mjstate, "time": np.array(self.time)}
        if self.acc_mean is not None:
            out["acc_mean"] = self.acc_mean
        return out

    @classmethod
    def from_arrays(cls, arrays: dict, source: str) -> Snapshot:
        """The snapshot of :meth:`arrays`; a :class:`UserError` naming ``source`` when they are not one."""
        if "mjstate" not in arrays or "time" not in arrays:
            raise UserError(
                f"{source}: not a simulator snapshot (needs arrays 'mjstate' and 'time', has {sorted(arrays)}); "
                "it was written by an older superball: start a new run"
            )
        acc = arrays.get("acc_mean")
        return cls(np.asarray(arrays["mjstate"], float).copy(), float(arrays["time"]),
                   None if acc is None else np.asarray(acc, float).ravel().copy())  # fmt: skip


class SimState:
    """Full state after a step (all SI), computed when first read: :meth:`Simulator.state` copies the raw
    arrays (a few microseconds) and each attribute is derived from them on first access, then kept, so a state
    costs only what is read of it.

    Attributes:
        time: simulated time since reset [s].
        node_pos / node_vel: rod-end positions [m] / velocities [m/s], (n_nodes, 3).
        payload_pos: payload positions [m], (n_payloads, 3).
        com: centre of mass of the whole robot [m], (3,).
        cable_length / cable_tension / rest_length: per cable [m] / [N] / [m], (n_cables,).
        motor_position: cable reeled in by each motor relative to nominal [m], (n_motors,).
        motor_speed: each motor's rest-length rate [m/s], (n_motors,): the commanded rate of the last period, or
            with ``motor.lag`` the lagged speed it has reached.
        contacts: names of the end caps touching the terrain.
        bottom_face: index into ``Simulator.faces`` of the face pointing along gravity.
        imu_acc: end-cap accelerometer readings [m/s^2], (n_nodes, 3): specific force in each
            sensor frame (z along the bar, pointing to the end cap), noise-free; with
            ``World.accelerometer = "mean"`` (default) its mean over the last control period's
            physics substeps, with ``"last"`` the last substep (one physics step of latency).
    """

    def __init__(self, time: float, qpos: np.ndarray, qvel: np.ndarray, rmat: np.ndarray, act: np.ndarray,
                 contact_geoms: np.ndarray | None, imu_acc: np.ndarray | None, index: extract.StateIndex,
                 contact_names: tuple[dict, frozenset], motor_speed: np.ndarray):  # fmt: skip
        self.time, self.imu_acc, self.motor_speed = time, imu_acc, motor_speed
        self._q, self._v, self._rmat, self._act, self._geoms, self._c = qpos, qvel, rmat, act, contact_geoms, index
        self._caps, self._terrain = contact_names

    def __repr__(self) -> str:
        return f"SimState(time={self.time:.4g} s, com={self.com.round(3).tolist()}, bottom_face={self.bottom_face})"

    @property
    def qpos(self) -> np.ndarray:
        """MuJoCo's generalised positions (nq,) (each rod's free joint: position [m], quaternion): a copy."""
        return self._q.copy()

    @property
    def qvel(self) -> np.ndarray:
        """MuJoCo's generalised velocities (nv,) [m/s, rad/s]: a copy."""
        return self._v.copy()

    @property
    def act(self) -> np.ndarray:
        """MuJoCo's actuator activations (na,): every cable's rest length [m]: a copy."""
        return self._act.copy()

    @cached_property
    def _world(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """qpos, qvel, rotations and activations as a batch of one world (views)."""
        return self._q[None], self._v[None], self._rmat[None], self._act[None]

    @cached_property
    def node_pos(self) -> np.ndarray:
        q, _, r, _ = self._world
        return extract.node_pos(self._c, q, r)[0]

    @cached_property
    def node_vel(self) -> np.ndarray:
        _, v, r, _ = self._world
        return extract.node_vel(self._c, v, r)[0]

    @cached_property
    def payload_pos(self) -> np.ndarray:
        c = self._c
        return self._q[c.body_qidx[len(c.body_qidx) - c.n_payloads :]]

    @cached_property
    def com(self) -> np.ndarray:
        return extract.com(self._c, self._world[0])[0]

    @cached_property
    def _cables(self) -> tuple[np.ndarray, np.ndarray]:
        q, v, r, a = self._world
        length, tension = extract.cables(self._c, q, v, r, a, nodes=self.node_pos[None])
        return length[0], tension[0]

    @property
    def cable_length(self) -> np.ndarray:
        return self._cables[0]

    @property
    def cable_tension(self) -> np.ndarray:
        return self._cables[1]

    @cached_property
    def rest_length(self) -> np.ndarray:
        return self._act[self._c.actadr]

    @cached_property
    def motor_position(self) -> np.ndarray:
        return extract.motor_position(self._c, self._world[3])[0]

    @cached_property
    def contacts(self) -> tuple[str, ...]:
        if self._geoms is None:
            raise UserError("this state was built without its contacts (a batched episode does not record them): "
                            "step the robot with Simulator.step to read SimState.contacts")  # fmt: skip
        caps, ter = self._caps, self._terrain
        out = set()
        for g1, g2 in self._geoms.tolist():
            if g1 in caps and g2 in ter:
                out.add(caps[g1])
            elif g2 in caps and g1 in ter:
                out.add(caps[g2])
        return tuple(sorted(out))

    @cached_property
    def bottom_face(self) -> int:
        return int(extract.bottom_face(self._c, self.node_pos[None])[0])


@dataclass(frozen=True)
class Layout:
    """Where a robot's quantities sit in its MuJoCo model, and the constants the simulator steps with: what
    code that steps the same model elsewhere needs (:class:`superball.physics.batch.BatchSimulator`).

    Attributes:
        rod_qadr / rod_body: qpos address of each rod's free joint / its body id, (n_rods,).
        pay_qadr: qpos address of each payload's free joint, (n_payloads,).
        rod_mass / pay_mass: masses [kg], (n_rods,) / (n_payloads,).
        node_rod / node_sign: each node's rod and end (-1 first, +1 second), (n_nodes,).
        half_length: half of each rod's length [m], (n_rods,).
        lin_dofs / ang_dofs: the linear / angular velocity dofs of every free body.
        motor_act / motor_actadr: actuator id and its activation (rest length) address per motor, (n_motors,).
        max_speed: each motor's cable speed [m/s], (n_motors,); rest_limits: (2, n_motors) [m].
        nominal_rest: each motor cable's nominal rest length [m], (n_motors,).
        safe_tension: each motor's safe tension [N] (inf: none), (n_motors,).
        cable_act / cable_actadr: actuator id / activation address of every cable, (n_cables,).
        acc_idx: sensordata indices of the end-cap accelerometers, (3 n_nodes,).
        body_ids: the free bodies, rods then payloads (the order of ``lin_dofs`` / ``ang_dofs``).
        stiffness / force_max: each cable's stiffness [N/m] / force clamp [N], (n_cables,).
        energy_scale: the energy scale of the instability check without the kinetic and cable energy of the
            start (the work of lifting the robot by its own size) [J]; motor_power: the most power the
            motors can inject [W].
    """

    rod_qadr: np.ndarray
    rod_body: np.ndarray
    pay_qadr: np.ndarray
    rod_mass: np.ndarray
    pay_mass: np.ndarray
    node_rod: np.ndarray
    node_sign: np.ndarray
    half_length: np.ndarray
    lin_dofs: np.ndarray
    ang_dofs: np.ndarray
    motor_act: np.ndarray
    motor_actadr: np.ndarray
    max_speed: np.ndarray
    rest_limits: np.ndarray
    nominal_rest: np.ndarray
    safe_tension: np.ndarray
    cable_act: np.ndarray
    acc_idx: np.ndarray
    cable_actadr: np.ndarray
    body_ids: np.ndarray
    stiffness: np.ndarray
    force_max: np.ndarray
    energy_scale: float
    motor_power: float


class Simulator:
    """One MuJoCo simulation of ``robot`` on ``terrain``.

    Args:
        robot: the tensegrity description.
        terrain: ground (default flat).
        world: gravity and numerical settings (default: :func:`~superball.physics.mjcf.default_world`, the
            robot's stable physics step; a given world's step is used as given).
        variant: heavy robot, dead motors, failed end caps.
        control_dt: control period [s] (default 0.1 = 10 Hz).
    """

    def __init__(self, robot: Tensegrity, terrain: Terrain | None = None, world: World | None = None,
                 variant: Variant | None = None, control_dt: float = 0.1):  # fmt: skip
        self.terrain, self.variant = terrain or Flat(), variant or Variant()
        self.world = world or default_world(robot)
        self._made_with = (robot, self.terrain, self.world, self.variant, control_dt)
        self.robot = robot
        if self.variant.mass_scale != 1.0:  # a heavier robot is another robot: checked like any description
            try:
                self.robot = validate(robot.scaled_mass(self.variant.mass_scale))
            except TensegrityError as e:
                raise UserError(f"mass scale {self.variant.mass_scale:g} (--mass-scale) makes {robot.name} "
                                f"implausible: {e}") from None  # fmt: skip
        self.control_dt = control_dt
        self.n_sub = substeps(control_dt, self.world.physics_dt)

        if self.world.accelerometer not in ACCELEROMETER_MODELS:
            raise UserError(f"World.accelerometer = {self.world.accelerometer!r}: allowed {ACCELEROMETER_MODELS}")
        self._acc_mean: np.ndarray | None = None  # mean accelerometer reading over the last control period
        try:
            self.spec = model_spec(robot, self.terrain, self.world, self.variant)
            self.model = self.spec.compile()
        except ValueError as e:
            raise UserError(f"MuJoCo could not compile the model of {robot.name} ({robot.source}): {e}") from None
        self.data = mujoco.MjData(self.model)
        self._resolve_ids()
        self.faces = faces(self.robot)
        self._face_idx = np.array([f.nodes for f in self.faces], dtype=int).reshape(-1, 3)
        self._down = np.array([0.0, 0.0, -1.0])
        self.state_index = extract.StateIndex.build(
            self._rod_qadr, self._rod_vadr, self._pay_qadr, self.payload_dofs, self._node_rod,
            self._node_sign * self._half[self._node_rod], np.concatenate([self._rod_mass, self._pay_mass]),
            self.cable_ends, self._k, self._c, self._force_max, self._actadr, self.nominal_rest, self.motor_index,
            self._face_idx, self._down)  # fmt: skip
        self._contact_names = (self._cap_geoms, frozenset(self.terrain_geoms))
        self.time = 0.0

    # ---- set-up ------------------------------------------------------------------
    def _resolve_ids(self) -> None:
        m, r = self.model, self.robot
        body = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, rod.name) for rod in r.rods]
        self._rod_body = np.array(body)
        self._rod_qadr = np.array([m.jnt_qposadr[m.body_jntadr[b]] for b in body])
        self._rod_vadr = np.array([m.jnt_dofadr[m.body_jntadr[b]] for b in body])
        pb = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, p.name) for p in r.payloads]
        self._pay_qadr = np.array([m.jnt_qposadr[m.body_jntadr[b]] for b in pb], dtype=int)
        self.payload_dofs = np.array([m.jnt_dofadr[m.body_jntadr[b]] for b in pb], dtype=int)
        idx = r.rod_node_index
        self._half = np.array([r.rod_length(rod) / 2 for rod in r.rods])
        self._node_rod = np.empty(r.n_nodes, int)
        self._node_sign = np.empty(r.n_nodes)
        self._node_rod[idx[:, 0]], self._node_sign[idx[:, 0]] = np.arange(len(r.rods)), -1.0
        self._node_rod[idx[:, 1]], self._node_sign[idx[:, 1]] = np.arange(len(r.rods)), 1.0
        self._rod_mass = np.array([rod.mass for rod in r.rods])
        free = np.concatenate([self._rod_vadr, self.payload_dofs]).astype(int)
        self._lin_dofs = (free[:, None] + np.arange(3)).ravel()
        self._ang_dofs = (free[:, None] + np.arange(3, 6)).ravel()
        self._pay_mass = np.array([p.mass for p in r.payloads])
        net = Net.of(r)
        self.cable_ends = net.ends
        self._k, self._c = net.stiffness, net.damping
        self._act = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, c.name) for c in r.cables])
        self._actadr = m.actuator_actadr[self._act]
        self._force_max = -m.actuator_forcerange[self._act, 0]
        self.motor_index = net.motor_index
        self.motor_names = tuple(r.cables[k].name for k in self.motor_index)
        self.nominal_rest = net.rest[self.motor_index]
        self.rest_limits = m.actuator_actrange[self._act[self.motor_index]].T.copy()  # (2, n_motors)
        self.max_speed = m.actuator_ctrlrange[self._act[self.motor_index], 1].copy()
        self._motor_act = self._act[self.motor_index]
        self._motor_actadr = self._actadr[self.motor_index]
        self._safe = np.array([r.cables[k].drive.safe_tension for k in self.motor_index], float)
        self._check_safe = bool(np.isfinite(self._safe).any())
        self._safe_min = float(self._safe.min()) if len(self._safe) else math.inf
        lags = np.array([r.cables[k].drive.lag for k in self.motor_index], float)
        #: per motor, the share of the gap to the commanded speed closed in one physics step (1: no lag)
        self._lag_gain = np.where(lags > 0, -np.expm1(-self.world.physics_dt / np.maximum(lags, 1e-12)), 1.0)
        self.lagged = bool((lags > 0).any())
        self._rate_cmd = np.zeros(len(self.motor_index))
        self._motor_power = float(
            sum(r.cables[k].drive.max_tension * r.cables[k].drive.max_speed for k in self.motor_index)
            * self.variant.motor_speed
        )
        self._body_ids = np.concatenate([self._rod_body, np.array(pb, dtype=int)]).astype(int)
        self._body_mass = m.body_mass[self._body_ids].copy()
        size = float(np.ptp(r.node_positions, axis=0).max())
        self._lift_energy = float(self._body_mass.sum() * np.linalg.norm(m.opt.gravity) * size)
        self.limits = SafeLimitRecord()
        self._energy_count = 0
        self.node_sites = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in r.node_names])
        acc = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"{n}_acc") for n in r.node_names]
        self._acc_adr = np.array([m.sensor_adr[i] for i in acc], dtype=int)
        self._acc_idx = (self._acc_adr[:, None] + np.arange(3)).ravel()
        # a control period's substeps: accelerometers and actuator forces (see _substeps)
        self._acc_buf = np.empty((self.n_sub, len(self._acc_idx)))
        self._force_buf = np.empty((self.n_sub, self.model.nu))
        # views of the data's arrays, bound once (each attribute read of MjData builds a new array object)
        d = self.data
        self._qpos, self._qvel, self._sens, self._aforce = d.qpos, d.qvel, d.sensordata, d.actuator_force
        self._act_state, self._ctrl = d.act, d.ctrl
        self._rest_lo, self._rest_hi, self._neg_speed = self.rest_limits[0], self.rest_limits[1], -self.max_speed
        #: every degree of freedom is a free body's linear or angular one, so a non-finite velocity shows in the speeds
        self._dofs_all_free = len(self._lin_dofs) + len(self._ang_dofs) == m.nv
        self._vabs = np.empty(m.nv)
        body6 = np.arange(m.nv).reshape(-1, 6) if m.nv % 6 == 0 else None
        in_order = body6 is not None and np.array_equal(np.sort(self._lin_dofs), body6[:, :3].ravel()) and (
            np.array_equal(np.sort(self._ang_dofs), body6[:, 3:].ravel()))  # fmt: skip
        self._free6 = self._vabs.reshape(-1, 6) if in_order else None
        cap = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{n}_cap"): n for n in r.node_names}
        self._cap_geoms = cap
        self.terrain_geoms = {
            i for i in range(m.ngeom) if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) or "").startswith("terrain")
        }

    @property
    def n_motors(self) -> int:
        return len(self.motor_index)

    def twin(self) -> Simulator:
        """A new simulator of the same robot, terrain, world, variant and control period (its own model and data)."""
        robot, terrain, world, variant, control_dt = self._made_with
        return Simulator(robot, terrain, world, variant, control_dt)

    @property
    def lag_gain(self) -> np.ndarray:
        """Per motor, the share of the gap to the commanded cable speed closed in one physics step (1: no lag),
        (n_motors,): each substep the speed becomes ``speed + lag_gain * (command - speed)`` (a copy)."""
        return self._lag_gain.copy()

    @property
    def start_speed(self) -> float:
        """The speed given at the last reset or placement [m/s]; the instability check allows bodies up to
        ``SPEED_LIMIT`` plus twice it."""
        return self._v0

    @property
    def layout(self) -> Layout:
        """The model's indices and constants (:class:`Layout`)."""
        return Layout(self._rod_qadr, self._rod_body, self._pay_qadr, self._rod_mass, self._pay_mass, self._node_rod,
                      self._node_sign, self._half, self._lin_dofs, self._ang_dofs, self._motor_act,
                      self._motor_actadr, self.max_speed, self.rest_limits, self.nominal_rest, self._safe, self._act,
                      self._acc_idx, self._actadr, self._body_ids, self._k, self._force_max, self._lift_energy,
                      self._motor_power)  # fmt: skip

    @property
    def down(self) -> np.ndarray:
        return np.array([0.0, 0.0, -1.0])

    # ---- reset ---------------------------------------------------------------------
    def default_face(self) -> int:
        """Resting face used when none is given (:func:`~superball.model.topology.resting_face`)."""
        return resting_face(self.robot)

    def face_rotation(self, face: int, yaw: float = 0.0) -> np.ndarray:
        """Rotation (3, 3) that puts ``face`` of the design geometry flat on the ground, then yaws [rad]."""
        n = face_normals(self.robot.node_positions, self.faces)[face]
        align, _ = Rotation.align_vectors([self.down], [n])
        rot = Rotation.from_rotvec([0, 0, yaw]) * align
        return rot.as_matrix()

    def reset(self, seed: int | None = None, face: int | str | None = None, orientation=None, yaw: float | str = 0.0,
              position=(0.0, 0.0), velocity=(0.0, 0.0, 0.0), height: float | None = None,
              settle: bool | None = None, settle_time: float = 2.0) -> SimState:  # fmt: skip
        """Place the robot and return its state.

        Args:
            seed: seeds the random choices (``face="random"``, ``yaw="random"``).
            face: resting face index, ``"random"`` (one of :func:`~superball.model.topology.stable_faces`)
                or None (:meth:`default_face`).
            orientation: (3, 3) rotation matrix or (w, x, y, z) quaternion of the design geometry;
                overrides ``face`` and ``yaw``.
            yaw: heading rotation about the vertical after placing the face [rad] or ``"random"``.
            position: (x, y) [m] of the centre of the design geometry; z is set so the lowest
                end cap touches the terrain, unless ``height`` [m] of the lowest cap is given.
            velocity: initial linear velocity of every body [m/s], (3,).
            settle: let the robot come to rest under gravity for ``settle_time`` [s] before t = 0
                (default: when the initial velocity is zero and no height is given).
        """
        rng = np.random.default_rng(seed)
        rot = self._initial_rotation(rng, face, orientation, yaw)
        centre = self.robot.node_positions.mean(axis=0)
        nodes = (self.robot.node_positions - centre) @ rot.T
        shift = np.zeros(3)
        shift[:2] = np.asarray(position, float)[:2]
        caps = self.robot.cap_radii
        ground = self.terrain.height(nodes[:, 0] + shift[0], nodes[:, 1] + shift[1])
        clearance = 1e-3 if height is None else height
        shift[2] = clearance - np.min(nodes[:, 2] - caps - ground)
        self._place(rot, shift, np.asarray(velocity, float))
        if settle is None:
            settle = not np.any(velocity) and height is None
        if settle:
            self._settle(settle_time)
        self.time = 0.0
        self._energy_baseline()  # the settled state is the start
        self.limits = SafeLimitRecord(float(self._safe.min()) if self._check_safe else None)
        self._acc_mean = None  # at rest: the reading of the current substep
        return self.state()

    def _initial_rotation(self, rng, face, orientation, yaw) -> np.ndarray:
        if orientation is not None:
            o = np.asarray(orientation, float)
            return o if o.shape == (3, 3) else Rotation.from_quat(o[[1, 2, 3, 0]]).as_matrix()
        if not self.faces:  # flat or collinear structure: keep the design orientation
            return Rotation.from_rotvec([0, 0, 0.0 if yaw == "random" else float(yaw)]).as_matrix()
        if face == "random":
            face = int(rng.choice(stable_faces(self.robot)))
        elif face is None:
            face = self.default_face()
        if not 0 <= int(face) < len(self.faces):
            raise UserError(f"face = {face}: allowed 0..{len(self.faces) - 1} or 'random'")
        if yaw == "random":
            yaw = float(rng.uniform(-np.pi, np.pi))
        return self.face_rotation(int(face), self.heading_yaw(int(face)) + float(yaw))

    def heading_yaw(self, face: int) -> float:
        """Yaw that points the rolling direction (towards the next ring face) along +x; 0 without a ring."""
        ring = self.robot.ring.faces if self.robot.ring else ()
        if face not in ring:
            return 0.0
        nxt = ring[(list(ring).index(face) + 1) % len(ring)]
        rot = self.face_rotation(face)
        p = self.robot.node_positions @ rot.T
        d = p[list(self.faces[nxt].nodes)].mean(axis=0) - p[list(self.faces[face].nodes)].mean(axis=0)
        return -math.atan2(d[1], d[0])

    def _place(self, rot: np.ndarray, shift: np.ndarray, velocity: np.ndarray) -> None:
        """Set qpos/qvel for the design geometry rotated by ``rot`` about its centre, then shifted."""
        m, d, r = self.model, self.data, self.robot
        mujoco.mj_resetData(m, d)
        centre = r.node_positions.mean(axis=0)
        nodes = (r.node_positions - centre) @ rot.T + shift
        idx = r.rod_node_index
        for k in range(len(r.rods)):
            a, b = nodes[idx[k, 0]], nodes[idx[k, 1]]
            q, v = self._rod_qadr[k], self._rod_vadr[k]
            d.qpos[q : q + 3] = (a + b) / 2
            d.qpos[q + 3 : q + 7] = rod_frame_quat(b - a)
            d.qvel[v : v + 3] = velocity
        for j, p in enumerate(r.payloads):
            q, v = self._pay_qadr[j], self.payload_dofs[j]
            d.qpos[q : q + 3] = (np.array(p.position) - centre) @ rot.T + shift
            d.qpos[q + 3 : q + 7] = Rotation.from_matrix(rot).as_quat()[[3, 0, 1, 2]]
            d.qvel[v : v + 3] = velocity
        d.act[self._actadr] = [r.cable_rest_length(c) for c in r.cables]
        self._rate_cmd = np.zeros(self.n_motors)
        mujoco.mj_forward(m, d)
        self._v0 = float(np.linalg.norm(velocity))
        self._warn0 = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        self._energy_baseline()

    def place(self, node_pos: np.ndarray, node_vel: np.ndarray, motor_rest: np.ndarray, time: float = 0.0,
              motor_rate: np.ndarray | None = None) -> SimState:  # fmt: skip
        """Put the robot into a measured state: each rod centred between its two end nodes and along them, moving
        as their velocities say (the spin about a rod's own axis, which end positions cannot show, is zero), with
        the motors' rest lengths ``motor_rest`` and every passive cable at its nominal rest length. This is how a
        state from a log (a robot's node positions, estimated or tracked) becomes a simulation's start.

        Args:
            node_pos: (n_nodes, 3) node positions [m]; node_vel: (n_nodes, 3) node velocities [m/s].
            motor_rest: (n_motors,) motor rest lengths [m], clipped to each motor's range.
            time: the simulation time to start from [s].
            motor_rate: (n_motors,) the motors' cable speeds [m/s] (rest-length rates; what lagged motors start
                from, clipped to their speed limits), or None: at rest.
        """
        r = self.robot
        if r.payloads:
            raise UserError(f"{r.name}: a state from node positions places the rods only; this robot has payloads "
                            f"({', '.join(p.name for p in r.payloads)}) whose poses the nodes do not give")  # fmt: skip
        pos, vel = np.asarray(node_pos, float), np.asarray(node_vel, float)
        rest = np.asarray(motor_rest, float)
        if pos.shape != (r.n_nodes, 3) or vel.shape != pos.shape or rest.shape != (self.n_motors,):
            raise UserError(f"a placed state needs ({r.n_nodes}, 3) node positions and velocities and "
                            f"{self.n_motors} motor rest lengths; got {pos.shape}, {vel.shape}, {rest.shape}")  # fmt: skip
        if not (np.isfinite(pos).all() and np.isfinite(vel).all() and np.isfinite(rest).all()):
            raise UserError("a placed state must be finite (node positions, velocities, rest lengths)")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        idx = r.rod_node_index
        quat, mat = np.empty(4), np.empty(9)
        for k in range(len(r.rods)):
            a, b = pos[idx[k, 0]], pos[idx[k, 1]]
            q, v = self._rod_qadr[k], self._rod_vadr[k]
            axis = b - a
            quat[:] = rod_frame_quat(axis)
            d.qpos[q : q + 3] = (a + b) / 2
            d.qpos[q + 3 : q + 7] = quat
            d.qvel[v : v + 3] = (vel[idx[k, 0]] + vel[idx[k, 1]]) / 2
            omega = np.cross(axis, vel[idx[k, 1]] - vel[idx[k, 0]]) / float(axis @ axis)
            mujoco.mju_quat2Mat(mat, quat)
            d.qvel[v + 3 : v + 6] = mat.reshape(3, 3).T @ omega  # a free joint's angular velocity: body frame
        d.act[self._actadr] = [r.cable_rest_length(c) for c in r.cables]
        d.act[self._motor_actadr] = np.clip(rest, self.rest_limits[0], self.rest_limits[1])
        d.time = time
        self._rate_cmd = np.zeros(self.n_motors)
        if motor_rate is not None:
            rate = np.asarray(motor_rate, float)
            if rate.shape != (self.n_motors,) or not np.isfinite(rate).all():
                raise UserError(f"a placed state needs {self.n_motors} finite motor rates; got shape {rate.shape}")
            d.ctrl[self._motor_act] = np.clip(rate, -self.max_speed, self.max_speed)
        mujoco.mj_forward(m, d)
        self.time, self._acc_mean, self._v0 = time, None, float(np.abs(vel).max())
        self._warn0 = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        self._energy_baseline()
        return self.state()

    def _settle(self, duration: float) -> None:
        """Come to rest: 3/4 of ``duration`` with strong extra damping on the bodies, then free."""
        self.data.ctrl[:] = 0.0
        self._rate_cmd = np.zeros(self.n_motors)
        damping = self.model.dof_damping.copy()
        heavy = np.concatenate([self._rod_mass, self._pay_mass])
        for adr, mass in zip(np.concatenate([self._rod_vadr, self.payload_dofs]), heavy):
            self.model.dof_damping[adr : adr + 3] += 20.0 * mass  # 50 ms velocity time constant
        n = max(1, round(duration / self.control_dt))
        try:
            for _ in range(n - n // 4):
                self._advance()
        finally:
            self.model.dof_damping[:] = damping
        for _ in range(n // 4):
            self._advance()

    # ---- snapshots -----------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        """The full simulation state (:class:`Snapshot`, read with :func:`mujoco.mj_getState`)."""
        state = np.empty(mujoco.mj_stateSize(self.model, SNAPSHOT_STATE))
        mujoco.mj_getState(self.model, self.data, state, SNAPSHOT_STATE)
        acc = None if self._acc_mean is None else self._acc_mean.copy()  # so the next observation is the same
        return Snapshot(state, self.time, acc)

    def restore(self, snap: Snapshot) -> SimState:
        """Put the simulation back into a :meth:`snapshot` (:func:`mujoco.mj_setState`); returns its state.
        The instability check restarts from it as after :meth:`reset` (at rest)."""
        size = mujoco.mj_stateSize(self.model, SNAPSHOT_STATE)
        if snap.mjstate.shape != (size,):
            raise UserError(
                f"snapshot of {snap.mjstate.size} state values does not fit {self.robot.name}'s model "
                f"({size} values): it was taken of another robot or variant"
            )
        d = self.data
        mujoco.mj_setState(self.model, d, snap.mjstate, SNAPSHOT_STATE)
        mujoco.mj_forward(self.model, d)
        self._acc_mean = None if snap.acc_mean is None else snap.acc_mean.copy()
        self.time = snap.time
        self._v0 = 0.0
        self._warn0 = int(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)
        self._energy_baseline()
        return self.state()

    # ---- stepping ------------------------------------------------------------------
    def step(self, targets: np.ndarray | None = None) -> SimState:
        """Advance one control period towards motor rest-length ``targets`` [m], (n_motors,).

        Each motor moves its rest length towards its target at up to its cable speed, within
        its stroke. ``None`` holds the current rest lengths.
        """
        self.advance(targets)
        return self.state()

    def advance(self, targets: np.ndarray | None = None) -> None:
        """Like :meth:`step` without building the state (fast path for rollouts)."""
        self.apply(targets)
        self._advance()
        self.time += self.control_dt

    def advance_peak(self, targets: np.ndarray | None = None) -> float:
        """Like :meth:`advance`, returning the largest cable tension of every physics substep [N].

        :meth:`peak_tension` after :meth:`advance` samples only the last substep; limit checks
        (stepwise search, feasibility in learning) need the true peak.
        """
        self.apply(targets)
        peak = self._substeps(peak=True)
        self.time += self.control_dt
        return peak

    def apply(self, targets: np.ndarray | None) -> None:
        """Set the motor rate controls that move the rest lengths towards ``targets`` [m] in one period."""
        if targets is not None:
            t = np.asarray(targets, float)
            if t.shape != (self.n_motors,) or not np.isfinite(t).all():
                raise UserError(f"targets must be {self.n_motors} finite rest lengths [m], got shape {t.shape}")
            t = np.minimum(np.maximum(t, self._rest_lo), self._rest_hi)
            rate = (t - self._act_state[self._motor_actadr]) / self.control_dt
            rate = np.minimum(np.maximum(rate, self._neg_speed), self.max_speed)
        else:
            rate = np.zeros(self.n_motors)
        if self.lagged:  # the motors' speeds (d.ctrl, so snapshots hold them) follow this command each substep
            self._rate_cmd = rate
        else:
            self._ctrl[self._motor_act] = rate

    def _advance(self) -> None:
        self._substeps(peak=False)

    def _substeps(self, peak: bool) -> float:
        """One control period of physics substeps: the accelerometer mean, the safe-limit record, the peak
        tension when ``peak`` [N] (else 0), then the instability check. Each substep only copies what these need
        (accelerometers, actuator forces) into the period's buffers; they are worked out once per period."""
        m, d = self.model, self.data
        mean = self.world.accelerometer == "mean"
        forces = peak or self._check_safe
        acc_buf, force_buf, acc_idx, sens, aforce = (
            self._acc_buf,
            self._force_buf,
            self._acc_idx,
            self._sens,
            self._aforce,
        )
        t0 = d.time
        if self.lagged:
            act, gain, cmd, ctrl = self._motor_act, self._lag_gain, self._rate_cmd, d.ctrl
            for i in range(self.n_sub):  # first-order lag: exact over the step for a command held through it
                ctrl[act] += gain * (cmd - ctrl[act])
                mujoco.mj_step(m, d)
                if mean:
                    acc_buf[i] = sens[acc_idx]
                if forces:
                    force_buf[i] = aforce
        elif mean and forces:  # the common case, without a branch per substep
            for i in range(self.n_sub):
                mujoco.mj_step(m, d)
                acc_buf[i] = sens[acc_idx]
                force_buf[i] = aforce
        else:
            for i in range(self.n_sub):
                mujoco.mj_step(m, d)
                if mean:
                    acc_buf[i] = sens[acc_idx]
                if forces:
                    force_buf[i] = aforce
        if mean:
            self._acc_mean = acc_buf.sum(axis=0) / self.n_sub  # row by row: the order of a running sum
        top = -float(force_buf[:, self._act].min()) if peak else 0.0
        if self._check_safe:
            self.record_safe(force_buf, t0)
        self.check_stable()
        return top

    def record_safe(self, force: np.ndarray, t0: float) -> None:
        """Add a control period's substeps to :attr:`limits`: actuator forces (n_sub, nu) [N]; ``t0``, MuJoCo's
        time before the period [s] (each substep adds the physics step to it, as MuJoCo does). The simulator calls
        it each period; :class:`~superball.physics.batch.BatchSimulator` calls it with the batch's forces."""
        if -force.min() <= self._safe_min:  # the common case: no cable above any limit
            return
        f = force[:, self._motor_act]  # (n_sub, n_motors): minus the motor cables' tensions
        below = f + self._safe  # < 0 where a cable pulls above its limit (exactly minus tension - limit)
        over = below.min(axis=1) < 0
        n = int(np.count_nonzero(over))
        if not n:
            return
        rec = self.limits
        rec.substeps_over += n
        if rec.holds(-f.min()):
            return  # on the ground the common case: nothing new to record
        rows = np.flatnonzero(over)
        k = below[rows].argmin(axis=1)  # each such substep's cable furthest above its limit
        dt = np.full(len(force), self.model.opt.timestep)
        dt[0] += t0
        now = self._time_base + (np.cumsum(dt)[rows] - self._t_base)  # MuJoCo's times, summed in its order
        if rec.first_at_s is None:
            rec.first_at_s = float(now[0])
        top = -f[rows, k]
        j = int(top.argmax())  # the first of the largest, as substep by substep
        if rec.largest_N is None or top[j] > rec.largest_N:
            rec.largest_N, rec.largest_at_s = float(top[j]), float(now[j])
            rec.largest_cable = self.motor_names[int(k[j])]

    # ---- energy --------------------------------------------------------------------
    def mechanical_energy(self) -> float:
        """Kinetic + gravitational + cable elastic energy [J] of the current state (contacts not counted)."""
        m, d = self.model, self.data
        mujoco.mj_energyVel(m, d)
        kinetic = float(d.energy[1])
        grav = -float(self._body_mass @ (d.xipos[self._body_ids] @ m.opt.gravity))
        return kinetic + grav + self._elastic_energy()

    def _elastic_energy(self) -> float:
        """Energy stored in the stretched cables [J], with the force clamp (work against a constant force beyond it)."""
        d, k, fmax = self.data, self._k, self._force_max
        stretch = np.maximum(d.actuator_length[self._act] - d.act[self._actadr], 0.0)
        x_clamp = fmax / k
        return float(np.where(stretch < x_clamp, 0.5 * k * stretch**2, fmax * (stretch - 0.5 * x_clamp)).sum())

    def _energy_due(self) -> bool:
        """Every ``ENERGY_EVERY``-th check (a blow-up grows for many periods; the speed limits run every period)."""
        self._energy_count += 1
        return self._energy_count % ENERGY_EVERY == 0

    def _energy_baseline(self) -> None:
        self._e0 = self.mechanical_energy()  # also fills data.energy[1], the kinetic energy
        self._t_base, self._time_base = float(self.data.time), self.time
        self._e_scale = float(self.data.energy[1]) + self._elastic_energy() + self._lift_energy  # + lifting by its size

    def energy_excess(self) -> float:
        """Mechanical energy above its start value plus the most the motors could have injected since,
        as a share of the robot's energy scale (> ``ENERGY_MARGIN``: unstable)."""
        injected = self._motor_power * (self.data.time - self._t_base)
        return (self.mechanical_energy() - self._e0 - injected) / self._e_scale

    def check_stable(self) -> None:
        """Raise :class:`SimulationUnstable` with advice when MuJoCo reset the state, a state is not finite, a
        body moves or spins faster than any robot can, or (every ``ENERGY_EVERY``-th call) the mechanical
        energy grew beyond what the motors could inject."""
        d = self.data
        vabs = np.abs(self._qvel, out=self._vabs)
        if self._free6 is not None:  # every body free, its 6 dofs in order: strided views, no copies
            speed, spin = self._free6[:, :3].max(), self._free6[:, 3:].max()
        else:
            speed, spin = vabs[self._lin_dofs].max(), vabs[self._ang_dofs].max()
        limit = SPEED_LIMIT + 2 * self._v0
        calm = speed <= limit and spin <= SPIN_LIMIT  # False for a non-finite speed too
        finite = math.isfinite(self._qpos.sum()) and (self._dofs_all_free or math.isfinite(self._qvel.sum()))
        if calm and finite and int(d.warning[_BADQACC].number) <= self._warn0:
            if not self._energy_due():
                return
            excess = self.energy_excess()
            if excess <= ENERGY_MARGIN:
                return
        reason = None
        if int(d.warning[_BADQACC].number) > self._warn0 or not (
            np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
        ):
            reason = "non-finite accelerations (MuJoCo reset the state)"
        elif speed > limit:
            reason = f"a body reached {speed:.3g} m/s (limit {limit:.3g})"
        elif spin > SPIN_LIMIT:
            reason = f"a body spins at {spin:.3g} rad/s (limit {SPIN_LIMIT:g})"
        elif calm:
            reason = (
                f"the mechanical energy grew {excess:.3g} x the robot's energy scale "
                f"({self._e_scale:.3g} J) beyond what the motors could inject"
            )
        if reason:
            raise self.unstable(reason, self.time + d.time)

    def unstable(self, reason: str, at: float) -> SimulationUnstable:
        """The error of an instability found at time ``at`` [s], for ``reason``, with advice."""
        w = self.world
        return SimulationUnstable(
            f"{self.robot.name} on {self.terrain.name}: simulation unstable at t = {at:.3f} s: "
            f"{reason}. Physics step {w.physics_dt * 1e3:g} ms, integrator {w.integrator}. "
            f"Try a smaller step (--physics-dt {w.physics_dt / 4:g}), the implicitfast integrator, "
            "softer contact (contact_timeconst >= 2 x step), or lower cable stiffness/damping."
        )

    # ---- state -----------------------------------------------------------------------
    def state(self) -> SimState:
        """The current full state (from qpos/qvel, so it is exact after a step), derived when read (:class:`SimState`)."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)  # positions of the current qpos (mj_step leaves them one step old)
        geoms = np.asarray(d.contact.geom)[: d.ncon].copy() if d.ncon else _NO_CONTACTS
        return self.state_from(self.time, d.qpos, d.qvel, d.xmat, d.act, d.ctrl, self.imu_acc(), geoms)

    def state_from(self, time: float, qpos: np.ndarray, qvel: np.ndarray, xmat: np.ndarray, act: np.ndarray,
                   ctrl: np.ndarray, imu_acc: np.ndarray, contact_geoms: np.ndarray | None = None) -> SimState:  # fmt: skip
        """A :class:`SimState` of this robot from MuJoCo's arrays of one world (copied): ``time`` [s], qpos (nq,),
        qvel (nv,), every body's rotation ``xmat`` (nbody, 9), act (na,), ctrl (nu,), the accelerometers
        (n_nodes, 3) [m/s^2] and the contacts' geom pairs (None: not recorded, and reading ``contacts`` says so)."""
        rmat = xmat[self._rod_body].reshape(-1, 3, 3)  # fancy indexing: a copy
        return SimState(time, qpos.copy(), qvel.copy(), rmat, act.copy(), contact_geoms, imu_acc, self.state_index,
                        self._contact_names, ctrl[self._motor_act])  # fmt: skip

    def imu_acc(self) -> np.ndarray:
        """End-cap accelerometer readings [m/s^2], (n_nodes, 3), see :class:`SimState`: the mean over
        the last control period (``World.accelerometer = "mean"``; right after a reset, the current
        substep's) or the last substep."""
        if self.world.accelerometer == "mean" and self._acc_mean is not None:
            return self._acc_mean.reshape(-1, 3).copy()
        return self.data.sensordata[self._acc_idx].reshape(-1, 3).copy()

    def com(self) -> np.ndarray:
        """Centre of mass [m], (3,), from qpos (cheap), as :attr:`SimState.com`."""
        return extract.com(self.state_index, self._qpos[None])[0]

    def peak_tension(self) -> float:
        """Largest cable tension of the last physics step [N] (the engine's clamped force)."""
        return float(-self.data.actuator_force[self._act].min())

    def current_bottom_face(self) -> int:
        """Bottom face of the current configuration, as :attr:`SimState.bottom_face`."""
        mujoco.mj_kinematics(self.model, self.data)
        return int(extract.bottom_face(self.state_index, self.data.site_xpos[self.node_sites][None])[0])
