"""Which face is SUPERball resting on? k-nearest-neighbour classification of IMU readings (§6.2).

Features: the accelerometer reading along the bar axis of every end cap, divided by the mean
magnitude of the readings, (n_nodes,). At rest each is the cosine between its bar and gravity,
and six bar directions pin down the direction of gravity in the robot's frame, hence the bottom
face; the normalisation makes the model independent of the gravity level (Table 6.1 runs at
10 %-200 % of Earth gravity). The components across the bar are left
out on purpose: a strut may turn about its own axis (caps roll), which changes them without
changing the face.

Training data come from simulation: the robot is placed on every face of the icosahedron with a
random heading and random small motor offsets, settles, and the readings are taken with sensor
noise and a per-sample bias. The model is saved as the training set (``.npz``: features, labels,
k, robot name, noise settings) and rebuilt on load, which keeps files portable across
scikit-learn versions (no pickle).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from sklearn.neighbors import KNeighborsClassifier
from tqdm.auto import tqdm

from superball.errors import UserError
from superball.model.structure import Tensegrity
from superball.parallel import ProcessCache
from superball.physics.mujoco_sim import Simulator
from superball.physics.terrain import Flat, Terrain
from superball.sensors.corrupt import ImuNoise


def features(imu_acc: np.ndarray) -> np.ndarray:
    """Classifier features from accelerometer readings (..., n_nodes, 3) [m/s^2]: the bar-axis
    components divided by the mean reading magnitude (at rest, the cosines between the bars and
    gravity), so that a model trained at 1 g also works at 0.1 g or 2 g."""
    a = np.asarray(imu_acc, float)
    scale = np.linalg.norm(a, axis=-1).mean(axis=-1, keepdims=True)
    return a[..., 2] / np.maximum(scale, 1e-9)


def collect(robot: Tensegrity, samples_per_face: int = 20, seed: int = 0, terrain: Terrain | None = None,
            motor_jitter: float = 0.05, noise: ImuNoise = ImuNoise(), position_range: float = 0.0,
            progress: bool = True) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """Simulated labelled IMU data: (features (n, n_nodes) [m/s^2], true bottom faces (n,)).

    Args:
        robot: the robot.
        samples_per_face: placements per face of the icosahedron.
        seed: seeds headings, motor offsets, positions and noise.
        terrain: ground (default flat).
        motor_jitter: largest random retraction of each motor while at rest [m] (within its stroke).
        noise: accelerometer noise model.
        position_range: half-size of the square of random start positions [m] (rocky ground).
    The label is the face the robot actually rests on after settling (on rocky ground it may
    differ from the face it was placed on).
    """
    sim = Simulator(robot, terrain or Flat())
    rng = np.random.default_rng(seed)
    stroke = np.array([c.drive.stroke for c in sim.robot.motors])
    X, y = [], []
    total = samples_per_face * len(sim.faces)
    with tqdm(total=total, desc="face data", unit="pose", disable=not progress) as bar:
        for face in range(len(sim.faces)):
            for _ in range(samples_per_face):
                pos = rng.uniform(-position_range, position_range, 2) if position_range > 0 else (0.0, 0.0)
                sim.reset(face=face, yaw=float(rng.uniform(-np.pi, np.pi)), position=pos)
                targets = sim.nominal_rest - rng.uniform(0.0, 1.0, sim.n_motors) * np.minimum(motor_jitter, stroke)
                for _ in range(10):  # 1 s at the new motor positions, then read
                    sim.advance(targets)
                X.append(features(noise.apply(sim.imu_acc(), rng)))
                y.append(sim.current_bottom_face())
                bar.update()
    return np.array(X), np.array(y)


@dataclass
class FaceClassifier:
    """k-NN face classifier (scikit-learn) with its training set.

    Attributes:
        robot: name of the robot it was trained for; n_nodes: feature length.
        X / y: training features (normalised, see :func:`features`) (n, n_nodes) and labels (face indices) (n,).
        k: neighbours; info: how the data were made (seed, samples, noise).
    """

    robot: str
    X: np.ndarray
    y: np.ndarray
    k: int = 3
    info: dict | None = None

    def __post_init__(self):
        if len(self.X) == 0 or len(self.X) != len(self.y):
            raise UserError(f"FaceClassifier needs matching features and labels, got {len(self.X)} and {len(self.y)}")
        self._knn = KNeighborsClassifier(n_neighbors=min(self.k, len(self.X))).fit(self.X, self.y)

    @property
    def n_nodes(self) -> int:
        return self.X.shape[1]

    def predict(self, feats: np.ndarray) -> np.ndarray:
        """Faces of features (n, n_nodes) (from :func:`features`)."""
        f = np.atleast_2d(np.asarray(feats, float))
        if f.shape[1] != self.n_nodes:
            raise UserError(f"face classifier for {self.robot} expects {self.n_nodes} readings, got {f.shape[1]}")
        return self._knn.predict(f)

    def detect(self, imu_acc: np.ndarray) -> int:
        """The face from one set of accelerometer readings (n_nodes, 3) [m/s^2]."""
        return int(self.predict(features(imu_acc)[None])[0])

    def accuracy(self, X: np.ndarray, y: np.ndarray) -> float:
        return float(np.mean(self.predict(X) == np.asarray(y)))

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = json.dumps({"robot": self.robot, "k": self.k, "info": self.info or {}})
        with path.open("wb") as f:
            np.savez_compressed(f, X=self.X, y=self.y, meta=np.array(meta))
        return path

    @classmethod
    def load(cls, path: str | Path, robot: Tensegrity | None = None) -> FaceClassifier:
        """Read a file written by :meth:`save`; checks it was trained for ``robot`` if given."""
        path = Path(path)
        if not path.exists():
            raise UserError(f"face classifier {path} does not exist; train one with `superball faces train`")
        try:
            with np.load(path, allow_pickle=False) as z:
                X, y, meta = z["X"], z["y"], json.loads(str(z["meta"]))
        except (OSError, EOFError, ValueError, KeyError) as e:
            raise UserError(
                f"face classifier {path} is not a superball face model (.npz with X, y, meta): {e}"
            ) from None
        clf = cls(meta["robot"], X, y, int(meta.get("k", 3)), meta.get("info"))
        if robot is not None and (clf.robot != robot.name or clf.n_nodes != robot.n_nodes):
            raise UserError(f"face classifier {path} was trained for {clf.robot}, not {robot.name}")
        return clf


def train(robot: Tensegrity, samples_per_face: int = 20, seed: int = 0, k: int = 3, noise: ImuNoise = ImuNoise(),
          motor_jitter: float = 0.05, progress: bool = True) -> FaceClassifier:  # fmt: skip
    """Train on simulated flat-ground data for every face (see :func:`collect`)."""
    X, y = collect(robot, samples_per_face, seed, None, motor_jitter, noise, progress=progress)
    info = {"samples_per_face": samples_per_face, "seed": seed, "noise": asdict(noise), "motor_jitter_m": motor_jitter}
    return FaceClassifier(robot.name, X, y, k, info)


_CLASSIFIERS = ProcessCache("default face classifiers")


def default_classifier_cached(robot: Tensegrity, path: str | Path) -> FaceClassifier:
    """:func:`default_classifier`, kept in the file ``path``: read from it when it exists (a restarted process
    skips the training), else trained and written there. The process's default classifier is this one after."""
    path = Path(path)
    if path.exists():
        clf = FaceClassifier.load(path, robot)
        return _CLASSIFIERS.get((robot,), lambda: clf)
    clf = default_classifier(robot)
    tmp = clf.save(path.with_name(path.name + ".part.npz"))
    tmp.replace(path)
    return clf


def shipped_classifier_file(robot: Tensegrity) -> Path | None:
    """The packaged default classifier of a built-in robot (``estimation/data/faces-NAME.npz``, NAME with the
    model's revision), or None for other robots."""
    if robot.source != "built-in":
        return None
    path = Path(str(resources.files("superball.estimation") / "data" / f"faces-{robot.name}.npz"))
    return path if path.is_file() else None


def default_classifier(robot: Tensegrity) -> FaceClassifier:
    """The classifier the controllers use by default: :func:`train` with 20 flat-ground poses per face and
    seed 0. A built-in robot's ships with the package (``tests/test_locomotion.py`` checks it equals a fresh
    training); any other robot's is trained the first time in a process (4-10 s). The same robot gets the same
    classifier."""

    def make() -> FaceClassifier:
        shipped = shipped_classifier_file(robot)
        if shipped is not None:
            return FaceClassifier.load(shipped, robot)
        return train(robot, samples_per_face=20, seed=0, progress=False)

    return _CLASSIFIERS.get((robot,), make)
