"""The global policy of MDGPS: an MLP (3 hidden layers of 64 ReLU by default) in JAX + optax.

Trained by weighted supervised regression on the local controllers' mean actions: sample i at
time t weighs its action error by the local controller's precision Sigma_t^-1 (Alg. 2, line 6),
so confident local actions count more. Inputs and outputs are normalised with the statistics of
the first training set. Parameters are plain arrays (saved with :meth:`save` as ``.npz``); the forward pass and the file
format are the deploy-time :class:`superball.control.policy_files.MLP`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superball.control.policy_files import MLP, forward
from superball.extras import require


def _init(sizes, key):
    jax = require("jax", "learning")

    params = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        key, sub = jax.random.split(key)
        params.append((jax.random.normal(sub, (a, b)) * np.sqrt(2.0 / a), np.zeros(b)))
    return params


@dataclass
class MLPPolicy(MLP):
    """The trainable global policy: an :class:`~superball.control.policy_files.MLP` initialised from ``seed``
    (He normal) and fitted with Adam.

    Args:
        obs_dim / act_dim: input and output sizes; hidden: hidden layer widths; sigma: exploration std.
        seed: initialisation seed; lr: Adam learning rate; epochs / batch: training schedule.
    """

    seed: int = 0
    lr: float = 1e-3
    epochs: int = 50
    batch: int = 128

    def __post_init__(self):
        super().__post_init__()
        jax = require("jax", "learning")
        self.params = _init((self.obs_dim, *self.hidden, self.act_dim), jax.random.PRNGKey(self.seed))

    def fit(self, Ob: np.ndarray, U: np.ndarray, precision: np.ndarray | None = None, seed: int = 0) -> float:
        """Weighted regression on observations (n, obs_dim) -> actions (n, act_dim); returns the final loss.

        ``precision`` (n, act_dim, act_dim) weighs each action error (default identity)."""
        jax = require("jax", "learning")
        jnp = require("jax.numpy", "learning")
        optax = require("optax", "learning")

        Ob, U = np.asarray(Ob, float), np.asarray(U, float)
        if not self.stats:
            self.stats = {
                "o_mean": Ob.mean(0),
                "o_std": Ob.std(0) + 1e-6,
                "u_mean": U.mean(0),
                "u_std": U.std(0) + 1e-6,
            }
        s = self.stats
        On, Un = (Ob - s["o_mean"]) / s["o_std"], (U - s["u_mean"]) / s["u_std"]
        P = np.repeat(np.eye(self.act_dim)[None], len(Ob), 0) if precision is None else np.asarray(precision, float)
        P = P * np.outer(s["u_std"], s["u_std"])[None]  # precision in normalised action units
        P = P / np.mean(np.trace(P, axis1=1, axis2=2)) * self.act_dim

        opt = optax.adam(self.lr)
        state = opt.init(self.params)

        def loss(params, o, u, p):
            e = forward(params, o) - u
            return jnp.mean(jnp.einsum("bi,bij,bj->b", e, p, e))

        @jax.jit
        def step(params, state, o, u, p):
            val, grad = jax.value_and_grad(loss)(params, o, u, p)
            upd, state = opt.update(grad, state, params)
            return optax.apply_updates(params, upd), state, val

        rng = np.random.default_rng(seed)
        params, val = self.params, np.inf
        n = len(On)
        for _ in range(self.epochs):
            order = rng.permutation(n)
            for i in range(0, n, self.batch):
                j = order[i : i + self.batch]
                params, state, val = step(params, state, On[j], Un[j], P[j])
        # host copies: a resumed run (weights read from the .npz) then evaluates exactly the same arrays
        self.params = [(np.asarray(W), np.asarray(b)) for W, b in params]
        return float(val)
