"""What a system identification fits to: recordings of a robot's motion at the control rate, read from a run log
(``superball sim``) or a sensor log (encoders, with node positions tracked or estimated by ``superball
estimate``), and cut into the short chunks of multiple shooting.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from superball.errors import UserError
from superball.io.mcap_log import STATE_TOPIC, read_mcap
from superball.io.sensor_log import ENCODERS, ESTIMATE, TRUTH, read_sensor_log
from superball.model.structure import Tensegrity

#: the largest deviation of a log's time step from its median step allowed (share of the step)
CLOCK_TOLERANCE = 0.05
#: a node moving farther than this between two samples [m] marks a break in the recording (a reset between
#: segments, a tracking jump): no chunk spans it
JUMP = 0.5


@dataclass(frozen=True)
class Recording:
    """One recording at the control rate.

    Attributes:
        source: the file (or a description of a simulated recording), for messages and reports.
        kind: ``run log``, ``sensor log (estimate)`` or ``sensor log (truth)`` (with the count of states left out
            outside the encoders' span, if any).
        time: (T,) sample times [s], one control period apart.
        node_pos: (T, n_nodes, 3) node positions [m]; node_vel: (T, n_nodes, 3) node velocities [m/s].
        position_std: (T, n_nodes) 1-sigma uncertainty of each node position [m] (the estimator's, or the
            ``--position-noise`` a log without one is given).
        motor_position: (T, n_motors) cable reeled in from nominal [m] (the encoders).
        targets: (T, n_motors) the rest-length targets [m] commanded for the period that *ends* at each sample
            (row 0 unused), or None: the motors are driven along their measured positions.
        rest_length: (T, n_motors) measured absolute motor rest lengths [m] (a run log), or None: they are the
            model's nominal rest length minus ``motor_position``.
    """

    source: str
    kind: str
    time: np.ndarray
    node_pos: np.ndarray
    node_vel: np.ndarray
    position_std: np.ndarray
    motor_position: np.ndarray
    targets: np.ndarray | None = None
    rest_length: np.ndarray | None = None

    @property
    def dt(self) -> float:
        """The control period [s]."""
        return float(np.median(np.diff(self.time)))

    @property
    def duration(self) -> float:
        return float(self.time[-1] - self.time[0])

    def motor_rest(self, nominal_rest: np.ndarray) -> np.ndarray:
        """(T, n_motors) motor rest lengths [m] for a model whose motors' nominal rest lengths are ``nominal_rest``."""
        return self.rest_length if self.rest_length is not None else nominal_rest - self.motor_position

    def drive(self, nominal_rest: np.ndarray) -> np.ndarray:
        """(T, n_motors) rest-length targets [m] for the period ending at each sample: the commands of a run log,
        else the measured rest lengths at its end (the motors replayed)."""
        return self.targets if self.targets is not None else self.motor_rest(nominal_rest)

    def with_noise(self, position: float, velocity: float, seed: int) -> Recording:
        """The recording as a sensor with Gaussian noise of ``position`` [m] and ``velocity`` [m/s] (1 sigma) per
        axis would see it; ``position_std`` becomes ``position``."""
        rng = np.random.default_rng(seed)
        pos = self.node_pos + rng.normal(0.0, position, self.node_pos.shape)
        vel = self.node_vel + rng.normal(0.0, velocity, self.node_vel.shape)
        std = np.full(self.position_std.shape, float(position))
        return replace(self, node_pos=pos, node_vel=vel, position_std=std, source=f"{self.source} + noise")


def _check_clock(source: str, what: str, t: np.ndarray) -> None:
    if len(t) < 3:
        raise UserError(f"{source}: {what} has {len(t)} samples; a fit needs a recording of several control periods")
    step = np.diff(t)
    dt = float(np.median(step))
    if not dt > 0:
        raise UserError(f"{source}: {what}: the time does not advance (median step {dt:g} s)")
    bad = np.flatnonzero(np.abs(step - dt) > CLOCK_TOLERANCE * dt)
    if len(bad):
        k = int(bad[0])
        raise UserError(f"{source}: {what}: the clock jumps from {t[k]:.4f} s to {t[k + 1]:.4f} s (a step of "
                        f"{step[k]:g} s against the log's {dt:g} s); cut the log at the jump or fill the gap")  # fmt: skip


def _stack(source: str, topic: str, msgs: list[dict], field: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        out = np.array([np.asarray(m[field], float) for m in msgs])
    except (KeyError, TypeError, ValueError) as e:
        raise UserError(f"{source}: channel {topic}: field {field!r} missing or not numeric ({e})") from None
    if out.shape[1:] != shape:
        raise UserError(f"{source}: channel {topic}: field {field!r} has shape {out.shape[1:]} per message; "
                        f"this robot needs {shape}")  # fmt: skip
    return out


def read_recording(path: str | Path, robot: Tensegrity, position_noise: float) -> Recording:
    """A run log or a sensor log as a :class:`Recording` for ``robot``.

    A run log gives node positions, velocities, motor positions, rest lengths and the commanded targets. A sensor
    log gives its encoders and the node positions of ``/estimate/state`` (with the estimator's ``position_std``)
    or, in a simulated log without an estimate, of ``/truth/state``; encoder readings are taken at the state's
    times (linear interpolation), and states before the first or after the last encoder reading are left out (the
    recording's ``kind`` says how many).

    Args:
        position_noise: the 1-sigma node-position uncertainty [m] of a log that states none.

    Raises:
        UserError: not an MCAP log of either kind, a missing channel or field (named), a robot of another size,
            or a clock that jumps.
    """
    path = Path(path)
    source = str(path)
    n, nm = robot.n_nodes, len(robot.motors)
    contents = read_mcap(path, "log", topics=[STATE_TOPIC])
    if "superball" in contents.metadata and contents.messages:
        msgs = [json.loads(data) for _, _, _, data in contents.messages]
        t = _stack(source, STATE_TOPIC, msgs, "time", ())
        _check_clock(source, STATE_TOPIC, t)
        pos = _stack(source, STATE_TOPIC, msgs, "node_pos", (n, 3))
        vel = _stack(source, STATE_TOPIC, msgs, "node_vel", (n, 3))
        mpos = _stack(source, STATE_TOPIC, msgs, "motor_position", (nm,))
        motors = [robot.cables.index(c) for c in robot.motors]
        rest = _stack(source, STATE_TOPIC, msgs, "rest_length", (len(robot.cables),))[:, motors]
        tg = [m.get("targets") or [np.nan] * nm for m in msgs]
        targets = _stack(source, STATE_TOPIC, [{"targets": x} for x in tg], "targets", (nm,))
        targets[1:] = np.where(np.isfinite(targets[1:]), targets[1:], rest[1:])  # no command logged: held
        std = np.full((len(t), n), float(position_noise))
        return Recording(source, "run log", t, pos, vel, std, mpos, targets, rest)
    log = read_sensor_log(path, topics=[ENCODERS, ESTIMATE, TRUTH])
    enc = log.topic(ENCODERS)
    if not enc:
        raise UserError(f"{source}: channel {ENCODERS} is missing or empty; a fit needs the motors' encoders")
    topic = ESTIMATE if log.topic(ESTIMATE) else TRUTH
    states = log.topic(topic)
    if not states:
        raise UserError(f"{source}: neither {ESTIMATE} (from `superball estimate`) nor {TRUTH} holds node "
                        "positions; estimate the log first")  # fmt: skip
    t = _stack(source, topic, states, "time", ())
    _check_clock(source, topic, t)
    pos = _stack(source, topic, states, "node_pos", (n, 3))
    vel = _stack(source, topic, states, "node_vel", (n, 3))
    if topic == ESTIMATE:
        std = _stack(source, topic, states, "position_std", (n,))
        std = np.sqrt(std**2 + position_noise**2)
    else:
        std = np.full((len(t), n), float(position_noise))
    te = _stack(source, ENCODERS, enc, "time", ())
    mp = _stack(source, ENCODERS, enc, "motor_position", (nm,))
    inside = (t >= te[0] - 1e-9) & (t <= te[-1] + 1e-9)  # the states with motor positions known on both sides
    if inside.sum() < 3:
        raise UserError(f"{source}: {ENCODERS} covers {te[0]:.2f}-{te[-1]:.2f} s but {topic} "
                        f"{t[0]:.2f}-{t[-1]:.2f} s; the encoders must cover the state's times")  # fmt: skip
    left_out = int(len(t) - inside.sum())
    t, pos, vel, std = t[inside], pos[inside], vel[inside], std[inside]
    mpos = np.column_stack([np.interp(t, te, mp[:, j]) for j in range(nm)])
    kind = "sensor log (estimate)" if topic == ESTIMATE else "sensor log (truth)"
    if left_out:
        kind = f"{kind[:-1]}; {left_out} states outside the encoders' span left out)"
    return Recording(source, kind, t, pos, vel, std, mpos)


@dataclass(frozen=True)
class Chunk:
    """One shooting interval: ``steps`` control periods of recording ``recording`` from sample ``start``."""

    recording: int
    start: int
    steps: int


def chunks(recordings: tuple[Recording, ...], chunk_s: float) -> tuple[Chunk, ...]:
    """The recordings cut into consecutive chunks of ``chunk_s`` seconds (a shorter tail is dropped); a chunk whose
    samples are not all finite (a lost estimate) or that spans a break (a node moving more than :data:`JUMP`
    between two samples) is left out."""
    out = []
    for i, r in enumerate(recordings):
        steps = max(1, round(chunk_s / r.dt))
        moved = np.linalg.norm(np.diff(r.node_pos, axis=0), axis=2).max(axis=1)  # (T - 1,) [m]
        for s in range(0, len(r.time) - steps, steps):
            window = slice(s, s + steps + 1)
            finite = np.isfinite(r.node_pos[window]).all() and np.isfinite(r.node_vel[s]).all() \
                and np.isfinite(r.motor_position[window]).all()  # fmt: skip
            if finite and not (moved[s : s + steps] > JUMP).any():
                out.append(Chunk(i, s, steps))
    return tuple(out)


def simulate(sim, controller, duration: float, *, seed: int = 0, face: int | None = None,
             source: str = "simulated") -> Recording:  # fmt: skip
    """A :class:`Recording` of ``controller`` (``(t, state) -> targets``) driving ``sim`` for ``duration`` s from
    :meth:`~superball.physics.mujoco_sim.Simulator.reset` (``seed``, ``face``), like a run log of ``superball
    sim`` (exact states; ``position_std`` 0, to be set by :meth:`Recording.with_noise` or kept for a noise-free
    check)."""
    state = sim.reset(seed=seed, face=face)
    motors = np.asarray(sim.motor_index)
    rows = [(state.time, state.node_pos, state.node_vel, state.motor_position, np.full(sim.n_motors, np.nan),
             state.rest_length[motors])]  # fmt: skip
    for _ in range(round(duration / sim.control_dt)):
        targets = np.asarray(controller(sim.time, state), float)
        state = sim.step(targets)
        rows.append((state.time, state.node_pos, state.node_vel, state.motor_position, targets,
                     state.rest_length[motors]))  # fmt: skip
    t, pos, vel, mpos, tg, rest = (np.array(col) for col in zip(*rows))
    return Recording(source, "run log", t, pos, vel, np.full(pos.shape[:2], 1e-3), mpos, tg, rest)
