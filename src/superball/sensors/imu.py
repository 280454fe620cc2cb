"""End-cap inertial sensors and motor encoders (§4.2.2, §5.2.2).

Every end cap carries an MPU6000-class IMU (accelerometer + gyro) and a magnetometer at its sensor
site, 0.1 m in from the strut end, in the strut's frame (z along the strut). Readings:

* accelerometer: specific force [m/s^2] (gravity included: +g up at rest), from MuJoCo's
  accelerometer sensor at the site, plus white noise and a constant per-sensor bias;
* gyro: angular velocity [rad/s] in the sensor frame, plus white noise and bias;
* magnetometer: the Earth field [uT] rotated into the sensor frame, plus white noise, a constant
  hard-iron offset per sensor, and an optional disturbance (a soft field that varies in space,
  like the steel in a lab floor).

The world frame is x = magnetic north (horizontal), z up. :func:`madgwick` turns the readings into
orientations with the Madgwick AHRS of the ``ahrs`` package, and :func:`bar_axes` gives each
strut's unit axis in the world from them (the measurement the UKF fuses, §5.2.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from superball.errors import UserError
from superball.extras import require


@dataclass(frozen=True)
class ImuModel:
    """IMU error model and rate (all SI, magnetometer in uT).

    Attributes:
        rate: sample rate [Hz] (100).
        acc_sigma / acc_bias: accelerometer white noise and per-sensor bias std [m/s^2].
        gyro_sigma / gyro_bias: gyro white noise and bias std [rad/s].
        mag_sigma / mag_bias: magnetometer white noise and hard-iron offset std [uT].
        field: Earth field in the world frame [uT] (north, 0, vertical; ~48 uT at 62 deg dip).
        disturbance: amplitude of a spatially varying field disturbance [uT] (0 = none).
        disturbance_scale: wavelength of that disturbance [m].
        latency: delay of each reading [s] (the log time is the sample time plus this).
    """

    rate: float = 100.0
    acc_sigma: float = 0.04
    acc_bias: float = 0.1
    gyro_sigma: float = 0.005
    gyro_bias: float = 0.01
    mag_sigma: float = 0.5
    mag_bias: float = 1.0
    field: tuple[float, float, float] = (22.5, 0.0, -42.5)
    disturbance: float = 0.0
    disturbance_scale: float = 5.0
    latency: float = 0.0

    def __post_init__(self):
        for name in ("rate", "acc_sigma", "acc_bias", "gyro_sigma", "gyro_bias", "mag_sigma", "mag_bias",
                     "disturbance", "disturbance_scale", "latency"):  # fmt: skip
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0 or (name in ("rate", "disturbance_scale") and v == 0):
                raise UserError(f"ImuModel.{name} = {v}: must be a finite number >= 0 (rate, scale > 0)")


class ImuArray:
    """The IMUs of all end caps of one simulator, with their fixed biases drawn from ``seed``.

    ``read()`` returns accelerometer (n, 3) [m/s^2], gyro (n, 3) [rad/s] and magnetometer (n, 3) [uT]
    for the current MuJoCo state; failed end caps (``failed``) read NaN."""

    def __init__(self, sim, model: ImuModel = ImuModel(), seed: int = 0, failed: tuple[str, ...] = ()):
        self.sim, self.model = sim, model
        m, names = sim.model, sim.robot.node_names
        unknown = set(failed) - set(names)
        if unknown:
            raise UserError(f"failed IMUs {sorted(unknown)}: not end caps of {sim.robot.name} (allowed {list(names)})")
        sid = lambda kind, n: mujoco.mj_name2id(m, kind, n)  # noqa: E731
        self._site = np.array([sid(mujoco.mjtObj.mjOBJ_SITE, f"{n}_sensor") for n in names])
        acc = [sid(mujoco.mjtObj.mjOBJ_SENSOR, f"{n}_acc") for n in names]
        gyr = [sid(mujoco.mjtObj.mjOBJ_SENSOR, f"{n}_gyro") for n in names]
        self._acc = np.array([m.sensor_adr[i] for i in acc])[:, None] + np.arange(3)
        self._gyr = np.array([m.sensor_adr[i] for i in gyr])[:, None] + np.arange(3)
        self.rng = np.random.default_rng(seed)
        n = len(names)
        self.acc_bias = self.rng.normal(0, model.acc_bias, (n, 3))
        self.gyro_bias = self.rng.normal(0, model.gyro_bias, (n, 3))
        self.mag_bias = self.rng.normal(0, model.mag_bias, (n, 3))
        self._phase = self.rng.uniform(0, 2 * np.pi, 3)
        self.failed = np.array([nm in failed for nm in names])

    def orientation(self) -> np.ndarray:
        """True sensor-frame orientations (n, 3, 3): columns = sensor axes in the world."""
        return self.sim.data.site_xmat[self._site].reshape(-1, 3, 3).copy()

    def site_positions(self) -> np.ndarray:
        """True sensor-site positions (n, 3) [m]."""
        return self.sim.data.site_xpos[self._site].copy()

    def field_at(self, p: np.ndarray) -> np.ndarray:
        """Magnetic field in the world [uT] at positions (n, 3)."""
        f = np.broadcast_to(np.asarray(self.model.field, float), p.shape).copy()
        if self.model.disturbance > 0:
            k = 2 * np.pi / self.model.disturbance_scale
            f += self.model.disturbance * np.sin(k * p[:, [1, 2, 0]] + self._phase)
        return f

    def read(self) -> dict[str, np.ndarray]:
        d, md = self.sim.data, self.model
        R = self.orientation()
        n = len(R)
        acc = d.sensordata[self._acc] + self.acc_bias + self.rng.normal(0, md.acc_sigma, (n, 3))
        gyro = d.sensordata[self._gyr] + self.gyro_bias + self.rng.normal(0, md.gyro_sigma, (n, 3))
        world = self.field_at(self.site_positions())
        mag = np.einsum("nji,nj->ni", R, world) + self.mag_bias + self.rng.normal(0, md.mag_sigma, (n, 3))
        for a in (acc, gyro, mag):
            a[self.failed] = np.nan
        return {"acc": acc, "gyro": gyro, "mag": mag}


def madgwick(t: np.ndarray, acc: np.ndarray, gyro: np.ndarray, mag: np.ndarray, gain: float = 0.1,
             q0: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """Madgwick MARG orientation of every IMU over a recording.

    Args:
        t: sample times [s], (T,); acc [m/s^2], gyro [rad/s], mag [uT]: (T, n, 3), NaN = no reading.
        gain: filter gain beta; q0: initial quaternions (n, 4) (w, x, y, z), default from the first
            accelerometer and magnetometer readings (the filter's own initial estimate).

    Returns: quaternions (T, n, 4), sensor frame -> world (x north, z up); NaN where never read.
    """
    T, n, _ = acc.shape
    out = np.full((T, n, 4), np.nan)
    for i in range(n):
        ok = np.isfinite(acc[:, i]).all(1) & np.isfinite(gyro[:, i]).all(1) & np.isfinite(mag[:, i]).all(1)
        if not ok.any():
            continue
        first = int(np.argmax(ok))
        filt = require("ahrs.filters", "estimation").Madgwick(gain=gain, frequency=100.0)
        q = triad(acc[first, i], mag[first, i]) if q0 is None else np.asarray(q0[i], float)
        last = t[first]
        for k in range(first, T):
            if ok[k]:
                dt = max(t[k] - last, 1e-4)
                g = gyro[k, i] if np.any(gyro[k, i]) else np.full(3, 1e-12)
                q = filt.updateMARG(q, g, acc[k, i], mag[k, i], dt=dt)
                last = t[k]
            out[k, i] = q
    return out


def triad(acc: np.ndarray, mag: np.ndarray) -> np.ndarray:
    """Orientation quaternion (w, x, y, z), sensor -> world (x north, z up), from one accelerometer
    [m/s^2] and magnetometer reading (the robot at rest): up = acc, west = up x field."""
    z = acc / np.linalg.norm(acc)
    y = np.cross(z, mag)
    y /= np.linalg.norm(y)
    R = np.vstack([np.cross(y, z), y, z])  # rows: world axes in the sensor frame = sensor -> world
    return Rotation.from_matrix(R).as_quat()[[3, 0, 1, 2]]


def bar_axes(quats: np.ndarray, rod_node_index: np.ndarray) -> np.ndarray:
    """World unit axes of every strut (n_rods, 3) from the IMU quaternions (n_nodes, 4): the sensor
    z axis, averaged over the strut's working IMUs (NaN when both failed). Points from the strut's
    first node to its second."""
    z = np.full((len(quats), 3), np.nan)
    ok = np.isfinite(quats).all(1)
    for i in np.nonzero(ok)[0]:
        z[i] = require("ahrs", "estimation").Quaternion(quats[i]).to_DCM()[:, 2]
    axes = np.nanmean(z[rod_node_index], axis=1) if ok.any() else np.full((len(rod_node_index), 3), np.nan)
    norm = np.linalg.norm(axes, axis=1, keepdims=True)
    return axes / norm


@dataclass(frozen=True)
class EncoderModel:
    """Motor encoders: cable reeled in [m] quantised to ``resolution`` [m], at ``rate`` [Hz]."""

    resolution: float = 1e-4
    rate: float = 10.0

    def read(self, motor_position: np.ndarray) -> np.ndarray:
        return np.round(np.asarray(motor_position, float) / self.resolution) * self.resolution
