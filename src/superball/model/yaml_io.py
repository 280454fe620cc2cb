"""User-described tensegrities in YAML (schema in docs/robot-schema.md, examples in examples/).

Three forms:

* explicit: ``nodes`` (name -> [x, y, z] m), ``rods``, ``cables``, optional ``payloads``, ``defaults``
  for rod and cable fields, ``actuation_pattern`` (a v1-style ring) and ``start_face``;
* parametric icosahedron: ``icosahedron:`` with any :class:`IcosahedronParams` field and
  ``actuation: v1 | all``;
* parametric landing probe: ``probe:`` with the arguments of :func:`probe_r1`.

Files are read with limits (size, nesting depth, alias expansion) and duplicate keys are refused.
Every error names the file, the field and the value (cut to a readable length) and says what is allowed.
:func:`to_yaml` writes a description that :func:`load_robot` reads back equal (``load(dump(r)) == r``).
"""

from __future__ import annotations

import dataclasses
import inspect
import math
from pathlib import Path

import numpy as np
import yaml

from superball.io.files import UnreadableFile, read_bounded
from superball.model.robots import IcosahedronParams, icosahedron, probe_r1
from superball.model.structure import Cable, Motor, Payload, RingPattern, Rod, Tensegrity, TensegrityError
from superball.model.topology import equilateral_adjacency, faces, v1_actuation_pattern
from superball.model.validate import validate

#: Largest robot file read [bytes], deepest nesting, largest document after alias expansion [nodes].
MAX_BYTES, MAX_DEPTH, MAX_NODES = 4_000_000, 40, 500_000
MAX_INT_DIGITS = 30  # an integer longer than this is a typo (and beyond a float's range at 309)
#: Version of the schema that :func:`to_yaml` writes (the optional top-level ``schema`` key).
SCHEMA = 1

FORMS = {"nodes", "rods", "cables", "payloads", "defaults", "actuation_pattern"}
TOP_KEYS = {"schema", "name", "description", "icosahedron", "probe", "start_face"} | FORMS
ROD_KEYS = {"name", "nodes", "mass", "end_mass_fraction", "radius", "cap_radius", "sensor_offset"}
CABLE_KEYS = {"name", "ends", "stiffness", "damping", "rest_length", "pretension", "motor", "routing_friction"}
MOTOR_KEYS = {"max_speed", "stroke", "extension", "max_tension", "safe_tension", "node", "lag"}
PAYLOAD_KEYS = {"name", "mass", "radius", "position"}
PATTERN_KEYS = {"flank", "ring", "ring_cables"}
NUMBER_FIELDS = {
    "mass", "end_mass_fraction", "radius", "cap_radius", "sensor_offset", "stiffness", "damping",
    "rest_length", "pretension", "max_speed", "stroke", "extension", "max_tension", "safe_tension",
}  # fmt: skip
NAME_FIELDS = {"name", "node"}


class _Refused(yaml.YAMLError):
    """A limit of :func:`read_yaml` was exceeded."""


class _Loader(yaml.SafeLoader):
    """Safe YAML with a nesting limit and duplicate keys refused."""

    depth = 0

    def compose_node(self, parent, index):
        self.depth += 1
        try:
            if self.depth > MAX_DEPTH:
                mark = self.peek_event().start_mark
                raise _Refused(f"nesting deeper than {MAX_DEPTH} levels (line {mark.line + 1})")
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1

    def construct_yaml_int(self, node):
        if len(node.value.lstrip("+-")) > MAX_INT_DIGITS:
            raise _Refused(f"an integer of {len(node.value)} digits (line {node.start_mark.line + 1}); "
                           f"numbers have at most {MAX_INT_DIGITS}")  # fmt: skip
        return super().construct_yaml_int(node)

    def construct_mapping(self, node, deep=False):
        seen: dict = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.setdefault(key, key_node.start_mark.line + 1)
            except TypeError:
                raise _Refused(
                    f"a mapping key must be text or a number (line {key_node.start_mark.line + 1})"
                ) from None
            if first != key_node.start_mark.line + 1:
                raise _Refused(f"duplicate key {key!r} (lines {first} and {key_node.start_mark.line + 1})")
        return super().construct_mapping(node, deep)


_Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_yaml_int)


def _expanded_size(node, memo: dict, busy: set) -> int:
    """Nodes of the document with every alias expanded (a recursive alias counts as too many)."""
    key = id(node)
    if key in memo:
        return memo[key]
    if key in busy:
        return MAX_NODES + 1
    busy.add(key)
    size = 1
    if isinstance(node, yaml.SequenceNode):
        size += sum(_expanded_size(v, memo, busy) for v in node.value)
    elif isinstance(node, yaml.MappingNode):
        size += sum(_expanded_size(k, memo, busy) + _expanded_size(v, memo, busy) for k, v in node.value)
    busy.discard(key)
    memo[key] = min(size, MAX_NODES + 1)
    return memo[key]


def read_yaml(path: str | Path) -> object:
    """The document of a YAML file, read with limits; raises :class:`TensegrityError` naming the file.

    Limits: ``MAX_BYTES`` of text, ``MAX_DEPTH`` levels of nesting, ``MAX_NODES`` values after
    alias expansion (so an alias bomb is refused, not expanded); duplicate keys are refused.
    """
    src = str(path)
    try:
        text = read_bounded(path, "robot file", MAX_BYTES).decode("utf-8")
    except UnreadableFile as e:
        raise TensegrityError(src, "file", src, f"cannot be read: {e.reason}") from None
    except UnicodeDecodeError as e:
        raise TensegrityError(src, "file", f"byte {e.start}", "is not UTF-8 text") from None
    loader = None
    try:
        loader = _Loader(text)  # the reader refuses control characters here already
        node = loader.get_single_node()
        if node is not None and _expanded_size(node, {}, set()) > MAX_NODES:
            raise _Refused(f"more than {MAX_NODES} values once its aliases are expanded (an alias bomb?)")
        return None if node is None else loader.construct_document(node)
    except yaml.YAMLError as e:
        msg = " ".join(str(e).split())
        raise TensegrityError(src, "yaml", msg[:200], "the file is not valid YAML, or exceeds a limit") from None
    finally:
        if loader is not None:
            loader.dispose()


def _check_value(src: str, where: str, k: str, v: object) -> None:
    if k in NUMBER_FIELDS:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise TensegrityError(
                src, where, v, "must be a finite number (SI units; leave the key out for its default)"
            )
    if k in NAME_FIELDS and not _is_name(v):
        raise TensegrityError(src, where, v, "must be a name (text; quote it if it looks like a number)")


def _is_name(v: object) -> bool:
    return isinstance(v, str) and 0 < len(v) <= 200 and v.strip() == v


def _keys(
    src: str, where: str, d: object, allowed: set[str], required: frozenset[str] | set[str] = frozenset()
) -> dict:
    if not isinstance(d, dict):
        raise TensegrityError(src, where, d, "must be a mapping (key: value)")
    unknown = sorted(map(str, set(d) - allowed))
    if unknown:
        raise TensegrityError(src, f"{where}.{unknown[0]}", "...", f"unknown key; allowed: {sorted(allowed)}")
    missing = sorted(required - set(d))
    if missing:
        raise TensegrityError(src, f"{where}.{missing[0]}", None, "required key is missing")
    for k, v in d.items():
        _check_value(src, f"{where}.{k}", k, v)
    return d


def _vec3(src: str, where: str, v: object) -> list[float]:
    if not isinstance(v, (list, tuple)):
        raise TensegrityError(src, where, v, "must be [x, y, z], three finite numbers in metres")
    ok = len(v) == 3
    ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
    if not ok:
        raise TensegrityError(src, where, v, "must be [x, y, z], three finite numbers in metres")
    return [float(x) for x in v]


def _names(src: str, where: str, v: object, n: int) -> tuple[str, ...]:
    if not (isinstance(v, (list, tuple)) and len(v) == n and all(_is_name(x) for x in v)):
        raise TensegrityError(src, where, v, f"must be a list of {n} names")
    return tuple(v)


