"""Observations of the learned policies and the Gymnasium environment (§6.3.3), from a ``SimState``.

Modes (REFERENCE §4):

* ``"full"``: motor positions [m] (cable reeled in, n_motors), then for every end cap the
  elevation [rad] and the rotation (azimuth) [rad] of its bar axis, as an accelerometer and a
  magnetometer give them: n_motors + 2 n_nodes values (36 for v1).
* ``"limited"``: the acceleration along the bar axis of every end-cap accelerometer [m/s^2]
  (specific force, gravity included): n_nodes values (12 for v1).
"""

from __future__ import annotations

import numpy as np

from superball.choices import OBS_MODES, ObsMode
from superball.errors import UserError

#: Accelerometer range [m/s^2] (MPU6000, +-16 g, §4.2.2).
ACC_RANGE = 16 * 9.81


def observation_bounds(robot, obs_mode: str) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the observation of ``obs_mode`` for ``robot`` (see the module docstring)."""
    n = robot.n_nodes
    if obs_mode == ObsMode.FULL:
        stroke = np.array([c.drive.stroke for c in robot.motors])
        ext = np.array([c.drive.extension for c in robot.motors])
        low = np.concatenate([-ext, np.full(n, -np.pi / 2), np.full(n, -np.pi)])
        high = np.concatenate([stroke, np.full(n, np.pi / 2), np.full(n, np.pi)])
    elif obs_mode == ObsMode.LIMITED:  # the MPU6000 accelerometer range is +-16 g
        low, high = np.full(n, -ACC_RANGE), np.full(n, ACC_RANGE)
    else:
        raise UserError(f"obs_mode = {obs_mode!r}: allowed {OBS_MODES}")
    return low.astype(np.float32), high.astype(np.float32)


def observation_range(robot, obs_mode: str) -> np.ndarray:
    """The range of each observation that training and input noise are a share of (\"10 % of range\").

    ``full``: the motor stroke [m] and the angle ranges [rad] (the observation bounds). ``limited``:
    2 g, the span of a bar-axis reading over all orientations at rest (-g..+g), not the
    accelerometer's +-16 g full scale: 10 % of 32 g would be 3 g of noise on a 1 g signal.
    """
    if obs_mode == ObsMode.LIMITED:
        return np.full(robot.n_nodes, 2 * 9.81)
    low, high = observation_bounds(robot, obs_mode)
    return (high - low).astype(float)


def observe(robot, state, obs_mode: str, bounds: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The observation of a ``SimState`` (float32), clipped to ``bounds``; the same for the Gymnasium
    environment, MDGPS training and a learned policy running as a controller (:func:`observe_batch` of one)."""
    if obs_mode == ObsMode.LIMITED:  # only the accelerometers are read
        return observe_batch(robot, None, None, state.imu_acc[None], obs_mode, bounds)[0]
    return observe_batch(robot, state.node_pos[None], state.motor_position[None], None, obs_mode, bounds)[0]


def observe_batch(robot, node_pos: np.ndarray | None, motor_position: np.ndarray | None, imu_acc: np.ndarray | None,
                  obs_mode: str, bounds: tuple[np.ndarray, np.ndarray]) -> np.ndarray:  # fmt: skip
    """The observations of n states at once (float32, (n, d)), the one implementation :func:`observe` uses.

    Args:
        node_pos: end-cap positions [m], (n, n_nodes, 3); motor_position: [m], (n, n_motors) (``full`` reads these);
        imu_acc: accelerometer readings [m/s^2], (n, n_nodes, 3) (``limited`` reads these).
    """
    if obs_mode == ObsMode.LIMITED:
        if imu_acc is None:
            raise UserError("observe_batch: the limited observation needs imu_acc")
        return np.minimum(np.maximum(imu_acc[:, :, 2], bounds[0]), bounds[1]).astype(np.float32)
    if obs_mode != ObsMode.FULL:
        raise UserError(f"obs_mode = {obs_mode!r}: allowed {OBS_MODES}")
    if node_pos is None or motor_position is None:
        raise UserError("observe_batch: the full observation needs node_pos and motor_position")
    axis = node_pos - node_pos[:, robot.other_end]  # each bar's axis, pointing to the end cap
    axis /= np.sqrt((axis * axis).sum(axis=2, keepdims=True))
    elevation = np.arcsin(np.minimum(np.maximum(axis[:, :, 2], -1.0), 1.0))
    rotation = np.arctan2(axis[:, :, 1], axis[:, :, 0])
    obs = np.concatenate([motor_position, elevation, rotation], axis=1)
    return np.minimum(np.maximum(obs, bounds[0]), bounds[1]).astype(np.float32)
