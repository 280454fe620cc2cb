"""Many simulations of one robot stepped together on MuJoCo's thread pool (``mujoco.batch``).

Each simulation keeps its own :class:`~superball.physics.mujoco_sim.Simulator` (its model, for the
per-simulation parameters, and its data, for resets); the control periods run in one
:class:`mujoco.batch.Batch` call over all of them. A period gives, bit for bit, what
:meth:`Simulator.advance_peak` and :meth:`Simulator.state` give one simulation: the same controls,
substeps, accelerometer mean, peak tension and safe-limit exceedances, and the same instability checks
(the energy balance is computed from the batch's state at the period's end, as the simulator does).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np

from superball.errors import UserError
from superball.physics import extract
from superball.physics.mujoco_sim import ENERGY_EVERY, ENERGY_MARGIN, SPEED_LIMIT, SPIN_LIMIT, Simulator

_POS = int(mujoco.mjtStage.mjSTAGE_POS)
_CTRL = int(mujoco.mjtState.mjSTATE_CTRL)
#: what :meth:`BatchSimulator.state` keeps: MuJoCo's integration state in the batch and the checks' references
_STATE = ("qpos", "qvel", "act", "ctrl", "warmstart", "mjtime", "acc_mean", "periods", "_v0", "_e0", "_e_scale",
          "_power", "_t_base")  # fmt: skip


@dataclass(frozen=True)
class BatchPeriod:
    """What one control period of the stepped simulations gave (arrays over the stepped ids).

    Attributes:
        ids: the simulations stepped, (n,).
        peak_tension: the largest cable tension over the period's physics substeps [N], (n,).
        substeps_over: substeps in which some motor cable pulled above its safe tension, (n,).
        unstable: the reason a simulation became unstable, or None, per stepped simulation.
    """

    ids: np.ndarray
    peak_tension: np.ndarray
    substeps_over: np.ndarray
    unstable: tuple[str | None, ...]


class BatchSimulator:
    """``len(sims)`` simulations of one robot layout, stepped in one call per control period.

    Args:
        sims: one simulator per simulation; their models may differ in parameters (masses, friction,
            stiffness, gravity, terrain heights) but not in sizes, motor limits or rest lengths. Each is placed with its own
            :meth:`Simulator.reset` and copied in with :meth:`load`. Motors with a lag (``motor.lag``) follow
            their commanded speeds substep by substep, as in the simulator.
        nthread: threads of the batch (default: the CPU cores this process may use).
    """

    def __init__(self, sims: Sequence[Simulator], nthread: int | None = None):
        if not sims:
            raise UserError("BatchSimulator needs at least one simulation")
        first = sims[0]
        sizes = ("nq", "nv", "na", "nu", "nbody", "ngeom", "nsensordata")
        for k, s in enumerate(sims):
            if any(getattr(s.model, n) != getattr(first.model, n) for n in sizes) or s.n_sub != first.n_sub:
                raise UserError(f"simulation {k} has another model layout or physics step than simulation 0")
        if nthread is None:
            nthread = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        if int(nthread) < 1:
            raise UserError(f"nthread = {nthread!r}: must be an integer >= 1")
        self.sims = list(sims)
        self.n = len(self.sims)
        self.layout = first.layout
        self.n_sub, self.control_dt, self.physics_dt = first.n_sub, first.control_dt, first.world.physics_dt
        self.mean_acc = first.world.accelerometer == "mean"
        self.nthread = int(nthread)
        self.batch = mujoco.batch.Batch(first.model, self.n, nthread=self.nthread)
        #: per simulation whether its motors lag, and each motor's lag gain (:attr:`Simulator.lag_gain`)
        self.lagged = np.array([s.lagged for s in self.sims])
        self.lag_gain = np.stack([s.lag_gain for s in self.sims])
        self.set_models()
        b = self.batch
        self.qpos, self.qvel, self.act, self.ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("act"), b.bind("ctrl")
        self.warmstart, self.mjtime = b.bind("qacc_warmstart"), b.bind("time")
        self.xmat = b.bind("xmat")
        self.acc_mean = np.zeros((self.n, len(self.layout.acc_idx)))
        self.periods = np.zeros(self.n, int)
        self._v0 = np.zeros(self.n)
        lay = self.layout
        self._check_safe = bool(np.isfinite(lay.safe_tension).any())
        self.index = first.state_index
        self._mass = np.tile(np.concatenate([lay.rod_mass, lay.pay_mass]), (self.n, 1))  # per simulation [kg]
        self._weights = np.tile(self.index.weights, (self.n, 1))  # each body's share of its simulation's mass
        nb, nc = len(lay.body_ids), len(lay.cable_act)
        self._inertia, self._gravity = np.zeros((self.n, nb, 3)), np.zeros((self.n, 3))
        self._k, self._fmax = np.zeros((self.n, nc)), np.zeros((self.n, nc))
        self._e0, self._e_scale, self._power, self._t_base = (np.zeros(self.n) for _ in range(4))
        self.length = b.bind("actuator_length")

    @property
    def time(self) -> np.ndarray:
        """Simulated time since each simulation's reset [s], (n,)."""
        return self.periods * self.control_dt

    def set_models(self) -> None:
        """Run every simulation on its simulator's current model (call again after replacing one)."""
        self.batch.set_models([s.model for s in self.sims])

    # ---- placing ---------------------------------------------------------------------
    def load(self, i: int) -> None:
        """Copy simulation ``i``'s simulator state (after its :meth:`Simulator.reset`) into the batch."""
        s, d = self.sims[i], self.sims[i].data
        self.qpos[i], self.qvel[i], self.act[i], self.ctrl[i] = d.qpos, d.qvel, d.act, d.ctrl
        self.warmstart[i], self.mjtime[i] = d.qacc_warmstart, d.time
        acc = s.snapshot().acc_mean
        self.acc_mean[i] = d.sensordata[self.layout.acc_idx] if acc is None else acc
        self.periods[i] = 0
        self._v0[i] = s.start_speed  # the speed check's allowance, as the simulator's
        own = self._take_model(i)
        self.batch.forward([i], stage=_POS)  # the cable lengths of the loaded state, for its energy
        kinetic, potential, elastic = self._energy([i])
        self._e0[i] = kinetic[0] + potential[0] + elastic[0]
        self._e_scale[i] = kinetic[0] + elastic[0] + own.energy_scale
        self._power[i], self._t_base[i] = own.motor_power, self.mjtime[i]

    def _take_model(self, i: int):
        """Copy what the checks read of simulation ``i``'s model (masses, inertias, gravity, cable stiffness and
        force limits) into the batch; returns its layout."""
        s = self.sims[i]
        own = s.layout
        self._mass[i] = np.concatenate([own.rod_mass, own.pay_mass])
        self._weights[i] = self._mass[i] / np.sum(self._mass[i])  # as StateIndex.build computes them
        self._inertia[i] = s.model.body_inertia[own.body_ids]
        self._gravity[i] = s.model.opt.gravity
        self._k[i], self._fmax[i] = own.stiffness, own.force_max
        return own

    def state(self) -> dict[str, np.ndarray]:
        """Every simulation's full state in the batch, to continue from it exactly with :meth:`set_state`:
        MuJoCo's integration state (time, qpos, qvel, act, ctrl, the solver's warm start), the accelerometer
        means, the periods since each reset and the instability checks' references. Arrays with n rows."""
        return {name: np.array(getattr(self, name), copy=True) for name in _STATE}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Put every simulation back into a :meth:`state` of a batch of the same size and layout, on each
        simulator's current model (set a replaced model with :meth:`set_models` first)."""
        for name in _STATE:
            value = np.asarray(state.get(name))
            if value.shape != getattr(self, name).shape:
                raise UserError(f"batch state: {name} of shape {value.shape} does not fit this batch "
                                f"({getattr(self, name).shape}): it was taken of another robot or batch size")  # fmt: skip
        for i in range(self.n):
            self._take_model(i)
        for name in _STATE:
            getattr(self, name)[...] = state[name]
        self.batch.forward(np.arange(self.n), stage=_POS)  # positions and cable lengths of the restored state

    # ---- stepping --------------------------------------------------------------------
    def step(self, targets: np.ndarray | None, ids=None, *, record_limits: bool = False) -> BatchPeriod:
        """One control period of simulations ``ids`` (default all) towards rest-length ``targets`` [m],
        (len(ids), n_motors) (None: hold the rest lengths), as :meth:`Simulator.advance_peak` does. With
        ``record_limits`` each simulation's :attr:`Simulator.limits` also gets the period's safe-limit exceedances,
        as its own stepping records them."""
        lay = self.layout
        ids = np.arange(self.n) if ids is None else np.asarray(ids, int)
        ctrl = np.zeros((len(ids), self.ctrl.shape[1]))
        if targets is not None:
            t = np.asarray(targets, float)
            if t.shape != (len(ids), len(lay.motor_act)) or not np.all(np.isfinite(t)):
                raise UserError(f"targets must be ({len(ids)}, {len(lay.motor_act)}) finite rest lengths [m], "
                                f"got shape {t.shape}")  # fmt: skip
            t = np.minimum(np.maximum(t, lay.rest_limits[0]), lay.rest_limits[1])
            rate = (t - self.act[ids][:, lay.motor_actadr]) / self.control_dt
            ctrl[:, lay.motor_act] = np.minimum(np.maximum(rate, -lay.max_speed), lay.max_speed)
        t_start = self.mjtime[ids].copy()
        t_end = t_start + self.n_sub * self.physics_dt
        lag = self.lagged[ids]
        if lag.any():  # each substep's controls: a lagged motor's speed follows its command, as in the simulator
            seq = np.repeat(ctrl[:, None, :], self.n_sub, axis=1)  # (n, n_sub, nu); without a lag, held
            speed = self.ctrl[ids[lag]][:, lay.motor_act]
            command, gain = ctrl[lag][:, lay.motor_act], self.lag_gain[ids[lag]]
            rows = np.flatnonzero(lag)
            for k in range(self.n_sub):
                speed = speed + gain * (command - speed)
                seq[rows[:, None], k, lay.motor_act] = speed
            rec = self.batch.rollout(self.n_sub, control=seq, control_spec=_CTRL,
                                     record=("sensordata", "actuator_force"), ids=ids)  # fmt: skip
            self.ctrl[ids] = seq[:, -1]
        else:
            self.ctrl[ids] = ctrl
            rec = self.batch.rollout(self.n_sub, record=("sensordata", "actuator_force"), ids=ids)
        force = rec["actuator_force"]  # (n, n_sub, nu)
        if self.mean_acc:
            acc = 0.0
            for k in range(self.n_sub):  # summed in the simulator's order
                acc = acc + rec["sensordata"][:, k, lay.acc_idx]
            self.acc_mean[ids] = acc / self.n_sub
        else:
            self.acc_mean[ids] = rec["sensordata"][:, -1, lay.acc_idx]
        peak = (-force[:, :, lay.cable_act]).max(axis=(1, 2))
        over = np.zeros(len(ids), int)
        if self._check_safe:
            tension = -force[:, :, lay.motor_act]  # (n, n_sub, n_motors)
            over = ((tension - lay.safe_tension).max(axis=2) > 0).sum(axis=1).astype(int)
            if record_limits:  # each simulation's record, as its own stepping keeps it
                top = tension.max(axis=(1, 2))
                for j in np.flatnonzero(over).tolist():
                    sim = self.sims[int(ids[j])]
                    if sim.limits.holds(float(top[j])):
                        sim.limits.substeps_over += int(over[j])
                    else:
                        sim.record_safe(force[j], float(t_start[j]))
        self.batch.forward(ids, stage=_POS)
        self.periods[ids] += 1
        unstable = self._check(ids, t_end)
        return BatchPeriod(ids, peak, over, unstable)

    def _check(self, ids: np.ndarray, t_end: np.ndarray) -> tuple[str | None, ...]:
        """Why each simulation of ``ids`` is unstable after its period, or None: the checks of
        :meth:`Simulator.check_stable`, on the batch's state."""
        lay = self.layout
        q, v = self.qpos[ids], self.qvel[ids]
        reset = np.abs(self.mjtime[ids] - t_end) > 0.5 * self.physics_dt  # MuJoCo reset it, or the rollout stopped
        finite = np.isfinite(q).all(axis=1) & np.isfinite(v).all(axis=1)
        speed, spin = np.abs(v[:, lay.lin_dofs]).max(axis=1), np.abs(v[:, lay.ang_dofs]).max(axis=1)
        limit = SPEED_LIMIT + 2 * self._v0[ids]
        due = self.periods[ids] % ENERGY_EVERY == 0
        excess = None
        if due.any():
            kinetic, potential, elastic = self._energy(ids)
            injected = self._power[ids] * (self.mjtime[ids] - self._t_base[ids])
            excess = np.where(due, (kinetic + potential + elastic - self._e0[ids] - injected) / self._e_scale[ids], 0.0)
        out: list[str | None] = [None] * len(ids)
        hot = excess is not None and excess > ENERGY_MARGIN
        for k in np.flatnonzero(reset | ~finite | (speed > limit) | (spin > SPIN_LIMIT) | hot):
            i = int(ids[k])
            if reset[k] or not finite[k] or self.batch.error(i):
                out[k] = "non-finite accelerations (MuJoCo reset the state)"
            elif speed[k] > limit[k]:
                out[k] = f"a body reached {speed[k]:.3g} m/s (limit {limit[k]:.3g})"
            elif spin[k] > SPIN_LIMIT:
                out[k] = f"a body spins at {spin[k]:.3g} rad/s (limit {SPIN_LIMIT:g})"
            elif excess is not None and excess[k] > ENERGY_MARGIN:
                out[k] = (f"the mechanical energy grew {excess[k]:.3g} x the robot's energy scale "
                          f"({self._e_scale[i]:.3g} J) beyond what the motors could inject")  # fmt: skip
        return tuple(out)

    def mechanical_energy(self, ids=None) -> np.ndarray:
        """Kinetic + gravitational + cable elastic energy [J] of simulations ``ids`` (default all), (n,), as
        :meth:`Simulator.mechanical_energy` (contacts not counted)."""
        ids = np.arange(self.n) if ids is None else np.asarray(ids, int)
        kinetic, potential, elastic = self._energy(ids)
        return kinetic + potential + elastic

    def _energy(self, ids) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Kinetic, gravitational and cable elastic energy [J], (n,) each, of simulations ``ids`` (after a
        forward pass: the cable lengths), as :meth:`Simulator.mechanical_energy` counts them. The kinetic
        energy comes from qvel directly: ``build_mjcf`` puts every body's inertial frame at its origin, with a
        diagonal inertia."""
        lay = self.layout
        ids = np.asarray(ids, int)
        q, v, nb = self.qpos[ids], self.qvel[ids], len(lay.body_ids)
        lin, ang = v[:, lay.lin_dofs].reshape(len(ids), nb, 3), v[:, lay.ang_dofs].reshape(len(ids), nb, 3)
        kinetic = 0.5 * (self._mass[ids] * (lin**2).sum(axis=2)).sum(axis=1)
        kinetic += 0.5 * (self._inertia[ids] * ang**2).sum(axis=(1, 2))
        qadr = np.concatenate([lay.rod_qadr, lay.pay_qadr]).astype(int)
        pos = q[:, qadr[:, None] + np.arange(3)]  # (n, nb, 3): the centres of mass
        potential = -(self._mass[ids] * np.einsum("nbj,nj->nb", pos, self._gravity[ids])).sum(axis=1)
        stretch = np.maximum(self.length[ids][:, lay.cable_act] - self.act[ids][:, lay.cable_actadr], 0.0)
        k, fmax = self._k[ids], self._fmax[ids]
        clamp = fmax / k
        elastic = np.where(stretch < clamp, 0.5 * k * stretch**2, fmax * (stretch - 0.5 * clamp)).sum(axis=1)
        return kinetic, potential, elastic

    # ---- state -----------------------------------------------------------------------
    def com(self, ids=None) -> np.ndarray:
        """Centre of mass [m], (n, 3), as :attr:`~superball.physics.mujoco_sim.SimState.com` computes it."""
        ids = np.arange(self.n) if ids is None else np.asarray(ids, int)
        return extract.com(self.index, self.qpos[ids], self._weights[ids])

    def node_pos(self, ids=None) -> np.ndarray:
        """End-cap positions [m], (n, n_nodes, 3), as :class:`SimState` computes them."""
        ids = np.arange(self.n) if ids is None else np.asarray(ids, int)
        rmat = self.xmat[ids].reshape(len(ids), -1, 3, 3)[:, self.layout.rod_body]  # (n, n_rods, 3, 3)
        return extract.node_pos(self.index, self.qpos[ids], rmat)

    def motor_position(self, ids=None) -> np.ndarray:
        """Cable reeled in by each motor relative to nominal [m], (n, n_motors)."""
        ids = np.arange(self.n) if ids is None else np.asarray(ids, int)
        return extract.motor_position(self.index, self.act[ids])

    def imu_acc(self, ids=None) -> np.ndarray:
        """End-cap accelerometer readings [m/s^2], (n, n_nodes, 3), as :meth:`Simulator.imu_acc`."""
        ids = np.arange(self.n) if ids is None else np.asarray(ids, int)
        return self.acc_mean[ids].reshape(len(ids), -1, 3).copy()