def _list(src: str, where: str, v: object, empty_ok: bool = False) -> list:
    if not isinstance(v, list) or (not v and not empty_ok):
        raise TensegrityError(src, where, v, "must be a list" if empty_ok else "must be a non-empty list")
    return v


def _number_map(src: str, where: str, spec: object, fields: set[str]) -> dict:
    spec = dict(_keys(src, where, spec if spec is not None else {}, fields))
    for k, v in spec.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise TensegrityError(src, f"{where}.{k}", v, "must be a finite number (SI units)")
    return spec


def _icosahedron_from(src: str, spec: object, name: str, description: str) -> Tensegrity:
    if spec is not None and not isinstance(spec, dict):
        raise TensegrityError(src, "icosahedron", spec, "must be a mapping of IcosahedronParams fields")
    spec = dict(spec or {})
    actuation = spec.pop("actuation", "v1")
    if actuation not in ("v1", "all"):
        raise TensegrityError(src, "icosahedron.actuation", actuation, "allowed: 'v1' (12 motors) or 'all' (24)")
    params = _number_map(src, "icosahedron", spec, {f.name for f in dataclasses.fields(IcosahedronParams)})
    try:
        t = icosahedron(name, IcosahedronParams(**params), actuation, description)
    except TensegrityError as e:
        raise TensegrityError(src, f"icosahedron ({e.field})", e.value, e.allowed) from None
    return dataclasses.replace(t, source=src)


def _probe_from(src: str, spec: object, name: str, description: str) -> Tensegrity:
    if spec is not None and not isinstance(spec, dict):
        raise TensegrityError(src, "probe", spec, "must be a mapping of probe parameters")
    args = _number_map(src, "probe", spec, set(inspect.signature(probe_r1).parameters))
    for k, v in args.items():
        if not v > 0:
            raise TensegrityError(src, f"probe.{k}", v, "must be > 0")
    try:
        t = probe_r1(**args)
    except TensegrityError as e:
        raise TensegrityError(src, f"probe ({e.field})", e.value, e.allowed) from None
    return dataclasses.replace(t, name=name, description=description or t.description, source=src)


def _explicit(src: str, doc: dict, name: str, description: str) -> Tensegrity:
    defaults = _keys(src, "defaults", doc.get("defaults") or {}, {"rod", "cable"})
    rod_def = _keys(src, "defaults.rod", defaults.get("rod") or {}, ROD_KEYS - {"name", "nodes"})
    cab_def = _keys(src, "defaults.cable", defaults.get("cable") or {}, CABLE_KEYS - {"name", "ends", "motor"})
    nodes = doc.get("nodes")
    if not isinstance(nodes, dict) or not nodes:
        raise TensegrityError(src, "nodes", nodes, "must map node names to [x, y, z] positions in metres")
    for n in nodes:
        if not _is_name(n):
            raise TensegrityError(src, "nodes", n, "node names must be text (quote a number: '1': [x, y, z])")
    names = tuple(nodes)
    pos = np.array([_vec3(src, f"nodes.{n}", nodes[n]) for n in nodes])
    rods = []
    for i, r in enumerate(_list(src, "rods", doc.get("rods"))):
        r = {**rod_def, **_keys(src, f"rods[{i}]", r, ROD_KEYS, {"nodes"})}
        r["nodes"] = _names(src, f"rods[{i}].nodes", r["nodes"], 2)
        r.setdefault("name", f"rod{i}")
        if "mass" not in r:
            raise TensegrityError(src, f"rods[{i}].mass", None, "required (here or in defaults.rod)")
        rods.append(Rod(**r))
    cables = [_cable(src, i, c, cab_def) for i, c in enumerate(_list(src, "cables", doc.get("cables")))]
    payloads = []
    for i, p in enumerate(_list(src, "payloads", doc.get("payloads") or [], empty_ok=True)):
        p = dict(_keys(src, f"payloads[{i}]", p, PAYLOAD_KEYS, {"name", "mass", "radius"}))
        p["position"] = tuple(_vec3(src, f"payloads[{i}].position", p.get("position", [0, 0, 0])))
        payloads.append(Payload(**p))
    return Tensegrity(name, names, pos, tuple(rods), tuple(cables), tuple(payloads), src, description)


