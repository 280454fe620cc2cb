"""Validation of a tensegrity description: every error names the source, field and value."""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.linalg import null_space
from scipy.optimize import linprog
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from superball.model.structure import Cable, Tensegrity, TensegrityError
from superball.model.topology import face_normals, faces, resting_face


class StructureWarning(UserWarning):
    """A description that loads but will not hold its design shape exactly (the CLI prints it as a warning)."""


#: Stiffness given to rods, as a multiple of the stiffest cable, in the stability check.
ROD_STIFFNESS_FACTOR = 1e3
#: Relative eigenvalue below which a mode of the tangent stiffness counts as a mechanism.
MECHANISM_TOL = 1e-9


def _positive(src: str, fieldname: str, value: float, allow_zero: bool = False) -> None:
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    ok = number and math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        need = "a finite number >= 0" if allow_zero else "a finite number > 0"
        raise TensegrityError(src, fieldname, value, f"must be {need}")


def _check_names(t: Tensegrity) -> None:
    seen: set[str] = set()
    groups = [("nodes", t.node_names), ("rods", [r.name for r in t.rods])]
    groups += [("cables", [c.name for c in t.cables]), ("payloads", [p.name for p in t.payloads])]
    for group, names in groups:
        for i, name in enumerate(names):
            if name in seen:
                raise TensegrityError(t.source, f"{group}[{i}].name", name, "names must be unique")
            seen.add(name)
    pos = t.node_positions
    if pos.shape != (len(t.node_names), 3) or not np.all(np.isfinite(pos)):
        raise TensegrityError(t.source, "nodes", pos.tolist(), "need one finite [x, y, z] per node")
    for n, p in zip(t.node_names, pos):
        for x in p:
            _plausible(t, f"nodes.{n}", "coordinate", float(x))


def _check_rods(t: Tensegrity) -> None:
    used: dict[str, str] = {}
    if not t.rods:
        raise TensegrityError(t.source, "rods", [], "a tensegrity needs at least one rod")
    for i, rod in enumerate(t.rods):
        where = f"rods[{i}] ({rod.name})"
        for n in rod.nodes:
            if n not in t.node_names:
                raise TensegrityError(t.source, f"{where}.nodes", n, f"unknown node; known: {list(t.node_names)}")
            if n in used:
                raise TensegrityError(
                    t.source, f"{where}.nodes", n, f"node already ends rod {used[n]} (class-1: one rod per node)"
                )
            used[n] = rod.name
        length = t.rod_length(rod)
        if rod.nodes[0] == rod.nodes[1] or length < 1e-6:
            raise TensegrityError(t.source, f"{where}.length", length, "rod length must be > 0 (distinct end nodes)")
        _positive(t.source, f"{where}.mass", rod.mass)
        _positive(t.source, f"{where}.radius", rod.radius)
        _positive(t.source, f"{where}.cap_radius", rod.cap_radius)
        _positive(t.source, f"{where}.sensor_offset", rod.sensor_offset, allow_zero=True)
        if not 0.0 <= rod.end_mass_fraction <= 1.0:
            raise TensegrityError(t.source, f"{where}.end_mass_fraction", rod.end_mass_fraction, "must be in [0, 1]")
        if rod.sensor_offset >= length / 2:
            raise TensegrityError(
                t.source, f"{where}.sensor_offset", rod.sensor_offset, "must be < half the rod length"
            )
    free = [n for n in t.node_names if n not in used]
    if free:
        raise TensegrityError(t.source, "nodes", free, "every node must end exactly one rod")


