"""Open-loop policy classes of §6.3.1–6.3.2: sine clusters (crater escape) and periodic step signals.

A policy maps time to motor rest-length targets [m] in ``Tensegrity.motors`` order. Both classes
are plain frozen dataclasses (picklable, JSON-serialisable with :func:`policy_to_dict`) and can be
called like the controllers of :mod:`superball.control` (``policy(t, state)``), so a saved policy
runs in ``superball sim --controller gait:FILE``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superball.control.base import Stateless, nominal_rest
from superball.control.packaged import resolve
from superball.errors import UserError
from superball.io.runfolder import check_digest, with_digest, write_json
from superball.model.structure import Tensegrity
from superball.model.topology import EQUILATERAL, cable_node_pairs, faces

#: [release] rest lengths are clamped to L0 (1 +- 0.5).
LENGTH_RANGE = 0.5
#: [release] sine frequencies 0.3-20 Hz; we command positions at 10 Hz, so frequencies above the
#: 5 Hz Nyquist limit would alias. Our range stops there.
FREQ_RANGE = (0.3, 5.0)


def equilateral_clusters(robot: Tensegrity) -> tuple[tuple[int, ...], ...]:
    """Motor indices of the three sides of each equilateral face (8 clusters of 3 for v2), (§6.3.1).

    Raises ValueError if a side of an equilateral face is not actuated.
    """
    pairs = cable_node_pairs(robot)
    motor_of = {cable: k for k, cable in enumerate(robot.cables.index(c) for c in robot.motors)}
    out = []
    for f in faces(robot):
        if f.kind != EQUILATERAL:
            continue
        a, b, c = f.nodes
        sides = [pairs[(min(e), max(e))] for e in ((a, b), (b, c), (a, c))]
        missing = [robot.cables[s].name for s in sides if s not in motor_of]
        if missing:
            raise UserError(
                f"{robot.name}: cables {missing} of equilateral face {f.index} are not actuated; the sine-cluster "
                "policy needs a fully actuated robot (e.g. superball-v2)"
            )
        out.append(tuple(sorted(motor_of[s] for s in sides)))
    return tuple(out)


def length_bounds(robot: Tensegrity) -> tuple[np.ndarray, np.ndarray]:
    """Allowed rest lengths [m] of each motor: L0 (1 +- 0.5) within the motor's stroke, (2, n_motors)."""
    nominal = nominal_rest(robot)
    stroke = np.array([c.drive.stroke for c in robot.motors])
    ext = np.array([c.drive.extension for c in robot.motors])
    lo = np.maximum(nominal * (1 - LENGTH_RANGE), nominal - stroke)
    hi = np.minimum(nominal * (1 + LENGTH_RANGE), nominal + ext)
    return lo, hi


