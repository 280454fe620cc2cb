"""A dynamic safety filter: each command is checked by simulating the next control periods before it is sent.

The static checks of :mod:`.check` bound the tensions of a configuration at rest; rolling loads the cables
dynamically (impacts, swinging rods, the motors' own acceleration), beyond any static bound. The filter predicts
instead: from the plant's state it steps a few candidate commands together through :func:`mujoco.rollout` on
a copy of the plant's model (the same MuJoCo model, with an actuator-force sensor on every motor cable), each
for one control period and then one period of holding (so the command leaves the robot in a state it can stop
in), and sends the candidate closest (L1) to the controller's command whose predicted motor-cable tensions stay
at or below each motor's safe tension, minus ``margin``, in every physics substep. The candidates are the
command, the command scaled towards the motors' current rest lengths, holding, and moving half or all the way
towards the nominal rest lengths (which carry only the pretension: the way out of a configuration that is
unsafe even at rest). When none is predicted safe and ``search`` > 0, a cross-entropy search looks further: each
of its ``search`` rounds rolls out :data:`SEARCH_SAMPLES` motor-speed commands drawn around the least unsafe one
so far (Gaussian in each motor's share of its top speed, the spread taken from the :data:`SEARCH_ELITES` least
unsafe), and the closest command predicted safe is sent as soon as one is found; when none is, the one with the
smallest predicted excess.

With the plant's true state the prediction is the plant's own next periods, up to the constraint solver's warm
start, which the state does not carry. Behind an estimated state the prediction is only as good as the estimate:
``margin`` [N] buys room for its error (``benchmarks/probes/dynamic_filter.py`` measures how the share of substeps
above the limit grows with state error).
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import rollout

from superball.control.base import CommandAware, as_controller
from superball.errors import UserError
from superball.physics.mujoco_sim import SimState, Simulator

#: The command's scales towards the current rest lengths tried after the command itself (then holding, scale 0).
SCALES = (0.75, 0.5, 0.25)
#: How far towards the nominal rest lengths the relaxing candidates move from the current ones.
RELAX = (0.5, 1.0)
#: Commands rolled out per round of the cross-entropy search, and the least unsafe ones its next draw centres on.
SEARCH_SAMPLES, SEARCH_ELITES = 16, 4
#: The first round's spread, in shares of each motor's top speed.
SEARCH_SPREAD = 0.5


class DynamicFilter:
    """Wrap a controller ``controller(t, state) -> rest-length targets [m]`` so that only commands whose predicted
    tensions stay under the motors' safe tensions reach the motors (see the module's docstring).

    Args:
        controller: the wrapped controller (None: a filter of given commands, :meth:`filter`).
        sim: the plant's simulator; its model (robot, terrain, world, variant) is the prediction's, copied at
            construction from its ``MjSpec`` (parameters changed later on the compiled model are not seen).
        margin: tension margin [N] below each motor's safe tension, room for the state's error (>= 0).
        scales: scales of the command towards the current rest lengths tried after it, each in (0, 1).
        hold_periods: control periods of holding simulated after each candidate's period (>= 0).
        search: rounds of the cross-entropy search when no candidate is predicted safe (0: none).
        seed: of the search's draws.

    Attributes:
        replaced / calls: commands replaced / filtered; predicted_over: calls where nothing sent was predicted safe;
        searched / found: calls that searched / whose search found a command predicted safe.
    """

    def __init__(self, controller, sim: Simulator, margin: float = 0.0, scales=SCALES, hold_periods: int = 1,
                 search: int = 0, seed: int = 0):  # fmt: skip
        if not (np.isfinite(margin) and margin >= 0):
            raise UserError(f"dynamic filter margin = {margin} N: must be a finite tension >= 0")
        scales = tuple(float(s) for s in scales)
        if not all(0 < s < 1 for s in scales):
            raise UserError(f"dynamic filter scales = {scales}: each must lie in (0, 1)")
        if hold_periods < 0:
            raise UserError(f"dynamic filter hold_periods = {hold_periods}: must be >= 0")
        if search < 0:
            raise UserError(f"dynamic filter search = {search}: must be a number of rounds >= 0")
        self.search, self.seed, self.rng = int(search), seed, np.random.default_rng(seed)
        self.controller = None if controller is None else as_controller(controller)
        self.margin, self.scales, self.hold_periods = float(margin), scales, int(hold_periods)
        spec = sim.spec.copy()
        robot = sim.robot
        motors = [robot.cables[k].name for k in sim.motor_index]
        for name in motors:
            spec.add_sensor(name=f"filter_force_{name}", type=mujoco.mjtSensor.mjSENS_ACTUATORFRC,
                            objtype=mujoco.mjtObj.mjOBJ_ACTUATOR, objname=name)  # fmt: skip
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self._datas = [self.data]
        m = self.model
        self.motor_act = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in motors])
        self.motor_actadr = m.actuator_actadr[self.motor_act]
        first = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"filter_force_{motors[0]}")
        self.force_adr = m.sensor_adr[first] + np.arange(len(motors))
        self.safe = np.array([robot.cables[k].drive.safe_tension for k in sim.motor_index], float) - self.margin
        self.rest_limits, self.max_speed = sim.rest_limits.copy(), sim.max_speed.copy()
        self.nominal = sim.nominal_rest.copy()
        self.control_dt, self.n_sub = sim.control_dt, sim.n_sub
        self.lagged, self.lag_gain = sim.lagged, sim.lag_gain  # lagged motors: speeds follow commands per substep
        self._state = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
        self.replaced = self.calls = self.predicted_over = self.searched = self.found = 0
        self.open_loop = False

    def reset(self, seed: int | None = None) -> None:
        """Reset the wrapped controller, the counters and the search's draws (``seed``: its seed, else the one given)."""
        if self.controller is not None:
            self.controller.reset(seed)
        self.replaced = self.calls = self.predicted_over = self.searched = self.found = 0
        self.rng = np.random.default_rng(self.seed if seed is None else seed)

    def _initial_state(self, state: SimState) -> np.ndarray:
        d = self.data
        d.time, d.qpos[:], d.qvel[:], d.act[:] = state.time, state.qpos, state.qvel, state.act
        mujoco.mj_getState(self.model, d, self._state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        return self._state.copy()

    def candidates(self, targets: np.ndarray, rest: np.ndarray) -> np.ndarray:
        """Candidate rest-length targets (K, n_motors) [m]: ``targets`` (clipped to the motors' range), scaled towards
        the current rest lengths ``rest`` (n_motors,) [m] by :attr:`scales`, ``rest`` itself (holding), then
        :data:`RELAX` of the way from ``rest`` to the nominal rest lengths."""
        t = np.clip(np.asarray(targets, float), self.rest_limits[0], self.rest_limits[1])
        s = np.array([1.0, *self.scales, 0.0])[:, None]
        r = np.array(RELAX)[:, None]
        return np.vstack([rest + s * (t - rest), rest + r * (self.nominal - rest)])

    def predict(self, state: SimState, targets: np.ndarray) -> np.ndarray:
        """Largest predicted excess over each motor's safe tension minus the margin [N] (K,), over every physics substep
        of one control period towards each row of rest-length ``targets`` (K, n_motors) [m] and :attr:`hold_periods`
        of holding after it, from ``state``; <= 0: predicted safe."""
        return (self.tensions(state, targets) - self.safe).max(axis=(1, 2))

    def tensions(self, state: SimState, targets: np.ndarray) -> np.ndarray:
        """Predicted motor-cable tensions [N], (K, substeps, n_motors), of every physics substep of one control period
        towards each row of rest-length ``targets`` (K, n_motors) [m], then :attr:`hold_periods` of holding."""
        targets = np.atleast_2d(np.asarray(targets, float))
        K = len(targets)
        rest = state.act[self.motor_actadr]
        rate = np.clip((targets - rest) / self.control_dt, -self.max_speed, self.max_speed)
        n = self.n_sub * (1 + self.hold_periods)
        ctrl = np.zeros((K, n, self.model.nu))
        if self.lagged:  # each substep the speed closes lag_gain of its gap to the command, as the plant's motors do
            speed = np.repeat(state.motor_speed[None], K, axis=0)
            for k in range(n):
                command = rate if k < self.n_sub else 0.0
                speed = speed + self.lag_gain * (command - speed)
                ctrl[:, k, self.motor_act] = speed
        else:
            ctrl[:, : self.n_sub, self.motor_act] = rate[:, None, :]
        _, sensor = rollout.rollout(self.model, self._datas, self._initial_state(state)[None], ctrl)
        return -sensor[:, :, self.force_adr]

    def filter(self, targets: np.ndarray, state: SimState) -> tuple[np.ndarray, bool]:
        """(the rest-length targets (n_motors,) [m] to send for the command ``targets`` from ``state``, replaced)."""
        rest = state.act[self.motor_actadr]
        cands = self.candidates(targets, rest)
        excess = self.predict(state, cands)
        if not (excess <= 0).any() and self.search:
            cands, excess = self._search(state, rest, cands, excess)
        ok = np.flatnonzero(excess <= 0)
        if len(ok):
            k = int(ok[np.argmin(np.abs(cands[ok] - cands[0]).sum(axis=1))])
        else:
            self.predicted_over += 1
            k = int(np.argmin(excess))
        return cands[k], k != 0

    def _search(self, state: SimState, rest: np.ndarray, cands: np.ndarray,
                excess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """The cross-entropy search (see the module docstring): ``cands`` and ``excess`` with every command it rolled
        out appended, stopping after the round that finds one predicted safe."""
        self.searched += 1
        step = self.max_speed * self.control_dt  # [m] each motor's travel in one period at top speed
        u = np.clip((cands - rest) / step, -1.0, 1.0)  # each candidate as shares of top speed
        order = np.argsort(excess)
        mean, spread = u[order[0]], np.full(u.shape[1], SEARCH_SPREAD)
        for _ in range(self.search):
            draw = np.clip(mean + spread * self.rng.standard_normal((SEARCH_SAMPLES, len(mean))), -1.0, 1.0)
            new = np.clip(rest + draw * step, self.rest_limits[0], self.rest_limits[1])
            e = self.predict(state, new)
            cands, excess, u = np.vstack([cands, new]), np.concatenate([excess, e]), np.vstack([u, draw])
            if (e <= 0).any():
                self.found += 1
                break
            elite = u[np.argsort(excess)[:SEARCH_ELITES]]
            mean, spread = elite[0], np.maximum(elite.std(axis=0), 0.05)
        return cands, excess

    def __call__(self, t: float, state=None) -> np.ndarray:
        if self.controller is None:
            raise TypeError("a DynamicFilter made without a controller only filters commands (filter)")
        if state is None:
            raise UserError("the dynamic filter needs the state (it predicts from it): run it closed loop")
        out, replaced = self.filter(self.controller(t, state), state)
        self.calls += 1
        self.replaced += int(replaced)
        if isinstance(self.controller, CommandAware):
            self.controller.commanded(out)
        return out