def _check_cable(t: Tensegrity, i: int, c: Cable) -> None:
    where = f"cables[{i}] ({c.name})"
    points = list(t.node_names) + [p.name for p in t.payloads]
    for e in c.ends:
        if e not in points:
            raise TensegrityError(t.source, f"{where}.ends", e, f"unknown node or payload; known: {points}")
    if c.ends[0] == c.ends[1]:
        raise TensegrityError(t.source, f"{where}.ends", list(c.ends), "a cable needs two different ends")
    _positive(t.source, f"{where}.stiffness", c.stiffness)
    _positive(t.source, f"{where}.damping", c.damping, allow_zero=True)
    _positive(t.source, f"{where}.routing_friction", c.routing_friction, allow_zero=True)
    if (c.rest_length is None) == (c.pretension is None):
        raise TensegrityError(t.source, where, None, "give exactly one of rest_length and pretension")
    if c.rest_length is not None:
        _positive(t.source, f"{where}.rest_length", c.rest_length)
    elif c.pretension is not None:
        _positive(t.source, f"{where}.pretension", c.pretension, allow_zero=True)
        rest = t.cable_rest_length(c)
        if rest <= 0:
            raise TensegrityError(t.source, f"{where}.pretension", c.pretension, "gives a rest length <= 0; lower it")
    if c.motor is not None:
        m = c.motor
        _positive(t.source, f"{where}.motor.max_speed", m.max_speed)
        _positive(t.source, f"{where}.motor.stroke", m.stroke, allow_zero=True)
        _positive(t.source, f"{where}.motor.lag", m.lag, allow_zero=True)
        if m.lag > 10.0:
            raise TensegrityError(t.source, f"{where}.motor.lag", m.lag, "implausible: a motor lag is seconds at most")
        _positive(t.source, f"{where}.motor.extension", m.extension, allow_zero=True)
        _positive(t.source, f"{where}.motor.max_tension", m.max_tension)
        if m.stroke >= t.cable_rest_length(c):
            raise TensegrityError(t.source, f"{where}.motor.stroke", m.stroke, "must be shorter than the rest length")
        if m.node not in c.ends:
            raise TensegrityError(
                t.source, f"{where}.motor.node", m.node, f"must be one of the cable ends {list(c.ends)}"
            )
        held = t.cable_pretension(c)
        if held > m.max_tension:
            raise TensegrityError(
                t.source, f"{where}.motor.max_tension", m.max_tension,
                f"is below the cable's own pretension {held:.4g} N: the motor could not hold the robot at rest "
                "(it would stall from the start); raise the stall tension or lower the pretension",
            )  # fmt: skip


def _points(t: Tensegrity) -> tuple[list[str], np.ndarray]:
    names = list(t.node_names) + [p.name for p in t.payloads]
    pos = np.vstack([t.node_positions] + [np.array(p.position, float)[None] for p in t.payloads])
    return names, pos


def _check_connected(t: Tensegrity) -> None:
    names, _ = _points(t)
    idx = {n: i for i, n in enumerate(names)}
    edges = [r.nodes for r in t.rods] + [c.ends for c in t.cables]
    rows = [idx[a] for a, _ in edges]
    cols = [idx[b] for _, b in edges]
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(names), len(names)))
    n_comp, labels = connected_components(graph, directed=False)
    if n_comp > 1:
        parts = [[names[i] for i in np.flatnonzero(labels == k)] for k in range(n_comp)]
        raise TensegrityError(t.source, "cables", f"{n_comp} separate parts", f"structure is not connected: {parts}")


def _members(t: Tensegrity) -> tuple[list[str], np.ndarray, list[tuple[int, int]], int]:
    """Point names, positions (p, 3) [m], members (cables first, then rods) as index pairs, cable count."""
    names, pos = _points(t)
    idx = {n: i for i, n in enumerate(names)}
    members = [(idx[c.ends[0]], idx[c.ends[1]]) for c in t.cables]
    members += [(idx[a], idx[b]) for a, b in (r.nodes for r in t.rods)]
    return names, pos, members, len(t.cables)


def equilibrium_matrix(pos: np.ndarray, members: list[tuple[int, int]]) -> np.ndarray:
    """(3p, m) matrix A with A @ w = net node forces [N] for member tensions w [N] (tension positive)."""
    A = np.zeros((3 * len(pos), len(members)))
    for k, (a, b) in enumerate(members):
        n = (pos[b] - pos[a]) / np.linalg.norm(pos[b] - pos[a])
        A[3 * a : 3 * a + 3, k] = n
        A[3 * b : 3 * b + 3, k] = -n
    return A


