"""User-described tensegrities in YAML (schema in docs/robot-schema.md, examples in examples/).

Two forms:

* explicit: ``nodes`` (name -> [x, y, z] m), ``rods``, ``cables``, optional ``payloads`` and
  ``defaults`` for rod and cable fields;
* parametric icosahedron: ``icosahedron:`` with any :class:`IcosahedronParams` field and
  ``actuation: v1 | all``.

Every error names the file, the field and the value and says what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import yaml

from superball.model.robots import IcosahedronParams, icosahedron
from superball.model.structure import Cable, Motor, Payload, Rod, Tensegrity, TensegrityError
from superball.model.validate import validate

TOP_KEYS = {"name", "description", "nodes", "rods", "cables", "payloads", "defaults", "icosahedron"}
ROD_KEYS = {"name", "nodes", "mass", "end_mass_fraction", "radius", "cap_radius", "sensor_offset"}
CABLE_KEYS = {"name", "ends", "stiffness", "damping", "rest_length", "pretension", "motor"}
MOTOR_KEYS = {"max_speed", "stroke", "extension", "max_tension", "safe_tension", "node"}
PAYLOAD_KEYS = {"name", "mass", "radius", "position"}
NUMBER_FIELDS = {
    "mass", "end_mass_fraction", "radius", "cap_radius", "sensor_offset", "stiffness", "damping",
    "rest_length", "pretension", "max_speed", "stroke", "extension", "max_tension", "safe_tension",
}  # fmt: skip


def _keys(src: str, where: str, d: object, allowed: set[str], required: set[str] = frozenset()) -> dict:
    if not isinstance(d, dict):
        raise TensegrityError(src, where, d, "must be a mapping (key: value)")
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise TensegrityError(src, f"{where}.{unknown[0]}", d[unknown[0]], f"unknown key; allowed: {sorted(allowed)}")
    missing = sorted(required - set(d))
    if missing:
        raise TensegrityError(src, f"{where}.{missing[0]}", None, "required key is missing")
    for k, v in d.items():
        if k in NUMBER_FIELDS and v is not None:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise TensegrityError(src, f"{where}.{k}", v, "must be a finite number (SI units)")
    return d


def _vec3(src: str, where: str, v: object) -> list[float]:
    ok = isinstance(v, (list, tuple)) and len(v) == 3
    ok = ok and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
    if not ok:
        raise TensegrityError(src, where, v, "must be [x, y, z], three finite numbers in metres")
    return [float(x) for x in v]


def _pair(src: str, where: str, v: object) -> tuple[str, str]:
    if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, str) for x in v)):
        raise TensegrityError(src, where, v, "must be a list of two names")
    return (v[0], v[1])


def _icosahedron_from(src: str, spec: dict, name: str, description: str) -> Tensegrity:
    fields = {f.name for f in dataclasses.fields(IcosahedronParams)}
    spec = dict(spec or {})
    actuation = spec.pop("actuation", "v1")
    if actuation not in ("v1", "all"):
        raise TensegrityError(src, "icosahedron.actuation", actuation, "allowed: 'v1' (12 motors) or 'all' (24)")
    _keys(src, "icosahedron", spec, fields)
    for k, v in spec.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise TensegrityError(src, f"icosahedron.{k}", v, "must be a finite number (SI units)")
    try:
        t = icosahedron(name, IcosahedronParams(**spec), actuation, description)
    except TensegrityError as e:
        raise TensegrityError(src, f"icosahedron ({e.field})", e.value, e.allowed) from None
    return dataclasses.replace(t, source=src)


def _explicit(src: str, doc: dict, name: str, description: str) -> Tensegrity:
    defaults = _keys(src, "defaults", doc.get("defaults") or {}, {"rod", "cable"})
    rod_def = _keys(src, "defaults.rod", defaults.get("rod") or {}, ROD_KEYS - {"name", "nodes"})
    cab_def = _keys(src, "defaults.cable", defaults.get("cable") or {}, CABLE_KEYS - {"name", "ends"})
    nodes = doc.get("nodes")
    if not isinstance(nodes, dict) or not nodes:
        raise TensegrityError(src, "nodes", nodes, "must map node names to [x, y, z] positions in metres")
    names = tuple(str(n) for n in nodes)
    pos = np.array([_vec3(src, f"nodes.{n}", nodes[n]) for n in nodes])
    rods = []
    for i, r in enumerate(_list(src, "rods", doc.get("rods"))):
        r = {**rod_def, **_keys(src, f"rods[{i}]", r, ROD_KEYS, {"nodes"})}
        r["nodes"] = _pair(src, f"rods[{i}].nodes", r["nodes"])
        r.setdefault("name", f"rod{i}")
        if "mass" not in r:
            raise TensegrityError(src, f"rods[{i}].mass", None, "required (here or in defaults.rod)")
        rods.append(Rod(**r))
    cables = [_cable(src, i, {**cab_def, **c}) for i, c in enumerate(_list(src, "cables", doc.get("cables")))]
    payloads = []
    for i, p in enumerate(doc.get("payloads") or []):
        p = dict(_keys(src, f"payloads[{i}]", p, PAYLOAD_KEYS, {"name", "mass", "radius"}))
        p["position"] = tuple(_vec3(src, f"payloads[{i}].position", p.get("position", [0, 0, 0])))
        payloads.append(Payload(**p))
    return Tensegrity(name, names, pos, tuple(rods), tuple(cables), tuple(payloads), src, description)


def _list(src: str, where: str, v: object) -> list:
    if not isinstance(v, list) or not v:
        raise TensegrityError(src, where, v, "must be a non-empty list")
    return v


def _cable(src: str, i: int, c: dict) -> Cable:
    c = dict(_keys(src, f"cables[{i}]", c, CABLE_KEYS, {"ends", "stiffness"}))
    c["ends"] = _pair(src, f"cables[{i}].ends", c["ends"])
    c.setdefault("name", f"cable{i}")
    if c.get("rest_length") is not None and c.get("pretension") is not None:
        raise TensegrityError(src, f"cables[{i}]", c["name"], "give rest_length or pretension, not both")
    motor = c.pop("motor", None)
    if motor is not None:
        m = _keys(src, f"cables[{i}].motor", motor, MOTOR_KEYS, {"max_speed", "stroke", "max_tension"})
        m = dict(m)
        m.setdefault("node", c["ends"][0])
        c["motor"] = Motor(**m)
    return Cable(**c)


def load_robot(path: str | Path) -> Tensegrity:
    """Read and validate a tensegrity YAML file; raises :class:`TensegrityError` on bad input."""
    src = str(path)
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise TensegrityError(src, "file", src, f"cannot be read ({e.strerror})") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise TensegrityError(src, "yaml", str(e).splitlines()[0], "the file is not valid YAML") from None
    if doc is None:
        raise TensegrityError(src, "file", "", "is empty; see examples/ for the schema")
    _keys(src, "(top level)", doc, TOP_KEYS, {"name"})
    name, description = str(doc["name"]), str(doc.get("description", ""))
    if "icosahedron" in doc:
        extra = sorted(set(doc) & {"nodes", "rods", "cables", "payloads", "defaults"})
        if extra:
            raise TensegrityError(src, extra[0], "...", "not allowed together with 'icosahedron'")
        return _icosahedron_from(src, doc["icosahedron"], name, description)
    return validate(_explicit(src, doc, name, description))


def to_yaml(t: Tensegrity) -> str:
    """Explicit YAML of ``t`` (loadable with :func:`load_robot`; rest lengths written out)."""
    doc = {
        "name": t.name,
        "description": t.description,
        "nodes": {n: [round(float(x), 9) for x in p] for n, p in zip(t.node_names, t.node_positions)},
        "rods": [
            {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(r).items()} for r in t.rods
        ],
        "cables": [],
    }
    for c in t.cables:
        d = {"name": c.name, "ends": list(c.ends), "stiffness": c.stiffness, "damping": c.damping,
             "rest_length": round(t.cable_rest_length(c), 12)}  # fmt: skip
        if c.motor:
            d["motor"] = {
                k: v
                for k, v in dataclasses.asdict(c.motor).items()
                if math.isfinite(v if not isinstance(v, str) else 0)
            }
        doc["cables"].append(d)
    if t.payloads:
        doc["payloads"] = [dict(dataclasses.asdict(p), position=list(p.position)) for p in t.payloads]
    return yaml.safe_dump(doc, sort_keys=False)
