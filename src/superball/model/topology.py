"""Icosahedron geometry and topology: faces, adjacency, resting face, v1 actuation pattern (§6.1.1).

The 6-strut tensegrity icosahedron has 12 nodes, 6 rods in 3 parallel pairs, and 24 cables
(the 30 icosahedron edges less the 6 that join ends of parallel struts). Its convex hull has 20
triangles: 8 "equilateral" ones bounded by 3 cables and 12 "isosceles" ones bounded by 2 cables
and one parallel-strut gap. Each cable lies in exactly one equilateral and one isosceles face.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from superball.errors import UserError
from superball.model.structure import RingPattern, Tensegrity

EQUILATERAL, ISOSCELES = "equilateral", "isosceles"


def icosahedron_geometry(rod_length: float, separation_ratio: float = 0.5) -> tuple[np.ndarray, list, list]:
    """Node positions, rods and cables of the 6-strut icosahedron.

    Args:
        rod_length: strut length L [m].
        separation_ratio: distance between parallel struts / L. 0.5 is the symmetric
            prestressable "expanded octahedron" in which all 24 cables are equally long
            (sqrt(3/8) L) and carry the same tension.

    Returns:
        positions (12, 3) [m], rods as 6 (i, j) node pairs, cables as 24 (i, j) node pairs.
    """
    h, a = rod_length / 2, separation_ratio * rod_length / 2
    ends = []
    for axis in range(3):  # rods parallel to x, y, z in pairs
        u = (axis + 2) % 3  # the axis along which the two parallel rods are offset
        for sign in (-1.0, 1.0):
            for end in (-1.0, 1.0):
                p = np.zeros(3)
                p[axis], p[u] = end * h, sign * a
                ends.append(p)
    pos = np.array(ends)
    rods = [(2 * k, 2 * k + 1) for k in range(6)]
    parallel = set()
    for axis in range(3):
        for end in range(2):
            parallel.add((4 * axis + end, 4 * axis + 2 + end))
    pairs = [(i, j) for i, j in combinations(range(12), 2) if (i, j) not in parallel and (i // 2 != j // 2)]
    lengths = np.array([np.linalg.norm(pos[i] - pos[j]) for i, j in pairs])
    order = np.argsort(lengths, kind="stable")[:24]
    cables = sorted(pairs[k] for k in order)
    return pos, rods, cables


@dataclass(frozen=True)
class Face:
    """A triangle of the structure's convex hull.

    Attributes:
        index: face id, stable for a given description.
        nodes: the three node indices, sorted.
        kind: ``"equilateral"`` (3 cable sides) or ``"isosceles"`` (a side without a cable).
        cables: indices (into ``Tensegrity.cables``) of the cables along its sides.
    """

    index: int
    nodes: tuple[int, int, int]
    kind: str
    cables: tuple[int, ...]


def cable_node_pairs(t: Tensegrity) -> dict[tuple[int, int], int]:
    """Map sorted (node i, node j) -> cable index for cables between two rod-end nodes."""
    out = {}
    for k, c in enumerate(t.cables):
        if c.ends[0] in t.node_names and c.ends[1] in t.node_names:
            i, j = sorted((t.node_index(c.ends[0]), t.node_index(c.ends[1])))
            out[(i, j)] = k
    return out


def faces(t: Tensegrity) -> tuple[Face, ...]:
    """Triangles of the convex hull of the rod-end nodes of the design geometry, sorted."""
    try:
        hull = ConvexHull(t.node_positions)
    except QhullError:  # flat or collinear structure: no faces
        return ()
    pairs = cable_node_pairs(t)
    tris: list[tuple[int, int, int]] = sorted(
        (int(a), int(b), int(c)) for a, b, c in (sorted(s) for s in hull.simplices)
    )
    out = []
    for k, tri in enumerate(tris):
        sides = [pairs.get((a, b)) for a, b in combinations(tri, 2)]
        cab = tuple(s for s in sides if s is not None)
        out.append(Face(k, tri, EQUILATERAL if len(cab) == 3 else ISOSCELES, cab))
    return tuple(out)


def face_normals(positions: np.ndarray, fcs) -> np.ndarray:
    """Outward unit normals of faces ``fcs`` (Faces or an (F, 3) node-index array) for node
    ``positions`` (n, 3) [m] -> (F, 3)."""
    centre = positions.mean(axis=0)
    tri = positions[fcs if isinstance(fcs, np.ndarray) else _face_array(fcs)]  # (F, 3, 3)
    u, v = (tri[:, 1] - tri[:, 0]).T, (tri[:, 2] - tri[:, 0]).T
    n = np.stack([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]], axis=1)
    n /= np.sqrt((n * n).sum(axis=1, keepdims=True))
    outward = ((tri.sum(axis=1) / 3 - centre) * n).sum(axis=1)
    return n * np.sign(outward)[:, None]


def _face_array(fcs: tuple[Face, ...]) -> np.ndarray:
    return np.array([f.nodes for f in fcs])


def bottom_face(positions: np.ndarray, fcs, down=(0.0, 0.0, -1.0)) -> int:
    """Index of the face whose outward normal points most along ``down`` (gravity) for node ``positions``
    (n, 3) [m]; -1 without faces (a :class:`BottomFace` test of one configuration)."""
    positions = np.asarray(positions, float)
    idx = fcs if isinstance(fcs, np.ndarray) else _face_array(fcs)
    return int(BottomFace.of(idx, len(positions), down)(positions[None])[0])


@dataclass(frozen=True, eq=False)
class BottomFace:
    """The bottom-face test over many configurations: which face's outward normal points most along ``down``.

    A face's outward side is the one away from the net's centre, tested for every face in every configuration
    (not fixed from the design geometry). One matrix product gives every face's two edge vectors and its
    centroid's offset from the centre, so a test costs a few NumPy calls.

    Attributes:
        edges: (3 F, n_nodes): rows b - a, c - a and a + b + c - 3 centre of each face (a, b, c).
        n_faces: F; down: gravity's direction, (3,).
    """

    edges: np.ndarray
    n_faces: int
    down: np.ndarray

    @classmethod
    def of(cls, face_idx: np.ndarray, n_nodes: int, down=(0.0, 0.0, -1.0)) -> BottomFace:
        """For faces as an (F, 3) node-index array of a net of ``n_nodes`` nodes."""
        idx = np.asarray(face_idx, int).reshape(-1, 3)
        f = len(idx)
        m = np.zeros((3 * f, n_nodes))
        rows = np.arange(f)
        np.add.at(m, (rows, idx[:, 1]), 1.0)
        np.add.at(m, (rows, idx[:, 0]), -1.0)
        np.add.at(m, (f + rows, idx[:, 2]), 1.0)
        np.add.at(m, (f + rows, idx[:, 0]), -1.0)
        for k in range(3):
            np.add.at(m, (2 * f + rows, idx[:, k]), 1.0)
        m[2 * f :] -= 3.0 / max(n_nodes, 1)
        return cls(m, f, np.asarray(down, float))

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        """Bottom face of each configuration: node positions (w, n_nodes, 3) [m] -> (w,) (-1 without faces)."""
        f, down = self.n_faces, self.down
        if f == 0:
            return np.full(len(positions), -1)
        e = self.edges @ positions  # (w, 3 F, 3)
        u, v, d = e[:, :f], e[:, f : 2 * f], e[:, 2 * f :]
        ux, uy, uz, vx, vy, vz = u[..., 0], u[..., 1], u[..., 2], v[..., 0], v[..., 1], v[..., 2]
        nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx  # a normal, either side
        outward = np.sign(d[..., 0] * nx + d[..., 1] * ny + d[..., 2] * nz)
        along = (nx * down[0] + ny * down[1] + nz * down[2]) * outward / np.sqrt(nx * nx + ny * ny + nz * nz)
        return along.argmax(axis=1)


def equilateral_adjacency(t: Tensegrity) -> dict[int, set[int]]:
    """Rolling neighbours among equilateral faces: F ~ G when an isosceles face holds a side of each.

    For the icosahedron this is the cube graph (8 faces, 3 neighbours each).
    """
    fcs = faces(t)
    eq = [f for f in fcs if f.kind == EQUILATERAL]
    owner = {c: f.index for f in eq for c in f.cables}
    adj: dict[int, set[int]] = {f.index: set() for f in eq}
    for f in fcs:
        if f.kind == ISOSCELES and len(f.cables) == 2:
            a, b = (owner[c] for c in f.cables)
            adj[a].add(b)
            adj[b].add(a)
    return adj


def _graph_distance(adj: dict[int, set[int]], start: int) -> dict[int, int]:
    dist, frontier = {start: 0}, [start]
    while frontier:
        nxt = []
        for u in frontier:
            for v in adj[u]:
                if v not in dist:
                    dist[v] = dist[u] + 1
                    nxt.append(v)
        frontier = nxt
    return dist


@dataclass(frozen=True)
class ActuationPattern:
    """SUPERball v1 actuation pattern (§6.1.1, Fig. 6.3).

    Attributes:
        flank: the two opposite, fully actuated equilateral faces.
        ring: the six ring faces in rolling order (ring[k] rolls onto ring[k+1]).
        ring_cable: for each ring face, the cable index of its one actuated side.
        actuated: all 12 actuated cable indices.
        motor_node: cable index -> node index of the end cap that carries its motor.
    """

    flank: tuple[int, int]
    ring: tuple[int, ...]
    ring_cable: tuple[int, ...]
    actuated: tuple[int, ...]
    motor_node: dict[int, int]


def v1_actuation_pattern(t: Tensegrity, flank: int | None = None) -> ActuationPattern:
    """Derive the v1 pattern from its rules (§6.1.1); ``flank``: one flank face (default the first
    equilateral face).

    Rules: two opposite equilateral faces (the flanks) have all sides actuated; the other six form
    a ring and each gets exactly one actuated side; every end cap ends exactly 2 actuated cables
    and hosts one motor. With the flanks fixed, the rules leave one choice per ring face: the side
    joining its two non-flank nodes. The rolling direction along the ring is the one in which the
    actuated side of ring[k] is shared (through an isosceles face) with the face before it, so
    shortening it pulls the robot off that edge and over the far edge onto ring[k+1]; the flop
    test in simulation checks this.
    """
    fcs = faces(t)
    adj = equilateral_adjacency(t)
    first = min(adj) if flank is None else flank
    dist = _graph_distance(adj, first)
    opposite = max(dist, key=lambda k: (dist[k], -k))
    pair = (first, opposite)
    flank_nodes = set(fcs[first].nodes) | set(fcs[opposite].nodes)
    ring_set = [k for k in sorted(adj) if k not in pair]
    ring = _ring_order(adj, ring_set)
    ring = _orient_ring(t, fcs, ring, [ring_cable_for(t, fcs, k, flank_nodes) for k in ring])
    ring_cable = [ring_cable_for(t, fcs, k, flank_nodes) for k in ring]
    actuated = sorted(set(ring_cable) | set(fcs[first].cables) | set(fcs[opposite].cables))
    return ActuationPattern(pair, tuple(ring), tuple(ring_cable), tuple(actuated), _motor_nodes(t, actuated))


def ring_cable_for(t: Tensegrity, fcs, k: int, flank_nodes: set[int]) -> int:
    """The one cable of ring face ``k`` that joins its two non-flank nodes."""
    free = tuple(sorted(n for n in fcs[k].nodes if n not in flank_nodes))
    if len(free) != 2:
        raise UserError(f"ring face {k} has {len(free)} non-flank nodes; the pattern rules need 2")
    return cable_node_pairs(t)[free]


def _ring_order(adj: dict[int, set[int]], ring_set: list[int]) -> list[int]:
    order = [ring_set[0]]
    while len(order) < len(ring_set):
        nxt = sorted(n for n in adj[order[-1]] if n in ring_set and n not in order)
        order.append(nxt[0])
    return order


def _isosceles_link(fcs, cable_a: int, face_b: int) -> bool:
    """True when an isosceles face holds cable ``cable_a`` and a side of equilateral ``face_b``."""
    sides_b = set(fcs[face_b].cables)
    return any(f.kind == ISOSCELES and cable_a in f.cables and sides_b & set(f.cables) for f in fcs)


def _orient_ring(t: Tensegrity, fcs, ring: list[int], ring_cable: list[int]) -> list[int]:
    """Choose the direction in which each ring face's actuated side links to the previous face."""
    n = len(ring)
    forward = all(_isosceles_link(fcs, ring_cable[k], ring[k - 1]) for k in range(n))
    if forward:
        return ring
    backward = all(_isosceles_link(fcs, ring_cable[k], ring[(k + 1) % n]) for k in range(n))
    if not backward:
        raise UserError("ring actuated sides are not consistently oriented; pattern rules violated")
    return [ring[0]] + ring[:0:-1]


