"""From a sensor log to a calibration and back: the glue of ``superball calibrate`` and ``estimate``.

Calibration file (JSON, schema ``superball.calibration/1``): ``anchors`` [m] (A, 3),
``anchor_offsets`` [m] (n_modules, A), ``robot_offsets`` [m] (n_modules, n_modules, null = pair
never seen), ``residual_rms_m``, ``samples``, ``used_ranges``, ``iterations``, ``warnings``,
``measured_anchors`` (indices held at hand measurements), ``log`` (source), and, for simulated
logs, ``truth`` (anchor error after rigid alignment, offset errors).
"""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import numpy as np

from superball.errors import UserError
from superball.estimation.calibration import ANCHOR_TARGET, UNTRUSTED, RangeData, align, calibrate
from superball.estimation.tracker import CalibrationResult
from superball.io.runfolder import check_digest, with_digest, write_json
from superball.io.sensor_log import UWB, SensorLog
from superball.model.structure import Tensegrity

CAL_SCHEMA = "superball.calibration/1"


def _site_body(robot: Tensegrity, sensor_offset: float) -> np.ndarray:
    """Module (sensor-site) positions of the design geometry [m], (n, 3)."""
    P = robot.node_positions
    out = P.copy()
    for a, b in robot.rod_node_index:
        u = (P[b] - P[a]) / np.linalg.norm(P[b] - P[a])
        out[a], out[b] = P[a] + sensor_offset * u, P[b] - sensor_offset * u
    return out


def cycles(log: SensorLog, n: int, na: int, period: float = 0.5):
    """One ranging cycle every ``period`` seconds: anchor ranges (T, n, na) and the robot-robot ranges
    of the same cycles as a list of (reporter, other, m) arrays. NaN = no surviving packet."""
    msgs = log.topic(UWB)
    if not msgs:
        raise UserError(f"{log.path}: no {UWB} messages; record ranging data first")
    out, robot, next_t = [], [], -np.inf
    for msg in msgs:
        if float(msg["time"]) + 1e-9 < next_t:
            continue
        r = np.asarray(msg["ranges"], float).reshape(-1, 4)
        if not len(r):
            continue
        tc, cnt = np.unique(r[:, 0], return_counts=True)
        g = r[r[:, 0] == tc[np.argmax(cnt)]]  # the fullest cycle of this message
        j, i = g[:, 1].astype(int), g[:, 2].astype(int)
        m = np.full((n, na), np.nan)
        a = (i >= n) & (i < n + na) & (j < n)
        m[j[a], i[a] - n] = g[a, 3]
        rr = (i < n) & (j < n)
        out.append(m)
        robot.append(np.column_stack([j[rr], i[rr], g[rr, 3]]))
        next_t = float(msg["time"]) + period
    return np.array(out), robot


def module_ranges(rr: list, n: int) -> np.ndarray:
    """The robot-robot ranges of :func:`cycles` as an array (T, n, n) [m] (reporter, other); NaN where none."""
    out = np.full((len(rr), n, n), np.nan)
    for t, r in enumerate(rr):
        if len(r):
            out[t, r[:, 0].astype(int), r[:, 1].astype(int)] = r[:, 2]
    return out


def calibrate_log(log: SensorLog, robot: Tensegrity, period: float = 0.5, use_measured: bool = True,
                  max_iter: int = 300, loss: str = "cauchy", offsets: str = "module",
                  progress: bool = False) -> dict:  # fmt: skip
    """Self-calibrate anchors and offsets from a recording (§5.1.3), with a progress bar if ``progress``. Returns
    the calibration file dict."""
    setup = log.setup
    n, na = len(setup["modules"]), int(setup["n_anchors"])
    if n != robot.n_nodes:
        raise UserError(f"{log.path}: field 'modules' lists {n} end caps, {robot.name} has {robot.n_nodes}")
    m, rr = cycles(log, n, na, period)
    so = float(setup["sensor_offset"])
    body = _site_body(robot, so)
    bars = robot.rod_node_index
    bl = np.array([np.linalg.norm(body[b] - body[a]) for a, b in bars])
    A0 = np.asarray(setup["anchors_nominal"], float)
    measured = {int(k): v for k, v in setup.get("anchors_measured", {}).items()} if use_measured else {}
    t0 = time.perf_counter()
    cal = calibrate(RangeData(m, bars, bl, body, module_ranges(rr, n)), A0, 3.8, measured=measured, loss=loss,
                    max_nfev=max_iter, offsets=offsets, progress=progress)  # fmt: skip
    wall = time.perf_counter() - t0
    # module-module offsets from the calibrated module positions of the same cycles
    res: dict[tuple[int, int], list] = {}
    for t, r in enumerate(rr):
        for j, i, mv in r:
            j, i = int(j), int(i)
            if np.isfinite(cal.modules[t, j]).all() and np.isfinite(cal.modules[t, i]).all():
                res.setdefault((j, i), []).append(mv - np.linalg.norm(cal.modules[t, j] - cal.modules[t, i]))
    ro = np.full((n, n), np.nan)
    for (j, i), v in res.items():
        ro[j, i] = np.median(v)
    both = np.where(np.isfinite(ro) & np.isfinite(ro.T), 0.5 * (ro + ro.T), np.where(np.isfinite(ro), ro, ro.T))
    out = {
        "schema": CAL_SCHEMA, "log": str(log.path), "anchors": cal.anchors.tolist(),
        "anchor_offsets": cal.offsets.tolist(), "robot_offsets": both.tolist(),
        "residual_rms_m": cal.residual_rms, "robust_residual_m": cal.robust_sigma,
        "anchor_std_m": None if cal.anchor_std is None else cal.anchor_std.tolist(), "trustworthy": cal.trustworthy, "samples": int(len(m)), "used_ranges": int(cal.used),
        "iterations": int(cal.nfev), "warnings": list(cal.warnings), "measured_anchors": sorted(measured), "offset_model": offsets,
        "wall_s": wall,
    }  # fmt: skip
    if log.truth is not None:  # a simulated log: its truth decides too
        vs = compare_truth(out, log.truth, n)
        out["truth"] = vs
        warns = list(cal.warnings)
        if vs["anchor_rms_aligned_m"] > ANCHOR_TARGET:
            warns.append(
                f"against the log's truth the anchors are {vs['anchor_rms_aligned_m'] * 100:.1f} cm RMS off after "
                f"alignment (target {ANCHOR_TARGET * 100:g} cm)"
            )
        out["warnings"], out["trustworthy"] = warns, not any(w.startswith(UNTRUSTED) for w in warns)
    return out


