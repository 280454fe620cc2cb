"""The learned MLP's file format and forward pass: weights, normalisation and exploration noise in a ``.npz``
without pickle, and its metadata (robot, observation mode). Training it is
:class:`superball.learning.mdgps.global_policy.MLPPolicy`; running it as a controller is
:class:`superball.control.policies.PolicyController`.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Self

import numpy as np

from superball.errors import UserError
from superball.extras import require
from superball.io.runfolder import DIGEST_FIELD


def forward(params, x):
    """The MLP's mean output for inputs ``x`` (B, d): ReLU hidden layers, linear output (JAX)."""
    jnp = require("jax.numpy", "learning")

    for W, b in params[:-1]:
        x = jnp.maximum(x @ W + b, 0.0)
    W, b = params[-1]
    return x @ W + b


@dataclass
class MLP:
    """pi(o) = MLP(o): a learned policy's network, with exploration noise ``sigma`` [action units].

    Inputs and outputs are normalised with ``stats`` (``o_mean``, ``o_std``, ``u_mean``, ``u_std``).

    Args:
        obs_dim / act_dim: input and output sizes; hidden: hidden layer widths.
        sigma: (act_dim,) exploration std; stats: normalisation; info: metadata (robot, observation mode).
    """

    obs_dim: int
    act_dim: int
    hidden: tuple[int, ...] = (64, 64, 64)
    sigma: np.ndarray | None = None
    stats: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        self.params: list = []
        if self.sigma is None:
            self.sigma = np.ones(self.act_dim)

    def _norm(self, Ob):
        s = self.stats
        return (Ob - s["o_mean"]) / s["o_std"] if s else Ob

    def __call__(self, Ob: np.ndarray) -> np.ndarray:
        """Mean actions (B, act_dim) for observations (B, obs_dim)."""
        Ob = np.atleast_2d(np.asarray(Ob, float))
        out = np.asarray(forward(self.params, self._norm(Ob)))
        s = self.stats
        return out * s["u_std"] + s["u_mean"] if s else out

    def save(self, path: str | Path, info: dict | None = None) -> Path:
        """Weights, normalisation and exploration noise as ``.npz`` (no pickle); ``info`` = metadata
        such as the robot and observation mode (read back as ``.info``)."""
        path = Path(path)
        arrays: dict[str, Any] = {f"W{i}": np.asarray(W) for i, (W, _) in enumerate(self.params)}
        arrays.update({f"b{i}": np.asarray(b) for i, (_, b) in enumerate(self.params)})
        arrays.update({f"stat_{k}": v for k, v in self.stats.items()})
        arrays["sigma"] = np.asarray(self.sigma)
        meta = {"obs_dim": self.obs_dim, "act_dim": self.act_dim, "hidden": list(self.hidden),
                "info": info if info is not None else self.info, DIGEST_FIELD: arrays_digest(arrays)}  # fmt: skip
        with path.open("wb") as f:
            np.savez(f, meta=np.array(json.dumps(meta)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Self:
        """The policy saved at ``path``; a clear error for a missing, truncated or foreign file."""
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                _check_meta(path, meta)
                digest = arrays_digest({k: z[k] for k in z.files if k != "meta"})
                pol = cls(meta["obs_dim"], meta["act_dim"], tuple(meta["hidden"]), sigma=z["sigma"])
                n = len(meta["hidden"]) + 1
                pol.params = [(z[f"W{i}"], z[f"b{i}"]) for i in range(n)]
                pol.stats = {k[5:]: z[k] for k in z.files if k.startswith("stat_")}
                pol.info = meta.get("info", {})
        except UserError:
            raise
        except (OSError, EOFError, KeyError, ValueError, TypeError, zipfile.BadZipFile) as e:
            raise UserError(f"policy file {path}: not an MDGPS policy ({type(e).__name__}: {e})") from None
        sizes = [pol.obs_dim, *pol.hidden, pol.act_dim]
        for i, (W, b) in enumerate(pol.params):
            if W.shape != (sizes[i], sizes[i + 1]) or b.shape != (sizes[i + 1],):
                raise UserError(f"policy file {path}: layer {i} has weights {W.shape} and biases {b.shape}, but its "
                                f"metadata says {sizes[i]} -> {sizes[i + 1]}; the file is damaged")  # fmt: skip
            if not (np.isfinite(W).all() and np.isfinite(b).all()):
                raise UserError(f"policy file {path}: layer {i} holds numbers that are not finite")
        want = meta.get(DIGEST_FIELD)  # none in a file written before policies carried one
        if want is not None and want != digest:  # after the shapes: a layer wrong in itself is named as such
            raise UserError(f"policy file {path}: its arrays do not match its {DIGEST_FIELD} (changed after it was "
                            "written); train or save it again")  # fmt: skip
        return pol


def arrays_digest(arrays: Mapping[str, np.ndarray]) -> str:
    """The SHA-256 (hex) of named arrays: each one's name, dtype, shape and bytes, in name order."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _whole(v, minimum: int) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and minimum <= v <= 1_000_000


def _check_meta(path, meta) -> None:
    """The metadata of a policy file: sizes as whole numbers, ``info`` a mapping."""
    if not isinstance(meta, dict):
        raise UserError(f"policy file {path}: its metadata is {type(meta).__name__}, not a mapping")
    for k in ("obs_dim", "act_dim"):
        if not _whole(meta.get(k), 1):
            raise UserError(f"policy file {path}: metadata {k} = {meta.get(k)!r}: must be a whole number >= 1")
    hidden = meta.get("hidden")
    if not isinstance(hidden, list) or not all(_whole(h, 1) for h in hidden):
        raise UserError(f"policy file {path}: metadata hidden = {hidden!r}: must list whole layer widths >= 1")
    if not isinstance(meta.get("info", {}), dict):
        raise UserError(f"policy file {path}: metadata info = {meta.get('info')!r}: must be a mapping")