def _motor_nodes(t: Tensegrity, actuated: list[int]) -> dict[int, int]:
    """Orient each cycle of actuated cables so that every node hosts exactly one motor."""
    ends = {k: (t.node_index(t.cables[k].ends[0]), t.node_index(t.cables[k].ends[1])) for k in actuated}
    remaining, motor_node = set(actuated), {}
    while remaining:
        k: int | None = min(remaining)
        node = ends[min(remaining)][0]
        while k is not None:
            remaining.discard(k)
            motor_node[k] = node
            a, b = ends[k]
            node = b if a == node else a
            k = next((j for j in sorted(remaining) if node in ends[j]), None)
    return motor_node


def centre_of_mass(t: Tensegrity) -> np.ndarray:
    """Centre of mass of the design geometry [m], (3,): each rod at its middle, payloads at their position."""
    pts = [t.node_positions[list(t.rod_node_index[k])].mean(axis=0) for k in range(len(t.rods))]
    masses = [r.mass for r in t.rods] + [p.mass for p in t.payloads]
    pts += [np.asarray(p.position, float) for p in t.payloads]
    return np.average(np.array(pts), axis=0, weights=masses)


def face_margins(t: Tensegrity, fcs: tuple[Face, ...] | None = None) -> np.ndarray:
    """Static stability margin of resting on each hull face of the design geometry [m], (n_faces,).

    The distance from the centre of mass, projected along the face normal, to the nearest edge of the
    support polygon (every node in the face's plane, so coplanar triangles count as one polygon);
    positive: the robot rests on that face, negative: it tips over.
    """
    fcs, pos = (faces(t) if fcs is None else fcs), t.node_positions
    if not fcs:
        return np.zeros(0)
    com = centre_of_mass(t)
    normals = face_normals(pos, fcs)
    size = float(np.ptp(pos, axis=0).max())
    out = np.empty(len(fcs))
    for k, (f, n) in enumerate(zip(fcs, normals)):
        a = pos[f.nodes[0]]
        plane = pos[np.abs((pos - a) @ n) < 1e-9 * size]
        u = pos[f.nodes[1]] - a
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        pts2 = np.column_stack([(plane - a) @ u, (plane - a) @ v])
        c2 = np.array([(com - a) @ u, (com - a) @ v])
        eq = ConvexHull(pts2).equations  # inside: eq[:, :2] @ x + eq[:, 2] <= 0
        out[k] = -float((eq[:, :2] @ c2 + eq[:, 2]).max())
    return out


