"""The controller contract: ``reset(seed)``, then ``controller(t, state)`` -> motor rest-length targets [m].

Every deploy-time controller (flops, stepwise, rolling, gaits, learned policies, the safety layer and
the link wrappers) satisfies :class:`Controller`. Open-loop controllers (``open_loop = True``) ignore
the state, so their targets can be computed ahead for batched rollouts (:func:`open_loop_targets`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from superball.errors import UserError
from superball.model.structure import Tensegrity

if TYPE_CHECKING:
    from superball.physics.mujoco_sim import SimState


@runtime_checkable
class Controller(Protocol):
    """Maps the time since reset [s] and the simulator state to rest-length targets [m].

    Attributes:
        open_loop: True when the targets depend on the time only (the state may be None).
    """

    open_loop: bool

    def reset(self, seed: int | None = None) -> None:
        """Back to the start of an episode; ``seed`` reseeds any randomness (None keeps the controller's own)."""

    def __call__(self, t: float, state: SimState | None) -> np.ndarray:
        """Targets (n_motors,) [m] in ``Tensegrity.motors`` order."""


@runtime_checkable
class CommandAware(Protocol):
    """A controller that wants to know what the motors received for its last targets, when a wrapper (the
    safety layer) changed them: e.g. a policy that remembers its past actions."""

    def commanded(self, targets: np.ndarray) -> None:
        """The rest-length targets (n_motors,) [m] sent to the motors for the controller's last call."""


class Stateless:
    """Mixin for controllers without state: ``reset`` does nothing."""

    def reset(self, seed: int | None = None) -> None:
        return None


def nominal_rest(robot: Tensegrity) -> np.ndarray:
    """Nominal rest lengths of the motors [m], (n_motors,)."""
    return np.array([robot.cable_rest_length(c) for c in robot.motors])


def open_loop_targets(controller: Controller, control_dt: float, duration: float) -> np.ndarray:
    """Targets of an open-loop controller at t = 0, dt, ..., [m], shape (n_steps, n_motors)."""
    if not controller.open_loop:
        raise UserError(f"{type(controller).__name__} is not open-loop: its targets depend on the state")
    n = int(round(duration / control_dt))
    return np.array([controller(k * control_dt, None) for k in range(n)])


class FunctionController(Stateless):
    """A plain function ``f(t, state) -> targets [m]`` as a closed-loop :class:`Controller`."""

    open_loop = False

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, t: float, state) -> np.ndarray:
        return self.fn(t, state)


def as_controller(c) -> Controller:
    """``c`` itself if it satisfies :class:`Controller`, else a plain callable wrapped as one."""
    if isinstance(c, Controller):
        return c
    if not callable(c):
        raise UserError(f"{type(c).__name__} is not a controller: give a callable (t, state) -> targets [m]")
    return FunctionController(c)
