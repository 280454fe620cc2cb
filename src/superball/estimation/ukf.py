"""Unscented Kalman Filter with additive noise (Wan & van der Merwe; thesis §5.2.2, ref. [112]).

Generic: the process function maps a batch of states (S, L) to (S, L) in one call (all 2L + 1 sigma
points together), the measurement function maps (S, L) to (S, m) for whatever m this step has, so
the measurement vector can change size at every update. Robustness: covariances are symmetrised,
Cholesky factors fall back to an eigenvalue floor when a matrix lost definiteness (large negative
mean weights at small alpha), and each scalar measurement whose normalised innovation exceeds
``gate`` is dropped before the gain is formed (outlier gating).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from superball.errors import UserError
from superball.estimation.settings import UKFParams


def robust_cholesky(P: np.ndarray, floor: float = 1e-12) -> np.ndarray:
    """Lower Cholesky factor of a symmetric matrix, repairing lost definiteness by an eigenvalue floor."""
    P = 0.5 * (P + P.T)
    try:
        return np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(P)
        w = np.maximum(w, floor * max(1.0, float(np.abs(w).max())))
        return np.linalg.cholesky((V * w) @ V.T)


class UKF:
    """State mean ``x`` (L,) and covariance ``P`` (L, L); process noise ``Q`` (L, L); ``params`` (None: the thesis's)."""

    def __init__(self, x0: np.ndarray, P0: np.ndarray, Q: np.ndarray, params: UKFParams | None = None):
        self.x = np.asarray(x0, float).copy()
        self.P = np.asarray(P0, float).copy()
        self.Q = np.asarray(Q, float)
        L = len(self.x)
        if self.P.shape != (L, L) or self.Q.shape != (L, L):
            raise UserError(f"P0 and Q must be ({L}, {L}), got {self.P.shape} and {self.Q.shape}")
        self.params = params = params or UKFParams()
        a, b, k = params.alpha, params.beta, params.kappa
        self.lam = a * a * (L + k) - L
        self.c = L + self.lam
        self.Wm = np.full(2 * L + 1, 0.5 / self.c)
        self.Wc = self.Wm.copy()
        self.Wm[0] = self.lam / self.c
        self.Wc[0] = self.lam / self.c + (1 - a * a + b)
        self.last_gated = 0
        self.last_used = 0
        self.last_innovation = np.zeros(0)

    @property
    def n_sigma(self) -> int:
        return len(self.Wm)

    def sigma_points(self) -> np.ndarray:
        """(2L + 1, L): the mean, then mean +- columns of sqrt(c P)."""
        S = robust_cholesky(self.P) * np.sqrt(self.c)
        return np.vstack([self.x, self.x + S.T, self.x - S.T])

    def _moments(self, Y):
        mean = self.Wm @ Y
        D = Y - mean
        return mean, D

    def predict(self, f, Q: np.ndarray | None = None) -> None:
        """Time update with the batched process function ``f`` (S, L) -> (S, L)."""
        Y = np.asarray(f(self.sigma_points()), float)
        self.x, D = self._moments(Y)
        self.P = (D.T * self.Wc) @ D + (self.Q if Q is None else Q)
        self.P = 0.5 * (self.P + self.P.T)

    def update(self, z: np.ndarray, h, R: np.ndarray, gate: float | None = None) -> np.ndarray:
        """Measurement update with ``z`` (m,), batched ``h`` (S, L) -> (S, m) and noise variances
        ``R`` (m,) or covariance (m, m). Scalars with |innovation| > gate x predicted std are dropped.

        Returns the boolean mask of the measurements used."""
        z = np.asarray(z, float)
        used = np.ones(len(z), bool)
        if len(z) == 0:
            self.last_gated = self.last_used = 0
            self.last_innovation = z
            return used
        X = self.sigma_points()
        Z = np.asarray(h(X), float)
        zhat, DZ = self._moments(Z)
        DX = X - self.Wm @ X
        R = np.asarray(R, float)
        Rm = np.diag(R) if R.ndim == 1 else R
        Pzz = (DZ.T * self.Wc) @ DZ + Rm
        Pxz = (DX.T * self.Wc) @ DZ
        nu = z - zhat
        self.last_innovation = nu.copy()
        if gate is not None:
            used = np.abs(nu) <= gate * np.sqrt(np.maximum(np.diag(Pzz), 1e-300))
            Pzz, Pxz, nu = Pzz[np.ix_(used, used)], Pxz[:, used], nu[used]
        self.last_used, self.last_gated = int(used.sum()), int((~used).sum())
        if not used.any():
            return used
        Pzz = 0.5 * (Pzz + Pzz.T)
        try:
            cf = cho_factor(Pzz, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            cf = (robust_cholesky(Pzz), True)
        K = cho_solve(cf, Pxz.T, check_finite=False).T  # (L, m)
        self.x = self.x + K @ nu
        self.P = self.P - K @ Pxz.T
        self.P = 0.5 * (self.P + self.P.T)
        return used
