"""First controllers: hold, single flop (§4.4, §6.1), open-loop flop sequence along the ring, sines.

Each satisfies :class:`superball.control.base.Controller` (open loop: the state is ignored) and returns
the motor rest-length targets [m], shape (n_motors,), in ``Tensegrity.motors`` order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superball.control.base import Stateless, nominal_rest
from superball.errors import UserError
from superball.model.structure import Tensegrity
from superball.model.topology import require_ring


@dataclass(frozen=True)
class Hold(Stateless):
    """Keep every motor at its nominal rest length."""

    robot: Tensegrity
    open_loop = True

    def __call__(self, t: float, state=None) -> np.ndarray:
        return nominal_rest(self.robot)


@dataclass(frozen=True)
class SingleFlop(Stateless):
    """Retract one side of the bottom triangle by ``amount`` [m] from ``start`` [s] on (§4.4).

    Attributes:
        robot: the robot.
        cable: name of the actuated cable to retract (a ring side for v1).
        amount: retraction [m] (<= the motor stroke).
        start: time of the step command [s].
        duration: how long the cable stays retracted [s], then it is released.
    """

    robot: Tensegrity
    cable: str
    amount: float = 0.3
    start: float = 0.0
    duration: float = 1e9
    open_loop = True

    def __post_init__(self):
        names = [c.name for c in self.robot.motors]
        if self.cable not in names:
            raise UserError(f"SingleFlop.cable = {self.cable!r}: not an actuated cable; choose from {names}")

    def __call__(self, t: float, state=None) -> np.ndarray:
        out = nominal_rest(self.robot)
        if self.start <= t < self.start + self.duration:
            out[[c.name for c in self.robot.motors].index(self.cable)] -= self.amount
        return out


@dataclass(frozen=True)
class FlopSequence(Stateless):
    """Open-loop rolling of v1 along its ring of faces (§6.1.1): one flop per cycle.

    Cycle k retracts the actuated side of ring face ``ring[(start + k) % 6]`` by ``amount`` [m]
    for ``move_time`` [s], then returns every motor to nominal for ``relax_time`` [s]. The robot
    must start on ring face ``ring[start]`` (the simulator's default face is ``ring[0]``).
    """

    robot: Tensegrity
    amount: float = 0.35
    move_time: float = 2.0
    relax_time: float = 2.0
    start: int = 0
    open_loop = True

    def __post_init__(self):
        ring = require_ring(self.robot, "controller roll")
        if not 0 <= self.start < len(ring.faces):
            raise UserError(f"roll start = {self.start}: a ring index, allowed 0..{len(ring.faces) - 1}")
        names = [c.name for c in self.robot.motors]
        missing = [c for c in ring.cables if c not in names]
        if missing:
            raise UserError(f"ring cables {missing} of {self.robot.name} are not actuated")

    @property
    def period(self) -> float:
        return self.move_time + self.relax_time

    def __call__(self, t: float, state=None) -> np.ndarray:
        out = nominal_rest(self.robot)
        k, phase = divmod(t, self.period)
        if phase < self.move_time:
            ring_cable = require_ring(self.robot, "controller roll").cables
            cable = ring_cable[(self.start + int(k)) % len(ring_cable)]
            out[[c.name for c in self.robot.motors].index(cable)] -= self.amount
        return out


@dataclass(frozen=True)
class SineWaves(Stateless):
    """Every motor follows ``nominal - amplitude (1 + sin(2 pi f t + phase_k)) / 2`` (benchmarks).

    Attributes: amplitude [m], frequency [Hz]; motor k has phase k * 2 pi / n_motors.
    """

    robot: Tensegrity
    amplitude: float = 0.3
    frequency: float = 0.25
    open_loop = True

    def __call__(self, t: float, state=None) -> np.ndarray:
        n = len(self.robot.motors)
        phase = 2 * np.pi * np.arange(n) / n
        return nominal_rest(self.robot) - self.amplitude * 0.5 * (1 + np.sin(2 * np.pi * self.frequency * t + phase))
