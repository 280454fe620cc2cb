"""Face-triggered rolling: the ring-face configurations of §6.2 applied without the relax state.

The stepwise controller (:mod:`superball.control.stepwise`) moves, then relaxes to the nominal
lengths and waits, so every roll starts from rest (13 m/min on flat ground). The
:class:`RollingController` keeps the same structure — classify the bottom face from the end-cap
accelerometers, command that ring face's motor configuration — but classifies at every 10 Hz
control step and switches to the next face's configuration the moment the robot lands on it, so
the robot keeps its momentum. Faces off the ring (the isosceles faces it passes while rolling, a
flank face) keep the last ring face's configuration.

Its six configurations are found by :func:`superball.learning.rolling_search.search_rolling`: CMA-ES (``cma``) over the 6 x n_motors
retractions in [0, stroke], maximising the mean speed of the closed loop (classifier and
accelerometer noise included) over short rolls from a few ring faces, starting from the stepwise
configurations. Every configuration must be *statically* safe — the no-gravity spring-net
tensions of :class:`superball.control.safety.SafetyModel` below the limit (250 N), the thesis's
safety criterion (§6.3.3) — or the candidate is rejected by a penalty without being simulated. The
dynamic peaks while rolling are reported, not bounded (as with the thesis's safety layer).

The packaged result (``superball/control/data/rolling_v1.json``) seeds MDGPS
(``superball mdgps train --init rolling``) and is the controller ``rolling`` of ``superball sim``.
It is the configuration set searched with the true bottom face (``rolling_v1_state.json``, 120
generations), which a further 50-generation search with the classifier in the loop, started from
it, did not improve on (``superball rolling --search --configs .../rolling_v1_state.json``): with
the period-mean accelerometers it rolls 25.3 m/min with the classifier (23.2 with last-substep
readings, which the classifier misreads while rolling).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from superball.choices import ROLLING_DETECT
from superball.control.base import nominal_rest
from superball.control.stepwise import check_configs, load_configs
from superball.errors import UserError
from superball.estimation.faces import FaceClassifier
from superball.model.structure import Tensegrity
from superball.sensors.corrupt import ImuNoise

DEFAULT_ROLLING = "rolling_v1.json"
#: configurations searched with the true bottom face (``detect="state"``), the privileged MDGPS seed
DEFAULT_ROLLING_STATE = "rolling_v1_state.json"


@dataclass
class RollingController:
    """Classify the bottom face at every call; command the last ring face's configuration.

    Args:
        robot: the robot (v1 pattern); configs: ring face -> retractions [m] (n_motors,) in [0, stroke].
        classifier: face classifier on accelerometer readings, or None: the simulator's true
            bottom face (``state.bottom_face``; privileged, simulation only: the local policies of
            MDGPS may use it, a deployed controller may not); noise: accelerometer noise applied
            before classification (None: exact readings); seed: its seed.
    Commands are rest-length targets [m] (n_motors,): nominal minus the configuration (nominal
    lengths until the first ring face is detected). ``log`` records (time [s], ring face) per switch.
    """

    robot: Tensegrity
    configs: dict[int, np.ndarray]
    classifier: FaceClassifier | None
    noise: ImuNoise | None = ImuNoise()
    seed: int = 0
    log: list = field(default_factory=list)
    open_loop = False

    def __post_init__(self):
        check_configs(self.robot, self.configs)
        self.configs = {int(f): np.asarray(u, float) for f, u in self.configs.items()}
        self._nominal = nominal_rest(self.robot)
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        """Back to the start: no face yet; clears the log and reseeds the noise (``seed``, or its own)."""
        if seed is not None:
            self.seed = seed
        self._rng = np.random.default_rng(self.seed)
        self._face: int | None = None
        self.log = []

    def __call__(self, t: float, state) -> np.ndarray:
        if self.classifier is None:
            face = int(state.bottom_face)
        else:
            acc = state.imu_acc if self.noise is None else self.noise.apply(state.imu_acc, self._rng)
            face = self.classifier.detect(acc)
        if face in self.configs and face != self._face:
            self._face = face
            self.log.append((round(t, 6), face))
        return self._nominal - (self.configs[self._face] if self._face is not None else 0.0)


def load_rolling(path: str | Path | None, robot: Tensegrity, detect: str = "classifier") -> dict[int, np.ndarray]:
    """Ring face -> retractions [m] from a ``superball rolling --search`` file (default: the packaged
    v1 configurations searched with ``detect``: ``classifier`` or ``state``)."""
    if detect not in DETECT:
        raise UserError(f"detect = {detect!r}: allowed {DETECT}")
    return load_configs(path, robot, default=DEFAULT_ROLLING if detect == "classifier" else DEFAULT_ROLLING_STATE)


DETECT = ROLLING_DETECT
