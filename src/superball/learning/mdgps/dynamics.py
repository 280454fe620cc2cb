"""Per-time-step linear-Gaussian dynamics fitted from samples with a GMM prior (GPS, §6.3.3).

For each time step t the joint Gaussian of y = [x_t; u_t; x_{t+1}] is estimated from the N
samples at t, regularised by a normal-inverse-Wishart prior taken from a Gaussian mixture fitted
(scikit-learn) to the tuples of *all* time steps and iterations: the prior's mean and scatter
are the mixture components weighted by how much the step's samples belong to them. Conditioning
the posterior Gaussian on [x; u] gives x_{t+1} = F_t [x_t; u_t] + f_t + N(0, W_t). With few
samples per step (fewer than dx + du) the prior is what makes the fit well posed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.mixture import GaussianMixture

from superball.errors import UserError
from superball.learning.mdgps.lqr import LinearDynamics


@dataclass
class GMMPrior:
    """Gaussian-mixture prior over y = [x; u; x'] tuples.

    Attributes:
        components: mixture size (fewer if there are few tuples); strength: prior pseudo-counts
            (the normal-inverse-Wishart m and n0); seed: k-means/EM seed; max_tuples: cap on the
            data kept.
    """

    components: int = 20
    strength: float = 1.0
    seed: int = 0
    max_tuples: int = 20000

    def __post_init__(self):
        self.data = None
        self._gmm = None

    def update(self, X: np.ndarray, U: np.ndarray) -> None:
        """Add samples: states X (N, T, dx) and actions U (N, T, du)."""
        y = _tuples(X, U)
        self.data = y if self.data is None else np.vstack([self.data, y])[-self.max_tuples :]
        k = int(max(1, min(self.components, len(self.data) // (2 * y.shape[1]) or 1)))
        self._gmm = GaussianMixture(k, covariance_type="full", reg_covar=1e-6, random_state=self.seed).fit(self.data)

    def eval(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        """(mu0, Phi, m, n0) of the normal-inverse-Wishart prior for the tuples ``y`` (N, dy)."""
        if self._gmm is None:
            raise RuntimeError("GMMPrior.eval before any update")
        w = self._gmm.predict_proba(y).mean(axis=0)
        mu = w @ self._gmm.means_
        d = self._gmm.means_ - mu
        sigma = np.einsum("k,kij->ij", w, self._gmm.covariances_) + np.einsum("k,ki,kj->ij", w, d, d)
        m = n0 = self.strength
        return mu, sigma * n0, m, n0


def _tuples(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    X, U = np.asarray(X, float), np.asarray(U, float)
    return np.concatenate([X[:, :-1], U[:, :-1], X[:, 1:]], axis=2).reshape(-1, X.shape[2] * 2 + U.shape[2])


def fit_dynamics(X: np.ndarray, U: np.ndarray, prior: GMMPrior | None = None, reg: float = 1e-6) -> LinearDynamics:
    """Fit x_{t+1} = F_t [x_t; u_t] + f_t + N(0, W_t) for t = 0..T-2 from N samples.

    Args:
        X: states (N, T, dx); U: actions (N, T, du) (the last action is unused).
        prior: GMM prior (updated by the caller); None: plain per-step regression (needs N > dx + du).
        reg: ridge added to the [x; u] covariance.
    Returns dynamics of length T - 1 (padded to T with the last step so policies of horizon T apply).
    """
    X, U = np.asarray(X, float), np.asarray(U, float)
    N, T, dx = X.shape
    du = U.shape[2]
    dxu = dx + du
    if prior is None and N <= dxu:
        raise UserError(f"fit_dynamics: {N} samples per step cannot fit {dxu} inputs without a prior (GMMPrior)")
    F, f, W = np.zeros((T, dx, dxu)), np.zeros((T, dx)), np.zeros((T, dx, dx))
    for t in range(T - 1):
        y = np.concatenate([X[:, t], U[:, t], X[:, t + 1]], axis=1)
        mean = y.mean(axis=0)
        scatter = (y - mean).T @ (y - mean)
        if prior is not None:
            mu0, Phi, m, n0 = prior.eval(y)
            d = (mean - mu0)[:, None]
            sigma = (Phi + scatter + (N * m) / (N + m) * (d @ d.T)) / (N + n0)
            mean = (m * mu0 + N * mean) / (m + N)
        else:
            sigma = scatter / N
        sigma = 0.5 * (sigma + sigma.T)
        sigma[:dxu, :dxu] += reg * np.eye(dxu)
        Sxx, Syx = sigma[:dxu, :dxu], sigma[dxu:, :dxu]
        F[t] = np.linalg.solve(Sxx, Syx.T).T
        f[t] = mean[dxu:] - F[t] @ mean[:dxu]
        Wt = sigma[dxu:, dxu:] - F[t] @ Sxx @ F[t].T
        W[t] = 0.5 * (Wt + Wt.T)
    F[T - 1], f[T - 1], W[T - 1] = F[T - 2], f[T - 2], W[T - 2]
    return LinearDynamics(F, f, W)