#: Largest change [share of the largest pretension] between the given pretensions and the balanced ones they
#: settle to before a warning says so.
PRETENSION_TOLERANCE = 0.05


def self_stress(t: Tensegrity) -> np.ndarray:
    """Member forces [N] of a state of self-stress that keeps every cable taut (cables, then rods).

    The design geometry's self-stresses are the null space of the equilibrium matrix. Of those, the one
    closest (least squares) to the description's pretensions is used when it keeps every cable in
    tension; otherwise one found by linear programming, scaled to the description's mean pretension.

    Raises:
        TensegrityError: no self-stress tensions every cable: the structure is a mechanism (e.g. a
            missing cable), naming the cables that can carry no tension.
    """
    names, pos, members, nc = _members(t)
    A = equilibrium_matrix(pos, members)
    N = null_space(A, rcond=1e-9)
    wanted = np.array([t.cable_pretension(c) for c in t.cables])
    scale = float(wanted.mean())
    cables = [c.name for c in t.cables]
    if N.shape[1] == 0:
        raise TensegrityError(
            t.source, "cables", f"{nc} cables, {len(t.rods)} rods",
            "the structure has no state of self-stress, so no pretension can hold it: it is a mechanism "
            "(a missing or misplaced cable?)",
        )  # fmt: skip
    Nc = N[:nc] / np.abs(N[:nc]).max()
    coef, *_ = np.linalg.lstsq(Nc, wanted / max(scale, 1e-300), rcond=None)
    w = Nc @ coef
    if w.min() > 1e-3 * np.abs(w).max():
        balanced = w * scale
        off = np.abs(balanced - wanted)
        k = int(np.argmax(off))
        if off[k] > PRETENSION_TOLERANCE * max(float(np.abs(wanted).max()), 1e-300):
            warnings.warn(StructureWarning(
                f"{t.source}: the given pretensions are not in equilibrium with the design geometry, so the robot "
                f"deforms as it settles; the nearest balanced pretensions differ by up to {off[k]:.4g} N (cable "
                f"{cables[k]}: given {wanted[k]:.4g} N, balanced {balanced[k]:.4g} N)"), stacklevel=3)  # fmt: skip
        return (N / np.abs(N[:nc]).max()) @ coef * scale
    # maximise the number of taut cables: N_c c >= s, 0 <= s <= 1, |c| bounded
    s_dim = N.shape[1]
    cost = np.concatenate([np.zeros(s_dim), -np.ones(nc)])
    A_ub = np.hstack([-Nc, np.eye(nc)])
    bounds = [(-1e3, 1e3)] * s_dim + [(0.0, 1.0)] * nc
    res = linprog(cost, A_ub=A_ub, b_ub=np.zeros(nc), bounds=bounds, method="highs")
    slack = [cables[i] for i in np.flatnonzero(res.x[s_dim:] < 1e-6)] if res.success else cables
    if len(slack) == nc:
        raise TensegrityError(
            t.source, "cables", slack,
            "no cable can carry tension in any equilibrium of the design geometry, so the structure cannot be "
            "pretensioned: it is a mechanism (a missing cable, or node positions that are not a tensegrity "
            "configuration)",
        )  # fmt: skip
    if slack:
        warnings.warn(StructureWarning(
            f"{t.source}: cables {slack} can carry no tension in any equilibrium of the design geometry; "
            "their pretension will deform the robot into another shape when it settles"), stacklevel=3)  # fmt: skip
    w = N @ res.x[:s_dim]
    return w * scale / w[:nc].mean()  # with no pretension at all (scale 0) no geometric stiffness


def tangent_stiffness(t: Tensegrity, forces: np.ndarray | None = None) -> np.ndarray:
    """Tangent stiffness of the point net at the design geometry, no gravity [N/m], (3p, 3p).

    Cables contribute material stiffness plus geometric stiffness T/l; rods are stiff bars
    (``ROD_STIFFNESS_FACTOR`` x the stiffest cable). ``forces``: member forces [N] (cables, then rods;
    default: :func:`self_stress`).
    """
    names, pos, members, nc = _members(t)
    forces = self_stress(t) if forces is None else forces
    kmax = max(c.stiffness for c in t.cables)
    stiff = [c.stiffness for c in t.cables] + [ROD_STIFFNESS_FACTOR * kmax] * len(t.rods)
    K = np.zeros((3 * len(names), 3 * len(names)))
    for (a, b), f, k in zip(members, forces, stiff):
        d = pos[b] - pos[a]
        length = np.linalg.norm(d)
        n = d / length
        block = k * np.outer(n, n) + (f / length) * (np.eye(3) - np.outer(n, n))
        for i, j, s in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
            K[3 * i : 3 * i + 3, 3 * j : 3 * j + 3] += s * block
    return K


