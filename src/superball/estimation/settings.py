"""The settings of the state estimator, one class that is also the options of ``superball estimate``: one
definition of each field, its unit, bounds and default. Kept apart from :mod:`superball.estimation.tracker`
(NumPy, JAX), so that the command line reads it cheaply.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from superball.choices import SPRING_BACKENDS, TRACKER_INITS, TRACKER_SETTINGS
from superball.errors import UserError
from superball.settings import Checked, check, opt
from superball.thesis import UKF_ALPHA, UKF_BETA, UKF_KAPPA


@dataclass(frozen=True)
class UKFParams(Checked):
    """Sigma-point spread alpha, prior-knowledge beta and secondary scaling kappa (thesis: 0.0139, 2, 0)."""

    alpha: float = opt(UKF_ALPHA, "UKF sigma-point spread (thesis)", above=0, maximum=1)
    beta: float = opt(UKF_BETA, "UKF prior-distribution parameter (thesis)", minimum=0)
    kappa: float = opt(UKF_KAPPA, "UKF secondary scaling (thesis)")


@dataclass(frozen=True)
class FilterSettings(UKFParams):
    """Filter options (SI); each field is also the ``superball estimate`` option of the same name (the
    switches are ``--no-imu``, ``--constant-offsets``, ``--no-robot-ranges``, ``--per-message``).

    Attributes:
        alpha / beta / kappa: the UKF's sigma-point parameters (:class:`UKFParams`, also as :attr:`ukf`).
        use_imu: fuse the IMU strut axes; anchors: anchor indices used (None = all);
        constant_offsets: replace every calibrated offset by their median; robot_ranges: fuse
            end-cap-to-end-cap ranges.
        sigma_range: range noise std [m] (3 cm, [release]); sigma_axis: strut-axis noise std (unit vector
            components, ~rad).
        q_pos / q_vel: process noise std per second^0.5 of positions [m] and velocities [m/s]
            (covariance q^2 dt I per prediction of dt seconds).
        gate: drop scalars whose |innovation| exceeds gate x predicted std (None or <= 0: no gating; kept as None).
        internal_dt: spring-mass step [s]; backend: ``jax`` or ``numpy``, the array backend of the spring-mass model
            and of the Madgwick filter of the IMUs.
        init: ``rigid`` (a rigid fit of the robot to the first message's anchor ranges) or ``design``
            (the design shape at ``init_position`` [m], a poor start).
        init_std: initial position std [m] (velocity std 0.5 m/s).
        per_cycle: update once per ranging cycle at the cycle's time (a fused message carries one or
            two cycles up to 0.1 s old); False = one update per message at its time.
        reinit_after / reinit_level: divergence monitor: when the median |innovation| of the anchor
            ranges stays above ``reinit_level`` [m] for ``reinit_after`` updates in a row (~1 s),
            the filter restarts from a rigid fit to the current ranges (0 = never).
    """

    use_imu: bool = opt(True, "fuse the IMU strut axes; --no-imu: ranges only", flag="--no-imu")
    anchors: tuple[int, ...] | None = opt(None, "anchor index the filter uses; repeatable (default: all)", metavar="I")
    constant_offsets: bool = opt(False, "replace every calibrated antenna offset by their median")
    robot_ranges: bool = opt(
        True, "fuse end-cap-to-end-cap ranges; --no-robot-ranges: anchor ranges only", flag="--no-robot-ranges"
    )
    sigma_range: float = opt(0.03, "range noise std of the filter [m]", above=0)
    sigma_axis: float = opt(0.05, "IMU strut-axis noise std (unit-vector components ~ rad)", above=0)
    q_pos: float = opt(0.02, "process noise of positions [m/sqrt(s)]: covariance q^2 dt per prediction", above=0)
    q_vel: float = opt(0.3, "process noise of velocities [m/s/sqrt(s)]", above=0)
    gate: float | None = opt(4.0, "drop a measurement whose innovation exceeds GATE predicted stds; <= 0 = no gating")
    internal_dt: float = opt(0.005, "spring-mass model step [s]", above=0, maximum=0.1)
    backend: str = opt(
        "jax", "array backend of the spring-mass model and the IMUs' Madgwick filter", choices=SPRING_BACKENDS
    )
    init: str = opt(
        "rigid",
        "initial state: rigid fit to the first anchor ranges, or the design shape at --init-position (a poor start)",
        choices=TRACKER_INITS,
    )
    init_position: tuple[float, float, float] = opt(
        (0.0, 0.0, 0.9), "centre of the design shape of --init design [m]", metavar=("X", "Y", "Z")
    )
    init_std: float = opt(0.3, "initial position std [m] (velocity std 0.5 m/s)", above=0)
    per_cycle: bool = opt(
        True,
        "one update per ranging cycle at its own time; --per-message: one per fused 10 Hz message",
        flag="--per-message",
    )
    reinit_after: int = opt(
        15, "restart from a rigid fit after this many updates in a row with bad anchor ranges; 0 = never", minimum=0
    )
    reinit_level: float = opt(0.15, "median |innovation| of the anchor ranges that counts as bad [m]", above=0)

    def __post_init__(self):
        check(self)
        if self.gate is not None and self.gate <= 0:
            object.__setattr__(self, "gate", None)
        if self.anchors is not None and (not self.anchors or min(self.anchors) < 0):
            raise UserError(f"--anchors {self.anchors}: anchor indices must be >= 0 (none given = all)")

    @property
    def ukf(self) -> UKFParams:
        """The UKF's sigma-point parameters."""
        return UKFParams(self.alpha, self.beta, self.kappa)

    def preset(self, name: str, n_anchors: int = 8) -> FilterSettings:
        """These settings in the configuration ``name`` of §5.3.3: full, no_imu, constant_offsets, four_anchors
        (every other of ``n_anchors`` anchors)."""
        if name == "full":
            return self
        if name == "no_imu":
            return replace(self, use_imu=False)
        if name == "constant_offsets":
            return replace(self, constant_offsets=True)
        if name == "four_anchors":
            return replace(self, anchors=tuple(range(0, n_anchors, 2)))
        raise UserError(f"filter setting {name!r}: allowed {', '.join(TRACKER_SETTINGS)}")

    @staticmethod
    def named(name: str, n_anchors: int = 8, **kw) -> FilterSettings:
        """The settings of §5.3.3 (:meth:`preset`) with the fields ``kw`` changed from their defaults."""
        return FilterSettings(**kw).preset(name, n_anchors)
