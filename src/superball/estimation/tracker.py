"""SUPERball state estimation (§5.2): a UKF on the spring-mass net fusing UWB ranges and IMU bar axes.

State y = [node positions N (n, 3), node velocities dN/dt (n, 3)] flattened, L = 6n (72 for
SUPERball, so 145 sigma points). At every fused ranging message (10 Hz) the filter

1. predicts with the spring-mass model (:mod:`.springmass`, 5 ms internal steps) from the last
   message, with the cable rest lengths from the motor encoders, all sigma points in one call;
2. updates with whatever arrived: anchor ranges |site_j - A_a| + o_ja, end-cap-to-end-cap ranges
   |site_j - site_i| + o_ji (sites = the UWB modules, ``sensor_offset`` in from the strut ends) and
   the strut axes from the Madgwick orientations of the end-cap IMUs, each scalar gated on its
   normalised innovation.

It reads only a sensor log and a calibration, so it runs the same on simulated and real recordings.
Settings of §5.3.3: ``full``, ``no_imu``, ``constant_offsets``, ``four_anchors``.
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from superball.choices import TRACKER_SETTINGS
from superball.errors import UserError
from superball.estimation.calibration import rigid_fit
from superball.estimation.settings import FilterSettings
from superball.estimation.ukf import UKF
from superball.io.sensor_log import ENCODERS, IMU, UWB, SensorLog
from superball.model.structure import Tensegrity
from superball.model.topology import BottomFace, faces
from superball.physics.springmass import SpringMass
from superball.sensors.imu import bar_axes, madgwick

SETTINGS = TRACKER_SETTINGS


@dataclass(frozen=True)
class CalibrationResult:
    """What the filter needs from the calibration: anchors (A, 3) [m], anchor-module offsets
    (n, A) [m] and module-module offsets (n, n) [m] (NaN = never seen, the median is used)."""

    anchors: np.ndarray
    anchor_offsets: np.ndarray
    robot_offsets: np.ndarray


class Tracker:
    """The UKF of §5.2 for ``robot`` with a calibration (see the module docstring)."""

    def __init__(self, robot: Tensegrity, calib: CalibrationResult, settings: FilterSettings | None = None,
                 sensor_offset: float | None = None):  # fmt: skip
        settings = settings or FilterSettings()
        self.robot, self.s = robot, settings
        self.model = SpringMass(robot, dt=settings.internal_dt, backend=settings.backend)
        self.n = robot.n_nodes
        self.A = np.asarray(calib.anchors, float)
        self.na = len(self.A)
        oa = np.asarray(calib.anchor_offsets, float)
        orr = np.asarray(calib.robot_offsets, float)
        med = float(np.nanmedian(np.concatenate([oa.ravel(), orr.ravel()])))
        self.offset_a = np.where(np.isfinite(oa), oa, med)
        self.offset_r = np.where(np.isfinite(orr), orr, med)
        if settings.constant_offsets:
            self.offset_a = np.full_like(self.offset_a, med)
            self.offset_r = np.full_like(self.offset_r, med)
        use = np.zeros(self.na, bool)
        use[list(range(self.na)) if settings.anchors is None else list(settings.anchors)] = True
        self.anchor_used = use
        self.bars = robot.rod_node_index
        self.partner = np.empty(self.n, int)
        self.partner[self.bars[:, 0]], self.partner[self.bars[:, 1]] = self.bars[:, 1], self.bars[:, 0]
        so = robot.rods[0].sensor_offset if sensor_offset is None else sensor_offset
        blen = np.array([robot.rod_length(r) for r in robot.rods])
        self.site_frac = np.empty(self.n)
        for k, (a, b) in enumerate(self.bars):
            self.site_frac[[a, b]] = so / blen[k]
        self.faces = faces(robot)
        self._face_idx = np.array([f.nodes for f in self.faces], dtype=int).reshape(-1, 3)
        self._bottom = BottomFace.of(self._face_idx, robot.n_nodes)  # the bottom-face test, built once
        self.ukf: UKF | None = None

    # ---- geometry --------------------------------------------------------------------------------
    def sites(self, P: np.ndarray) -> np.ndarray:
        """UWB module positions (..., n, 3) from node positions (..., n, 3) [m]."""
        return P + self.site_frac[:, None] * (P[..., self.partner, :] - P)

    def nodes_from_sites(self, S: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`sites` for rigid struts: node positions from module positions (n, 3)."""
        P = np.empty_like(S)
        for a, b in self.bars:
            u = S[b] - S[a]
            f = self.site_frac[a]
            # S_a = P_a + f (P_b - P_a), S_b = P_b - f (P_b - P_a)  =>  P_b - P_a = (S_b - S_a) / (1 - 2f)
            d = u / (1 - 2 * f)
            P[a] = S[a] - f * d
            P[b] = S[b] + f * d
        return P

    # ---- the filter ------------------------------------------------------------------------------
    def initial_state(self, first_ranges: np.ndarray, force_rigid: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Initial mean (L,) and covariance from ``first_ranges`` (n, A) (raw, NaN = missing)."""
        s, n = self.s, self.n
        body = self.robot.node_positions - self.robot.node_positions.mean(axis=0)
        rigid = s.init == "rigid" or force_rigid
        if rigid and np.isfinite(first_ranges[:, self.anchor_used]).sum() >= 6:
            r = np.where(self.anchor_used[None], first_ranges - self.offset_a, np.nan)
            sites = rigid_fit(self.A, r[None], self.sites(body))[0]
            P = self.nodes_from_sites(sites)
        else:
            P = body + np.asarray(s.init_position, float)
        x0 = np.concatenate([P.ravel(), np.zeros(3 * n)])
        std = 0.3 if force_rigid else s.init_std
        P0 = np.diag(np.concatenate([np.full(3 * n, std**2), np.full(3 * n, 0.5**2)]))
        return x0, P0

    def _q(self, dt: float) -> np.ndarray:
        n = self.n
        return np.diag(np.concatenate([np.full(3 * n, self.s.q_pos**2 * dt), np.full(3 * n, self.s.q_vel**2 * dt)]))

    def measurement(self, ranges: np.ndarray, axes: np.ndarray | None):
        """(z, h, R) for this step's ranges [[t, reporter, other, m], ...] and strut axes (n_rods, 3)."""
        n, s = self.n, self.s
        r = np.asarray(ranges, float).reshape(-1, 4)
        j, i, m = r[:, 1].astype(int), r[:, 2].astype(int), r[:, 3]
        is_anchor = i >= n
        keep = np.where(is_anchor, self.anchor_used[np.clip(i - n, 0, self.na - 1)], s.robot_ranges)
        keep &= (j < n) & (i < n + self.na)
        j, i, m, is_anchor = j[keep], i[keep], m[keep], is_anchor[keep]
        ja, ia = j[is_anchor], i[is_anchor] - n
        jr, ir = j[~is_anchor], i[~is_anchor]
        z = np.concatenate([m[is_anchor] - self.offset_a[ja, ia], m[~is_anchor] - self.offset_r[jr, ir]])
        Rv = np.full(len(z), s.sigma_range**2)
        use_axes = axes is not None and s.use_imu
        ok_axes = np.isfinite(axes).all(1) if axes is not None and use_axes else np.zeros(0, bool)
        if axes is not None and use_axes:
            z = np.concatenate([z, axes[ok_axes].ravel()])
            Rv = np.concatenate([Rv, np.full(3 * int(ok_axes.sum()), s.sigma_axis**2)])
        A, bars = self.A[ia], self.bars[ok_axes] if use_axes else None

        def h(X):
            P = X[:, : 3 * n].reshape(len(X), n, 3)
            S = self.sites(P)
            out = [np.linalg.norm(S[:, ja] - A, axis=-1), np.linalg.norm(S[:, jr] - S[:, ir], axis=-1)]
            if use_axes:
                d = P[:, bars[:, 1]] - P[:, bars[:, 0]]
                out.append((d / np.linalg.norm(d, axis=-1, keepdims=True)).reshape(len(X), -1))
            return np.concatenate(out, axis=1)

        return z, h, Rv, int(is_anchor.sum())

    def run(self, log: SensorLog, progress: bool = True) -> dict:
        """Filter a whole sensor log. Returns times (T,), node_pos (T, n, 3), node_vel, position_std
        (T, n), bottom_face (T,), ranges used / gated per step and the wall time per update [s].

        BLAS runs single-threaded here: the matrices are small (72 x 72, ~200 x 145) and a thread
        pool next to JAX's made every update ~2.5 x slower on 2 cores."""
        with threadpool_limits(1):
            return self._run(log, progress)

    def _run(self, log: SensorLog, progress: bool) -> dict:
        s = self.s
        msgs = log.topic(UWB)
        # the filter starts at the first message with ranges (as the runtime's estimator node does): a log may
        # open with the robot's other sensors before its radios range
        start = next((k for k, msg in enumerate(msgs) if len(msg["ranges"])), None)
        if start is None:
            raise UserError(f"{log.path}: no ranges in its {len(msgs)} {UWB} messages; nothing to filter")
        msgs = msgs[start:]
        enc_t, enc = log.times(ENCODERS), log.array(ENCODERS, "motor_position")
        if len(enc_t) == 0:
            raise UserError(f"{log.path}: no {ENCODERS} messages (the filter needs the cable rest lengths)")
        quats = imu_t = None
        if s.use_imu and log.topic(IMU):
            imu_t = log.times(IMU)
            quats = madgwick(
                imu_t, log.array(IMU, "acc"), log.array(IMU, "gyro"), log.array(IMU, "mag"), backend=s.backend
            )
        self.begin(float(msgs[0]["time"]), msgs[0]["ranges"])
        out: dict[str, list] = {k: [] for k in ("time", "node_pos", "node_vel", "position_std", "bottom_face", "used",
                                                "gated")}  # fmt: skip
        wall = []
        for msg in tqdm(msgs, desc="UKF", unit="update", disable=not progress, mininterval=0.5):
            t = float(msg["time"])
            w0 = _time.perf_counter()
            k = int(np.searchsorted(enc_t, t, side="right")) - 1
            axes = None
            if quats is not None and imu_t is not None:
                axes = bar_axes(quats[min(int(np.searchsorted(imu_t, t)), len(imu_t) - 1)], self.bars)
            est = self.step(t, msg["ranges"], enc[max(k, 0)], axes)
            wall.append(_time.perf_counter() - w0)
            for key in out:
                out[key].append(t if key == "time" else est[key])
        res = {k: np.array(v) for k, v in out.items()}
        res["wall_per_update_s"] = np.array(wall)
        res["reinit_times"] = np.array(self.reinit_times)
        return res

    def begin(self, t: float, ranges) -> None:
        """Start the filter at time ``t`` [s] from the first message's ranges [[t, reporter, other, m], ...]."""
        n = self.n
        first = np.full((n, self.na), np.nan)
        for _, j, i, m in ranges:
            if int(i) >= n and int(j) < n:
                first[int(j), int(i) - n] = m
        x0, P0 = self.initial_state(first)
        self.ukf = UKF(x0, P0, self._q(0.1), self.s.ukf)
        self._t_prev = t
        self._window: list[float] = []
        self.reinit_times: list[float] = []

    def step(self, t: float, ranges, motor_position: np.ndarray, axes: np.ndarray | None = None) -> dict:
        """One fused ranging message at ``t`` [s] (after :meth:`begin`): ``ranges`` [[t, reporter, other, m], ...],
        the encoders (n_motors,) [m] in force over it, the strut axes (n_rods, 3) from the IMUs or None. Returns the
        estimate: node_pos, node_vel (n, 3), position_std (n,) [m], bottom_face, and the ranges used and gated."""
        n, s, ukf = self.n, self.s, self.ukf
        if ukf is None:
            raise RuntimeError("Tracker.step before Tracker.begin")
        rest = self.model.rest_lengths(motor_position)
        ranges = np.asarray(ranges, float).reshape(-1, 4)
        # one update per ranging cycle, at the cycle's own time; the IMU axes with the last one
        groups, times = cycles(ranges) if s.per_cycle else ([ranges], [t])
        times = times or [t]
        used_n = gated_n = 0
        window = self._window
        for gi, (g, tg) in enumerate(zip(groups or [ranges], times)):
            last = gi == len(times) - 1
            tg = t if last else max(tg, self._t_prev)
            dt = tg - self._t_prev
            if dt > 1e-9:
                ukf.predict(lambda X, dt=dt, rest=rest: self.model.propagate(X, rest, dt), self._q(dt))
                self._t_prev = tg
            z, h, Rv, n_anchor = self.measurement(g, axes if last else None)
            used = ukf.update(z, h, Rv, gate=s.gate)
            used_n += int(used.sum())
            gated_n += int((~used).sum())
            if n_anchor:
                window.append(float(np.median(np.abs(ukf.last_innovation[:n_anchor]))))
            if s.reinit_after and len(window) >= s.reinit_after and min(window[-s.reinit_after :]) > s.reinit_level:
                # the filter sits in a wrong state: restart from a rigid fit to this cycle's anchor ranges
                cur = np.full((n, self.na), np.nan)
                for _, j, i, m in g:
                    if n <= int(i) < n + self.na and int(j) < n:
                        cur[int(j), int(i) - n] = m
                if np.isfinite(cur[:, self.anchor_used]).sum() >= 6:
                    x0, P0 = self.initial_state(cur, force_rigid=True)
                    ukf.x, ukf.P = x0, P0
                    window.clear()
                    self.reinit_times.append(tg)
        P = ukf.x[: 3 * n].reshape(n, 3)
        return {"node_pos": P.copy(), "node_vel": ukf.x[3 * n :].reshape(n, 3).copy(),
                "position_std": np.sqrt(np.diag(ukf.P)[: 3 * n].reshape(n, 3).sum(1)),
                "bottom_face": int(self._bottom(np.asarray(P, float)[None])[0]), "used": used_n,
                "gated": gated_n}  # fmt: skip


#: ranges stamped less than this apart [s] belong to one ranging cycle: each radio stamps its reports of a cycle
#: itself, a few ms apart (the runtime's twelve end caps: 3 ms median), while cycles are >= 60 ms apart
CYCLE_GAP = 0.02


def cycles(ranges: np.ndarray) -> tuple[list[np.ndarray], list[float]]:
    """The ranges [[t, reporter, other, m], ...] (R, 4) split into ranging cycles (stamps within :data:`CYCLE_GAP`
    of the previous), in time order, and each cycle's time (its latest stamp) [s]."""
    if not len(ranges):
        return [], []
    u = np.unique(ranges[:, 0])
    label = np.cumsum(np.concatenate([[True], np.diff(u) > CYCLE_GAP])) - 1
    of_range = label[np.searchsorted(u, ranges[:, 0])]
    return ([ranges[of_range == k] for k in range(label[-1] + 1)],
            [float(u[label == k].max()) for k in range(label[-1] + 1)])  # fmt: skip


def truth_at(truth_t: np.ndarray, truth_pos: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The true node positions (T, n, 3) [m] at times ``t`` (T,) [s], interpolated linearly between the truth's
    samples ``truth_t`` (K,) / ``truth_pos`` (K, n, 3) (held beyond its ends): a robot's truth and its estimates are
    stamped by different clocks, and a truth sample up to a period away is centimetres off on a rolling robot."""
    truth_pos = np.asarray(truth_pos, float)
    flat = truth_pos.reshape(len(truth_pos), -1)
    return np.stack([np.interp(t, truth_t, col) for col in flat.T], axis=-1).reshape(len(t), *truth_pos.shape[1:])


def evaluate(est: dict, truth_t: np.ndarray, truth_pos: np.ndarray, truth_face: np.ndarray, settle: float = 5.0,
             threshold: float = 0.1) -> dict:  # fmt: skip
    """Accuracy of an estimate against the truth: positions interpolated to the estimate's times (:func:`truth_at`),
    the bottom face of the truth sample nearest in time.

    Returns end-cap RMSE [m] after ``settle`` seconds and over the whole run, centre-of-mass error
    (mean, RMS, max) [m] after ``settle``, time to converge [s] (after which the 1 s running
    end-cap RMS error stays below ``threshold``; None when it never does) and the share of steps with the right
    bottom face.

    Raises:
        UserError: the run is not longer than ``settle``, so there is nothing to evaluate.
    """
    span = float(est["time"][-1] - est["time"][0]) if len(est["time"]) else 0.0
    if span <= settle:
        raise UserError(
            f"the log holds {span:.1f} s of messages; the accuracy is measured after the first {settle:g} s "
            "(the filter's convergence), so the log must be longer"
        )
    P, T = est["node_pos"], truth_at(truth_t, truth_pos, est["time"])
    hi = np.minimum(np.clip(np.searchsorted(truth_t, est["time"]), 1, None), len(truth_t) - 1)
    lo = np.maximum(hi - 1, 0)
    idx = np.where(np.abs(truth_t[hi] - est["time"]) < np.abs(truth_t[lo] - est["time"]), hi, lo)  # nearest sample
    err = np.linalg.norm(P - T, axis=-1)  # (K, n)
    t = est["time"] - est["time"][0]
    late = t >= settle
    com_err = np.linalg.norm(P.mean(1) - T.mean(1), axis=-1)
    per_step = np.sqrt((err**2).mean(1))
    win = max(int(round(1.0 / max(np.median(np.diff(t)), 1e-3))), 1)
    run = np.sqrt(np.convolve(per_step**2, np.ones(win) / win, mode="same"))
    bad = np.nonzero(run >= threshold)[0]
    conv = 0.0 if len(bad) == 0 else (float(t[bad[-1]]) if bad[-1] + 1 < len(t) else None)
    face_ok = est["bottom_face"] == truth_face[idx]
    return {
        "endcap_rmse_m": float(np.sqrt((err[late] ** 2).mean())),
        "endcap_rmse_all_m": float(np.sqrt((err**2).mean())),
        "com_error_mean_m": float(com_err[late].mean()),
        "com_error_rms_m": float(np.sqrt((com_err[late] ** 2).mean())),
        "com_error_max_m": float(com_err[late].max()),
        "converge_s": conv,
        "bottom_face_correct": float(face_ok[late].mean()),
        "settle_s": settle,
        "steps": int(len(t)),
    }
