"""Self-calibration of the UWB constellation (§5.1.3, Eqs 5.8–5.9, extended by the module ranges).

From recorded anchor-to-end-cap raw ranges m_ij[t] the anchor positions N^anchor, the offsets
o_ij and every end-cap module position N^float[t] are estimated jointly by nonlinear least
squares on

    r_ijt = alpha_jt (||N_i^anchor - N_j^float[t]|| + o_ij - m_ij[t]) / sigma
    r_jkt = (||N_j^float[t] - N_k^float[t]|| + o_jk - m_jk[t]) / sigma      (module-to-module ranges)
    r_kt  = (||N_a^float[t] - N_b^float[t]|| - l_k) / sigma_bar              (bar k joins modules a, b)

with alpha_jt = 1 when module j has >= 4 anchor ranges at t. With the ``module`` offset model
(o = d_j + d_i, one antenna delay per device) the module-to-module ranges, which the thesis's
formulation leaves out, fix each sample's shape and the split of the delays between modules and
anchors; without them the per-sample module positions absorb the errors and the anchors can end
tens of centimetres off with residuals at the noise level. The solver is Levenberg–Marquardt with
the Schur complement, as in bundle adjustment: the module positions are eliminated per sample
(a 3 n_modules block), leaving a small dense system in the free anchor coordinates and the
offsets; robust losses (soft-L1, Huber, Cauchy) by iteratively reweighted least squares; exact
derivatives. The gauge is fixed by three or more hand-measured anchors (held), else by pinning
anchor 0 (3 coordinates), anchor 1 (y, z) and anchor 2 (z) at their initial values; compare with
the truth after :func:`align`. Initial module positions: a rigid-body fit of the robot's shape
per sample when ``RangeData.body`` is given, else damped multilateration.

A fit says when it cannot be trusted (:attr:`Calibration.trustworthy`): when its robust residual
scale is far above the range noise (it did not reach the data), or when the Gauss–Newton
covariance leaves an anchor's standard error above ``MAX_ANCHOR_STD`` (the recording does not
determine it: too short, or over too little of the anchor field).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm.auto import tqdm

from superball.errors import UserError

#: A fit whose robust residual scale exceeds this many range-noise sigmas did not reach the data.
NOISE_FACTOR = 1.5
#: The calibration's accuracy target: anchors within this RMS of the truth after rigid alignment [m].
ANCHOR_TARGET = 0.05
#: Largest standard error of an anchor position [m] before the recording counts as too poor to calibrate
#: (twice it stays within the 5 cm target).
MAX_ANCHOR_STD = 0.025
#: Largest distance [m] between a hand-measured anchor and where the ranges alone put it, after the best rigid
#: alignment of the two, before the measurements count as contradicting the recording (twice the 5 cm target:
#: tape errors of a few centimetres pass, a misread or moved anchor does not).
MAX_MEASURED_DISAGREEMENT = 0.10


@dataclass(frozen=True)
class RangeData:
    """Anchor ranges of a recording.

    Attributes:
        m: raw ranges [m], (T, n_modules, n_anchors), NaN where no measurement survived.
        bars: (n_bars, 2) module index pairs on the same bar; bar_lengths [m], (n_bars,).
        body: optional module positions of the undeformed robot in its own frame [m], (n_modules, 3):
            used to start every sample from a rigid-body fit to all its ranges.
        mm: optional raw module-to-module ranges [m], (T, n_modules, n_modules) (reporter, other), NaN
            where none: with the ``module`` offset model they join the fit (o_jk = d_j + d_k), which
            fixes each sample's shape and the split of the delays between modules and anchors.
    """

    m: np.ndarray
    bars: np.ndarray
    bar_lengths: np.ndarray
    body: np.ndarray | None = None
    mm: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        return self.m.shape


#: the warnings that make a calibration untrustworthy (how each begins)
UNTRUSTED = (
    "the fit's robust",
    "the anchors are poorly",
    "the hand-measured anchors contradict",
    "against the log's truth",
)


@dataclass(frozen=True)
class Calibration:
    """Estimated anchors (n_anchors, 3) [m], offsets (n_modules, n_anchors) [m], module positions
    (T, n_modules, 3) [m], residual RMS [m] of the used ranges, the solver's report and warnings; the robust
    residual scale (1.4826 x median absolute deviation) [m] and each anchor's standard error [m], (n_anchors,)."""

    anchors: np.ndarray
    offsets: np.ndarray
    modules: np.ndarray
    residual_rms: float
    used: int
    nfev: int
    warnings: tuple[str, ...] = ()
    robust_sigma: float = float("nan")
    anchor_std: np.ndarray | None = None

    @property
    def trustworthy(self) -> bool:
        """The fit reached the range noise, determines every anchor and agrees with the hand-measured anchors
        (no warning of any of these kinds)."""
        return not any(w.startswith(UNTRUSTED) for w in self.warnings)


