"""Face-triggered rolling: switching rule, configuration checks, the search (static safety, resume)."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from superball.control.rolling import RollingController, load_rolling
from superball.control.safety import SafetyModel
from superball.control.stepwise import load_configs
from superball.learning.rolling_search import RollingSearch, search_rolling


class _Script:
    """A classifier that reports a scripted sequence of faces."""

    def __init__(self, faces):
        self.faces = list(faces)

    def detect(self, acc):
        return self.faces.pop(0)


def test_controller_switches_on_ring_faces_and_holds_elsewhere(v1):
    configs = load_configs(None, v1)
    ring = v1.ring.faces
    off_ring = next(f for f in range(20) if f not in ring)
    nominal = np.array([v1.cable_rest_length(c) for c in v1.motors])
    script = [off_ring, ring[0], ring[0], off_ring, ring[1], off_ring]
    ctrl = RollingController(v1, configs, _Script(script), noise=None)
    state = SimpleNamespace(imu_acc=np.zeros((12, 3)))
    out = [ctrl(0.1 * k, state) for k in range(len(script))]
    np.testing.assert_allclose(out[0], nominal)  # nothing detected yet: nominal lengths
    for k, face in ((1, ring[0]), (2, ring[0]), (3, ring[0]), (4, ring[1]), (5, ring[1])):
        np.testing.assert_allclose(out[k], nominal - configs[face])
    assert [f for _, f in ctrl.log] == [ring[0], ring[1]]


def test_bad_configurations_are_refused_with_the_face_and_values(v1, tmp_path):
    configs = load_configs(None, v1)
    bad = {**configs, v1.ring.faces[0]: np.full(12, 0.5)}
    with pytest.raises(ValueError, match="face 3 must be 12 retractions in \\[0, stroke = 0.4 m\\]"):
        RollingController(v1, bad, _Script([]))
    path = tmp_path / "rolling.json"
    path.write_text(json.dumps({"robot": v1.name, "motors": [c.name for c in v1.motors],
                                "configurations": [{"face": 3, "retraction": [float("nan")] * 12}]}))  # fmt: skip
    with pytest.raises(ValueError, match=f"{path}: field 'configurations'"):
        load_rolling(path, v1)


@pytest.mark.parametrize("detect", ["classifier", "state"])
def test_packaged_rolling_gaits_are_statically_safe_and_cover_the_ring(v1, detect):
    configs = load_rolling(None, v1, detect)
    assert sorted(configs) == sorted(v1.ring.faces)
    # searched under the thesis's free-floating check; standing on a face some carry more (issue 29's note)
    assert SafetyModel(v1, statics="free").is_safe(np.array(list(configs.values()))).all()


def test_search_keeps_every_configuration_safe_and_resumes_to_the_same_result(v1, tmp_path):
    s1 = RollingSearch(search_duration=1.5, starts=(0,), popsize=4, generations=1, seed=5)
    s2 = RollingSearch(search_duration=1.5, starts=(0,), popsize=4, generations=2, seed=5)
    direct = search_rolling(v1, s2, workers=1, progress=False)
    ckpt = tmp_path / "state.pkl"
    search_rolling(v1, s1, workers=1, checkpoint=ckpt, progress=False)
    with pytest.raises(ValueError, match="other settings"):
        search_rolling(v1, RollingSearch(search_duration=1.5, starts=(0,), popsize=4, generations=2, seed=6), workers=1,
                       checkpoint=ckpt, progress=False)  # fmt: skip
    resumed = search_rolling(v1, s2, workers=1, checkpoint=ckpt, progress=False)  # one more generation
    assert resumed["best_m_per_min"] == direct["best_m_per_min"]
    assert resumed["configurations"] == direct["configurations"]
    assert direct["best_m_per_min"] >= direct["start_m_per_min"] > 0  # never worse than the stepwise start
    U = np.array([c["retraction"] for c in direct["configurations"]])
    assert SafetyModel(v1, statics="free").is_safe(U).all()  # the search's constraint: the thesis's check
    assert len(direct["history"]) == 2


def test_state_detection_reads_the_true_bottom_face(v1):
    configs = load_rolling(None, v1, detect="state")
    ring = v1.ring.faces
    nominal = np.array([v1.cable_rest_length(c) for c in v1.motors])
    ctrl = RollingController(v1, configs, None)
    u = ctrl(0.0, SimpleNamespace(bottom_face=ring[2], imu_acc=None))  # no accelerometers needed
    np.testing.assert_allclose(u, nominal - configs[ring[2]])
    with pytest.raises(ValueError, match="detect = 'imu'"):
        load_rolling(None, v1, detect="imu")
    with pytest.raises(ValueError, match="--detect 'imu'"):
        RollingSearch(detect="imu")
