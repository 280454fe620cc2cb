"""Vectorised spring-net of a tensegrity (§5.2.1): nodes joined by pull-only cables and stiff bars.

Built from the same :class:`~superball.model.Tensegrity` as MuJoCo and the Euler–Lagrange model.
This module holds the statics used by the safety layer (§6.3.3): the equilibrium of the net for any
vector of cable rest lengths, free-floating (no gravity, no ground: the thesis's check) or resting on flat
ground under gravity (:class:`Support`), solved for a whole batch at once by Newton iterations with a
backtracking line search on the potential energy

    E(X) = sum_cables k/2 max(L - L0, 0)^2 + sum_bars k_bar/2 (L - L_bar)^2
           [+ sum_nodes m g z + k_ground/2 max(r - z, 0)^2  on the ground],

with the exact gradient and Hessian (a taut spring of length L and unit vector u has the 3x3
stiffness k [(1 - L0/L) I + (L0/L) u u^T]). Bars are springs 10^4 times stiffer than the stiffest
cable, so a bar shortens by ~1e-4 of a cable's stretch; the six rigid-body modes are removed by a
tiny diagonal shift of the Hessian. On the ground each rod's mass is split over its two end caps (exact for
the statics of a rigid rod whose centre of mass is its middle), and each end-cap sphere of radius r bears
on the plane z = 0 through a unilateral spring as stiff as a bar: frictionless support, so the tensions are
those of the unique equilibrium in which the ground pushes only normally (with friction the static problem
is indeterminate; the ground pins the contacts where they landed). Payload-free structures only (the safety
layer's robots).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from superball.errors import UserError
from superball.model.net import Net
from superball.model.structure import Tensegrity

BAR_STIFFNESS_RATIO = 1e4
G = 9.81
#: An end cap held on the ground (``equilibrium(hold=...)``) is lifting off once the ground bears less than this
#: share of its weight: the structure balances on an edge of its support and tips at any disturbance.
LIFT_OFF = 1e-3


@dataclass(frozen=True)
class Support:
    """Flat, frictionless ground at z = 0 under gravity for :meth:`SpringNet.equilibrium`.

    Attributes:
        gravity: gravitational acceleration [m/s^2] (down = -z).
    """

    gravity: float = G


@dataclass(frozen=True)
class Equilibrium:
    """Batched statics result (B configurations).

    Attributes:
        nodes: node positions [m], (B, n_nodes, 3).
        tension: cable tensions [N], (B, n_cables).
        residual: largest force imbalance at a node [N], (B,).
        converged: residual below the tolerance, (B,).
        iterations: Newton iterations used.
    """

    nodes: np.ndarray
    tension: np.ndarray
    residual: np.ndarray
    converged: np.ndarray
    iterations: int


@dataclass(frozen=True)
class Resting:
    """Batched statics on the ground: each of M (configuration, face) pairs a configuration can rest on.

    Attributes:
        config: index of the configuration, (M,); face: the support polygon's nodes, M tuples.
        equilibrium: the equilibrium on the ground of each pair (nodes, tensions, residuals).
        ground_force: normal force of the ground on each end cap [N], (M, n).
        stays: the ground still bears at least :data:`LIFT_OFF` of the weight of every end cap of the support
            polygon, (M,) (False: the configuration does not rest on that face, it tips off it).
    """

    config: np.ndarray
    face: tuple[tuple[int, ...], ...]
    equilibrium: Equilibrium
    ground_force: np.ndarray
    stays: np.ndarray


class SpringNet:
    """Spring-net model of ``robot``: cables (pull-only) and bars between its nodes.

    Attributes:
        ends: (n_cables, 2) node indices of each cable; k: stiffness [N/m], (n_cables,).
        rest: nominal rest lengths [m], (n_cables,); motor_index: cables with a motor.
        bars: (n_rods, 2) node indices; bar_length [m]; bar_k [N/m].
    """

    def __init__(self, robot: Tensegrity):
        if robot.payloads:
            raise UserError(f"{robot.name}: the spring-net statics handle payload-free structures only")
        self.robot = robot
        net = Net.of(robot)
        self.ends, self.k, self.rest, self.motor_index = net.ends, net.stiffness, net.rest, net.motor_index
        self.bars, self.bar_length = net.bars, net.bar_length
        self.bar_k = BAR_STIFFNESS_RATIO * float(self.k.max())
        self.n = robot.n_nodes
        self.node_mass, self.cap_radius = net.node_mass, net.cap_radius
        self._pairs = np.vstack([self.ends, self.bars])
        S = len(self._pairs)
        self._inc = np.zeros((S, self.n))  # signed incidence: -1 at the first end, +1 at the second
        self._inc[np.arange(S), self._pairs[:, 0]] = -1.0
        self._inc[np.arange(S), self._pairs[:, 1]] = 1.0
        self._blocks = np.einsum("si,sj->sij", self._inc, self._inc).reshape(S, self.n * self.n)

    def rest_lengths(self, motor_position: np.ndarray) -> np.ndarray:
        """Rest lengths (B, n_cables) [m] for motor positions (B, n_motors) [m] (cable reeled in, + shortens)."""
        mp = np.atleast_2d(np.asarray(motor_position, float))
        if mp.shape[1] != len(self.motor_index):
            raise UserError(f"motor positions must have {len(self.motor_index)} columns, got {mp.shape[1]}")
        rest = np.repeat(self.rest[None], len(mp), axis=0)
        rest[:, self.motor_index] -= mp
        return rest

    def _springs(self, X, rest):
        """Per-spring (B, S) length L, unit vector u (B, S, 3), stiffness and rest with bars appended."""
        B = len(X)
        k = np.concatenate(
            [np.broadcast_to(self.k, (B, len(self.k))), np.full((B, len(self.bars)), self.bar_k)], axis=1
        )
        r0 = np.concatenate([rest, np.broadcast_to(self.bar_length, (B, len(self.bars)))], axis=1)
        d = X[:, self._pairs[:, 1]] - X[:, self._pairs[:, 0]]
        L = np.sqrt((d * d).sum(-1))
        taut = np.ones_like(L, bool)
        taut[:, : len(self.k)] = L[:, : len(self.k)] > rest
        return d / L[..., None], L, k, r0, taut

    def energy(self, X: np.ndarray, rest: np.ndarray, support: Support | None = None) -> np.ndarray:
        """Potential energy [J], (B,), of node positions (B, n, 3) with cable rest lengths (B, n_cables): elastic,
        plus gravity's and the ground's with ``support``."""
        _, L, k, r0, taut = self._springs(X, rest)
        e = 0.5 * (k * taut * (L - r0) ** 2).sum(-1)
        if support is not None:
            z = X[..., 2]
            e = e + support.gravity * (self.node_mass * z).sum(-1)
            e = e + 0.5 * self.bar_k * (np.maximum(self.cap_radius - z, 0.0) ** 2).sum(-1)
        return e

    def ground_force(self, X: np.ndarray) -> np.ndarray:
        """Normal force of the ground on each end cap [N], (B, n), of node positions (B, n, 3) (the support's
        unilateral spring; 0 off the ground)."""
        return self.bar_k * np.maximum(self.cap_radius - X[..., 2], 0.0)

    def tensions(self, X: np.ndarray, rest: np.ndarray) -> np.ndarray:
        """Cable tensions [N], (B, n_cables): k max(L - L0, 0)."""
        d = X[:, self.ends[:, 1]] - X[:, self.ends[:, 0]]
        L = np.sqrt((d * d).sum(-1))
        return self.k * np.maximum(L - rest, 0.0)

    def _grad_hess(self, X, rest, support=None):
        u, L, k, r0, taut = self._springs(X, rest)
        B, S = L.shape
        f = k * taut * (L - r0)  # spring force magnitude (tension > 0), (B, S)
        g = np.einsum("sn,bsx->bnx", self._inc, f[..., None] * u)  # -(force on node) = dE/dX
        ratio = np.where(taut, r0 / L, 0.0)
        kt = (k * taut)[..., None, None]
        K = kt * ((1 - ratio)[..., None, None] * np.eye(3) + ratio[..., None, None] * u[..., :, None] * u[..., None, :])
        H = (K.reshape(B, S, 9).transpose(0, 2, 1) @ self._blocks).reshape(B, 3, 3, self.n, self.n)
        H = H.transpose(0, 3, 1, 4, 2).reshape(B, 3 * self.n, 3 * self.n)
        if support is not None:
            g[..., 2] += support.gravity * self.node_mass - self.ground_force(X)
            iz = 3 * np.arange(self.n) + 2
            H[:, iz, iz] += self.bar_k * (X[..., 2] <= self.cap_radius)
        return g.reshape(B, -1), H

    def equilibrium(self, rest: np.ndarray, X0: np.ndarray | None = None, tol: float = 1e-4,
                    max_iter: int = 60, support: Support | None = None,
                    hold: np.ndarray | None = None) -> Equilibrium:  # fmt: skip
        """Static equilibrium for cable rest lengths (B, n_cables) [m]: free-floating, or on ``support``.

        Args:
            rest: cable rest lengths [m], (B, n_cables) or (n_cables,).
            X0: starting node positions [m], (B, n, 3) or (n, 3) (default: the design geometry; on the
                ground, start from a pose resting on it, e.g. :meth:`resting_pose`).
            tol: force-imbalance tolerance [N] at every node.
            max_iter: Newton iteration limit.
            support: ground and gravity (None: free-floating, no gravity).
            hold: (B, n) bools, end caps that must stay on the ground: after the first step, a configuration is
                given up (not converged) as soon as the ground bears less than :data:`LIFT_OFF` of one's weight,
                since it does not rest on that support.
        """
        rest = np.atleast_2d(np.asarray(rest, float))
        B = len(rest)
        X = np.array(np.broadcast_to(self.robot.node_positions if X0 is None else X0, (B, self.n, 3)), float)
        shift = 1e-8 * self.bar_k * np.eye(3 * self.n)  # removes the rigid-body null space
        E = self.energy(X, rest, support)
        ia = np.arange(B)
        it = 0
        while it < max_iter:
            it += 1
            g, H = self._grad_hess(X[ia], rest[ia], support)
            keep = np.abs(g).max(axis=1) > tol
            if hold is not None and it > 1:
                keep &= ~(hold[ia] & self._lifting(X[ia], support)).any(axis=1)
            ia, g, H = ia[keep], g[keep], H[keep]
            if len(ia) == 0:
                break
            step = -np.linalg.solve(H + shift, g[..., None])[..., 0].reshape(len(ia), self.n, 3)
            alpha, Xa, ra, Ea = np.ones(len(ia)), X[ia], rest[ia], E[ia]
            Xn = Xa + step
            En = self.energy(Xn, ra, support)
            for _ in range(29):  # backtracking on the energy, each configuration until its energy does not rise
                bad = np.flatnonzero(En > Ea + 1e-12)
                if len(bad) == 0:
                    break
                alpha[bad] *= 0.5
                Xn[bad] = Xa[bad] + alpha[bad, None, None] * step[bad]
                En[bad] = self.energy(Xn[bad], ra[bad], support)
            X[ia], E[ia] = Xn, np.minimum(En, Ea)
        g, _ = self._grad_hess(X, rest, support)
        res = np.abs(g).reshape(B, self.n, 3).max(axis=(1, 2))
        return Equilibrium(X, self.tensions(X, rest), res, res <= tol, it)

    def _lifting(self, X: np.ndarray, support: Support | None) -> np.ndarray:
        """(B, n) bools: end caps on which the ground bears less than :data:`LIFT_OFF` of their weight."""
        g = G if support is None else support.gravity
        return self.ground_force(X) < LIFT_OFF * g * self.node_mass

    def resting_poses(self, X: np.ndarray, plane_tol: float = 1e-3) -> tuple[np.ndarray, np.ndarray, list]:
        """Every way configurations of node positions (B, n, 3) [m] can be put down on flat ground: per convex-hull
        face whose support polygon (the nodes within ``plane_tol`` [m] of its plane) holds the centre of mass
        strictly inside, the configuration rotated so that face is down and translated so its lowest end cap
        touches z = 0. Returns (poses (M, n, 3) [m], configuration index (M,), the support polygon's nodes)."""
        X = np.asarray(X, float)
        poses, which, polys = [], [], []
        for b, P in enumerate(X):
            try:
                eqs = ConvexHull(P).equations
            except QhullError:
                continue
            on = np.abs(P @ eqs[:, :3].T + eqs[:, 3]).T < plane_tol  # (faces, n): the nodes in each face's plane
            _, first = np.unique(on, axis=0, return_index=True)
            first = np.sort(first)[on[np.sort(first)].sum(axis=1) >= 3]
            rot = _rotations_to_down(eqs[first, :3])  # (F, 3, 3)
            com = np.average(P, axis=0, weights=self.node_mass)
            Q = np.einsum("fij,nj->fni", rot, P - com)  # centre of mass at the origin, each face down
            for f, R in zip(first, Q):
                nodes = np.flatnonzero(on[f])
                if len(nodes) == 3:  # a triangle: the origin strictly inside by the signs of the edge products
                    t = R[nodes, :2]
                    e = np.roll(t, -1, axis=0) - t
                    side = e[:, 0] * -t[:, 1] - e[:, 1] * -t[:, 0]
                    if not ((side > 0).all() or (side < 0).all()):
                        continue
                else:
                    try:
                        eq2 = ConvexHull(R[nodes, :2]).equations
                    except QhullError:
                        continue
                    if eq2[:, 2].max() >= 0:  # the centre of mass (the origin) is not inside: it tips
                        continue
                R[:, 2] -= (R[:, 2] - self.cap_radius).min()
                R[nodes, 2] = self.cap_radius[nodes]  # the support polygon touches exactly
                poses.append(R)
                which.append(b)
                polys.append(tuple(int(i) for i in nodes))
        return np.array(poses).reshape(-1, self.n, 3), np.array(which, int), polys

    def resting(self, rest: np.ndarray, X: np.ndarray, support: Support | None = None, tol: float = 1e-4,
                max_iter: int = 60) -> Resting:  # fmt: skip
        """Equilibria on the ground of cable rest lengths (B, n_cables) [m] on every face each can rest on
        (:meth:`resting_poses` of ``X`` (B, n, 3) [m], e.g. their free-floating equilibria, which are also the
        Newton starts)."""
        support = Support() if support is None else support
        rest = np.atleast_2d(np.asarray(rest, float))
        poses, which, polys = self.resting_poses(X)
        if len(which) == 0:
            empty = Equilibrium(poses, np.zeros((0, len(self.k))), np.zeros(0), np.zeros(0, bool), 0)
            return Resting(which, (), empty, np.zeros((0, self.n)), np.zeros(0, bool))
        hold = np.zeros((len(which), self.n), bool)
        for m, p in enumerate(polys):
            hold[m, list(p)] = True
        eq = self.equilibrium(rest[which], poses, tol=tol, max_iter=max_iter, support=support, hold=hold)
        force = self.ground_force(eq.nodes)
        stays = ~(hold & self._lifting(eq.nodes, support)).any(axis=1)
        return Resting(which, tuple(polys), eq, force, stays)


def _rotations_to_down(normals: np.ndarray) -> np.ndarray:
    """Rotations (F, 3, 3) taking unit vectors ``normals`` (F, 3) to -z (Rodrigues; a half turn about x for +z)."""
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    c = -n[:, 2]  # cos of the angle to -z
    v = np.stack([-n[:, 1], n[:, 0], np.zeros(len(n))], axis=1)  # n x (0, 0, -1)
    vx = np.zeros((len(n), 3, 3))
    vx[:, 0, 1], vx[:, 0, 2], vx[:, 1, 0], vx[:, 1, 2], vx[:, 2, 0], vx[:, 2, 1] = (
        -v[:, 2], v[:, 1], v[:, 2], -v[:, 0], -v[:, 1], v[:, 0])  # fmt: skip
    up = c < -1 + 1e-12
    R = np.eye(3) + vx + (vx @ vx) / np.where(up, 1.0, 1 + c)[:, None, None]
    R[up] = np.diag([1.0, -1.0, -1.0])
    return R
