"""Mirror Descent Guided Policy Search (§6.3.3, Algs 2-3): building blocks.

Done: time-varying linear-Gaussian controllers, the KL-bounded LQR step with its dual variable
(:mod:`.lqr`), per-step dynamics fitting with a GMM prior (:mod:`.dynamics`), the MLP global
policy in JAX + optax (:mod:`.global_policy`) and one MDGPS iteration in named steps with the
step-size rule (:mod:`.algorithm`), tested on a linear system. Not yet: the SUPERball
environment (96-D state, the bar-endpoint velocity cost, observations with noise and dropout),
sequential local policies over 6 faces, checkpoints, the CLI and Table 6.1's learned columns.
"""

from .dynamics import GMMPrior, fit_dynamics
from .lqr import (
    KLStep,
    LinearDynamics,
    LinearGaussianPolicy,
    QuadraticCost,
    expected_cost,
    forward,
    kl_bounded_update,
    lqr_backward,
    policy_kl,
)

__all__ = [
    "GMMPrior", "KLStep", "LinearDynamics", "LinearGaussianPolicy", "QuadraticCost", "expected_cost", "fit_dynamics",
    "forward", "kl_bounded_update", "lqr_backward", "policy_kl",
]  # fmt: skip
