"""The global policy of MDGPS: an MLP (3 hidden layers of 64 ReLU by default) in JAX + optax.

Trained by weighted supervised regression on the local controllers' mean actions: sample i at
time t weighs its action error by the local controller's precision Sigma_t^-1 (Alg. 2, line 6),
so confident local actions count more. Inputs and outputs are normalised with the statistics of
the first training set. Parameters are plain arrays (saved with :meth:`save` as ``.npz``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from superball.errors import UserError


def _init(sizes, key):
    import jax

    params = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        key, sub = jax.random.split(key)
        params.append((jax.random.normal(sub, (a, b)) * np.sqrt(2.0 / a), np.zeros(b)))
    return params


def _forward(params, x):
    import jax.numpy as jnp

    for W, b in params[:-1]:
        x = jnp.maximum(x @ W + b, 0.0)
    W, b = params[-1]
    return x @ W + b


@dataclass
class MLPPolicy:
    """pi(o) = MLP(o) with Gaussian exploration noise ``sigma`` [action units] per dimension.

    Args:
        obs_dim / act_dim: input and output sizes; hidden: hidden layer widths.
        seed: initialisation seed; lr: Adam learning rate; epochs / batch: training schedule.
    """

    obs_dim: int
    act_dim: int
    hidden: tuple[int, ...] = (64, 64, 64)
    seed: int = 0
    lr: float = 1e-3
    epochs: int = 50
    batch: int = 128
    sigma: np.ndarray | None = None
    stats: dict = field(default_factory=dict)

    def __post_init__(self):
        import jax

        self.params = _init((self.obs_dim, *self.hidden, self.act_dim), jax.random.PRNGKey(self.seed))
        if self.sigma is None:
            self.sigma = np.ones(self.act_dim)
        self._step = None

    def _norm(self, Ob):
        s = self.stats
        return (Ob - s["o_mean"]) / s["o_std"] if s else Ob

    def __call__(self, Ob: np.ndarray) -> np.ndarray:
        """Mean actions (B, act_dim) for observations (B, obs_dim)."""
        Ob = np.atleast_2d(np.asarray(Ob, float))
        out = np.asarray(_forward(self.params, self._norm(Ob)))
        s = self.stats
        return out * s["u_std"] + s["u_mean"] if s else out

    def fit(self, Ob: np.ndarray, U: np.ndarray, precision: np.ndarray | None = None, seed: int = 0) -> float:
        """Weighted regression on observations (n, obs_dim) -> actions (n, act_dim); returns the final loss.

        ``precision`` (n, act_dim, act_dim) weighs each action error (default identity)."""
        import jax
        import jax.numpy as jnp
        import optax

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
            e = _forward(params, o) - u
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

    def save(self, path: str | Path, info: dict | None = None) -> Path:
        """Weights, normalisation and exploration noise as ``.npz`` (no pickle); ``info`` = metadata
        such as the robot and observation mode (read back as ``.info``)."""
        path = Path(path)
        arrays = {f"W{i}": np.asarray(W) for i, (W, _) in enumerate(self.params)}
        arrays.update({f"b{i}": np.asarray(b) for i, (_, b) in enumerate(self.params)})
        arrays.update({f"stat_{k}": v for k, v in self.stats.items()})
        meta = {"obs_dim": self.obs_dim, "act_dim": self.act_dim, "hidden": list(self.hidden),
                "info": info if info is not None else getattr(self, "info", {})}  # fmt: skip
        with path.open("wb") as f:
            np.savez(f, sigma=self.sigma, meta=np.array(json.dumps(meta)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> MLPPolicy:
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                pol = cls(meta["obs_dim"], meta["act_dim"], tuple(meta["hidden"]), sigma=z["sigma"])
                n = len(meta["hidden"]) + 1
                pol.params = [(z[f"W{i}"], z[f"b{i}"]) for i in range(n)]
                pol.stats = {k[5:]: z[k] for k in z.files if k.startswith("stat_")}
                pol.info = meta.get("info", {})
        except (OSError, EOFError, KeyError, ValueError) as e:
            raise UserError(f"policy file {path}: not an MDGPS policy ({type(e).__name__}: {e})") from None
        return pol
