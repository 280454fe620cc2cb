"""What every node of one runtime needs to know, written by the supervisor to ``runtime.json`` in the run folder."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from superball.runtime.bus import LinkModel

#: the nodes that live on the laptop (the rest are the end caps)
LAPTOP = ("controller", "estimator", "recorder", "supervisor")


@dataclass(frozen=True)
class Fault:
    """A scheduled fault: ``kind`` kill / restart (of node ``node``), estop / release, at run time ``at`` [s]."""

    kind: str
    at: float
    node: str = ""


@dataclass(frozen=True)
class RuntimeSpec:
    """One run of the runtime.

    Attributes:
        robot: built-in robot name or robot YAML file.
        controller: controller spec (superball.control.registry).
        safety: the safety layer the controller runs behind (a ``--safety`` spec), or None.
        state: what the controller's state holds: ``sensors`` (the end caps' IMUs and encoders, as on a robot),
            ``estimate`` (also the estimator's node positions) or ``truth`` (also the simulated plant's).
        terrain / face / seed / imu_noise: the simulated plant's terrain, start face (None: default), seed, IMU
            noise scale.
        duration: run length [s].
        connect: the Zenoh endpoints every node connects to (the supervisor's router).
        radio: the link model between the end caps and the laptop.
        links: end cap -> its own link model, in place of ``radio``.
        clock_offsets: node -> clock error [s].
        watchdog: silence of the controller or the supervisor after which an end cap holds its motors [s].
        tension_limit: tension above which an end cap refuses to reel in [N] (None: the motor's stall tension).
        control_rate / imu_rate / state_rate: Hz.
        out: the run folder.
        faults: the fault schedule.
        estimator: the estimator node's calibration: ``truth`` (the simulated plant's), a calibration file, or None
            (no estimator node).
        live: the port the recorder streams the plant's scene and tensions to Foxglove on (None: no live view).
    """

    robot: str
    controller: str
    duration: float
    connect: list[str]
    out: str
    state: str = "sensors"
    safety: str | None = None
    terrain: str = "flat"
    face: int | None = None
    seed: int = 0
    imu_noise: float = 0.0
    radio: LinkModel = LinkModel()
    links: dict[str, LinkModel] = field(default_factory=dict)
    clock_offsets: dict[str, float] = field(default_factory=dict)
    watchdog: float = 0.5
    tension_limit: float | None = None
    control_rate: float = 10.0
    imu_rate: float = 100.0
    state_rate: float = 10.0
    faults: tuple[Fault, ...] = ()
    live: int | None = None
    estimator: str | None = "truth"

    def write(self, path: Path) -> None:
        path.write_text(json.dumps(asdict(self), indent=1))

    @classmethod
    def read(cls, path: str | Path) -> RuntimeSpec:
        d = json.loads(Path(path).read_text())
        d["radio"] = LinkModel(**d["radio"])
        d["links"] = {cap: LinkModel(**v) for cap, v in d.get("links", {}).items()}
        d["faults"] = tuple(Fault(**f) for f in d["faults"])
        return cls(**d)

    def nodes_dir(self) -> Path:
        return Path(self.out) / "nodes"

    def classifier_cache(self) -> Path:
        """Where the run keeps the default face classifier, so a (re)started controller reads it, not trains it."""
        return Path(self.out) / "cache" / "face_classifier.npz"