def rod_forces(pos, cables, tensions, rods) -> np.ndarray:
    """Rod axial forces (tension positive, so compression is negative) balancing the cables."""
    p = len(pos)
    residual = np.zeros((p, 3))
    for (a, b), f in zip(cables, tensions):
        n = (pos[b] - pos[a]) / np.linalg.norm(pos[b] - pos[a])
        residual[a] += f * n
        residual[b] -= f * n
    A = np.zeros((3 * p, len(rods)))
    for k, (a, b) in enumerate(rods):
        n = (pos[b] - pos[a]) / np.linalg.norm(pos[b] - pos[a])
        A[3 * a : 3 * a + 3, k] = n
        A[3 * b : 3 * b + 3, k] = -n
    sol, *_ = np.linalg.lstsq(A, -residual.ravel(), rcond=None)
    return sol


def check_stable(t: Tensegrity) -> np.ndarray:
    """Refuse a structure that is a mechanism at its design geometry; returns its tangent stiffness [N/m].

    Prestress stability: with a self-stress that keeps every cable taut (:func:`self_stress`), the
    tangent stiffness may have no zero modes beyond the 6 rigid-body ones.
    """
    K = tangent_stiffness(t)
    eig = np.linalg.eigvalsh(K)
    scale = max(abs(eig).max(), 1e-12)
    soft = int(np.sum(eig < MECHANISM_TOL * scale))
    rigid_modes = 6
    if soft > rigid_modes:
        raise TensegrityError(
            t.source,
            "cables",
            f"{soft - rigid_modes} mechanism(s)",
            "structure is unstable at its design geometry: it has that many deformation modes that no cable "
            "resists; add cables or pretension, or fix the node positions",
        )
    return K


#: The most rods, cables and payloads a description may have. The structural checks (self-stress null space
#: and prestress stability of the 3 n x m equilibrium matrix) grow as the cube of the size: at these limits
#: they take seconds; the largest tensegrity robots built have tens of struts.
MAX_COUNTS = {"rods": 250, "cables": 2000, "payloads": 50}


def _check_counts(t: Tensegrity) -> None:
    for name, limit in MAX_COUNTS.items():
        n = len(getattr(t, name))
        if n > limit:
            raise TensegrityError(t.source, name, f"{n} entries", f"at most {limit} are allowed (the structural "
                                  "checks grow as the cube of the size)")  # fmt: skip


def validate(t: Tensegrity) -> Tensegrity:
    """Check ``t`` and return it; raise :class:`TensegrityError` naming the offending field. The counts
    (:data:`MAX_COUNTS`) are checked first, before any work that grows with them."""
    _check_counts(t)
    _check_names(t)
    _check_rods(t)
    if not t.cables:
        raise TensegrityError(t.source, "cables", [], "a tensegrity needs cables")
    for i, c in enumerate(t.cables):
        _check_cable(t, i, c)
    for i, p in enumerate(t.payloads):
        _positive(t.source, f"payloads[{i}] ({p.name}).mass", p.mass)
        _positive(t.source, f"payloads[{i}] ({p.name}).radius", p.radius)
    _check_magnitudes(t)
    _check_connected(t)
    K = check_stable(t)
    _check_weight(t, K)
    return t


