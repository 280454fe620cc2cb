"""Validation of a tensegrity description: every error names the source, field and value."""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from superball.model.structure import Cable, Tensegrity, TensegrityError

#: Stiffness given to rods, as a multiple of the stiffest cable, in the stability check.
ROD_STIFFNESS_FACTOR = 1e3
#: Relative eigenvalue below which a mode of the tangent stiffness counts as a mechanism.
MECHANISM_TOL = 1e-9


def _positive(src: str, fieldname: str, value: float, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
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
    if (c.rest_length is None) == (c.pretension is None):
        raise TensegrityError(t.source, where, None, "give exactly one of rest_length and pretension")
    if c.rest_length is not None:
        _positive(t.source, f"{where}.rest_length", c.rest_length)
    else:
        _positive(t.source, f"{where}.pretension", c.pretension, allow_zero=True)
        rest = t.cable_rest_length(c)
        if rest <= 0:
            raise TensegrityError(t.source, f"{where}.pretension", c.pretension, "gives a rest length <= 0; lower it")
    if c.motor is not None:
        m = c.motor
        _positive(t.source, f"{where}.motor.max_speed", m.max_speed)
        _positive(t.source, f"{where}.motor.stroke", m.stroke, allow_zero=True)
        _positive(t.source, f"{where}.motor.extension", m.extension, allow_zero=True)
        _positive(t.source, f"{where}.motor.max_tension", m.max_tension)
        if m.stroke >= t.cable_rest_length(c):
            raise TensegrityError(t.source, f"{where}.motor.stroke", m.stroke, "must be shorter than the rest length")
        if m.node not in c.ends:
            raise TensegrityError(
                t.source, f"{where}.motor.node", m.node, f"must be one of the cable ends {list(c.ends)}"
            )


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


def tangent_stiffness(t: Tensegrity) -> np.ndarray:
    """Tangent stiffness of the point net at the design geometry, no gravity [N/m], (3p, 3p).

    Cables contribute material stiffness when taut plus geometric stiffness T/l; rods are stiff
    bars whose compressions are the least-squares equilibrium of the cable tensions.
    """
    names, pos = _points(t)
    idx = {n: i for i, n in enumerate(names)}
    members, forces, stiff = [], [], []
    kmax = max(c.stiffness for c in t.cables)
    for c in t.cables:
        members.append((idx[c.ends[0]], idx[c.ends[1]]))
        tension = t.cable_pretension(c)
        forces.append(tension)
        stiff.append(c.stiffness if tension > 0 else 0.0)
    rod_members = [(idx[a], idx[b]) for a, b in (r.nodes for r in t.rods)]
    forces_rod = rod_forces(pos, members, np.array(forces), rod_members)
    members += rod_members
    forces = np.concatenate([forces, forces_rod])
    stiff += [ROD_STIFFNESS_FACTOR * kmax] * len(rod_members)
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


def check_stable(t: Tensegrity) -> None:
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
            "structure is unstable at its design geometry: add cables or pretension "
            "(slack cables carry no stiffness), or fix the node positions",
        )


def validate(t: Tensegrity) -> Tensegrity:
    """Check ``t`` and return it; raise :class:`TensegrityError` naming the offending field."""
    _check_names(t)
    _check_rods(t)
    if not t.cables:
        raise TensegrityError(t.source, "cables", [], "a tensegrity needs cables")
    for i, c in enumerate(t.cables):
        _check_cable(t, i, c)
    for i, p in enumerate(t.payloads):
        _positive(t.source, f"payloads[{i}] ({p.name}).mass", p.mass)
        _positive(t.source, f"payloads[{i}] ({p.name}).radius", p.radius)
    _check_connected(t)
    check_stable(t)
    return t
