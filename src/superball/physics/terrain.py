"""Terrains: flat, slope, rocky heightfield, crater (Table 6.1 conditions, §6.3.1 crater escape).

Each terrain knows its height ``height(x, y)`` [m] (used to place the robot) and writes its MJCF
geoms. Heights of heightfield terrains are generated here, deterministically from a seed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import RegularGridInterpolator
from scipy.ndimage import gaussian_filter

from superball.errors import UserError
from superball.specs import number, parse_options, split_spec


class TerrainError(UserError):
    """Bad terrain parameters; the message names the parameter and the allowed range."""


def _check(name: str, value: float, lo: float, hi: float = math.inf, lo_open: bool = False) -> None:
    bad = not math.isfinite(value) or value > hi or (value <= lo if lo_open else value < lo)
    if bad:
        lb = "(" if lo_open else "["
        raise TerrainError(f"terrain parameter {name} = {value!r}: allowed {lb}{lo}, {hi}]")


@dataclass(frozen=True)
class Flat:
    """Flat hard ground at z = 0. ``friction``: sliding friction coefficient."""

    friction: float = 1.0
    name = "flat"

    def height(self, x, y):
        return np.zeros_like(np.asarray(x, float) + np.asarray(y, float))

    def normal(self) -> np.ndarray:
        return np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Slope:
    """Inclined plane through the origin rising along +x by ``angle`` [deg].

    A positive angle is uphill for a robot heading +x, a negative angle downhill.
    """

    angle: float = 5.0
    friction: float = 1.0
    name = "slope"

    def __post_init__(self):
        _check("slope.angle", abs(self.angle), 0.0, 45.0)

    def height(self, x, y):
        return np.asarray(x, float) * math.tan(math.radians(self.angle)) + 0 * np.asarray(y, float)

    def normal(self) -> np.ndarray:
        a = math.radians(self.angle)
        return np.array([-math.sin(a), 0.0, math.cos(a)])


class _HeightField:
    """Common parts of heightfield terrains (frozen dataclasses with fields ``extent`` and ``cell``): a square grid
    of half-size ``extent`` [m] and spacing ``cell`` [m]."""

    extent: float
    cell: float

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        n = int(round(2 * self.extent / self.cell)) + 1
        axis = np.linspace(-self.extent, self.extent, n)
        return axis, axis

    def heights(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _interp(self) -> RegularGridInterpolator:
        cache = self.__dict__.get("_interp_cache")
        if cache is None:
            ax, ay = self.grid()
            cache = RegularGridInterpolator((ay, ax), self.heights(), bounds_error=False, fill_value=None)
            object.__setattr__(self, "_interp_cache", cache)
        return cache

    def height(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        return self._interp()(np.stack([y.ravel(), x.ravel()], axis=1)).reshape(x.shape)

    def normal(self) -> np.ndarray:
        return np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Rocky(_HeightField):
    """Random rocky ground: Gaussian-filtered white noise.

    Attributes:
        roughness: standard deviation of the height [m].
        feature_size: correlation length of the bumps (Gaussian filter sigma) [m].
        seed: seed of the height noise.
        extent: half-size of the square patch [m]; beyond it the ground is a plane at z = 0.
        cell: grid spacing [m] (default: a quarter of ``feature_size``, at most 0.25 m).
    """

    roughness: float = 0.05
    feature_size: float = 0.5
    seed: int = 0
    extent: float = 25.0
    cell: float = 0.0
    friction: float = 1.0
    name = "rocky"

    def __post_init__(self):
        _check("rocky.roughness", self.roughness, 0.0, 2.0)
        _check("rocky.feature_size", self.feature_size, 0.0, 50.0, lo_open=True)
        _check("rocky.extent", self.extent, 1.0, 500.0)
        if not (float(self.seed).is_integer() and 0 <= self.seed < 2**63):
            raise TerrainError(f"terrain parameter rocky.seed = {self.seed!r}: allowed an integer >= 0")
        if self.cell <= 0:
            object.__setattr__(self, "cell", min(0.25, self.feature_size / 4))
        if (2 * self.extent / self.cell) > 4000:
            raise TerrainError(f"rocky terrain grid too large: extent {self.extent} m / cell {self.cell} m")

    def heights(self) -> np.ndarray:
        ax, ay = self.grid()
        rng = np.random.default_rng(self.seed)
        h = gaussian_filter(rng.standard_normal((len(ay), len(ax))), self.feature_size / self.cell, mode="wrap")
        h = h - h.mean()
        std = h.std()
        return h * (self.roughness / std) if std > 0 else h


@dataclass(frozen=True)
class Crater(_HeightField):
    """A circular crater with the robot starting on its floor (§6.3.1).

    The floor (radius ``radius - depth / tan(wall_angle)``) is at z = 0, the walls rise at
    ``wall_angle`` to the rim at ``radius``, and the ground outside is flat at z = ``depth``.

    Attributes:
        radius: rim radius [m]; depth: depth [m]; wall_angle: wall slope [deg].
        extent: half-size of the square patch [m] (must exceed the radius).
        cell: grid spacing [m].
    """

    radius: float = 5.0
    depth: float = 1.0
    wall_angle: float = 20.0
    extent: float = 30.0
    cell: float = 0.1
    friction: float = 1.0
    name = "crater"

    def __post_init__(self):
        _check("crater.radius", self.radius, 0.0, 200.0, lo_open=True)
        _check("crater.depth", self.depth, 0.0, 50.0, lo_open=True)
        _check("crater.wall_angle", self.wall_angle, 0.0, 80.0, lo_open=True)
        floor = self.radius - self.depth / math.tan(math.radians(self.wall_angle))
        if floor < 0:
            raise TerrainError(
                f"crater walls too shallow: depth {self.depth} m at {self.wall_angle} deg needs radius >= "
                f"{self.depth / math.tan(math.radians(self.wall_angle)):.2f} m (got {self.radius})"
            )
        if self.extent <= self.radius:
            raise TerrainError(f"crater.extent = {self.extent} must exceed crater.radius = {self.radius}")

    def heights(self) -> np.ndarray:
        ax, ay = self.grid()
        r = np.hypot(*np.meshgrid(ax, ay))
        floor = self.radius - self.depth / math.tan(math.radians(self.wall_angle))
        return np.clip((r - floor) * math.tan(math.radians(self.wall_angle)), 0.0, self.depth)


Terrain = Flat | Slope | Rocky | Crater

TERRAINS = {"flat": Flat, "slope": Slope, "rocky": Rocky, "crater": Crater}


def terrain_from_spec(spec: str) -> Terrain:
    """Parse ``"NAME[:key=value,...]"``, e.g. ``"rocky:roughness=0.1,seed=3"`` or ``"uphill:angle=5"``.

    ``uphill`` / ``downhill`` are slopes with a positive / negative angle.
    """
    name, args = split_spec(spec)
    sign = {"uphill": 1.0, "downhill": -1.0}.get(name)
    cls = TERRAINS.get("slope" if sign is not None else name)
    if cls is None:
        raise TerrainError(f"unknown terrain {name!r}; choose one of flat, slope, uphill, downhill, rocky, crater")
    params = {f.name: number(int, minimum=0) if f.name == "seed" else float
              for f in dataclasses.fields(cls) if f.init and not f.name.startswith("_")}  # fmt: skip
    kwargs = parse_options("terrain", spec, args, params, TerrainError)
    if sign is not None:
        kwargs["angle"] = sign * abs(kwargs.get("angle", 5.0))
        name = "slope"
    return cls(**kwargs)
