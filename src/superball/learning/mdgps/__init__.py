"""Mirror Descent Guided Policy Search (§6.3.3, Algs 2-3): building blocks.

Done: time-varying linear-Gaussian controllers, the KL-bounded LQR step with its dual variable
(:mod:`.lqr`), and per-step dynamics fitting with a GMM prior (:mod:`.dynamics`). The global
policy (MLP), the sample collection on SUPERball and the training loop follow with issue 6.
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