def _cable(src: str, i: int, c: object, defaults: dict) -> Cable:
    c = {**defaults, **_keys(src, f"cables[{i}]", c, CABLE_KEYS, {"ends"})}
    if "stiffness" not in c:
        raise TensegrityError(src, f"cables[{i}].stiffness", None, "required (here or in defaults.cable)")
    c["ends"] = _names(src, f"cables[{i}].ends", c["ends"], 2)
    c.setdefault("name", f"cable{i}")
    if c.get("rest_length") is not None and c.get("pretension") is not None:
        raise TensegrityError(src, f"cables[{i}]", c["name"], "give rest_length or pretension, not both")
    motor = c.pop("motor", None)
    if motor is not None:
        m = dict(_keys(src, f"cables[{i}].motor", motor, MOTOR_KEYS, {"max_speed", "stroke", "max_tension"}))
        m.setdefault("node", c["ends"][0])
        c["motor"] = Motor(**m)
    return Cable(**c)


def _face_of(src: str, where: str, t: Tensegrity, v: object) -> int:
    """Index of the hull face whose three nodes are named in ``v``."""
    tri = _names(src, where, v, 3)
    missing = [n for n in tri if n not in t.node_names]
    if missing:
        raise TensegrityError(src, where, missing[0], f"unknown node; known: {list(t.node_names)}")
    key = tuple(sorted(t.node_index(n) for n in tri))
    for f in faces(t):
        if f.nodes == key:
            return f.index
    raise TensegrityError(src, where, list(tri), "these three nodes are not a face of the robot's convex hull")


def _face_names(t: Tensegrity, k: int) -> list[str]:
    return [t.node_names[i] for i in faces(t)[k].nodes]


def _pattern(src: str, t: Tensegrity, spec: object) -> RingPattern | None:
    """The ring actuation pattern declared in the file, or derived for an icosahedron whose ring is actuated."""
    if spec is None:
        return _derived_pattern(t)
    spec = _keys(src, "actuation_pattern", spec, PATTERN_KEYS, PATTERN_KEYS)
    ring = tuple(
        _face_of(src, f"actuation_pattern.ring[{i}]", t, f)
        for i, f in enumerate(_list(src, "actuation_pattern.ring", spec["ring"]))
    )
    flank_spec = _list(src, "actuation_pattern.flank", spec["flank"])
    if len(flank_spec) != 2:
        raise TensegrityError(src, "actuation_pattern.flank", flank_spec, "must list the two flank faces")
    flank = tuple(_face_of(src, f"actuation_pattern.flank[{i}]", t, f) for i, f in enumerate(flank_spec))
    ring_cable = _names(src, "actuation_pattern.ring_cables", spec["ring_cables"], len(ring))
    motors = {c.name for c in t.motors}
    for k, name in enumerate(ring_cable):
        if name not in motors:
            raise TensegrityError(
                src, f"actuation_pattern.ring_cables[{k}]", name, f"must be an actuated cable; motors: {sorted(motors)}"
            )
    return RingPattern(ring, flank, tuple(ring_cable))


def _derived_pattern(t: Tensegrity) -> RingPattern | None:
    """The v1 ring pattern of an icosahedron whose actuated cables are exactly those of one choice of
    flanks (§6.1.1), else none."""
    motors = {c.name for c in t.motors}
    try:
        adj = equilateral_adjacency(t)
    except Exception:  # noqa: BLE001 - a topology without the icosahedron's face structure has no ring
        return None
    if len(adj) != 8 or any(len(v) != 3 for v in adj.values()):
        return None
    for first in sorted(adj):
        try:
            p = v1_actuation_pattern(t, first)
        except Exception:  # noqa: BLE001 - the v1 rules do not fit this choice of flank
            continue
        if {t.cables[k].name for k in p.actuated} == motors:
            return RingPattern(p.ring, p.flank, tuple(t.cables[k].name for k in p.ring_cable))
    return None


