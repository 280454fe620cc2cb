"""Sensor and link corruption, one module for every user: noise, bias, drop-out with hold, lag, packet loss.

* :class:`ImuNoise`: accelerometer white noise and bias of the MPU6000 (§4.2.2), used by the face
  classifier's training data and the stepwise/rolling controllers.
* :class:`ObservationNoise`: Gaussian noise as a share of each reading's range plus drop-out (a lost
  reading holds its last value): the input noise of Table 6.1, used by MDGPS training, the deployed
  policy controller and the reality-gap check.
* :class:`CommandLink`: commands that arrive ``lag_steps`` control periods late and are lost per motor
  with a probability (that motor keeps its last target): the 10 Hz link of the reality-gap check.

Randomness is passed in as a seed or ``np.random.Generator``; the same seed gives the same sequence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superball.errors import UserError
from superball.seeding import generator_from_state, generator_state


@dataclass(frozen=True)
class ImuNoise:
    """Accelerometer errors of the MPU6000 (§4.2.2), per reading.

    Attributes:
        sigma: white noise standard deviation [m/s^2] (400 ug/sqrt(Hz) at ~100 Hz bandwidth ~ 0.04).
        bias: standard deviation of a constant bias per sensor and sample [m/s^2].
    """

    sigma: float = 0.04
    bias: float = 0.1

    def apply(self, acc: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return acc + rng.normal(0.0, self.sigma, acc.shape) + rng.normal(0.0, self.bias, acc.shape)


class ObservationNoise:
    """Noise of std ``noise`` x ``scale`` per reading, then drop-out: each reading is lost with probability
    ``dropout`` and holds its last value (a lost sensor packet).

    Args:
        noise: share of each reading's range, in [0, 1).
        dropout: probability that a reading is lost, in [0, 1).
        scale: (d,) range of each reading (e.g. ``observation_range``), in its unit.
        seed: seed of the noise; :meth:`reset` restarts the sequence.
    """

    def __init__(self, noise: float, dropout: float, scale: np.ndarray, seed: int = 0):
        if not (0.0 <= noise < 1.0 and 0.0 <= dropout < 1.0):
            raise UserError(f"input noise = {noise}, dropout = {dropout}: both must be in [0, 1)")
        self.noise, self.dropout, self.scale = float(noise), float(dropout), np.asarray(scale, float)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Restart the noise sequence (with ``seed``, or the last one) and forget the held readings."""
        if seed is not None:
            self.seed = seed
        self.rng = np.random.default_rng(self.seed)
        self.last: np.ndarray | None = None

    def state(self) -> dict:
        """What continues this noise exactly (:meth:`set_state`): its seed, generator and held readings."""
        return {"seed": self.seed, "rng": generator_state(self.rng),
                "last": None if self.last is None else self.last.copy()}  # fmt: skip

    def set_state(self, state: dict) -> None:
        """Continue from a :meth:`state`."""
        rng = generator_from_state(state["rng"], "observation noise")
        assert rng is not None, "observation noise always has a generator"
        self.seed, self.rng = state["seed"], rng
        self.last = None if state["last"] is None else np.array(state["last"], float)

    def use(self, rng: np.random.Generator) -> None:
        """Draw from ``rng`` (shared with the caller, e.g. a training loop) and forget the held readings."""
        self.rng, self.last = rng, None

    def __call__(self, o: np.ndarray) -> np.ndarray:
        """The corrupted copy of the readings ``o`` (d,)."""
        o = np.array(o, float)
        if self.noise:
            o = o + self.rng.normal(0.0, self.noise * self.scale)
        if self.dropout and self.last is not None:
            lost = self.rng.random(len(o)) < self.dropout
            o[lost] = self.last[lost]
        self.last = o
        return o


class CommandLink:
    """Commands delivered ``lag_steps`` calls late; each motor's command lost with probability ``loss``.

    Args:
        initial: (n_motors,) targets the motors hold before the first command arrives [m].
        lag_steps: delay in control periods (>= 0); loss: probability in [0, 1); seed: of the losses.
    Attributes: ``last`` the targets the motors hold [m]; ``lost`` / ``sent`` counts of motor commands.
    """

    def __init__(self, initial: np.ndarray, lag_steps: int, loss: float, seed: int):
        self.initial = np.asarray(initial, float)
        self.lag_steps, self.loss, self.seed = int(lag_steps), float(loss), seed
        self.reset()

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.seed)
        self.queue: list[np.ndarray] = []
        self.last = self.initial.copy()
        self.lost = self.sent = 0

    def __call__(self, u: np.ndarray) -> np.ndarray:
        """Send ``u`` (n_motors,) [m]; returns the targets the motors hold after this period."""
        self.queue.append(np.asarray(u, float))
        if len(self.queue) > self.lag_steps:
            u = self.queue.pop(0)
            ok = self.rng.random(len(u)) >= self.loss
            self.last = np.where(ok, u, self.last)
            self.lost += int((~ok).sum())
            self.sent += len(u)
        return self.last