def resting_face(t: Tensegrity, fcs: tuple[Face, ...] | None = None) -> int:
    """The face a robot is placed on when none is given; -1 when it has no hull faces.

    In order: the description's ``start_face``; the first face of its ring pattern; the first
    equilateral face (3 cable sides) it rests on stably; the face with the largest stability margin.
    """
    if t.start_face is not None:
        return t.start_face
    if t.ring is not None:
        return t.ring.faces[0]
    fcs = faces(t) if fcs is None else fcs
    if not fcs:
        return -1
    margin = face_margins(t, fcs)
    stable_eq = [f.index for f in fcs if f.kind == EQUILATERAL and margin[f.index] > 0]
    return stable_eq[0] if stable_eq else int(np.argmax(margin))


def stable_faces(t: Tensegrity) -> list[int]:
    """Faces a random start may choose: the equilateral faces the robot rests on, else every face it rests on."""
    fcs = faces(t)
    margin = face_margins(t, fcs)
    eq = [f.index for f in fcs if f.kind == EQUILATERAL and margin[f.index] > 0]
    return eq or [f.index for f in fcs if margin[f.index] > 0] or [resting_face(t, fcs)]


def require_ring(t: Tensegrity, what: str) -> RingPattern:
    """The ring pattern of ``t`` (faces in rolling order and their actuated sides), or a :class:`UserError`
    naming the robot, its file and what needs it."""
    if t.ring is None:
        raise UserError(
            f"{what} needs a ring actuation pattern (a SUPERball-style icosahedron whose ring cables are actuated), "
            f"and robot {t.name} ({t.source}) has none; declare actuation_pattern in its file, or use a controller "
            "that works on any robot: hold, sines, flop:cable=NAME, gait:FILE, policy:FILE"
        )
    return t.ring
