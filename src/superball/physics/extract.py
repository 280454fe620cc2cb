"""A robot's state from MuJoCo's raw arrays, over an array of worlds.

One implementation for one simulation (:class:`~superball.physics.mujoco_sim.SimState`, a batch of one)
and many (:class:`~superball.physics.batch.BatchSimulator`), so the two are equal by construction. Every
function takes arrays with a leading world axis ``n`` and returns one row per world; :class:`StateIndex`
holds the model's addresses, precomputed as index arrays so that each quantity costs a few NumPy calls.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superball.model.topology import BottomFace


@dataclass(frozen=True, eq=False)
class StateIndex:
    """Where a robot's quantities sit in its MuJoCo arrays, and the constants that turn them into a state.

    Attributes:
        body_qidx: qpos indices of every free body's position, rods then payloads, (n_bodies, 3).
        pay_vidx: qvel indices of each payload's linear velocity, (n_payloads, 3).
        node_rod: each end cap's rod, (n_nodes,); arm: its signed half rod length [m], (n_nodes, 1).
        node_qidx: qpos indices of each end cap's rod centre, (n_nodes, 3).
        node_vidx / node_widx: qvel indices of each end cap's rod's linear / angular velocity, (n_nodes, 3).
        node_axes: indices into a flattened (n_rods, 3, 3) rotation array of each end cap's rod's x, y and z
            axes, (3, n_nodes, 3).
        mass: rods then payloads [kg], (n_bodies,); weights: each one's share of the total, (n_bodies,).
        cable_ends: each cable's two points (end caps, then payloads), (n_cables, 2); cable_diff: the matrix
            that takes the second minus the first, (n_cables, n_points).
        stiffness / damping / force_max: per cable [N/m] / [N s/m] / [N], (n_cables,).
        actadr: each cable's rest length in ``act``, (n_cables,).
        nominal_rest / motor_index: each motor cable's nominal rest length [m] and its cable, (n_motors,).
        faces: the bottom-face test of the robot's triangular faces (:class:`~superball.model.topology.BottomFace`).
    """

    body_qidx: np.ndarray
    pay_vidx: np.ndarray
    node_rod: np.ndarray
    arm: np.ndarray
    node_qidx: np.ndarray
    node_vidx: np.ndarray
    node_widx: np.ndarray
    node_axes: np.ndarray
    mass: np.ndarray
    weights: np.ndarray
    cable_ends: np.ndarray
    cable_diff: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    force_max: np.ndarray
    actadr: np.ndarray
    nominal_rest: np.ndarray
    motor_index: np.ndarray
    faces: BottomFace

    @classmethod
    def build(cls, rod_qadr, rod_vadr, pay_qadr, pay_vadr, node_rod, node_arm, mass, cable_ends, stiffness, damping,
              force_max, actadr, nominal_rest, motor_index, face_idx, down) -> StateIndex:  # fmt: skip
        """From each free joint's qpos / qvel address and the per-node, per-cable constants."""
        three = np.arange(3)
        rod_qadr, pay_qadr = np.asarray(rod_qadr, int), np.asarray(pay_qadr, int)
        rod_vadr, pay_vadr = np.asarray(rod_vadr, int), np.asarray(pay_vadr, int)
        node_rod = np.asarray(node_rod, int)
        ends = np.asarray(cable_ends, int).reshape(-1, 2)
        diff = np.zeros((len(ends), len(node_rod) + len(pay_qadr)))
        np.add.at(diff, (np.arange(len(ends)), ends[:, 1]), 1.0)
        np.add.at(diff, (np.arange(len(ends)), ends[:, 0]), -1.0)
        return cls(
            body_qidx=np.concatenate([rod_qadr, pay_qadr])[:, None] + three,
            pay_vidx=pay_vadr[:, None] + three,
            node_rod=node_rod,
            arm=np.asarray(node_arm, float).reshape(-1, 1),
            node_qidx=rod_qadr[node_rod][:, None] + three,
            node_vidx=rod_vadr[node_rod][:, None] + three,
            node_widx=rod_vadr[node_rod][:, None] + three + 3,
            node_axes=np.stack([9 * node_rod[:, None] + 3 * three + k for k in range(3)]),
            mass=np.asarray(mass, float),
            weights=np.asarray(mass, float) / np.sum(mass),
            cable_ends=ends,
            cable_diff=diff,
            stiffness=np.asarray(stiffness, float),
            damping=np.asarray(damping, float),
            force_max=np.asarray(force_max, float),
            actadr=np.asarray(actadr, int),
            nominal_rest=np.asarray(nominal_rest, float),
            motor_index=np.asarray(motor_index, int),
            faces=BottomFace.of(face_idx, len(node_rod), down),
        )

    @property
    def n_payloads(self) -> int:
        return len(self.pay_vidx)


