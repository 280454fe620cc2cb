"""The plant: what the end-cap nodes drive. A :class:`Plant` takes each motor's position setpoint and gives each
end cap's readings; :class:`SimPlant` is the MuJoCo simulation, and a hardware driver replaces it by implementing
the same Protocol (docs/runtime.md).

Over the bus the plant process serves the end caps on internal keys that stand for the wire inside each end cap
(lossless, not ROS topics):

* ``superball/hw/<module>/setpoint`` (end cap -> plant): float64 little-endian, the position setpoint [m] of each
  motor the end cap carries (``robot.motors`` order), sent when it changes and every 0.5 s; the motor drives to it
  at up to its speed within its stroke;
* ``superball/hw/uwb`` (radios -> end caps, every ranging cycle): float64 little-endian rows ``[time, reporter,
  other, raw distance]`` of the cycle's ranges (modules: end caps in node order, then anchors);
* ``superball/hw/reading`` (plant -> end caps, every tick): float64 little-endian ``[time, acc (n_nodes x 3), gyro
  (n_nodes x 3), motor position (n_motors), velocity (n_motors), tension (n_motors)]`` (time [s] of the plant's clock,
  acceleration [m/s^2] and angular velocity [rad/s] in each sensor frame, position [m] reeled in from nominal,
  velocity [m/s], cable tension [N]); each end cap reads its own part.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from superball.model.structure import Tensegrity
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import terrain_from_spec
from superball.sensors.imu import ImuArray, ImuModel
from superball.sensors.uwb import UWBNetwork, default_anchors


def uwb_network(robot: Tensegrity, seed: int) -> UWBNetwork:
    """The simulated plant's UWB network: broadcast ranging at :data:`UWB_RATE` to the default eight anchors, its
    hardware (clocks, antenna offsets) drawn from ``seed`` (so an oracle estimator can rebuild its calibration)."""
    return UWBNetwork(robot.n_nodes, default_anchors(), rate=UWB_RATE, seed=seed)


SETPOINT_KEY = "superball/hw/{module}/setpoint"
UWB_KEY = "superball/hw/uwb"
#: the ranging cycle of the runtime's UWB network [Hz] (one fused estimate per cycle)
UWB_RATE = 10.0
READING_KEY = "superball/hw/reading"


@dataclass(frozen=True)
class Reading:
    """Every end cap's sensors at one time.

    Attributes:
        time: plant time [s].
        acc / gyro: (n_nodes, 3) accelerometer [m/s^2] (mean over the last tick) and gyro [rad/s], sensor frames.
        motor_position / motor_velocity / tension: (n_motors,) [m] reeled in from nominal, [m/s], cable tension [N].
    """

    time: float
    acc: np.ndarray
    gyro: np.ndarray
    motor_position: np.ndarray
    motor_velocity: np.ndarray
    tension: np.ndarray


@dataclass(frozen=True)
class Truth:
    """What only a simulated plant knows: node positions / velocities (n_nodes, 3) [m], [m/s], every cable's
    tension (n_cables,) [N] and the centre of mass (3,) [m]."""

    node_pos: np.ndarray
    node_vel: np.ndarray
    tension: np.ndarray
    com: np.ndarray


@runtime_checkable
class Plant(Protocol):
    """The robot's motors and sensors, as the end caps see them.

    Attributes:
        robot: the tensegrity.
        tick: the period the plant advances by per :meth:`advance` [s].
    """

    robot: Tensegrity
    tick: float

    def advance(self, setpoints: np.ndarray) -> Reading:
        """Drive each motor towards its position setpoint (n_motors,) [m] for one tick; return the readings."""

    def truth(self) -> Truth | None:
        """The true state (None for a robot, which has no such sensor)."""


class SimPlant:
    """The MuJoCo simulation as a plant: ticks of ``tick`` s (100 Hz), the motors' speed and stroke as the
    simulator models them, IMU noise scaled by ``imu_noise`` (0: exact readings; 1: :class:`ImuModel`)."""

    def __init__(self, robot: Tensegrity, terrain: str = "flat", tick: float = 0.01, seed: int = 0,
                 face: int | None = None, imu_noise: float = 0.0):  # fmt: skip
        self.robot, self.tick = robot, tick
        self.sim = Simulator(robot, terrain_from_spec(terrain), control_dt=tick)
        self.sim.reset(seed=seed, face=face)
        base = ImuModel()
        self.imu_noise = float(imu_noise)
        model = ImuModel(acc_sigma=base.acc_sigma * imu_noise, acc_bias=base.acc_bias * imu_noise,
                         gyro_sigma=base.gyro_sigma * imu_noise, gyro_bias=base.gyro_bias * imu_noise)  # fmt: skip
        self._imu = ImuArray(self.sim, model, seed=seed)
        self._last = self.sim.state().motor_position
        self.uwb = uwb_network(robot, seed)
        self._next_range = 0.0

    @property
    def time(self) -> float:
        return self.sim.time

    def read(self) -> Reading:
        s = self.sim.state()
        raw = self._imu.read()
        acc = np.asarray(s.imu_acc, float)
        if self.imu_noise:  # the tick's mean specific force with the model's bias and white noise
            acc = acc + self._imu.acc_bias + self._imu.rng.normal(0, self._imu.model.acc_sigma, acc.shape)
        pos = s.motor_position
        vel = (pos - self._last) / self.tick
        self._last = pos
        tension = s.cable_tension[self.sim.motor_index]
        return Reading(s.time, acc, raw["gyro"], pos, vel, tension)

    def advance(self, setpoints: np.ndarray) -> Reading:
        self.sim.advance(self.sim.nominal_rest - np.asarray(setpoints, float))
        return self.read()

    def ranging(self) -> np.ndarray | None:
        """The ranges [[time, reporter, other, m], ...] of a cycle due at the current time, else None."""
        if self.sim.time + 1e-9 < self._next_range:
            return None
        self._next_range += 1.0 / self.uwb.rate
        rows = [[r.t, r.reporter, r.other, r.m] for r in self.uwb.measure(self.sim.time, self._imu.site_positions())]
        return np.array(rows, float).reshape(-1, 4)

    def truth(self) -> Truth:
        s = self.sim.state()
        return Truth(s.node_pos, s.node_vel, s.cable_tension, s.com)


def pack_reading(r: Reading) -> bytes:
    """``r`` for the wire (module docstring)."""
    parts: list[np.ndarray] = [np.array([r.time]), r.acc.ravel(), r.gyro.ravel(), r.motor_position,
                               r.motor_velocity, r.tension]  # fmt: skip
    return np.concatenate(parts).astype("<f8").tobytes()


def unpack_reading(data: bytes, k: int, motors: list[int], n_motors: int) -> tuple[float, np.ndarray, np.ndarray,
                                                                                    np.ndarray]:  # fmt: skip
    """End cap ``k``'s part of a reading: (time [s], acc (3,), gyro (3,), (len(motors), 3) = position, velocity,
    tension of its motors ``motors``); ValueError if the payload has another size."""
    a = np.frombuffer(data, "<f8")
    n = (len(a) - 1 - 3 * n_motors) // 6
    if n <= k or len(a) != 1 + 6 * n + 3 * n_motors:
        raise ValueError(f"reading of {len(a)} values does not fit {n_motors} motors and end cap {k}")
    acc, gyro = a[1 + 3 * k : 4 + 3 * k], a[1 + 3 * n + 3 * k : 4 + 3 * n + 3 * k]
    mot = a[1 + 6 * n :].reshape(3, n_motors)[:, motors].T
    return float(a[0]), acc.copy(), gyro.copy(), mot.copy()
