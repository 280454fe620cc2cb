"""Fitting the simulator to recordings: multiple shooting, an identifiability analysis before the fit, bounded
least squares and chunk-robust intervals after it.

Multiple shooting: every recording is cut into short chunks (default 1 s); each chunk starts the simulator from
the recorded state (:meth:`~superball.physics.mujoco_sim.Simulator.place`) and drives it with the recorded
commands, and the residuals are the predicted minus the recorded node positions over the chunk, each divided by
its position uncertainty. Short chunks keep the residuals smooth in the parameters; one long rollout is chaotic
(a roll onto another face or not) and its least-squares landscape is full of local minima.

The fit is SciPy's bounded trust-region least squares (``least_squares(method="trf")``) on a forward-difference
Jacobian whose columns are simulated in parallel worker processes. SciPy rather than ``mujoco.sysid``: the
parameters are the robot description's (a parameter vector becomes a robot file, compiled per evaluation, not
edits of compiled model fields), the intervals need the chunk structure (below), and nothing beyond SciPy is
installed.

Before fitting, the Fisher information ``J^T J`` of the whitened residuals at the model's values predicts each
parameter's standard error; one whose predicted 1-sigma error exceeds :data:`IDENTIFIABLE_SHARE` of its bounds'
span cannot be determined by these recordings, is held at the model's value, and the report names the motion
that would show it. After fitting, the covariance is the cluster-robust (sandwich) estimate with one cluster per
chunk, ``H^-1 (sum_c J_c^T r_c r_c^T J_c) H^-1 * G / (G - 1)``, so that the errors the start states carry into a
whole chunk, and whatever the model cannot explain, widen the intervals instead of being counted as independent
noise. A parametric bootstrap then simulates replicates of the recordings from the fitted model with the stated
noise (scaled down where the residuals show less) drawn afresh (positions, velocities, hence the start states too) and refits each by a few Gauss-Newton
steps: the steps' mean is the bias the noise gives the fit (subtracted from the value reported); their spread, and
the correction itself (what it leaves is taken to be of its size), are added in
quadrature to the robust standard error. No standard error is taken below the one the information at the fit
gives when each chunk counts as a single independent observation (the conservative rule of the identifiability
check): the error a start state carries runs through its whole chunk, and the bias the linearised projection and
the bootstrap leave shows in no scatter. 95 % intervals use Student's t with ``G - 1`` degrees of
freedom. A fit whose residuals stay far above the
stated noise (reduced chi-square above :data:`ADEQUATE_CHI2`) is reported as lacking an effect: its values are
effective, not physical, and none is reported as confident.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import optimize, signal, stats

from superball.model.structure import Tensegrity
from superball.parallel import worker_pool
from superball.physics.mjcf import World
from superball.physics.mujoco_sim import SimulationUnstable, Simulator
from superball.physics.terrain import Terrain
from superball.sysid.data import Chunk, Recording
from superball.sysid.params import Parameter, applies_to, apply

#: a parameter whose predicted (before) or estimated (after) 1-sigma error exceeds this share of its bounds' span
#: is not determined by the recordings
IDENTIFIABLE_SHARE = 0.05
#: reduced chi-square of the whitened residuals above which the fitted model is taken to lack an effect
ADEQUATE_CHI2 = 4.0
#: replicates of the parametric bootstrap that corrects the fit's bias and widens its intervals by the noise
BOOTSTRAP = 16
#: Gauss-Newton steps the bootstrap takes on each replicate
BOOTSTRAP_STEPS = 3
#: how far inside its bounds (share of the span) a parameter's fit starts when the model's value is on one
START_INSIDE = 0.02
#: start-state degrees of freedom per rod (:meth:`Problem.start_state`) and their finite-difference steps
START_DOF = 10
START_STEPS = np.array([2e-3] * 3 + [2e-3] * 2 + [5e-3] * 3 + [5e-3] * 2)
#: the residual of a chunk whose simulation became unstable [m]: a plain miss of this size from then on
UNSTABLE_MISS = 1.0


@dataclass(frozen=True)
class Problem:
    """Everything a residual evaluation needs (picklable, sent once to each worker).

    Attributes:
        robot, world, terrain: the nominal model.
        params: the fitted parameters.
        recordings: the recordings; chunks: their shooting intervals.
    """

    robot: Tensegrity
    world: World
    terrain: Terrain
    params: tuple[Parameter, ...]
    recordings: tuple[Recording, ...]
    chunks: tuple[Chunk, ...]
    #: samples of the Savitzky-Golay filter (order 2) the start positions are smoothed with (1: as recorded)
    start_window: int = 1
    #: the 1-sigma noise of the recorded node velocities [m/s] (the bootstrap's; positions state their own)
    velocity_std: float = 0.01
    #: seed of the bootstrap's noise
    seed: int = 0
    #: take the start states as uncertain (the default): the residual parts a small change of a chunk's start
    #: state (within the recorded noise) explains are projected out, linearised (:func:`start_projection`)
    fit_starts: bool = True

    def start_state(self, chunk: Chunk, delta: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(node positions (n, 3) [m], node velocities (n, 3) [m/s]) ``chunk`` starts from: the recorded ones
        (positions smoothed, :meth:`start`), moved by ``delta`` (n_rods, :data:`START_DOF`): per rod its centre
        (3, m), its direction (2 small angles about axes across it, rad), its centre's velocity (3, m/s) and its
        angular velocity across its axis (2, rad/s). The rods keep their recorded lengths."""
        rec = self.recordings[chunk.recording]
        pos, vel = self.start(chunk).copy(), rec.node_vel[chunk.start].copy()
        if delta is None:
            return pos, vel
        idx = self.robot.rod_node_index
        for k, (i, j) in enumerate(idx):
            a, b, va, vb = pos[i], pos[j], vel[i], vel[j]
            axis = b - a
            length = float(np.linalg.norm(axis))
            d = axis / length
            e1 = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
            e1 /= np.linalg.norm(e1)
            e2 = np.cross(d, e1)
            dk = delta[k]
            mid = (a + b) / 2 + dk[0:3]
            dn = d + dk[3] * e1 + dk[4] * e2
            dn /= np.linalg.norm(dn)
            omega = np.cross(d, vb - va) / length + dk[8] * e1 + dk[9] * e2
            vmid = (va + vb) / 2 + dk[5:8]
            half = 0.5 * length * dn
            pos[i], pos[j] = mid - half, mid + half
            vel[i], vel[j] = vmid - np.cross(omega, half), vmid + np.cross(omega, half)
        return pos, vel

    def start(self, chunk: Chunk) -> np.ndarray:
        """(n_nodes, 3) the start positions [m] of ``chunk``: the recording smoothed over ``start_window``
        samples centred on its first one, so that sensor noise does not start the chunk with spurious cable
        stretch (the residuals compare with the positions as recorded)."""
        rec = self.recordings[chunk.recording]
        w = self.start_window
        if w <= 2:
            return rec.node_pos[chunk.start]
        lo = max(0, chunk.start - w // 2)
        hi = min(len(rec.time), lo + w)
        lo = max(0, hi - w)
        window = rec.node_pos[lo:hi]
        if len(window) < 3:
            return rec.node_pos[chunk.start]
        return signal.savgol_filter(window, len(window) - (1 - len(window) % 2), 2, axis=0)[chunk.start - lo]

    @property
    def nominal(self) -> np.ndarray:
        return np.array([p.nominal for p in self.params])

    @property
    def rows(self) -> np.ndarray:
        """(m,) the chunk index of every residual row."""
        n = self.robot.n_nodes * 3
        return np.concatenate([np.full(c.steps * n, k) for k, c in enumerate(self.chunks)])

    @property
    def weights(self) -> np.ndarray:
        """(m,) 1 / sigma [1/m] of every residual row (each node's three axes alike)."""
        out = []
        for c in self.chunks:
            std = self.recordings[c.recording].position_std[c.start + 1 : c.start + c.steps + 1]
            out.append(np.repeat(1.0 / std, 3, axis=1).ravel())
        return np.concatenate(out)


def simulator(problem: Problem, values: np.ndarray, control_dt: float) -> Simulator:
    """The simulator of the model with the parameters at ``values``."""
    robot, world, terrain = apply(problem.params, values, problem.robot, problem.world, problem.terrain)
    return Simulator(robot, terrain, world, control_dt=control_dt)


def predict(problem: Problem, values: np.ndarray, which: range | list[int] | None = None,
            offset: tuple[int, float] | None = None) -> list[np.ndarray]:  # fmt: skip
    """The node positions [m] the model with ``values`` predicts over each chunk in ``which`` (default all), each
    (steps, n_nodes, 3), started from the recorded state (every chunk's moved by ``offset`` = (start-state degree
    of freedom, step), see :meth:`Problem.start_state`) and driven by the recorded commands. A chunk whose
    simulation becomes unstable keeps its last stable prediction shifted by :data:`UNSTABLE_MISS`."""
    which = range(len(problem.chunks)) if which is None else which
    sims: dict[float, Simulator] = {}
    out = []
    for k in which:
        c = problem.chunks[k]
        rec = problem.recordings[c.recording]
        dt = rec.dt
        if dt not in sims:
            sims[dt] = simulator(problem, values, dt)
        sim = sims[dt]
        rest, drive = rec.motor_rest(sim.nominal_rest), rec.drive(sim.nominal_rest)
        s = c.start
        delta = None
        if offset is not None:
            delta = np.zeros((len(problem.robot.rods), START_DOF))
            delta.flat[offset[0]] = offset[1]
        pos, vel = problem.start_state(c, delta)
        rate = (rest[s] - rest[s - 1]) / dt if s > 0 else None  # lagged motors start at their measured speed
        sim.place(pos, vel, rest[s], float(rec.time[s]), rate)
        pred = np.empty((c.steps, problem.robot.n_nodes, 3))
        for j in range(c.steps):
            try:
                sim.advance(drive[s + j + 1])
            except SimulationUnstable:
                last = pred[j - 1] if j else rec.node_pos[s]
                pred[j:] = last + UNSTABLE_MISS
                break
            pred[j] = sim.state().node_pos
        out.append(pred)
    return out


def residuals(problem: Problem, values: np.ndarray, which=None, offset: tuple[int, float] | None = None) -> np.ndarray:
    """Whitened residuals (predicted - recorded) / sigma of the chunks in ``which`` (default all), flattened; the
    start states moved by ``offset`` (see :func:`predict`)."""
    which = range(len(problem.chunks)) if which is None else which
    preds = predict(problem, values, which, offset)
    out = []
    for k, p in zip(which, preds):
        c = problem.chunks[k]
        rec = problem.recordings[c.recording]
        window = slice(c.start + 1, c.start + c.steps + 1)
        out.append(((p - rec.node_pos[window]) / rec.position_std[window][:, :, None]).ravel())
    return np.concatenate(out)


_WORKER: dict = {}


def _init_worker(problem: Problem) -> None:
    _WORKER["problem"] = problem


def _task(values: np.ndarray, which: list[int], offset: tuple[int, float] | None = None) -> np.ndarray:
    return residuals(_WORKER["problem"], values, which, offset)


class Evaluator:
    """Residual evaluations of many parameter vectors at once, the chunks split over ``workers`` processes (1: in
    this process). Use as a context manager; counts the simulated chunk-evaluations in :attr:`evaluations`."""

    def __init__(self, problem: Problem, workers: int | None = None):
        self.problem = problem
        self.workers = max(1, min(workers or os.cpu_count() or 1, len(problem.chunks)))
        n = len(problem.chunks)
        self.groups = [list(range(n))[g :: self.workers] for g in range(self.workers)]
        self.order = np.argsort(np.concatenate([np.asarray(g) for g in self.groups]), kind="stable")
        self.pool = None
        self.evaluations = 0

    def __enter__(self) -> Evaluator:
        if self.workers > 1:
            self.pool = worker_pool(self.workers, __name__, _init_worker, (self.problem,))
        return self

    def __exit__(self, *exc) -> None:
        if self.pool is not None:
            self.pool.shutdown(wait=True, cancel_futures=True)

    def _join(self, parts: list[np.ndarray]) -> np.ndarray:
        rows = self.problem.robot.n_nodes * 3
        per_chunk = []
        for g, part in zip(self.groups, parts):
            offset = 0
            for k in g:
                size = self.problem.chunks[k].steps * rows
                per_chunk.append(part[offset : offset + size])
                offset += size
        return np.concatenate([per_chunk[i] for i in self.order])

    def __call__(self, vectors: list[np.ndarray]) -> list[np.ndarray]:
        """The whitened residuals of each parameter vector."""
        self.evaluations += len(vectors)
        if self.pool is None:
            return [residuals(self.problem, v) for v in vectors]
        futures = [[self.pool.submit(_task, v, g) for g in self.groups] for v in vectors]
        return [self._join([f.result() for f in fs]) for fs in futures]

    def offsets(self, values: np.ndarray, offsets: list[tuple[int, float]]) -> list[np.ndarray]:
        """The whitened residuals of ``values`` with every chunk's start moved by each offset (see :func:`predict`)."""
        self.evaluations += len(offsets)
        if self.pool is None:
            return [residuals(self.problem, values, None, o) for o in offsets]
        futures = [[self.pool.submit(_task, values, g, o) for g in self.groups] for o in offsets]
        return [self._join([f.result() for f in fs]) for fs in futures]

    def each(self, pairs: list[tuple[np.ndarray, list[int]]]) -> list[np.ndarray]:
        """The whitened residuals of each (parameter vector, chunk indices) pair: a vector on its own chunks."""
        self.evaluations += len(pairs)
        if self.pool is None:
            return [residuals(self.problem, v, which) for v, which in pairs]
        return [f.result() for f in [self.pool.submit(_task, v, which) for v, which in pairs]]


def jacobian(evaluate: Callable, x: np.ndarray, r: np.ndarray, params: tuple[Parameter, ...],
             free: list[int], *, central: bool = False) -> np.ndarray:  # fmt: skip
    """(m, len(free)) finite-difference Jacobian of the whitened residuals in the parameters' units: forward
    differences (a step that would leave the bounds goes the other way), or central ones (``central``; a side that
    would leave the bounds is replaced by ``x``). Every column is evaluated in one batch."""
    steps, vectors = [], []
    for i in free:
        p = params[i]
        h = p.fd_step
        if central:
            up, down = min(x[i] + h, p.high), max(x[i] - h, p.low)
            for value in (up, down):
                v = x.copy()
                v[i] = value
                vectors.append(v)
            steps.append(up - down)
            continue
        if x[i] + h > p.high:
            h = -h
        v = x.copy()
        v[i] += h
        steps.append(h)
        vectors.append(v)
    cols = evaluate(vectors)
    if central:
        return np.column_stack([(cols[2 * j] - cols[2 * j + 1]) / h for j, h in enumerate(steps)])
    return np.column_stack([(c - r) / h for c, h in zip(cols, steps)])


@dataclass
class Identifiability:
    """What recordings can tell about each parameter, from the Fisher information of the whitened residuals.

    The information is counted conservatively: the residuals of one chunk share the error of its start state,
    so a chunk counts as one independent observation (the information ``J^T J`` times chunks / rows). Parameters
    are held back one at a time, the worst determined first, until every one left is determined with the others.

    Attributes:
        sensitivity: (p,) RMS change of the whitened residuals per span of each parameter (0: invisible).
        predicted_std: (p,) the predicted 1-sigma error of each parameter [its unit], fitted together with the
            parameters kept (inf where the information is singular along it).
        identifiable: (p,) bool, kept for the fit: ``predicted_std <= IDENTIFIABLE_SHARE * span``.
        partners: for each parameter held back, the kept or held parameters it is confounded with (those that
            move most along the direction the recordings do not see), else ().
    """

    sensitivity: np.ndarray
    predicted_std: np.ndarray
    identifiable: np.ndarray
    partners: list[tuple[str, ...]]


def _marginal_std(Ju: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-span marginal standard errors of the columns of ``Ju`` (information ``Ju^T Ju * scale``), with the
    eigen-decomposition of the information."""
    F = Ju.T @ Ju * scale
    w, V = np.linalg.eigh(F)
    tiny = w <= max(float(w.max()), 1e-300) * 1e-12
    inv_w = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, w))
    var = (V**2) @ inv_w
    var = np.where((V[:, tiny] ** 2).sum(axis=1) > 1e-6, np.inf, var)  # along a singular direction
    return np.sqrt(var), w, V


def identifiability(J: np.ndarray, params: tuple[Parameter, ...], clusters: int | None = None) -> Identifiability:
    """The analysis of :class:`Identifiability` for the Jacobian ``J`` (m, p) of the whitened residuals, counting
    ``clusters`` independent observations (default: every row)."""
    span = np.array([p.span for p in params])
    Ju = J * span  # per span of each parameter
    scale = 1.0 if clusters is None else clusters / max(len(J), 1)
    sens = np.sqrt((Ju**2).mean(axis=0))
    keep = list(range(len(params)))
    std = np.full(len(params), np.inf)
    partners: list[tuple[str, ...]] = [()] * len(params)
    while keep:
        s, w, V = _marginal_std(Ju[:, keep], scale)
        std[keep] = s * span[keep]
        worst = int(np.argmax(s))
        if s[worst] <= IDENTIFIABLE_SHARE:
            break
        weak = V[:, int(np.argmin(w))]  # the direction the recordings see least
        others = [keep[j] for j in np.argsort(-np.abs(weak)) if keep[j] != keep[worst] and abs(weak[j]) > 0.25]
        partners[keep[worst]] = tuple(params[j].name for j in others)
        keep.pop(worst)
    ok = np.zeros(len(params), bool)
    ok[keep] = True
    return Identifiability(sens, std, ok, partners)


def robust_covariance(J: np.ndarray, r: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The cluster-robust (sandwich) covariance of least-squares parameters: Jacobian ``J`` (m, p) and residuals
    ``r`` (m,) whitened, ``rows`` (m,) the cluster (chunk) of each row; scaled by G / (G - 1)."""
    H = J.T @ J
    Hi = np.linalg.pinv(H)
    G = int(rows.max()) + 1
    scores = np.zeros((G, J.shape[1]))
    np.add.at(scores, rows, J * r[:, None])
    B = scores.T @ scores
    return Hi @ B @ Hi * (G / max(G - 1, 1))


@dataclass
class ParameterResult:
    """One parameter's outcome (values in the parameter's unit).

    ``status``: ``identified``; ``conditional`` (determined only given a confounded parameter held at the model's
    value, named in ``confounded``: right if that one is); ``poorly determined`` (fitted, but its interval spans more than the share of its
    bounds that counts as determined); ``at bound`` (the fit ran into a bound: the interval is not trustworthy);
    ``effective`` (fitted by a model that lacks an effect); ``not identifiable`` (held at the model's value).
    """

    name: str
    unit: str
    nominal: float
    low: float
    high: float
    value: float
    std: float | None
    interval: tuple[float, float] | None
    status: str
    predicted_std: float
    sensitivity: float
    excitation: str
    #: the parameters it is confounded with (a parameter held back), or those it is conditional on, else ()
    confounded: tuple[str, ...] = ()
    #: the least-squares value before the bootstrap's bias correction, and that bias [its unit]
    fitted: float | None = None
    bias: float = 0.0

    @property
    def confident(self) -> bool:
        return self.status == "identified"

    def as_dict(self) -> dict:
        return {"name": self.name, "unit": self.unit, "nominal": self.nominal, "bounds": [self.low, self.high],
                "value": self.value, "std": self.std, "interval95": None if self.interval is None else list(self.interval),
                "status": self.status, "confident": self.confident, "predicted_std": finite_or_none(self.predicted_std),
                "sensitivity": self.sensitivity, "excitation": self.excitation if not self.confident else "",
                "confounded_with": list(self.confounded), "least_squares_value": self.fitted, "bias": self.bias}  # fmt: skip


def finite_or_none(x: float) -> float | None:
    """``x`` as a float, or None where it is not finite (JSON has no inf or NaN)."""
    return float(x) if np.isfinite(x) else None


@dataclass
class FitResult:
    """The outcome of :func:`fit`.

    Attributes:
        params: one :class:`ParameterResult` per parameter.
        values: (p,) the identified values, bias-corrected (the model's for a parameter not identifiable).
        chunks: shooting intervals fitted; residual_rms_before / after: RMS node-position error over them [m].
        chi2_before / chi2_after: reduced chi-square of the whitened residuals (1: at the stated noise).
        explained: share of the residual power the fit removed; unexplained: share of the starting residual
            power left above the stated noise (what the model cannot explain).
        lacks_effect: the residuals stay above :data:`ADEQUATE_CHI2` times the noise.
        evaluations: residual evaluations; iterations: least-squares iterations; wall_s: time [s].
        message: SciPy's termination message.
    """

    params: list[ParameterResult]
    values: np.ndarray
    chunks: int
    residual_rms_before: float
    residual_rms_after: float
    chi2_before: float
    chi2_after: float
    explained: float
    unexplained: float
    lacks_effect: bool
    evaluations: int
    iterations: int
    wall_s: float
    message: str
    curve: list[float] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"params": [p.as_dict() for p in self.params], "chunks": self.chunks,
                "residual_rms_before_m": self.residual_rms_before, "residual_rms_after_m": self.residual_rms_after,
                "chi2_before": self.chi2_before, "chi2_after": self.chi2_after, "explained": self.explained,
                "unexplained": self.unexplained, "lacks_effect": self.lacks_effect, "evaluations": self.evaluations,
                "iterations": self.iterations, "wall_s": self.wall_s, "message": self.message,
                "cost_curve": self.curve}  # fmt: skip


def rms_m(problem: Problem, r: np.ndarray) -> float:
    """RMS node-position error [m] of whitened residuals ``r``."""
    return float(np.sqrt(np.mean((r / problem.weights) ** 2)))


@dataclass
class StartProjection:
    """The linearised elimination of the chunks' start states: per chunk an orthonormal basis ``Q`` (rows + prior
    rows, dof) of the residual directions a small change of its start state makes (its predictions and the
    recorded start itself, weighted by the stated noise), and the prior rows at the recorded start."""

    bases: list[np.ndarray]
    prior0: list[np.ndarray]
    sizes: list[int]

    def reduce(self, r: np.ndarray) -> np.ndarray:
        """Whitened residuals (m,) or a Jacobian (m, p) with each chunk's start-state part projected out; the prior
        rows appended per chunk."""
        out, offset = [], 0
        for Q, prior, size in zip(self.bases, self.prior0, self.sizes):
            part = r[offset : offset + size]
            offset += size
            extra = prior if part.ndim == 1 else np.zeros((len(prior), part.shape[1]))
            aug = np.concatenate([part, extra])
            out.append(aug - Q @ (Q.T @ aug))
        return np.concatenate(out)

    def rows(self) -> np.ndarray:
        """(m + prior rows,) the chunk of every reduced row."""
        return np.concatenate([np.full(size + len(p), k) for k, (size, p) in enumerate(zip(self.sizes, self.prior0))])


def _prior(problem: Problem, chunk: Chunk, delta: np.ndarray | None) -> np.ndarray:
    """The start-state prior rows of ``chunk``: the start's node positions and velocities against the recorded
    ones, whitened by the stated position noise and the velocity noise."""
    rec = problem.recordings[chunk.recording]
    pos, vel = problem.start_state(chunk, delta)
    s = chunk.start
    dp = (pos - rec.node_pos[s]) / rec.position_std[s][:, None]
    dv = (vel - rec.node_vel[s]) / max(problem.velocity_std, 1e-4)
    return np.concatenate([dp.ravel(), dv.ravel()])


def start_projection(problem: Problem, ev: Evaluator, values: np.ndarray, r: np.ndarray) -> StartProjection:
    """:class:`StartProjection` at ``values`` (whitened residuals ``r``): every start-state degree of freedom
    moved in all chunks at once (one evaluation each, :data:`START_STEPS`), the columns split per chunk."""
    n_rods = len(problem.robot.rods)
    dirs = [(j, float(START_STEPS[j % START_DOF])) for j in range(n_rods * START_DOF)]
    cols = ev.offsets(values, dirs)
    sizes = [c.steps * problem.robot.n_nodes * 3 for c in problem.chunks]
    bases, priors = [], []
    offset = 0
    for c, size in zip(problem.chunks, sizes):
        p0 = _prior(problem, c, None)
        J = np.empty((size + len(p0), len(dirs)))
        for j, (d, h) in enumerate(dirs):
            delta = np.zeros((n_rods, START_DOF))
            delta.flat[d] = h
            J[:size, j] = (cols[j][offset : offset + size] - r[offset : offset + size]) / h
            J[size:, j] = (_prior(problem, c, delta) - p0) / h
        offset += size
        U, sv, _ = np.linalg.svd(J, full_matrices=False)
        bases.append(U[:, sv > max(float(sv.max()), 1e-300) * 1e-8])
        priors.append(p0)
    return StartProjection(bases, priors, sizes)


def force_scale_confounded(params: tuple[Parameter, ...], robot: Tensegrity) -> tuple[str, ...]:
    """The stiffness and damping parameters that, with ``mass``, cover every cable: scaling the masses, every
    stiffness and every damping alike leaves the motion unchanged (up to the rods' small angular damping and the
    motors' stall clamp), so kinematic recordings cannot fix the three together; () when the set is not complete
    or ``mass`` is not fitted."""
    if not any(p.kind == "mass" for p in params):
        return ()
    names = []
    for kind in ("stiffness", "damping"):
        chosen = [p for p in params if p.kind == kind]
        covered = {c.name for c in robot.cables if any(applies_to(p, c) for p in chosen)}
        if covered != {c.name for c in robot.cables}:
            return ()
        names += [p.name for p in chosen]
    return tuple(names)


@dataclass
class Assessment:
    """What a problem's recordings tell before any fit, at the nominal values: the residuals ``r0``, the
    start-state projection (None: the starts as recorded), the Jacobian ``J0`` (central differences) and the
    :class:`Identifiability` of the parameters (a mass parameter confounded with the force scale held back)."""

    r0: np.ndarray
    projection: StartProjection | None
    J0: np.ndarray
    identifiability: Identifiability

    def reduce(self, a: np.ndarray) -> np.ndarray:
        """Residuals (or Jacobian rows) with the start-state directions projected out."""
        return a if self.projection is None else self.projection.reduce(a)


def assess(problem: Problem, ev: Evaluator) -> Assessment:
    """The :class:`Assessment` of ``problem``, its residuals evaluated by ``ev``."""
    params, x0 = problem.params, problem.nominal
    r0 = ev([x0])[0]
    proj = start_projection(problem, ev, x0, r0) if problem.fit_starts else None
    J0 = jacobian(ev, x0, r0, params, list(range(len(params))), central=True)
    ident = identifiability(J0 if proj is None else proj.reduce(J0), params, len(problem.chunks))
    confounded = force_scale_confounded(params, problem.robot)
    for i, prm in enumerate(params):
        if prm.kind == "mass" and confounded:
            ident.identifiable[i], ident.partners[i] = False, confounded
    return Assessment(r0, proj, J0, ident)


def fit(problem: Problem, *, workers: int | None = None, max_iter: int = 30, replicates_n: int = BOOTSTRAP,
        progress: Callable[[str], None] | None = None) -> FitResult:  # fmt: skip
    """Identify ``problem.params`` from its recordings (see the module docstring).

    Args:
        workers: worker processes (default: every core).
        max_iter: the most least-squares iterations (Jacobian evaluations).
        replicates_n: replicates of the parametric bootstrap (:func:`bootstrap`; < 2: none, the intervals are the
            chunk-robust ones alone).
        progress: called with a line after each stage and iteration (None: silent).
    """
    t0 = time.perf_counter()
    say = progress or (lambda _line: None)
    params, x0 = problem.params, problem.nominal
    with Evaluator(problem, workers) as ev:
        a = assess(problem, ev)
        r0, proj, before, reduce = a.r0, a.projection, a.identifiability, a.reduce
        if proj is not None:
            say(f"start states: {sum(Q.shape[1] for Q in proj.bases)} directions of the chunks' starts projected out")
        free = [i for i in range(len(params)) if before.identifiable[i]]
        say(f"identifiability: {len(free)} of {len(params)} parameters determined by these recordings")
        x = x0.copy()
        cache: dict[bytes, np.ndarray] = {x0.tobytes(): r0}
        curve = [float(reduce(r0) @ reduce(r0))]
        iterations = 0
        message = "no parameter is identifiable: nothing fitted"

        lo = np.array([params[i].low for i in free])
        span = np.array([params[i].span for i in free])

        def full(u: np.ndarray) -> np.ndarray:
            """The parameter vector of the fitted ones at ``u`` (each scaled to [0, 1] over its bounds)."""
            v = x0.copy()
            v[free] = lo + u * span
            return v

        def raw(u: np.ndarray) -> np.ndarray:
            v = full(u)
            key = v.tobytes()
            if key not in cache:
                cache.clear()
                cache[key] = ev([v])[0]
            return cache[key]

        def fun(u: np.ndarray) -> np.ndarray:
            return reduce(raw(u))

        def jac(u: np.ndarray) -> np.ndarray:
            nonlocal iterations
            iterations += 1
            r = fun(u)
            curve.append(float(r @ r))
            say(f"iteration {iterations}: cost {0.5 * curve[-1]:.4g}")
            return reduce(jacobian(ev, full(u), raw(u), params, free)) * span

        if free:
            # started a little inside the bounds: SciPy's first trust radius is the size of the scaled start, so a
            # start on a bound (a friction of 0) would take steps of nothing
            u0 = np.clip((x0[free] - lo) / span, START_INSIDE, 1 - START_INSIDE)
            sol = optimize.least_squares(fun, u0, jac=jac, bounds=(0.0, 1.0), method="trf", max_nfev=max_iter,
                                         xtol=1e-8, ftol=1e-10, gtol=1e-10)  # fmt: skip
            x = full(sol.x)
            message = str(sol.message)
        cache.clear()
        cache[x.tobytes()] = ev([x])[0]
        r1 = cache[x.tobytes()] if free else r0
        J1 = reduce(jacobian(ev, x, r1, params, free)) if free else np.zeros((len(reduce(r0)), 0))
        evaluations = ev.evaluations
    e0, e1 = reduce(r0), reduce(r1)  # the residuals the fit minimised
    eliminated = 0 if proj is None else sum(Q.shape[1] for Q in proj.bases)
    m, p = len(e0), len(free)
    G = len(problem.chunks)
    chi2_0 = float(e0 @ e0) / max(m - eliminated, 1)
    chi2_1 = float(e1 @ e1) / max(m - eliminated - p, 1)
    lacks = chi2_1 > ADEQUATE_CHI2
    cov = robust_covariance(J1, e1, problem.rows if proj is None else proj.rows()) if free else np.zeros((0, 0))
    # the replicates' noise: the stated one, or less where the residuals show the logs are quieter than stated
    noise = float(np.sqrt(min(chi2_1, 1.0)))
    bias, spread = bootstrap(problem, x, J1, free, replicates_n, workers, reduce, noise) \
        if free and replicates_n > 1 else (np.zeros(len(free)), np.zeros(len(free)))  # fmt: skip
    least = x.copy()
    for j, i in enumerate(free):  # the bias-corrected value, within the bounds
        x[i] = float(np.clip(x[i] - bias[j], params[i].low, params[i].high))
    tq = float(stats.t.ppf(0.975, max(G - 1, 1)))
    span_free = np.array([params[i].span for i in free])
    # the floor of every standard error: the information at the fit counted one independent observation per chunk
    # (the errors a start state carries run through its whole chunk, and what the projection linearises or the
    # bootstrap's few steps miss is bias no scatter shows)
    floor = _marginal_std(J1 * span_free, G / max(len(J1), 1))[0] * span_free if free else np.zeros(0)
    results = []
    for i, prm in enumerate(params):
        pred = float(before.predicted_std[i])
        if i not in free:
            results.append(ParameterResult(prm.name, prm.unit, prm.nominal, prm.low, prm.high, prm.nominal, None, None,
                                           "not identifiable", pred, float(before.sensitivity[i]), prm.excitation,
                                           before.partners[i]))  # fmt: skip
            continue
        j = free.index(i)
        # the residuals' scatter, the noise's spread, and the bias correction itself (the replicates' refits start
        # from the fit's values: what the correction leaves is taken to be of its own size)
        sd = float(max(np.sqrt(max(cov[j, j], 0.0) + spread[j] ** 2 + bias[j] ** 2), floor[j]))
        val = float(x[i])
        at_bound = min(val - prm.low, prm.high - val) < 1e-3 * prm.span
        if lacks:
            status = "effective"
        elif at_bound:
            status = "at bound"
        elif sd > IDENTIFIABLE_SHARE * prm.span:
            status = "poorly determined"
        else:
            status = "identified"
        results.append(ParameterResult(prm.name, prm.unit, prm.nominal, prm.low, prm.high, val, sd,
                                       (val - tq * sd, val + tq * sd), status, pred, float(before.sensitivity[i]),
                                       prm.excitation, fitted=float(least[i]), bias=float(bias[j])))  # fmt: skip
    held = {r.name: r.confounded for r in results if r.status == "not identifiable" and r.confounded}
    for r in results:  # a value fitted with a confounded partner held at the model's value holds only given that
        given = tuple(name for name, partners in held.items() if r.name in partners)
        if given and r.status == "identified":
            r.status, r.confounded = "conditional", given
    rss0, rss1 = float(e0 @ e0), float(e1 @ e1)
    return FitResult(results, x, G, rms_m(problem, r0), rms_m(problem, r1), chi2_0, chi2_1,
                     1.0 - rss1 / rss0 if rss0 > 0 else 0.0,
                     float(np.clip((rss1 - (m - eliminated - p)) / rss0, 0.0, 1.0)) if rss0 > 0 else 0.0, lacks,
                     evaluations,
                     iterations, time.perf_counter() - t0, message, curve)  # fmt: skip


def replicates(problem: Problem, values: np.ndarray, count: int, scale: float = 1.0) -> Problem:
    """``count`` noisy copies of the recordings as the model with ``values`` would have made them (a parametric
    bootstrap): every sample a chunk predicts replaced by that prediction, then the stated position noise and
    ``velocity_std`` drawn afresh, both times ``scale`` (seeded by ``problem.seed``); the copies' chunks follow the
    original's."""
    clean = [r.node_pos.copy() for r in problem.recordings]
    for c, pred in zip(problem.chunks, predict(problem, values)):
        clean[c.recording][c.start + 1 : c.start + c.steps + 1] = pred
    rng = np.random.default_rng(problem.seed)
    recs, parts = [], []
    for k in range(count):
        for i, r in enumerate(problem.recordings):
            pos = clean[i] + rng.normal(size=clean[i].shape) * (scale * r.position_std[:, :, None])
            vel = r.node_vel + rng.normal(0.0, scale * problem.velocity_std, r.node_vel.shape)
            recs.append(replace(r, node_pos=pos, node_vel=vel))
        parts += [replace(c, recording=k * len(problem.recordings) + c.recording) for c in problem.chunks]
    return replace(problem, recordings=tuple(recs), chunks=tuple(parts))


def bootstrap(problem: Problem, values: np.ndarray, J: np.ndarray, free: list[int], count: int,
              workers: int | None, reduce: Callable[[np.ndarray], np.ndarray] = lambda r: r,
              scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(bias, standard deviation) of the fitted parameters ``free`` [their units] under the stated noise: where
    :data:`BOOTSTRAP_STEPS` Gauss-Newton steps from ``values`` take the fit of each of ``count`` replicates
    (:func:`replicates`), with the Jacobian ``J`` (m, len(free)) of the whitened residuals at ``values``. The noise of the start states biases a
    fit (a noisy start stretches the cables, which more damping explains away); the mean step estimates that
    bias, the steps' spread the noise's share of the error."""
    boot = replicates(problem, values, count, scale)
    n = len(problem.chunks)
    own = [list(range(k * n, (k + 1) * n)) for k in range(count)]
    pinv = np.linalg.pinv(J)
    lo = np.array([problem.params[i].low for i in free])
    hi = np.array([problem.params[i].high for i in free])
    steps = np.zeros((count, len(free)))
    with Evaluator(boot, workers) as ev:
        for _ in range(BOOTSTRAP_STEPS):  # Gauss-Newton on each replicate, with the fit's Jacobian
            vectors = []
            for k in range(count):
                v = np.asarray(values, float).copy()
                v[free] = np.clip(v[free] + steps[k], lo, hi)
                vectors.append(v)
            res = [reduce(r) for r in ev.each([(v, own[k]) for k, v in enumerate(vectors)])]
            steps = np.array([np.clip(vectors[k][free] - pinv @ res[k], lo, hi) - values[free] for k in range(count)])
    return steps.mean(axis=0), steps.std(axis=0, ddof=1)


def errors(problem: Problem, values: np.ndarray) -> list[np.ndarray]:
    """Per chunk, the (steps,) RMS node-position error [m] at each step of the prediction, for ``values``."""
    out = []
    for c, pred in zip(problem.chunks, predict(problem, np.asarray(values, float))):
        rec = problem.recordings[c.recording]
        diff = pred - rec.node_pos[c.start + 1 : c.start + c.steps + 1]
        out.append(np.sqrt((diff**2).sum(axis=2).mean(axis=1)))
    return out


def prediction_error(problem: Problem, values: np.ndarray) -> float:
    """RMS node-position error [m] (the distance of each node from its recorded position) of the model with
    ``values`` over every step of every chunk of ``problem``."""
    return float(np.sqrt(np.mean(np.concatenate(errors(problem, values)) ** 2)))
