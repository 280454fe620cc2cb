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
orientations with Madgwick's AHRS (as the ``ahrs`` package writes it, vectorised over the IMUs), and :func:`bar_axes` gives each
strut's unit axis in the world from them (the measurement the UKF fuses, §5.2.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from superball.choices import SPRING_BACKENDS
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
             q0: np.ndarray | None = None, backend: str = "numpy") -> np.ndarray:  # fmt: skip
    """Madgwick MARG orientation of every IMU over a recording, all IMUs of a sample in one vectorised update.

    The update is Madgwick's gradient-descent MARG filter as the ``ahrs`` package (0.4) writes it
    (``ahrs.filters.Madgwick.updateMARG``, its IMU-only update where a magnetometer reads exactly zero), term for
    term, so the orientations equal that package's to rounding (tested to 1e-9), with one exception: where the
    gradient is round-off (:data:`GRADIENT_ROUNDOFF`; the first sample after a TRIAD start), ahrs steps
    gain x dt in an arbitrary direction and this filter makes no step. (Where the magnetometer reads exactly zero,
    ahrs's ``updateMARG`` calls its IMU-only update without the time step, which then takes 1 / frequency; this
    filter uses the time step.) An IMU's filter starts at its first sample with every reading, steps by the time
    since its last such sample (at least 0.1 ms), and holds its orientation over samples with a missing reading.

    Args:
        t: sample times [s], (T,); acc [m/s^2], gyro [rad/s], mag [uT]: (T, n, 3), NaN = no reading.
        gain: filter gain beta; q0: initial quaternions (n, 4) (w, x, y, z), default from the first
            accelerometer and magnetometer readings (the filter's own initial estimate).
        backend: one of :data:`MADGWICK_BACKENDS`; both give the same orientations to rounding.

    Returns: quaternions (T, n, 4), sensor frame -> world (x north, z up); NaN where never read.
    """
    if backend not in MADGWICK_BACKENDS:
        raise UserError(f"madgwick backend = {backend!r}: allowed {', '.join(MADGWICK_BACKENDS)}")
    T, n, _ = acc.shape
    if T == 0:
        return np.full((0, n, 4), np.nan)
    ok = np.isfinite(acc).all(2) & np.isfinite(gyro).all(2) & np.isfinite(mag).all(2)  # (T, n)
    first = np.where(ok.any(axis=0), np.argmax(ok, axis=0), T)  # each IMU's first sample with every reading
    start = np.zeros((n, 4))
    for i in np.flatnonzero(first < T):
        start[i] = triad(acc[first[i], i], mag[first[i], i]) if q0 is None else np.asarray(q0[i], float)
    g = np.where(ok[..., None], gyro, 1.0)
    g = np.where((g == 0.0).all(axis=2, keepdims=True), 1e-12, g)  # a gyro reading exactly zero: still corrected
    a, m = np.where(ok[..., None], acc, 1.0), np.where(ok[..., None], mag, 1.0)  # lost readings: not used
    if backend == "jax":
        jax = require("jax", "learning")
        with jax.enable_x64(True):
            out = np.asarray(_jax_scan()(np.asarray(t, float), a, g, m, ok, first, start, float(gain)))
    else:
        out = np.full((T, n, 4), np.nan)
        q, last = start.copy(), np.zeros(n)
        for k in range(T):
            now = ok[k]
            new = now & (first == k)
            last[new] = t[k]
            if now.any():
                q[now] = _marg_update(np, q[now], g[k, now], a[k, now], m[k, now], np.maximum(t[k] - last[now], 1e-4),
                                      gain)  # fmt: skip
                last[now] = t[k]
            out[k, first <= k] = q[first <= k]
    return out


#: array backends of :func:`madgwick`: ``jax`` = one compiled scan over the samples (the default of the UKF's
#: settings), ``numpy`` = a loop over the samples
MADGWICK_BACKENDS = SPRING_BACKENDS
_JIT: dict = {}


def _jax_scan():
    """The Madgwick filter over a whole recording as one jitted ``lax.scan`` (compiled once per shape)."""
    if "scan" not in _JIT:
        jax = require("jax", "learning")
        jnp = require("jax.numpy", "learning")

        def run(t, acc, gyro, mag, ok, first, start, gain):
            def body(carry, k):
                q, last = carry
                now = ok[k]
                last = jnp.where(now & (first == k), t[k], last)
                new_q = _marg_update(jnp, q, gyro[k], acc[k], mag[k], jnp.maximum(t[k] - last, 1e-4), gain)
                q = jnp.where(now[:, None], new_q, q)
                last = jnp.where(now, t[k], last)
                return (q, last), jnp.where((first <= k)[:, None], q, jnp.nan)

            _, out = jax.lax.scan(body, (start, jnp.zeros(start.shape[0])), jnp.arange(t.shape[0]))
            return out

        _JIT["scan"] = jax.jit(run)
    return _JIT["scan"]


