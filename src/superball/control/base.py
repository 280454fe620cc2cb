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


#: the members of the :class:`Controller` Protocol
CONTROLLER_MEMBERS = ("open_loop", "reset", "__call__")


def as_controller(c) -> Controller:
    """``c`` itself if it satisfies :class:`Controller`; a plain function ``(t, state) -> targets`` wrapped as a
    closed-loop one. An object that implements part of the Protocol (e.g. ``reset`` and ``__call__`` without
    ``open_loop``) is refused, naming what it lacks: wrapping it would hide its ``reset``."""
    if isinstance(c, Controller):
        return c
    has = [m for m in CONTROLLER_MEMBERS if m != "__call__" and hasattr(c, m)]
    if has:
        lacks = [m for m in CONTROLLER_MEMBERS if not hasattr(c, m)]
        raise TypeError(f"{type(c).__name__} implements part of the Controller protocol ({', '.join(has)}) but "
                        f"lacks {', '.join(lacks)}: give it the rest, or pass a plain function")  # fmt: skip
    if not callable(c):
        raise UserError(f"{type(c).__name__} is not a controller: give a callable (t, state) -> targets [m]")
    return FunctionController(c)


def check_controller(controller, robot: Tensegrity, state: SimState, *, steps: int = 3, dt: float = 0.1) -> None:
    """Exercise ``controller`` against the :class:`Controller` contract and raise ``AssertionError`` saying what
    is wrong (in the spirit of Gymnasium's ``check_env``).

    Checked: every member of the Protocol is there; ``open_loop`` is a bool; ``reset(seed)`` and ``reset()``
    return None; each call returns a finite float array of shape (n_motors,) [m] that is a new array (a caller
    may keep it); after ``reset(seed)`` with the same seed the same targets come back (the same seed, the same
    result); an open-loop controller gives the same targets with ``state=None``.

    Args:
        controller: the object to check; robot: the robot it was made for; state: a state of that robot.
        steps: calls per episode checked; dt: time between them [s].
    """
    lacks = [m for m in CONTROLLER_MEMBERS if not hasattr(controller, m)]
    assert not lacks, f"{type(controller).__name__} lacks {', '.join(lacks)} of the Controller protocol"
    assert isinstance(controller.open_loop, bool), f"open_loop = {controller.open_loop!r}: must be a bool"
    n = len(robot.motors)

    def episode(seed: int) -> list[np.ndarray]:
        assert controller.reset(seed) is None, "reset(seed) must return None"
        out: list[np.ndarray] = []
        returned: list[np.ndarray] = []
        for k in range(steps):
            u = controller(k * dt, state)
            assert not any(u is r for r in returned), (
                f"call {k}: returned an array it returned before; return a new one"
            )
            returned.append(u)
            assert isinstance(u, np.ndarray), f"call {k}: returned {type(u).__name__}, not a numpy array"
            assert u.shape == (n,), f"call {k}: targets of shape {u.shape}, expected ({n},) for {robot.name}"
            assert np.issubdtype(u.dtype, np.floating) and np.isfinite(u).all(), f"call {k}: non-finite targets {u}"
            out.append(u.copy())
        return out

    first, again = episode(7), episode(7)
    for k, (a, b) in enumerate(zip(first, again)):
        assert np.array_equal(a, b), f"call {k}: reset(7) twice gave other targets ({a} vs {b}): reset misses state"
    if controller.open_loop:
        controller.reset(7)
        blind = [controller(k * dt, None) for k in range(steps)]
        for k, (a, b) in enumerate(zip(first, blind)):
            assert np.array_equal(a, b), f"call {k}: open_loop is True but the targets depend on the state"
    assert controller.reset() is None, "reset() must return None"
