"""First controllers: hold, single flop (§4.4, §6.1), open-loop flop sequence along the ring, sines.

A controller is called as ``controller(t, state)`` with the time since reset [s] and the
:class:`~superball.physics.mujoco_sim.SimState` (open-loop controllers ignore it) and returns the
motor rest-length targets [m], shape (n_motors,), in ``Tensegrity.motors`` order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superball.errors import UserError
from superball.model.structure import Tensegrity


def nominal_rest(robot: Tensegrity) -> np.ndarray:
    """Nominal rest lengths of the motors [m], (n_motors,)."""
    return np.array([robot.cable_rest_length(c) for c in robot.motors])


@dataclass(frozen=True)
class Hold:
    """Keep every motor at its nominal rest length."""

    robot: Tensegrity
    open_loop = True

    def __call__(self, t: float, state=None) -> np.ndarray:
        return nominal_rest(self.robot)


@dataclass(frozen=True)
class SingleFlop:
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
class FlopSequence:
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
        if not self.robot.meta.get("ring_cable"):
            raise UserError(f"{self.robot.name} has no ring actuation pattern; FlopSequence needs one (v1)")
        names = [c.name for c in self.robot.motors]
        missing = [c for c in self.robot.meta["ring_cable"] if c not in names]
        if missing:
            raise UserError(f"ring cables {missing} of {self.robot.name} are not actuated")

    @property
    def period(self) -> float:
        return self.move_time + self.relax_time

    def __call__(self, t: float, state=None) -> np.ndarray:
        out = nominal_rest(self.robot)
        k, phase = divmod(t, self.period)
        if phase < self.move_time:
            ring_cable = self.robot.meta["ring_cable"]
            cable = ring_cable[(self.start + int(k)) % len(ring_cable)]
            out[[c.name for c in self.robot.motors].index(cable)] -= self.amount
        return out


@dataclass(frozen=True)
class SineWaves:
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


CONTROLLERS = {"hold": Hold, "flop": SingleFlop, "roll": FlopSequence, "sines": SineWaves}


def make_controller(spec: str, robot: Tensegrity):
    """Build a controller from ``"NAME[:key=value,...]"``: hold, flop:cable=c18,amount=0.3, roll, sines,
    stepwise[:move_time=2,relax_time=1,steer=0.1,steer_face=2], rolling[:seed=0,configs=PATH,detect=state] (the
    face-triggered rolling gait of :mod:`superball.control.rolling`), ``gait:PATH`` (a saved open-loop
    gait) or ``policy:PATH`` (a learned MDGPS policy from ``superball mdgps train``)."""
    name, _, args = spec.partition(":")
    if name == "gait":
        from superball.control.gaits import load_policy

        if not args:
            raise UserError("controller gait needs a file: gait:PATH (a policy file from superball coevolve/crater)")
        return load_policy(args, robot)
    if name == "stepwise":
        return _stepwise(robot, args)
    if name == "rolling":
        return _rolling(robot, args)
    if name == "policy":
        from superball.learning.mdgps.train import load_policy_controller

        if not args:
            raise UserError("controller policy needs a file: policy:PATH (a policy.npz from superball mdgps train)")
        return load_policy_controller(args, robot)
    if name not in CONTROLLERS:
        raise UserError(f"unknown controller {name!r}; choose one of {sorted(CONTROLLERS)}")
    kwargs = {}
    for item in filter(None, args.split(",")):
        key, eq, val = item.partition("=")
        if not eq:
            raise UserError(f"controller {spec!r}: expected key=value, got {item!r}")
        try:
            kwargs[key] = int(val) if key == "start" else float(val)
        except ValueError:
            kwargs[key] = val
    if name == "flop" and "cable" not in kwargs:
        ring = robot.meta.get("ring_cable")
        if not ring:
            raise UserError("controller flop needs cable=NAME for a robot without a ring pattern")
        kwargs["cable"] = ring[0]
    try:
        return CONTROLLERS[name](robot, **kwargs)
    except TypeError as e:
        raise UserError(f"controller {spec!r}: {e}") from None


def open_loop_targets(controller, control_dt: float, duration: float) -> np.ndarray:
    """Targets of an open-loop controller at t = 0, dt, ..., [m], shape (n_steps, n_motors)."""
    if not getattr(controller, "open_loop", False):
        raise UserError(f"{type(controller).__name__} is not open-loop")
    n = int(round(duration / control_dt))
    return np.array([controller(k * control_dt) for k in range(n)])


def _stepwise(robot: Tensegrity, args: str):
    """The closed-loop stepwise controller with the packaged configurations and a freshly trained classifier."""
    from superball.control.stepwise import StepwiseController, load_configs, load_timing
    from superball.estimation.faces import default_classifier

    kwargs = dict(load_timing())
    for item in filter(None, args.split(",")):
        key, eq, val = item.partition("=")
        if not eq or key not in ("move_time", "relax_time", "wait_time", "steer", "steer_face", "seed"):
            raise UserError(f"controller stepwise: unknown option {item!r}; allowed move_time, relax_time, wait_time, "
                             "steer, steer_face, seed")  # fmt: skip
        try:
            kwargs[key] = int(val) if key in ("steer_face", "seed") else float(val)
        except ValueError:
            raise UserError(f"controller stepwise: {key} must be a number, got {val!r}") from None
    return StepwiseController(robot, load_configs(None, robot), default_classifier(robot), **kwargs)


def _rolling(robot: Tensegrity, args: str):
    """The face-triggered rolling controller (packaged or given configurations, a freshly trained classifier)."""
    from superball.control.rolling import RollingController, load_rolling
    from superball.estimation.faces import default_classifier

    kwargs, path, detect = {}, None, "classifier"
    for item in filter(None, args.split(",")):
        key, eq, val = item.partition("=")
        if not eq or key not in ("seed", "configs", "detect"):
            raise UserError(f"controller rolling: unknown option {item!r}; allowed seed=N, configs=PATH, "
                             "detect=classifier|state")  # fmt: skip
        if key == "configs":
            path = val
            continue
        if key == "detect":
            detect = val
            continue
        try:
            kwargs[key] = int(val)
        except ValueError:
            raise UserError(f"controller rolling: seed must be an integer, got {val!r}") from None
    configs = load_rolling(path, robot, detect)  # checks detect
    return RollingController(robot, configs, default_classifier(robot) if detect == "classifier" else None, **kwargs)