def com(ix: StateIndex, qpos: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Centre of mass [m], (n, 3), of qpos (n, nq); ``weights``: each world's body masses over their sum,
    (n, n_bodies) (default the index's, :attr:`StateIndex.weights`)."""
    w = ix.weights[None] if weights is None else weights
    return (w[:, :, None] * qpos[:, ix.body_qidx]).sum(axis=1)  # summed body by body, whatever n is


def node_pos(ix: StateIndex, qpos: np.ndarray, rmat: np.ndarray) -> np.ndarray:
    """End-cap positions [m], (n, n_nodes, 3), of qpos (n, nq) and the rods' rotations (n, n_rods, 3, 3)."""
    return qpos[:, ix.node_qidx] + ix.arm * rmat.reshape(len(rmat), -1)[:, ix.node_axes[2]]


def node_vel(ix: StateIndex, qvel: np.ndarray, rmat: np.ndarray) -> np.ndarray:
    """End-cap velocities [m/s], (n, n_nodes, 3): each rod's centre velocity plus its angular velocity (local
    frame in a free joint's qvel) crossed with the arm along the rod's axis."""
    w = qvel[:, ix.node_widx]  # (n, n_nodes, 3): each node's rod's angular velocity, local frame
    flat = rmat.reshape(len(rmat), -1)
    x, y = flat[:, ix.node_axes[0]], flat[:, ix.node_axes[1]]  # (n, n_nodes, 3): the rods' frame axes
    return qvel[:, ix.node_vidx] + ix.arm * (w[:, :, 1:2] * x - w[:, :, 0:1] * y)


def cables(ix: StateIndex, qpos: np.ndarray, qvel: np.ndarray, rmat: np.ndarray, act: np.ndarray,
           nodes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Each cable's length [m] and tension [N], (n, n_cables) each: stiffness times stretch beyond the rest
    length plus damping times the lengthening rate, clamped to [0, force_max] (pull only). ``nodes``: the end-cap
    positions when already known."""
    pts = node_pos(ix, qpos, rmat) if nodes is None else nodes
    vel = node_vel(ix, qvel, rmat)
    if ix.n_payloads:
        pts = np.concatenate([pts, qpos[:, ix.body_qidx[-ix.n_payloads :]]], axis=1)
        vel = np.concatenate([vel, qvel[:, ix.pay_vidx]], axis=1)
    n, m = pts.shape[:2]
    both = np.concatenate([pts, vel], axis=2).transpose(1, 0, 2).reshape(m, 6 * n)  # (points, n x 6)
    ends = (ix.cable_diff @ both).reshape(-1, n, 6).transpose(1, 0, 2)  # one 2-D product: every cable's b - a
    delta, dv = ends[:, :, :3], ends[:, :, 3:]
    length = np.sqrt((delta * delta).sum(axis=2))
    rate = (delta * dv).sum(axis=2) / length
    force = ix.stiffness * (length - act[:, ix.actadr]) + ix.damping * rate
    return length, np.minimum(np.maximum(force, 0.0), ix.force_max)


def bottom_face(ix: StateIndex, nodes: np.ndarray) -> np.ndarray:
    """Index of the face whose outward normal points most along gravity, (n,), for end-cap positions
    (n, n_nodes, 3) [m] (:class:`~superball.model.topology.BottomFace`); -1 without faces."""
    return ix.faces(nodes)


def motor_position(ix: StateIndex, act: np.ndarray) -> np.ndarray:
    """Cable reeled in by each motor relative to nominal [m], (n, n_motors), of the activations (n, na)."""
    return ix.nominal_rest - act[:, ix.actadr[ix.motor_index]]