@dataclass(frozen=True)
class SineClusters(Stateless):
    """Eq. 6.1 per cluster: every motor of cluster j follows L0_k (1 + A_j sin(2 pi f_j t + phi_j) + D_j).

    Attributes:
        nominal: nominal rest lengths L0 [m], (n_motors,).
        clusters: motor indices of each cluster (8 equilateral faces of 3 motors for v2).
        params: (n_clusters, 4) rows of amplitude A and offset D (fractions of L0), frequency f [Hz],
            phase phi [rad]: columns ``A, f, phi, D``.
    The commanded length is clamped to L0 (1 +- 0.5) (the simulator then clamps to the stroke).
    """

    nominal: tuple[float, ...]
    clusters: tuple[tuple[int, ...], ...]
    params: tuple[tuple[float, float, float, float], ...]
    open_loop = True
    kind = "sine_clusters"

    #: physical bounds of A, f [Hz], phi [rad], D used for uniform sampling (§6.3.1, [release]).
    BOUNDS = ((0.0, 0.5), FREQ_RANGE, (-math.pi, math.pi), (-0.5, 0.5))

    def __post_init__(self):
        p = np.asarray(self.params, float)
        if p.shape != (len(self.clusters), 4) or not np.all(np.isfinite(p)):
            raise UserError(f"SineClusters.params must be finite, shape ({len(self.clusters)}, 4); got {p.shape}")

    @classmethod
    def from_vector(cls, robot: Tensegrity, x: np.ndarray, clusters=None) -> SineClusters:
        """Policy from physical parameters, flat (4 n_clusters,) as (A, f, phi, D) per cluster."""
        clusters = clusters or equilateral_clusters(robot)
        nominal = tuple(float(robot.cable_rest_length(c)) for c in robot.motors)
        p = np.asarray(x, float).reshape(len(clusters), 4)
        return cls(nominal, tuple(clusters), tuple((float(r[0]), float(r[1]), float(r[2]), float(r[3])) for r in p))

    @classmethod
    def unit_to_physical(cls, u: np.ndarray) -> np.ndarray:
        """Map unit-cube coordinates (..., 4 n) in [0, 1] to physical (A, f, phi, D) values."""
        u = np.asarray(u, float)
        lo = np.array([b[0] for b in cls.BOUNDS] * (u.shape[-1] // 4))
        hi = np.array([b[1] for b in cls.BOUNDS] * (u.shape[-1] // 4))
        return lo + np.clip(u, 0.0, 1.0) * (hi - lo)

    @property
    def vector(self) -> np.ndarray:
        return np.asarray(self.params, float).ravel()

    def at(self, t: np.ndarray) -> np.ndarray:
        """Rest-length targets [m] at the times ``t`` [s], (len(t), n_motors)."""
        t = np.asarray(t, float).reshape(-1, 1)
        rel = np.zeros((len(t), len(self.nominal)))
        for (a, f, phi, d), motors in zip(self.params, self.clusters):
            rel[:, list(motors)] = a * np.sin(2 * np.pi * f * t + phi) + d
        return np.asarray(self.nominal) * (1.0 + np.clip(rel, -LENGTH_RANGE, LENGTH_RANGE))

    def targets(self, control_dt: float, n_steps: int) -> np.ndarray:
        """Rest-length targets [m] at t = 0, dt, ..., (n_steps, n_motors)."""
        return self.at(np.arange(n_steps) * control_dt)

    def __call__(self, t: float, state=None) -> np.ndarray:
        return self.at(np.array([t]))[0]


@dataclass(frozen=True)
class StepSignals(Stateless):
    """Periodic step signals (Eq. 6.3): motor k holds ``values[k][j]`` during sub-interval j.

    Attributes:
        values: rest lengths [m], (n_motors, n_sub); the period is split into n_sub equal parts.
        period: signal period t [s].
    """

    values: tuple[tuple[float, ...], ...]
    period: float
    open_loop = True
    kind = "step_signals"

    def __post_init__(self):
        v = np.asarray(self.values, float)
        if v.ndim != 2 or v.shape[1] < 1 or not np.all(np.isfinite(v)):
            raise UserError(f"StepSignals.values must be a finite (n_motors, n_sub) table, got shape {v.shape}")
        if not (math.isfinite(self.period) and self.period > 0):
            raise UserError(f"StepSignals.period = {self.period} s: must be > 0")

    @property
    def n_sub(self) -> int:
        return len(self.values[0])

    def index(self, t: np.ndarray) -> np.ndarray:
        """Sub-interval of each time [s] (the signal is periodic in t with ``period``)."""
        phase = np.mod(np.asarray(t, float), self.period) / self.period
        return np.minimum((phase * self.n_sub).astype(int), self.n_sub - 1)

    def targets(self, control_dt: float, n_steps: int) -> np.ndarray:
        """Rest-length targets [m] at t = 0, dt, ..., (n_steps, n_motors)."""
        v = np.asarray(self.values, float)
        # a hair of tolerance so that t = k dt lands in the sub-interval it starts
        j = self.index(np.arange(n_steps) * control_dt + 1e-9)
        return v[:, j].T

    def __call__(self, t: float, state=None) -> np.ndarray:
        return np.asarray(self.values, float)[:, int(self.index(np.asarray(t + 1e-9)))]


POLICY_KINDS = {"sine_clusters": SineClusters, "step_signals": StepSignals}


def policy_to_dict(policy, robot: str, **extra) -> dict:
    """JSON-ready description of a policy (``kind``, ``robot`` and its fields)."""
    if isinstance(policy, SineClusters):
        body = {"nominal": list(policy.nominal), "clusters": [list(c) for c in policy.clusters],
                "params": [list(p) for p in policy.params]}  # fmt: skip
    elif isinstance(policy, StepSignals):
        body = {"values": [list(v) for v in policy.values], "period": policy.period}
    else:
        raise TypeError(f"cannot save a {type(policy).__name__}")
    return {"kind": policy.kind, "robot": robot, **body, **extra}


def save_policy(path: str | Path, policy, robot: str, **extra) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, with_digest(policy_to_dict(policy, robot, **extra)), indent=1)
    return path


def load_policy(path: str | Path, robot: Tensegrity | None = None):
    """Read a policy file written by :func:`save_policy` (or ``packaged:NAME``); checks it fits ``robot`` if given."""
    path = resolve(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"policy file {path} does not exist") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"policy file {path} is not valid JSON: {e}") from None
    except (OSError, ValueError) as e:  # a folder, no permission, a NUL in the name
        raise UserError(f"policy file {str(path)!r} cannot be read: {e}") from None
    kind = d.get("kind") if isinstance(d, dict) else None
    if not isinstance(kind, str) or kind not in POLICY_KINDS:
        raise UserError(f"policy file {path}: field 'kind' = {kind!r}: allowed {sorted(POLICY_KINDS)}")
    try:
        pol: SineClusters | StepSignals
        if kind == "sine_clusters":
            pol = SineClusters(tuple(d["nominal"]), tuple(tuple(c) for c in d["clusters"]),
                               tuple(tuple(p) for p in d["params"]))  # fmt: skip
            n = len(pol.nominal)
        else:
            period, values = d["period"], d["values"]
            if isinstance(period, bool) or not isinstance(period, (int, float)):
                raise UserError(f"policy file {path}: field 'period' = {period!r}: must be a number of seconds")
            if not isinstance(values, list) or not all(
                isinstance(row, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in row)
                for row in values
            ):
                raise UserError(f"policy file {path}: field 'values' must be a table of rest lengths [m] (numbers)")
            steps = StepSignals(tuple(tuple(v) for v in values), float(period))
            pol, n = steps, len(steps.values)
    except UserError as e:
        raise e if str(path) in str(e) else UserError(f"policy file {path}: {e}") from None
    except KeyError as e:
        raise UserError(f"policy file {path}: missing field {e.args[0]!r} for kind {kind!r}") from None
    except (TypeError, ValueError) as e:
        raise UserError(f"policy file {path}: {e}") from None
    if robot is not None and n != len(robot.motors):
        raise UserError(
            f"policy file {path} drives {n} motors (robot {d.get('robot')!r}) but {robot.name} has {len(robot.motors)}"
        )
    if robot is not None and isinstance(pol, StepSignals):
        lo, hi = length_bounds(robot)
        for k, values in enumerate(pol.values):
            bad = [v for v in values if not (lo[k] - 1e-9 <= v <= hi[k] + 1e-9)]
            if bad:
                raise UserError(f"policy file {path}: values[{k}] = {bad[0]:.4g} m: motor {k}'s rest length must stay "
                                f"within {lo[k]:.4g}..{hi[k]:.4g} m (its stroke and extension)")  # fmt: skip
    check_digest(d, f"policy file {path}")  # last: a field that is wrong in itself is named as such
    return pol
