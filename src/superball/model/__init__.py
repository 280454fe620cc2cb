"""Tensegrity descriptions: structure, built-in robots, topology helpers, YAML I/O."""

from pathlib import Path

from superball.errors import UserError
from superball.model.robots import REGISTRY, builtin, resolve_name
from superball.model.structure import (
    Cable,
    Motor,
    ParametricForm,
    Payload,
    RingPattern,
    Rod,
    Tensegrity,
    TensegrityError,
)
from superball.model.topology import (
    ActuationPattern,
    Face,
    bottom_face,
    equilateral_adjacency,
    faces,
    v1_actuation_pattern,
)
from superball.model.validate import validate
from superball.model.yaml_io import load_robot, to_yaml


def get_robot(name_or_path: str, **params) -> Tensegrity:
    """A built-in robot by name (``superball-v1``, ``probe``, ...) or a robot YAML file by path."""
    if name_or_path.endswith((".yaml", ".yml")) or Path(name_or_path).is_file():
        if params:
            raise UserError("parameters apply to built-in robots only; edit the YAML file instead")
        return load_robot(name_or_path)
    return builtin(name_or_path, **params)


__all__ = [
    "REGISTRY", "ActuationPattern", "Cable", "Face", "Motor", "ParametricForm", "Payload", "RingPattern", "Rod", "Tensegrity", "TensegrityError",
    "bottom_face", "builtin", "equilateral_adjacency", "faces", "get_robot", "load_robot", "resolve_name",
    "to_yaml", "v1_actuation_pattern", "validate",
]  # fmt: skip