#: Plausible ranges of a robot's quantities (SI); outside them a value is a typo or a unit slip.
PLAUSIBLE = {
    "coordinate": (0.0, 1e3, "m"), "rod length": (1e-3, 1e3, "m"), "mass": (1e-4, 1e5, "kg"),
    "radius": (1e-5, 1e2, "m"), "stiffness": (1e-2, 1e9, "N/m"), "damping": (0.0, 1e7, "N s/m"),
    "tension": (0.0, 1e8, "N"), "speed": (0.0, 1e2, "m/s"),
}  # fmt: skip
#: Largest sag under the robot's own weight, as a share of its size, before it is refused.
MAX_SAG = 0.25


def _plausible(t: Tensegrity, where: str, kind: str, value: float) -> None:
    lo, hi, unit = PLAUSIBLE[kind]
    if not lo <= abs(value) <= hi:
        raise TensegrityError(
            t.source, where, value, f"is not a plausible {kind} for a robot: allowed {lo:g} to {hi:g} {unit} (SI units)"
        )


def _check_magnitudes(t: Tensegrity) -> None:
    for i, r in enumerate(t.rods):
        where = f"rods[{i}] ({r.name})"
        _plausible(t, f"{where}.length", "rod length", t.rod_length(r))
        _plausible(t, f"{where}.mass", "mass", r.mass)
        _plausible(t, f"{where}.radius", "radius", r.radius)
        _plausible(t, f"{where}.cap_radius", "radius", r.cap_radius)
    for i, c in enumerate(t.cables):
        where = f"cables[{i}] ({c.name})"
        _plausible(t, f"{where}.stiffness", "stiffness", c.stiffness)
        _plausible(t, f"{where}.damping", "damping", c.damping)
        _plausible(t, f"{where}.routing_friction", "tension", c.routing_friction)
        _plausible(t, f"{where}.pretension", "tension", t.cable_pretension(c))
        if c.motor is not None:
            _plausible(t, f"{where}.motor.max_speed", "speed", c.drive.max_speed)
            _plausible(t, f"{where}.motor.max_tension", "tension", c.drive.max_tension)
    for i, p in enumerate(t.payloads):
        _plausible(t, f"payloads[{i}] ({p.name}).mass", "mass", p.mass)
        _plausible(t, f"payloads[{i}] ({p.name}).radius", "radius", p.radius)
        for x in p.position:
            _plausible(t, f"payloads[{i}] ({p.name}).position", "coordinate", float(x))


def gravity_sag(t: Tensegrity, K: np.ndarray | None = None, g: float = 9.81) -> float:
    """Largest node displacement [m] of the linear static response to the robot's own weight when it rests
    on its default face (the nodes of its support polygon held), from the tangent stiffness ``K`` [N/m]."""
    K = check_stable(t) if K is None else K
    fcs = faces(t)
    if not fcs:
        return 0.0
    face = resting_face(t, fcs)
    down = face_normals(t.node_positions, fcs)[face]
    names, _ = _points(t)
    mass = np.zeros(len(names))
    for r, (a, b) in zip(t.rods, t.rod_node_index):
        mass[[a, b]] += r.mass / 2
    mass[t.n_nodes :] = [p.mass for p in t.payloads]
    load = (mass[:, None] * g * down[None, :]).ravel()
    held = np.zeros(len(names), bool)  # every node of the support polygon (coplanar faces count as one)
    a = t.node_positions[fcs[face].nodes[0]]
    size = float(np.ptp(t.node_positions, axis=0).max())
    held[: t.n_nodes] = np.abs((t.node_positions - a) @ down) < 1e-9 * size
    free = ~np.repeat(held, 3)
    try:
        u = np.linalg.solve(K[np.ix_(free, free)], load[free])
    except np.linalg.LinAlgError:
        return math.inf
    return float(np.abs(u).max())


def _check_weight(t: Tensegrity, K: np.ndarray) -> None:
    size = float(np.ptp(t.node_positions, axis=0).max())
    sag = gravity_sag(t, K)
    if not sag <= MAX_SAG * size:
        raise TensegrityError(
            t.source, "cables", f"sag {sag:.3g} m under its own weight",
            f"the structure cannot carry its own weight: resting on its default face it would deform by more than "
            f"{MAX_SAG:.0%} of its {size:.3g} m size; stiffen the cables, raise the pretension or lighten the rods",
        )  # fmt: skip
