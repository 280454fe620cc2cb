"""Vectorised spring-net of a tensegrity (§5.2.1): nodes joined by pull-only cables and stiff bars.

Built from the same :class:`~superball.model.Tensegrity` as MuJoCo and the Euler–Lagrange model.
This module holds the statics used by the safety layer (§6.3.3): the equilibrium of the net
without gravity and ground for any vector of cable rest lengths, solved for a whole batch at once
by Newton iterations with a backtracking line search on the elastic energy

    E(X) = sum_cables k/2 max(L - L0, 0)^2 + sum_bars k_bar/2 (L - L_bar)^2,

with the exact gradient and Hessian (a taut spring of length L and unit vector u has the 3x3
stiffness k [(1 - L0/L) I + (L0/L) u u^T]). Bars are springs 10^4 times stiffer than the stiffest
cable, so a bar shortens by ~1e-4 of a cable's stretch; the six rigid-body modes are removed by a
tiny diagonal shift of the Hessian. Payload-free structures only (the safety layer's robots).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superball.errors import UserError
from superball.model.net import Net
from superball.model.structure import Tensegrity

BAR_STIFFNESS_RATIO = 1e4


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

    def energy(self, X: np.ndarray, rest: np.ndarray) -> np.ndarray:
        """Elastic energy [J], (B,), of node positions (B, n, 3) with cable rest lengths (B, n_cables)."""
        _, L, k, r0, taut = self._springs(X, rest)
        return 0.5 * (k * taut * (L - r0) ** 2).sum(-1)

    def tensions(self, X: np.ndarray, rest: np.ndarray) -> np.ndarray:
        """Cable tensions [N], (B, n_cables): k max(L - L0, 0)."""
        d = X[:, self.ends[:, 1]] - X[:, self.ends[:, 0]]
        L = np.sqrt((d * d).sum(-1))
        return self.k * np.maximum(L - rest, 0.0)

    def _grad_hess(self, X, rest):
        u, L, k, r0, taut = self._springs(X, rest)
        B, S = L.shape
        f = k * taut * (L - r0)  # spring force magnitude (tension > 0), (B, S)
        g = np.einsum("sn,bsx->bnx", self._inc, f[..., None] * u)  # -(force on node) = dE/dX
        ratio = np.where(taut, r0 / L, 0.0)
        kt = (k * taut)[..., None, None]
        K = kt * ((1 - ratio)[..., None, None] * np.eye(3) + ratio[..., None, None] * u[..., :, None] * u[..., None, :])
        H = (K.reshape(B, S, 9).transpose(0, 2, 1) @ self._blocks).reshape(B, 3, 3, self.n, self.n)
        H = H.transpose(0, 3, 1, 4, 2).reshape(B, 3 * self.n, 3 * self.n)
        return g.reshape(B, -1), H

    def equilibrium(self, rest: np.ndarray, X0: np.ndarray | None = None, tol: float = 1e-4,
                    max_iter: int = 60) -> Equilibrium:  # fmt: skip
        """Static equilibrium without gravity or ground for cable rest lengths (B, n_cables) [m].

        Args:
            rest: cable rest lengths [m], (B, n_cables) or (n_cables,).
            X0: starting node positions [m], (B, n, 3) or (n, 3) (default: the design geometry).
            tol: force-imbalance tolerance [N] at every node.
            max_iter: Newton iteration limit.
        """
        rest = np.atleast_2d(np.asarray(rest, float))
        B = len(rest)
        X = np.array(np.broadcast_to(self.robot.node_positions if X0 is None else X0, (B, self.n, 3)), float)
        shift = 1e-8 * self.bar_k * np.eye(3 * self.n)  # removes the rigid-body null space
        E = self.energy(X, rest)
        ia = np.arange(B)
        it = 0
        while it < max_iter:
            it += 1
            g, H = self._grad_hess(X[ia], rest[ia])
            keep = np.abs(g).max(axis=1) > tol
            ia, g, H = ia[keep], g[keep], H[keep]
            if len(ia) == 0:
                break
            step = -np.linalg.solve(H + shift, g[..., None])[..., 0].reshape(len(ia), self.n, 3)
            alpha = np.ones(len(ia))
            for _ in range(30):  # backtracking on the energy
                Xn = X[ia] + alpha[:, None, None] * step
                En = self.energy(Xn, rest[ia])
                bad = En > E[ia] + 1e-12
                if not bad.any():
                    break
                alpha[bad] *= 0.5
            X[ia], E[ia] = Xn, np.minimum(En, E[ia])
        g, _ = self._grad_hess(X, rest)
        res = np.abs(g).reshape(B, self.n, 3).max(axis=(1, 2))
        return Equilibrium(X, self.tensions(X, rest), res, res <= tol, it)