def multilaterate(anchors: np.ndarray, ranges: np.ndarray, x0: np.ndarray, iterations: int = 30) -> np.ndarray:
    """Damped Gauss-Newton positions (B, 3) from ranges (B, n_anchors) [m] (NaN = missing) to
    ``anchors``; steps are capped at 1 m. Rows with fewer than 4 ranges are returned as NaN."""
    x = np.array(np.broadcast_to(x0, (len(ranges), 3)), float)
    ok = np.isfinite(ranges)
    r = np.where(ok, ranges, 0.0)
    for _ in range(iterations):
        d = x[:, None, :] - anchors[None]
        dist = np.linalg.norm(d, axis=2) + 1e-9
        J = d / dist[..., None] * ok[..., None]
        e = (dist - r) * ok
        H = np.einsum("bai,baj->bij", J, J) + 1e-2 * np.eye(3)
        g = np.einsum("bai,ba->bi", J, e)
        step = np.linalg.solve(H, g[..., None])[..., 0]
        norm = np.linalg.norm(step, axis=1, keepdims=True)
        x -= step * np.minimum(1.0, 1.0 / np.maximum(norm, 1e-12))
    x[ok.sum(axis=1) < 4] = np.nan
    return x


def _fill_gaps(X: np.ndarray, bars: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Initial positions for modules without a fix (NaN in (T, n, 3)): the two ends of a bar sit
    about symmetrically around the robot's centre, so a module is placed opposite its bar partner
    through the centre of the fixed modules of that sample; with no partner, at that centre; with
    no fix at all in the sample, at the nearest sample's centre (or ``fallback``)."""
    X = X.copy()
    T, n, _ = X.shape
    good = np.isfinite(X[..., 0])
    cnt = good.sum(axis=1)
    centre = np.where(
        cnt[:, None] > 0, np.nansum(np.where(good[..., None], X, 0.0), axis=1) / np.maximum(cnt, 1)[:, None], np.nan
    )
    have = np.flatnonzero(cnt > 0)
    if len(have) == 0:
        X[:] = fallback
        return X
    near = have[np.clip(np.searchsorted(have, np.arange(T)), 0, len(have) - 1)]
    centre = np.where(np.isfinite(centre), centre, centre[near])
    partner, spoke = np.empty(n, int), np.zeros((n, 3))
    partner[bars[:, 0]], partner[bars[:, 1]] = bars[:, 1], bars[:, 0]
    for k, (a, b) in enumerate(bars):  # both ends unknown: a 0.5 m spoke, a different axis per bar
        spoke[a, k % 3], spoke[b, k % 3] = 0.5, -0.5
    for j in range(n):
        miss = ~good[:, j]
        p_ok = miss & good[:, partner[j]]
        X[p_ok, j] = 2 * centre[p_ok] - X[p_ok, partner[j]]
        rest = miss & ~p_ok
        X[rest, j] = centre[rest] + spoke[j]
    return X


def rigid_fit(anchors: np.ndarray, ranges: np.ndarray, body: np.ndarray, starts: int = 12, iterations: int = 25,
              seed: int = 0) -> np.ndarray:  # fmt: skip
    """Per sample, the rigid placement R body + c that best fits all its ranges (T, n, n_anchors)
    [m] (NaN = missing): batched Gauss-Newton on (rotation vector, translation) from ``starts``
    random orientations, keeping the best; returns module positions (T, n, 3)."""
    T, n, na = ranges.shape
    ok = np.isfinite(ranges)
    r = np.where(ok, ranges, 0.0)
    body = body - body.mean(axis=0)
    rng = np.random.default_rng(seed)
    centre0 = np.broadcast_to(anchors.mean(axis=0) * np.array([1.0, 1.0, 0.0]) + [0.0, 0.0, 0.7], (T, 3))
    best_x: np.ndarray | None = None
    best_cost = np.full(T, np.inf)
    for _start in range(starts):
        R = Rotation.random(T, random_state=rng.integers(2**31)).as_matrix()
        c = np.array(centre0, float)
        for _ in range(iterations):
            X = np.einsum("tij,nj->tni", R, body) + c[:, None]
            d = X[:, :, None] - anchors[None, None]
            dist = np.linalg.norm(d, axis=3) + 1e-9
            u = d / dist[..., None]
            e = (dist - r) * ok
            arm = X - c[:, None]  # (T, n, 3)
            # dX = dc + dw x arm  ->  d dist = u . dc + (arm x u) . dw
            Jw = np.cross(arm[:, :, None], u)
            J = np.concatenate([u, Jw], axis=3) * ok[..., None]  # (T, n, na, 6)
            J = J.reshape(T, -1, 6)
            e = e.reshape(T, -1)
            H = np.einsum("tki,tkj->tij", J, J) + 1e-3 * np.eye(6)
            g = np.einsum("tki,tk->ti", J, e)
            step = -np.linalg.solve(H, g[..., None])[..., 0]
            norm = np.linalg.norm(step, axis=1, keepdims=True)
            step *= np.minimum(1.0, 1.0 / np.maximum(norm, 1e-12))
            c = c + step[:, :3]
            R = Rotation.from_rotvec(step[:, 3:]).as_matrix() @ R
        X = np.einsum("tij,nj->tni", R, body) + c[:, None]
        dist = np.linalg.norm(X[:, :, None] - anchors[None, None], axis=3)
        cost = (((dist - r) * ok) ** 2).sum(axis=(1, 2))
        better = cost < best_cost
        best_cost[better] = cost[better]
        best_x = X if best_x is None else np.where(better[:, None, None], X, best_x)
    assert best_x is not None  # at least one iteration ran
    return best_x


def _frame_check(anchors: np.ndarray) -> list[str]:
    out = []
    if len(anchors) < 4:
        out.append(f"only {len(anchors)} anchors: positions in 3-D need at least 4")
    sv = np.linalg.svd(anchors - anchors.mean(axis=0), compute_uv=False)
    if len(sv) >= 3 and sv[2] < 0.05 * sv[0]:
        out.append(f"anchors are nearly coplanar (spread {sv[2]:.2f} m out of plane vs {sv[0]:.2f} m): the height "
                   "of the robot is poorly determined; place anchors at several heights")  # fmt: skip
    return out


def calibrate(data: RangeData, anchors0: np.ndarray, offset0: float | np.ndarray = 3.8, measured: dict | None = None,
              sigma: float = 0.03, sigma_bar: float = 0.01, loss: str = "cauchy", max_nfev: int = 300,
              offsets: str = "module", progress: bool = False) -> Calibration:  # fmt: skip
    """Jointly estimate anchors, offsets and module positions (see the module docstring).

    Args:
        data: the recording; anchors0: initial anchor positions (n_anchors, 3) [m] (a rough layout).
        offset0: initial offsets [m] (a scalar: the typical antenna-delay offset, ~3.8 m raw).
        measured: hand-measured anchors {index: (x, y, z)} [m]; three or more fix the frame.
        sigma / sigma_bar: range noise and bar-length tolerance [m] (residual scales).
        offsets: ``module``: each offset is the sum of two antenna delays, o_ja = d_j + d_a (the
            DWM1000's delay is a property of each device; 20 unknowns for 12 modules and 8
            anchors); ``pair``: one free offset per module-anchor pair as in the thesis (96).
        loss: robust loss: ``cauchy`` (default; redescending, so the late non-line-of-sight packets
            that pass the signal-power test barely pull; solved after a soft-L1 stage, from its
            result), ``soft_l1``, ``huber`` or ``linear``.
        progress: show a progress bar counting the solver's iterations.
    """
    m = np.asarray(data.m, float)
    T, nm, na = m.shape
    A0 = np.asarray(anchors0, float).copy()
    if A0.shape != (na, 3):
        raise UserError(f"anchors0 must be ({na}, 3) for {na} anchors, got {A0.shape}")
    measured = {int(k): np.asarray(v, float) for k, v in (measured or {}).items()}
    for k, v in measured.items():
        if not 0 <= k < na:
            raise UserError(f"measured anchor index {k}: allowed 0..{na - 1}")
        A0[k] = v
    warn = _frame_check(A0)
    for w in warn:
        warnings.warn(w, stacklevel=2)
    seen = np.isfinite(m)
    alpha = seen.sum(axis=2) >= 4  # (T, nm)
    use = seen & alpha[..., None]
    if use.sum() < 3 * (nm * na):
        raise UserError(f"only {int(use.sum())} usable ranges (modules seeing >= 4 anchors); record more motion")
    Off0 = np.broadcast_to(np.asarray(offset0, float), (nm, na)).copy()
    # initial module positions: multilaterate on offset-corrected ranges
    start = A0.mean(axis=0) * np.array([1.0, 1.0, 0.0]) + np.array([0.0, 0.0, 0.5])
    if data.body is not None:
        X0 = rigid_fit(A0, m - Off0[None], np.asarray(data.body, float))
    else:
        X0 = _fill_gaps(multilaterate(A0, (m - Off0[None]).reshape(-1, na), start).reshape(T, nm, 3),
                        np.asarray(data.bars, int), start)  # fmt: skip

    # unknowns: free anchor coordinates and offsets (global), module positions (local, per sample and bar)
    if len(measured) >= 3:
        fixed = np.zeros((na, 3), bool)
        fixed[list(measured)] = True
    else:
        fixed = np.zeros((na, 3), bool)
        fixed[0] = True
        fixed[1, 1:] = True
        fixed[2, 2] = True
    bars = np.asarray(data.bars, int)
    bl = np.asarray(data.bar_lengths, float)
    rod_of, side_of = np.full(nm, -1), np.zeros(nm, int)
    for k, (a, b) in enumerate(bars):
        rod_of[a], side_of[a], rod_of[b], side_of[b] = k, 0, k, 1
    if np.any(rod_of < 0):
        raise UserError("every module must be on one bar (data.bars)")
    if offsets not in ("module", "pair"):
        raise UserError(f"offsets = {offsets!r}: allowed 'module' (o_ja = d_j + d_a), 'pair' (one per pair)")
    problem = _Problem(m, use, A0, fixed, bars, bl, sigma, sigma_bar, loss, offsets, data.mm)
    problem.bar = tqdm(desc="calibration", unit="iteration", disable=not progress, dynamic_ncols=True)
    try:
        return _fit(problem, m, use, Off0, X0, max_nfev, loss, measured, sigma, warn)
    finally:
        problem.bar.close()


def _fit(problem: _Problem, m, use, Off0, X0, max_nfev: int, loss: str, measured: dict, sigma: float,
         warn: list) -> Calibration:  # fmt: skip
    """The fit of :func:`calibrate` (its robust stages, residuals, checks and warnings)."""
    if loss == "cauchy":
        # graduated non-convexity: the Cauchy scale shrinks 30 -> 10 -> 3 sigma, each stage from the
        # last one's result (at 3 sigma from a rough layout every residual looks like an outlier)
        nfev, Off, X = 0, Off0, X0
        for scale, ftol in ((30.0, 1e-4), (10.0, 1e-4), (3.0, 1e-6)):  # early stages only warm-start
            problem.f_scale, problem.ftol = scale, ftol
            A, Off, X, n = problem.solve(Off, X, max(max_nfev - nfev, 1))
            problem.A0, problem.local_first = A.copy(), 0  # later stages start from a good layout
            nfev += n
    else:
        A, Off, X, nfev = problem.solve(Off0, X0, max_nfev)
    t_idx, j_idx, i_idx = np.nonzero(use)
    res = np.linalg.norm(A[i_idx] - X[t_idx, j_idx], axis=1) + Off[j_idx, i_idx] - m[t_idx, j_idx, i_idx]
    robust = float(1.4826 * np.median(np.abs(res - np.median(res))))
    std = problem.anchor_std(problem.g, X)
    if len(measured) >= 3:
        warn += _measured_check(problem, A, Off, X, measured, max_nfev)
    if robust > NOISE_FACTOR * sigma:
        warn.append(f"the fit's robust residual scale {robust * 100:.1f} cm is far above the {sigma * 100:g} cm range "
                    "noise: it did not converge to the data (a wrong local minimum or a wrong model)")  # fmt: skip
    if std.max() > MAX_ANCHOR_STD:
        worst = int(np.argmax(std))
        warn.append(f"the anchors are poorly determined by this recording: anchor {worst} has a standard error of "
                    f"{std[worst] * 100:.1f} cm (limit {MAX_ANCHOR_STD * 100:g} cm); record longer, over more of the "
                    "anchor field")  # fmt: skip
    return Calibration(A, Off, X, float(np.sqrt(np.mean(res**2))), len(res), nfev, tuple(warn), robust, std)


def _measured_check(problem: _Problem, A, Off, X, measured: dict, max_nfev: int) -> list[str]:
    """Refit with the hand-measured anchors free (the frame fixed by pinning anchors 0-2 as without
    measurements), from the held fit's solution, and compare the measured anchors with where the ranges put
    them after the best rigid alignment: a warning when one is more than :data:`MAX_MEASURED_DISAGREEMENT`
    away (the held fit then bends the whole layout and the offsets to a wrong anchor)."""
    fixed = np.zeros_like(problem.fixed)
    fixed[0], fixed[1, 1:], fixed[2, 2] = True, True, True
    free = problem.with_fixed(A, fixed)
    A2, _, _, _ = free.solve(Off, X, max_nfev)
    idx = sorted(measured)
    M = np.array([measured[k] for k in idx])
    aligned, _ = align(A2[idx], M)
    gap = np.linalg.norm(aligned - M, axis=1)
    worst = int(np.argmax(gap))
    if gap[worst] <= MAX_MEASURED_DISAGREEMENT:
        return []
    return [f"the hand-measured anchors contradict the ranges: anchor {idx[worst]} is {gap[worst] * 100:.0f} cm from "
            f"where the ranges put it after the best rigid alignment (limit {MAX_MEASURED_DISAGREEMENT * 100:g} cm; "
            "all: " + ", ".join(f"{k}: {g * 100:.0f} cm" for k, g in zip(idx, gap)) + "); a misread or moved "
            "anchor, or a changed file: check the measurements, or calibrate without them (--no-measured)"]  # fmt: skip


class _Problem:
    """Levenberg–Marquardt on the calibration least squares with the Schur complement: the module
    positions are eliminated per sample (a 3 n_modules block), leaving a small dense system in the
    free anchor coordinates and the offsets (as in bundle adjustment). Robust losses by iteratively
    reweighted least squares."""

    def __init__(self, m, use, A0, fixed, bars, bl, sigma, sigma_bar, loss, offsets="module", mm=None):
        self._args = (m, use, bars, bl, sigma, sigma_bar, loss, offsets, mm)
        self.bar: tqdm | None = None  # a progress bar that counts the iterations of every solve
        self.offsets = offsets
        self.T, self.nm, self.na = m.shape
        self.L = 3 * self.nm  # local unknowns per sample
        self.A0, self.fixed = A0, fixed
        self.t, self.j, self.i = np.nonzero(use)
        self.meas = m[self.t, self.j, self.i]
        self.bars, self.bl = bars, bl
        # module-to-module ranges (module offset model only): pairs j < k of each sample
        mm_use = None
        if mm is not None and offsets == "module":
            sym = np.where(np.isfinite(mm) & np.isfinite(mm.transpose(0, 2, 1)), 0.5 * (mm + mm.transpose(0, 2, 1)),
                           np.where(np.isfinite(mm), mm, mm.transpose(0, 2, 1)))  # fmt: skip
            upper = np.triu(np.ones((self.nm, self.nm), bool), 1)
            mm_use = np.isfinite(sym) & upper[None]
            self.mt, self.mj, self.mk = np.nonzero(mm_use)
            self.mmeas = sym[self.mt, self.mj, self.mk]
        self.has_mm = mm_use is not None and len(self.mmeas) > 0
        # a bar constrains only samples where both of its modules have another residual (otherwise the
        # unconstrained end would only slow the solver down)
        seen = use.any(axis=2)
        if self.has_mm:
            seen = seen | mm_use.any(axis=2) | mm_use.any(axis=1)
        self.bar_mask = (seen[:, bars[:, 0]] & seen[:, bars[:, 1]]).astype(float)
        self.sigma, self.sigma_bar, self.loss = sigma, sigma_bar, loss
        self.a_free = np.flatnonzero(~fixed.ravel())
        self.n_a = len(self.a_free)
        a_col = -np.ones(self.na * 3, int)
        a_col[self.a_free] = np.arange(self.n_a)
        self.acol = a_col[self.i[:, None] * 3 + np.arange(3)]  # (n_r, 3), -1 where fixed
        if self.offsets == "pair":  # one unknown o_ja per module-anchor pair
            self.n_g = self.n_a + self.nm * self.na
            self.ocol = (self.n_a + self.j * self.na + self.i)[:, None]
        elif self.has_mm:  # o = d_j + d_a, o_jk = d_j + d_k: the module ranges fix the split, every delay free
            self.n_g = self.n_a + self.nm + self.na
            self.ocol = np.column_stack([self.n_a + self.j, self.n_a + self.nm + self.i])
            self.mcol = np.column_stack([self.n_a + self.mj, self.n_a + self.mk])
        else:  # o_ja = d_j + d_a: one delay per module and per anchor, anchor 0's held (the split is free)
            self.n_g = self.n_a + self.nm + self.na - 1
            self.ocol = np.column_stack([self.n_a + self.j, np.where(self.i > 0, self.n_a + self.nm + self.i - 1, -1)])
        self.nb = len(bars)
        self.lcol = self.j[:, None] * 3 + np.arange(3)  # (n_r, 3) within the sample's block
        if self.has_mm:
            self.mlcol = np.concatenate([self.mj[:, None] * 3 + np.arange(3), self.mk[:, None] * 3 + np.arange(3)], 1)
        self.local_first = 8  # first iterations move only the module positions (anchors, offsets held)

    def with_fixed(self, A0: np.ndarray, fixed: np.ndarray) -> _Problem:
        """The same recording from anchors ``A0`` with the coordinates ``fixed`` held, at this problem's robust
        scale and tolerance, moving anchors and offsets from the first iteration (a warm start)."""
        m, use, bars, bl, sigma, sigma_bar, loss, offsets, mm = self._args
        p = _Problem(m, use, np.array(A0, float), fixed, bars, bl, sigma, sigma_bar, loss, offsets, mm)
        p.f_scale, p.ftol, p.local_first, p.bar = self.f_scale, self.ftol, 0, self.bar
        return p

    def _weights(self, r):
        if self.loss == "linear":
            return np.ones_like(r)
        z = r * r / self.f_scale**2  # residuals in units of sigma
        if self.loss == "soft_l1":
            return 1.0 / np.sqrt(1.0 + z)
        if self.loss == "huber":
            return np.where(z <= 1.0, 1.0, 1.0 / np.sqrt(z))
        if self.loss == "cauchy":
            return 1.0 / (1.0 + z)
        raise UserError(f"loss = {self.loss!r}: allowed linear, soft_l1, huber, cauchy")

    def _rho(self, r):
        f2 = self.f_scale**2
        z = r * r / f2
        if self.loss == "linear":
            return r * r
        if self.loss == "soft_l1":
            return f2 * 2.0 * (np.sqrt(1.0 + z) - 1.0)
        if self.loss == "cauchy":
            return f2 * np.log1p(z)
        return f2 * np.where(z <= 1.0, z, 2.0 * np.sqrt(z) - 1.0)

    def _delays(self, g) -> tuple[np.ndarray, np.ndarray]:
        """(module delays (nm,), anchor delays (na,)) [m] of the module offset model."""
        d_mod = g[self.n_a : self.n_a + self.nm]
        if self.has_mm:
            return d_mod, g[self.n_a + self.nm :]
        return d_mod, np.concatenate([[self.d_anchor0], g[self.n_a + self.nm :]])

    def _anchors(self, g):
        A = self.A0.ravel().copy()
        A[self.a_free] = g[: self.n_a]
        if self.offsets == "pair":
            return A.reshape(self.na, 3), g[self.n_a :].reshape(self.nm, self.na)
        d_mod, d_anc = self._delays(g)
        return A.reshape(self.na, 3), d_mod[:, None] + d_anc[None, :]

    def _pack_offsets(self, Off):
        """Offset unknowns of ``Off`` (nm, na): the pairs, or delays fitted to it."""
        if self.offsets == "pair":
            return Off.ravel()
        if self.d_anchor0 is None:
            self.d_anchor0 = float(np.mean(Off)) / 2
        d_mod = Off[:, 0] - self.d_anchor0
        d_anc = (Off - d_mod[:, None]).mean(axis=0)
        return np.concatenate([d_mod, d_anc if self.has_mm else d_anc[1:]])

    def _eval(self, g, X):
        A, Off = self._anchors(g)
        diff = A[self.i] - X[self.t, self.j]
        dist = np.linalg.norm(diff, axis=1)
        r = (dist + Off[self.j, self.i] - self.meas) / self.sigma
        db = X[:, self.bars[:, 0]] - X[:, self.bars[:, 1]]
        lb = np.linalg.norm(db, axis=2)
        rb = (lb - self.bl) / self.sigma_bar * self.bar_mask
        rm = um = None
        if self.has_mm:
            d_mod, _ = self._delays(g)
            dm = X[self.mt, self.mj] - X[self.mt, self.mk]
            lm = np.linalg.norm(dm, axis=1)
            rm = (lm + d_mod[self.mj] + d_mod[self.mk] - self.mmeas) / self.sigma
            um = dm / lm[:, None]
        return r, rb, diff / dist[:, None], db / lb[..., None], rm, um

    def cost(self, g, X):
        r, rb, _, _, rm, _ = self._eval(g, X)
        c = float(self._rho(r).sum() + (rb * rb).sum())
        return c + (float(self._rho(rm).sum()) if rm is not None else 0.0)

    def residuals(self, g, X) -> tuple[np.ndarray, np.ndarray | None]:
        """Anchor-range and module-range residuals [m] at (g, X)."""
        r, _, _, _, rm, _ = self._eval(g, X)
        return r * self.sigma, (rm * self.sigma if rm is not None else None)

    ftol = 1e-6  # stop when an accepted step lowers the cost by less than this share
    f_scale = 3.0  # robust-loss scale in units of sigma

    offsets = "module"  # offset model: "module" (o_ja = d_j + d_a) or "pair" (free o_ja)
    d_anchor0 = None  # held delay of anchor 0 [m] (module model without module ranges)

    def _add(self, U, bg, V, blv, W, t, lcol, lvals, gcols, gvals, rw):
        """Accumulate residuals with local Jacobian ``lvals`` at ``lcol`` of sample ``t`` and global
        Jacobian ``gvals`` at ``gcols`` (-1: none) into the normal equations."""
        gvals = np.where(gcols >= 0, gvals, 0.0)
        gc = np.where(gcols >= 0, gcols, 0)
        np.add.at(U, (gc[:, :, None], gc[:, None, :]), gvals[:, :, None] * gvals[:, None, :])
        np.add.at(bg, gc, gvals * rw[:, None])
        np.add.at(V, (t[:, None, None], lcol[:, :, None], lcol[:, None, :]), lvals[:, :, None] * lvals[:, None, :])
        np.add.at(blv, (t[:, None], lcol), lvals * rw[:, None])
        np.add.at(W, (t[:, None, None], gc[:, :, None], lcol[:, None, :]), gvals[:, :, None] * lvals[:, None, :])

    def _normal(self, g, X):
        """The normal equations at (g, X): U (ng, ng), bg (ng,), V (T, L, L), blv (T, L), W (T, ng, L)."""
        T, nb, ng, L = self.T, self.nb, self.n_g, self.L
        r, rb, u, ub, rm, um = self._eval(g, X)
        U, bg = np.zeros((ng, ng)), np.zeros(ng)
        V, blv, W = np.zeros((T, L, L)), np.zeros((T, L)), np.zeros((T, ng, L))
        w = np.sqrt(self._weights(r))
        gcols = np.concatenate([self.acol, self.ocol], axis=1)  # (n_r, 4 or 5)
        gvals = np.concatenate(
            [u / self.sigma * w[:, None], np.repeat((w / self.sigma)[:, None], self.ocol.shape[1], 1)], 1
        )
        self._add(U, bg, V, blv, W, self.t, self.lcol, -u / self.sigma * w[:, None], gcols, gvals, r * w)
        if rm is not None:
            wm = np.sqrt(self._weights(rm))
            lv = np.concatenate([um, -um], axis=1) / self.sigma * wm[:, None]
            gv = np.repeat((wm / self.sigma)[:, None], 2, 1)
            self._add(U, bg, V, blv, W, self.mt, self.mlcol, lv, self.mcol, gv, rm * wm)
        jb = np.zeros((T, nb, L))  # bar-length residuals: local only
        for k, (a, b) in enumerate(self.bars):
            jb[:, k, 3 * a : 3 * a + 3] = ub[:, k] * self.bar_mask[:, k, None] / self.sigma_bar
            jb[:, k, 3 * b : 3 * b + 3] = -ub[:, k] * self.bar_mask[:, k, None] / self.sigma_bar
        V += np.einsum("tki,tkj->tij", jb, jb)
        blv += np.einsum("tki,tk->ti", jb, rb)
        return U, bg, V, blv, W

    def anchor_std(self, g, X) -> np.ndarray:
        """Standard error of each anchor's position [m], (na,) (0 for a held anchor): the largest of its
        free coordinates' from the Gauss-Newton covariance (Schur complement) at (g, X), for range noise sigma."""
        U, _, V, _, W = self._normal(g, X)
        dv = np.einsum("bii->bi", V)
        Vi = np.linalg.inv(V + 1e-9 * (dv.mean() + 1.0) * np.eye(self.L))
        S = U - np.einsum("tgl,tlm,thm->gh", W, Vi, W)
        cov = np.linalg.pinv(S, rcond=1e-12, hermitian=True)
        std = np.zeros(self.na * 3)
        std[self.a_free] = np.sqrt(np.clip(np.diag(cov)[: self.n_a], 0.0, None))
        return std.reshape(self.na, 3).max(axis=1)

    def solve(self, Off0, X0, max_iter):
        g = np.concatenate([self.A0.ravel()[self.a_free], self._pack_offsets(Off0)])
        X = X0.copy()
        lam, cost, it = 1e-3, self.cost(g, X), 0
        T, ng, L = self.T, self.n_g, self.L
        eye = np.eye(L)
        for it in range(1, max_iter + 1):
            if self.bar is not None:
                self.bar.update()
            U, bg, V, blv, W = self._normal(g, X)
            W2 = W.transpose(1, 0, 2).reshape(ng, -1)
            while True:
                dv = np.einsum("bii->bi", V)
                # Marquardt scaling plus a floor, so that a module with no range (only its bar)
                # cannot take huge steps along its null directions
                Vd = V + lam * (dv + 1e-3 * dv.mean())[..., None] * eye
                Vi = np.linalg.inv(Vd)
                WVi = W @ Vi
                WVi2 = WVi.transpose(1, 0, 2).reshape(ng, -1)  # one GEMM for the Schur complement
                S = U + lam * np.diag(np.diag(U) + 1e-3 * np.diag(U).mean()) - WVi2 @ W2.T
                rhs = -bg + WVi2 @ blv.reshape(-1)
                dg = np.linalg.solve(S, rhs) if it > self.local_first else np.zeros(ng)
                dl = -(Vi @ (blv + (W2.T @ dg).reshape(T, L))[..., None])[..., 0]
                g_new = g + dg
                X_new = X + dl.reshape(T, self.nm, 3)
                c_new = self.cost(g_new, X_new)
                if c_new < cost:
                    g, X, lam = g_new, X_new, max(lam / 3.0, 1e-9)
                    done = cost - c_new < self.ftol * cost and it > self.local_first
                    cost = c_new
                    break
                lam *= 5.0
                if lam > 1e9:
                    done = True
                    break
            if done:
                break
        A, Off = self._anchors(g)
        self.g = g
        return A, Off, X, it


def align(estimate: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, float]:
    """Rigidly align ``estimate`` (n, 3) to ``truth`` (rotation + translation, Kabsch); returns
    (aligned points, RMS error [m])."""
    ce, ct = estimate.mean(axis=0), truth.mean(axis=0)
    rot, _ = Rotation.align_vectors(truth - ct, estimate - ce)
    aligned = rot.apply(estimate - ce) + ct
    return aligned, float(np.sqrt(np.mean(np.sum((aligned - truth) ** 2, axis=1))))
