"""DWM1000 ultra-wideband ranging (§5.1.1–5.1.2): clocks, symmetric double-sided two-way ranging,
pair offsets, noise, non-line-of-sight packets and their rejection, pairwise and broadcast schedules.

Timestamps are what the modules report: local clock ticks of 15.65 ps on a 40-bit counter, each
module's clock running with its own offset and drift (ppm). From the six timestamps of a
poll/response/final exchange module j computes (Eqs 5.1–5.7)

    a = t_SF - t_SP,  b = t_RF - t_RP,  c = t_RF - t_SR,  d = t_SF - t_RR,
    m_ji = C/2 (c - d b / a)  =  ||N_j - N_i|| + o_ji + noise,

where the clock drifts cancel to first order (the estimate is the true time of flight times
j's clock rate, an error of drift x 3 ns) and o_ji = o_ij is the pair's antenna-delay offset.
A non-line-of-sight packet arrives late (a positive range bias); the signal-power test rejects
most of them and some good ones, 30-70 % of all packets in the thesis's setup.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from superball.choices import UWB_RANGING
from superball.errors import UserError

C = 299_792_458.0  # speed of light [m/s]
TICK = 1.0 / (128 * 499.2e6)  # DWM1000 timestamp resolution: 15.65 ps
COUNTER = 2**40  # timestamp counter wraps here (ticks)


@dataclass(frozen=True)
class Clock:
    """A module's clock: local time = (true time + offset) (1 + drift_ppm 1e-6), in 15.65 ps ticks mod 2^40.

    Attributes: offset [s]; drift_ppm [ppm].
    """

    offset: float = 0.0
    drift_ppm: float = 0.0

    def ticks(self, t: float) -> int:
        """Timestamp (integer ticks, wrapped at 2^40) of true time ``t`` [s]."""
        local = (t + self.offset) * (1.0 + self.drift_ppm * 1e-6)
        return int(math.floor(local / TICK)) % COUNTER


def tick_diff(later: int, earlier: int) -> int:
    """Difference of two 40-bit timestamps (ticks), correct across one counter wrap."""
    return (later - earlier) % COUNTER


@dataclass(frozen=True)
class Exchange:
    """The six timestamps of one poll/response/final exchange (ticks) and the distance module j computes."""

    t_sp: int
    t_rp: int
    t_sr: int
    t_rr: int
    t_sf: int
    t_rf: int

    @property
    def abcd(self) -> tuple[int, int, int, int]:
        a = tick_diff(self.t_sf, self.t_sp)
        b = tick_diff(self.t_rf, self.t_rp)
        c = tick_diff(self.t_rf, self.t_sr)
        d = tick_diff(self.t_sf, self.t_rr)
        return a, b, c, d

    @property
    def raw_distance(self) -> float:
        """m_ji = C/2 (c - d b / a) [m] (Eq. 5.6 before the offset is removed)."""
        a, b, c, d = self.abcd
        return 0.5 * C * (c - d * b / a) * TICK


def sds_twr(clock_i: Clock, clock_j: Clock, t0: float, distance: float, reply: float = 1e-3,
            final_delay: float = 1e-3, delay_error: float = 0.0) -> Exchange:  # fmt: skip
    """Simulate one exchange: module i polls at true time ``t0`` [s]; the modules are ``distance`` [m]
    apart; j replies after ``reply`` [s], i sends the final ``final_delay`` [s] after the response.
    ``delay_error`` [s] is added to the time of flight (antenna delays + NLOS excess path)."""
    tof = distance / C + delay_error
    t_rp = t0 + tof
    t_sr = t_rp + reply
    t_rr = t_sr + tof
    t_sf = t_rr + final_delay
    t_rf = t_sf + tof
    return Exchange(clock_i.ticks(t0), clock_j.ticks(t_rp), clock_j.ticks(t_sr), clock_i.ticks(t_rr),
                    clock_i.ticks(t_sf), clock_j.ticks(t_rf))  # fmt: skip


@dataclass(frozen=True)
class RangingNoise:
    """Measurement errors (all SI).

    Attributes:
        sigma: white range noise [m] (3 cm, [release]).
        nlos_probability: share of packets that travel a non-line-of-sight path.
        nlos_bias: mean excess path of a non-line-of-sight packet [m] (exponential).
        reject_nlos / reject_los: probability that the signal-power test rejects a NLOS / LOS packet.
        offset_mean / offset_std: antenna-delay pair offsets o_ij [m] ([release]: raw ~3.8 m).
        offset_model: ``module``: o_ij = d_i + d_j + e_ij with one antenna delay d per device
            (std offset_std / sqrt 2, so o_ij still spreads by offset_std) and a small pair term e_ij
            (std ``pair_std``: antenna orientation, board differences); ``pair``: every o_ij drawn
            independently (the thesis's per-pair model taken literally).
    """

    sigma: float = 0.03
    nlos_probability: float = 0.2
    nlos_bias: float = 0.3
    reject_nlos: float = 0.9
    reject_los: float = 0.4
    offset_mean: float = 3.8
    offset_std: float = 0.1
    offset_model: str = "module"
    pair_std: float = 0.005

    @property
    def rejection_rate(self) -> float:
        """Expected share of rejected packets."""
        p = self.nlos_probability
        return p * self.reject_nlos + (1 - p) * self.reject_los


@dataclass(frozen=True)
class Measurement:
    """One reported range: time [s], reporting module, other module, raw distance m [m]."""

    t: float
    reporter: int
    other: int
    m: float


def schedule_pairs(robot: list[int], anchors: list[int], mode: str) -> list[tuple[int, int]]:
    """(reporter, other) measurements one ranging cycle produces.

    ``broadcast``: every robot module reports every other module it heard, so two measurements
    per robot pair (one each way) and one per anchor-robot pair (anchors do not report; §5.1.2).
    ``pairwise``: one bidirectional exchange per unordered pair involving a robot module, reported
    by the responder (a robot module when there is one)."""
    if mode == "broadcast":
        out = [(j, i) for j in robot for i in robot if i != j]
        out += [(j, a) for j in robot for a in anchors]
        return out
    if mode == "pairwise":
        out = [(j, i) for k, j in enumerate(robot) for i in robot[k + 1 :]]
        out += [(j, a) for j in robot for a in anchors]
        return out
    raise UserError(f"ranging mode = {mode!r}: allowed {', '.join(UWB_RANGING)}")


def cycle_duration(n_modules: int, n_pairs: int, mode: str, slot: float = 1e-3, pair_time: float = 3e-3) -> float:
    """Time one cycle takes [s]: broadcast = 3 packets per module in 1 ms slots; pairwise = ~3 ms per pair."""
    return 3 * n_modules * slot if mode == "broadcast" else n_pairs * pair_time


@dataclass
class UWBNetwork:
    """Ranging between the robot's end-cap modules and fixed anchors.

    Args:
        n_robot: modules on the robot (one per end cap); anchors: (n_anchors, 3) positions [m].
        mode: ``broadcast`` (15 Hz cycle, 1 ms slots) or ``pairwise``.
        rate: cycle rate [Hz]; noise: error model; seed: the hardware (clocks, pair offsets) and,
        unless ``noise_seed`` is given, the noise; noise_seed: the per-run noise and packet losses.
    """

    n_robot: int
    anchors: np.ndarray
    mode: str = "broadcast"
    rate: float = 15.0
    noise: RangingNoise = field(default_factory=RangingNoise)
    seed: int = 0
    clock_drift_ppm: float = 20.0
    noise_seed: int | None = None

    def __post_init__(self):
        self.anchors = np.asarray(self.anchors, float).reshape(-1, 3)
        n = self.n_robot + len(self.anchors)
        rng = np.random.default_rng(self.seed)
        self._rng = rng
        self.clocks = [
            Clock(float(rng.uniform(0, 1e3)), float(rng.uniform(-1, 1) * self.clock_drift_ppm)) for _ in range(n)
        ]
        nz = self.noise
        if nz.offset_model == "pair":
            off = rng.normal(nz.offset_mean, nz.offset_std, (n, n))
        elif nz.offset_model == "module":
            d = rng.normal(nz.offset_mean / 2, nz.offset_std / np.sqrt(2), n)
            off = d[:, None] + d[None, :] + rng.normal(0.0, nz.pair_std, (n, n))
        else:
            raise UserError(f"offset_model = {nz.offset_model!r}: allowed 'module', 'pair'")
        self.offsets = np.triu(off, 1) + np.triu(off, 1).T  # o_ij = o_ji
        self.robot_ids = list(range(self.n_robot))
        self.anchor_ids = list(range(self.n_robot, n))
        if self.noise_seed is not None:
            self._rng = np.random.default_rng(self.noise_seed)
        self.pairs = schedule_pairs(self.robot_ids, self.anchor_ids, self.mode)
        dur = cycle_duration(n, len(self.pairs), self.mode)
        if dur > 1.0 / self.rate:
            raise UserError(
                f"{self.mode} ranging of {n} modules takes {dur * 1e3:.0f} ms per cycle, longer than the "
                f"{1e3 / self.rate:.0f} ms of {self.rate:g} Hz; lower the rate or use broadcast ranging"
            )

    def measure(self, t: float, robot_positions: np.ndarray, exact: bool = False) -> list[Measurement]:
        """One cycle at true time ``t`` [s] for robot module positions (n_robot, 3) [m].

        Every scheduled pair is ranged by timestamps (clocks, drift, 15.65 ps ticks); then the
        pair offset, the noise and NLOS bias are applied and the signal-power test drops packets.
        ``exact`` skips offsets, noise, NLOS and rejection (for tests)."""
        pos = np.vstack([np.asarray(robot_positions, float), self.anchors])
        out = []
        nz = self.noise
        for k, (j, i) in enumerate(self.pairs):
            dist = float(np.linalg.norm(pos[j] - pos[i]))
            excess, nlos = 0.0, False
            if not exact:
                nlos = self._rng.random() < nz.nlos_probability
                excess = (self.offsets[i, j] + (self._rng.exponential(nz.nlos_bias) if nlos else 0.0)) / C
                if self._rng.random() < (nz.reject_nlos if nlos else nz.reject_los):
                    continue
            ex = sds_twr(self.clocks[i], self.clocks[j], t + k * 1e-3, dist, delay_error=excess)
            m = ex.raw_distance + (0.0 if exact else float(self._rng.normal(0.0, nz.sigma)))
            out.append(Measurement(t, j, i, m))
        return out


def default_anchors() -> np.ndarray:
    """Eight anchors over ~91 m^2 (a 9.5 m x 9.6 m rectangle) at several heights [m] (§5.3)."""
    x, y = 4.75, 4.8
    return np.array([[-x, -y, 0.2], [x, -y, 1.5], [x, y, 0.2], [-x, y, 1.5],
                     [0.0, -y, 2.5], [x, 0.0, 0.8], [0.0, y, 2.5], [-x, 0.0, 0.8]])  # fmt: skip