def compare_truth(cal: dict, truth: dict, n: int) -> dict:
    """Errors of a calibration against a simulated log's truth (anchors after rigid alignment)."""
    A, At = np.asarray(cal["anchors"], float), np.asarray(truth["anchors"], float)
    aligned, rms = align(A, At)
    off = np.asarray(truth["offsets"], float)
    oa = np.asarray(cal["anchor_offsets"], float) - off[:n, n:]
    orr = np.asarray(cal["robot_offsets"], float) - off[:n, :n]
    per = np.linalg.norm(aligned - At, axis=1)
    raw = np.linalg.norm(A - At, axis=1)
    return {"anchor_rms_aligned_m": rms, "anchor_max_aligned_m": float(per.max()),
            "anchor_rms_unaligned_m": float(np.sqrt((raw**2).mean())),
            "anchor_offset_rms_m": float(np.sqrt(np.mean(oa**2))),
            "robot_offset_rms_m": float(np.sqrt(np.nanmean(orr**2)))}  # fmt: skip


def save_calibration(cal: dict, path: str | Path) -> None:
    def clean(x):
        if isinstance(x, float) and not np.isfinite(x):
            return None
        if isinstance(x, list):
            return [clean(v) for v in x]
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        return x

    write_json(Path(path), with_digest(clean(cal)), indent=1)


def load_calibration(path: str | Path, n: int, na: int) -> CalibrationResult:
    """Read a calibration file and check it fits ``n`` end-cap modules and ``na`` anchors."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such calibration file (write one with `superball calibrate LOG`)")
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise UserError(
            f"{path}: not valid JSON ({e}); expected a calibration file from `superball calibrate`"
        ) from None
    if not isinstance(d, dict) or d.get("schema") != CAL_SCHEMA:
        raise UserError(f"{path}: field 'schema' = {d.get('schema') if isinstance(d, dict) else None!r}; "
                         f"expected {CAL_SCHEMA!r}")  # fmt: skip
    shapes = {"anchors": (na, 3), "anchor_offsets": (n, na), "robot_offsets": (n, n)}
    arr = {}
    for k, shape in shapes.items():
        try:
            arr[k] = np.array(d[k], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise UserError(f"{path}: field {k!r} missing or not numeric") from None
        if arr[k].shape != shape:
            raise UserError(f"{path}: field {k!r} has shape {arr[k].shape}; this log needs {shape}")
    if not np.isfinite(arr["anchors"]).all():
        raise UserError(f"{path}: field 'anchors' has non-finite values")
    check_digest(d, f"calibration file {path}")  # after the fields: one wrong in itself is named as such
    if d.get("trustworthy") is False:
        why = "; ".join(w for w in d.get("warnings", []) if isinstance(w, str)) or "see its warnings"
        warnings.warn(f"{path}: this calibration was not trustworthy when it was fitted ({why}); the estimates "
                      "inherit its errors", stacklevel=2)  # fmt: skip
    return CalibrationResult(arr["anchors"], arr["anchor_offsets"], arr["robot_offsets"])


def truth_calibration(log: SensorLog) -> CalibrationResult:
    """The true anchors and offsets of a simulated log (for an oracle run of the filter)."""
    if log.truth is None:
        raise UserError(f"{log.path}: no 'superball.truth' record (a real recording); pass --calibration FILE")
    n = len(log.setup["modules"])
    off = np.asarray(log.truth["offsets"], float)
    return CalibrationResult(np.asarray(log.truth["anchors"], float), off[:n, n:], off[:n, :n])