def load_robot(path: str | Path) -> Tensegrity:
    """Read and validate a tensegrity YAML file; raises :class:`TensegrityError` on bad input."""
    src = str(path)
    doc = read_yaml(path)
    if doc is None:
        raise TensegrityError(src, "file", "", "is empty; see examples/ for the schema")
    doc = _keys(src, "(top level)", doc, TOP_KEYS, {"name"})
    if doc.get("schema", SCHEMA) != SCHEMA:
        raise TensegrityError(src, "schema", doc["schema"], f"this version of superball reads schema {SCHEMA}")
    name, description = doc["name"], doc.get("description", "")
    if not isinstance(description, str):
        raise TensegrityError(src, "description", description, "must be text")
    forms = [k for k in ("icosahedron", "probe") if k in doc]
    if len(forms) > 1:
        raise TensegrityError(
            src, forms[1], "...", f"give one form: 'icosahedron', 'probe' or explicit nodes; not both {forms}"
        )
    if forms:
        extra = sorted(set(doc) & FORMS)
        if extra:
            raise TensegrityError(src, extra[0], "...", f"not allowed together with '{forms[0]}'")
        build = _icosahedron_from if forms[0] == "icosahedron" else _probe_from
        t = build(src, doc[forms[0]], name, description)
    else:
        t = _explicit(src, doc, name, description)
        t = dataclasses.replace(t, ring=_pattern(src, t, doc.get("actuation_pattern")))
    if doc.get("start_face") is not None:
        t = dataclasses.replace(t, start_face=_face_of(src, "start_face", t, doc["start_face"]))
    return validate(t)


def _plain(v):
    """YAML-friendly: tuples as lists, floats exact (``repr`` round-trips)."""
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, (np.floating, float)):
        return float(v)
    return v


def to_yaml(t: Tensegrity) -> str:
    """YAML of ``t`` that :func:`load_robot` reads back equal: the parametric form where ``t`` was built from
    one, else the explicit form (cables as given: rest length or pretension), with its actuation pattern and
    start face."""
    doc: dict = {"schema": SCHEMA, "name": t.name, "description": t.description}
    if t.form is not None:
        doc[t.form.kind] = {k: _plain(v) for k, v in t.form.params.items()}
    else:
        doc["nodes"] = {n: [float(x) for x in p] for n, p in zip(t.node_names, t.node_positions)}
        doc["rods"] = [{k: _plain(v) for k, v in dataclasses.asdict(r).items()} for r in t.rods]
        doc["cables"] = [_cable_doc(c) for c in t.cables]
        if t.payloads:
            doc["payloads"] = [{k: _plain(v) for k, v in dataclasses.asdict(p).items()} for p in t.payloads]
        if t.ring is not None:
            doc["actuation_pattern"] = {
                "flank": [_face_names(t, k) for k in t.ring.flank],
                "ring": [_face_names(t, k) for k in t.ring.faces],
                "ring_cables": list(t.ring.cables),
            }
    if t.start_face is not None:
        doc["start_face"] = _face_names(t, t.start_face)
    return yaml.safe_dump(doc, sort_keys=False, allow_unicode=True, default_flow_style=None, width=120)


def _cable_doc(c: Cable) -> dict:
    d = {"name": c.name, "ends": list(c.ends), "stiffness": float(c.stiffness), "damping": float(c.damping)}
    if c.rest_length is not None:
        d["rest_length"] = float(c.rest_length)
    if c.pretension is not None:
        d["pretension"] = float(c.pretension)
    if c.routing_friction:
        d["routing_friction"] = float(c.routing_friction)
    if c.motor:
        m = dataclasses.asdict(c.motor)
        d["motor"] = {k: _plain(v) for k, v in m.items()
                      if not (k == "safe_tension" and math.isinf(v)) and not (k == "lag" and v == 0)}  # fmt: skip
    return d