#: |J^T f| below which the Madgwick gradient is round-off (f and J are of order 1; a real misfit of 1e-6 rad
#: gives ~1e-6): :func:`madgwick` makes no correction step then
GRADIENT_ROUNDOFF = 1e-12


def _marg_update(xp, q, gyr, acc, mag, dt, gain: float):
    """One Madgwick MARG step of m filters: quaternions (m, 4), readings (m, 3), steps dt [s] (m,), with the array
    module ``xp`` (NumPy, or ``jax.numpy`` inside the compiled scan). Written on the components, (m,) arrays, in
    ahrs's order of operations."""
    q = q / xp.sqrt((q * q).sum(axis=1))[:, None]  # ahrs.Quaternion(q) normalises its input
    w, x, y, z = q.T
    gx, gy, gz = gyr.T
    qdot = 0.5 * xp.stack([-x * gx - y * gy - z * gz, w * gx + y * gz - z * gy,
                           w * gy - x * gz + z * gx, w * gz + x * gy - y * gx])  # (eq. 12), (4, m)  # fmt: skip
    a_norm, m_norm = xp.sqrt((acc * acc).sum(axis=1)), xp.sqrt((mag * mag).sum(axis=1))
    use_mag = m_norm > 0  # else the IMU-only update: the accelerometer rows of f and J
    ax, ay, az = (acc / xp.where(a_norm > 0, a_norm, 1.0)[:, None]).T
    mx, my, mz = xp.where(use_mag[:, None], mag / xp.where(use_mag, m_norm, 1.0)[:, None], 0.0).T
    # h = q (0, m) q*  (eq. 45): first (0, m) q*, then q times it
    pw = mx * x + my * y + mz * z
    px = mx * w - my * z + mz * y
    py = mx * z + my * w - mz * x
    pz = -mx * y + my * x + mz * w
    h1 = w * px + x * pw + y * pz - z * py
    h2 = w * py - x * pz + y * pw + z * px
    bx, bz = xp.sqrt(h1 * h1 + h2 * h2), w * pz + x * py - y * px + z * pw  # (eq. 46)
    f0, f1, f2 = 2.0 * (x * z - w * y) - ax, 2.0 * (w * x + y * z) - ay, 2.0 * (0.5 - x**2 - y**2) - az
    f3 = xp.where(use_mag, 2.0 * bx * (0.5 - y**2 - z**2) + 2.0 * bz * (x * z - w * y) - mx, 0.0)
    f4 = xp.where(use_mag, 2.0 * bx * (x * y - w * z) + 2.0 * bz * (w * x + y * z) - my, 0.0)
    f5 = xp.where(use_mag, 2.0 * bx * (w * y + x * z) + 2.0 * bz * (0.5 - x**2 - y**2) - mz, 0.0)  # (eq. 31)
    # J^T f with the Jacobian of eq. 32
    grad = xp.stack([
        -2.0 * y * f0 + 2.0 * x * f1 - 2.0 * bz * y * f3 + (-2.0 * bx * z + 2.0 * bz * x) * f4 + 2.0 * bx * y * f5,
        2.0 * z * f0 + 2.0 * w * f1 - 4.0 * x * f2 + 2.0 * bz * z * f3 + (2.0 * bx * y + 2.0 * bz * w) * f4
        + (2.0 * bx * z - 4.0 * bz * x) * f5,
        -2.0 * w * f0 + 2.0 * z * f1 - 4.0 * y * f2 + (-4.0 * bx * y - 2.0 * bz * w) * f3
        + (2.0 * bx * x + 2.0 * bz * z) * f4 + (2.0 * bx * w - 4.0 * bz * y) * f5,
        2.0 * x * f0 + 2.0 * y * f1 + (-4.0 * bx * z + 2.0 * bz * x) * f3 + (-2.0 * bx * w + 2.0 * bz * y) * f4
        + 2.0 * bx * x * f5,
    ])  # (eq. 34), (4, m)  # fmt: skip
    g_norm = xp.sqrt((grad * grad).sum(axis=0))
    f_norm = f0 * f0 + f1 * f1 + f2 * f2 + f3 * f3 + f4 * f4 + f5 * f5
    # a gradient at round-off (a start from TRIAD fits acc and mag exactly) has no direction: ahrs normalises it to
    # an arbitrary one and steps gain x dt along it; here the correction is skipped
    step = (a_norm > 0) & (f_norm > 0) & (g_norm > GRADIENT_ROUNDOFF)
    qdot = qdot - xp.where(step, gain * grad / xp.where(step, g_norm, 1.0), 0.0)  # (eq. 33)
    q_new = q + (qdot * dt).T  # (eq. 13)
    return q_new / xp.sqrt((q_new * q_new).sum(axis=1))[:, None]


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
    w, x, y, zz = (quats[ok] / np.linalg.norm(quats[ok], axis=1, keepdims=True)).T  # as ahrs.Quaternion normalises
    z[ok] = np.stack([2.0 * (x * zz + w * y), 2.0 * (y * zz - w * x), 1.0 - 2.0 * (x**2 + y**2)], axis=1)  # DCM[:, 2]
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
