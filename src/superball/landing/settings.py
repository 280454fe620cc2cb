"""The settings of a drop test, one class that is also the options of ``superball landing``: one definition of each
field, its unit, bounds and default. Kept apart from :mod:`superball.landing.drop` (which imports MuJoCo and SciPy),
so that the command line reads it cheaply.
"""

from __future__ import annotations

from dataclasses import dataclass

from superball.choices import INTEGRATORS
from superball.errors import UserError
from superball.settings import MAX_IMPACT_SPEED, MIN_PHYSICS_DT, Checked, check, opt
from superball.thesis import SAFE_G


@dataclass(frozen=True)
class DropConfig(Checked):
    """Numerical and physical settings of one drop; each field is also the ``superball landing`` option of the
    same name (``gravity_scale`` is ``--gravity-scale``).

    Attributes:
        speed: impact speed [m/s] (thesis: 15; 11.4 = Titan terminal velocity in the cross-check).
        physics_dt: MuJoCo step [s].
        integrator: MuJoCo integrator; ``Euler`` (semi-implicit) keeps ``qacc`` equal to the
            acceleration of each recorded state.
        contact_timeconst: contact time constant [s] (hard surface: small; >= 2 physics_dt).
        contact_dampratio: contact damping ratio.
        friction: ground sliding friction coefficient.
        gravity_scale: multiple of 9.81 m/s^2.
        max_duration: longest simulated time [s].
        after_rebound: time to keep simulating once the payload moves up [s].
        cfc: SAE J211 channel frequency class of the acceleration filter [Hz] (0: unfiltered).
        g_limit: safe peak G load (thesis 25 G).
    """

    speed: float = opt(
        15.0,
        "impact speed [m/s] (at most 100: beyond any landing a tensegrity survives)",
        above=0,
        maximum=MAX_IMPACT_SPEED,
    )
    physics_dt: float = opt(2.5e-4, "MuJoCo step [s]", minimum=MIN_PHYSICS_DT, maximum=1e-3)
    integrator: str = opt(
        "Euler", "MuJoCo integrator (Euler keeps qacc equal to each recorded state's acceleration)",
        choices=INTEGRATORS,
    )  # fmt: skip
    contact_timeconst: float = opt(1e-3, "ground contact time constant [s], >= 2 x physics-dt", above=0)
    contact_dampratio: float = opt(1.0, "ground contact damping ratio", above=0)
    friction: float = opt(1.0, "ground friction coefficient", minimum=0)
    gravity_scale: float = opt(1.0, "gravity as a multiple of 9.81 m/s^2", flag="--gravity-scale", minimum=0)
    max_duration: float = opt(0.6, "longest simulated time per drop [s]", above=0, maximum=1e6)
    after_rebound: float = opt(0.05, "time simulated once the payload moves up again [s]", minimum=0)
    cfc: float = opt(60.0, "SAE J211 channel frequency class of the acceleration filter [Hz], 0 = raw", minimum=0)
    g_limit: float = opt(SAFE_G, "safe peak G load", above=0)

    def __post_init__(self):
        check(self)
        if self.contact_timeconst < 2 * self.physics_dt:
            raise UserError(f"--contact-timeconst {self.contact_timeconst:g}: must be >= 2 x --physics-dt "
                            f"({2 * self.physics_dt:g} s); MuJoCo's contact is unstable below")  # fmt: skip
        if not (self.cfc == 0 or self.cfc * 2.0775 * 2 < 1 / self.physics_dt):
            raise UserError(f"--cfc {self.cfc:g}: must be 0 or below the Nyquist frequency of --physics-dt "
                            f"{self.physics_dt:g} s (cfc < {1 / (4.155 * self.physics_dt):g})")  # fmt: skip
