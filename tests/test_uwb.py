"""UWB ranging model (issue 4, first part): timestamps, drift cancellation, schedules, rejection."""

import numpy as np
import pytest

from superball.sensors.uwb import (
    COUNTER,
    TICK,
    C,
    Clock,
    RangingNoise,
    UWBNetwork,
    cycle_duration,
    default_anchors,
    schedule_pairs,
    sds_twr,
)


@pytest.mark.parametrize("distance", [0.5, 3.0, 12.0])
def test_noise_free_timestamps_give_the_distance_and_cancel_clock_drift(distance):
    fast, slow = Clock(offset=12.3, drift_ppm=+20.0), Clock(offset=0.7, drift_ppm=-20.0)
    ex = sds_twr(fast, slow, t0=5.0, distance=distance, reply=1e-3, final_delay=1e-3)
    assert abs(ex.raw_distance - distance) < 3 * C * TICK  # a few 15.65 ps ticks (~5 mm each)
    # what the double-sided scheme removes: a single-sided estimate with the same clocks is metres off
    a, b, c, d = ex.abcd
    single = 0.5 * C * ((a - d) - (b - c)) * TICK  # round trip minus reply, each in its own clock
    assert abs(single - distance) > 1.0
    # the estimate scales with the responder's clock rate only (a 20 ppm effect on the time of flight)
    ideal = sds_twr(Clock(), Clock(), 5.0, distance)
    assert abs(ideal.raw_distance - distance) < 3 * C * TICK


def test_timestamps_wrap_at_40_bits_without_changing_the_distance():
    period = COUNTER * TICK  # ~17.2 s
    clk = Clock()
    t0 = period - 1.5e-3  # the counter wraps inside the exchange
    ex = sds_twr(clk, Clock(offset=3.0), t0, 4.0)
    assert ex.t_sf < ex.t_sp  # wrapped
    assert abs(ex.raw_distance - 4.0) < 3 * C * TICK


def test_schedules_produce_the_stated_measurement_counts():
    robot, anchors = list(range(12)), list(range(12, 20))
    bc = schedule_pairs(robot, anchors, "broadcast")
    assert len(bc) == 12 * 11 + 12 * 8  # two per robot pair, one per anchor-robot pair
    assert sum((j, i) in bc for j in robot for i in robot if i < j) == 66 and all(
        (i, j) in bc for i, j in bc if i in robot and j in robot
    )
    assert not any(r in anchors for r, _ in bc)  # anchors do not report
    pw = schedule_pairs(robot, anchors, "pairwise")
    assert len(pw) == 66 + 96
    assert cycle_duration(20, len(bc), "broadcast") == pytest.approx(0.060)  # 3 packets x 20 modules x 1 ms
    assert cycle_duration(20, len(pw), "pairwise") == pytest.approx(0.486)  # ~3 ms per pair
    with pytest.raises(ValueError, match="longer than"):
        UWBNetwork(12, default_anchors(), mode="pairwise", rate=15.0)
    with pytest.raises(ValueError, match="longer than"):
        UWBNetwork(12, np.zeros((11, 3)), mode="broadcast", rate=15.0)  # 23 modules: 69 ms > 66.7 ms
    with pytest.raises(ValueError, match="allowed"):
        schedule_pairs(robot, anchors, "gossip")


def test_network_offsets_noise_and_rejection_rate():
    anchors = default_anchors()
    noise = RangingNoise(sigma=0.03, nlos_probability=0.2, reject_nlos=0.9, reject_los=0.4)
    net = UWBNetwork(12, anchors, noise=noise, seed=1)
    assert np.allclose(net.offsets, net.offsets.T)
    rng = np.random.default_rng(2)
    robot = rng.uniform(-2, 2, (12, 3))
    exact = net.measure(0.0, robot, exact=True)
    pos = np.vstack([robot, anchors])
    assert len(exact) == len(net.pairs)
    assert max(abs(m.m - np.linalg.norm(pos[m.reporter] - pos[m.other])) for m in exact) < 0.01
    kept, errs = 0, []
    cycles = 200
    for k in range(cycles):
        for m in net.measure(k / 15.0, robot):
            kept += 1
            errs.append(m.m - np.linalg.norm(pos[m.reporter] - pos[m.other]) - net.offsets[m.reporter, m.other])
    rejected = 1 - kept / (cycles * len(net.pairs))
    assert rejected == pytest.approx(noise.rejection_rate, abs=0.02)  # 0.5 here; thesis 30-70 %
    errs = np.array(errs)
    assert np.median(errs) == pytest.approx(0.0, abs=0.01)  # LOS packets: offset removed, no bias
    assert 0.025 < np.percentile(errs, 75) - np.percentile(errs, 25) < 0.06  # ~1.35 sigma for the LOS part
    assert errs.max() > 0.3  # surviving NLOS packets read long
