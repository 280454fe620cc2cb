"""Mirror Descent Guided Policy Search (§6.3.3, Algs 2-3): building blocks.

Time-varying linear-Gaussian controllers, the KL-bounded LQR step with its dual variable
(:mod:`.lqr`), per-step dynamics fitting with a GMM prior (:mod:`.dynamics`), the MLP global
policy in JAX + optax (:mod:`.global_policy`), one MDGPS iteration in named steps with the
step-size rule (:mod:`.algorithm`), the SUPERball environment (:mod:`.superball_env`), and the
training loop with sequential local policies, checkpoints, ``--resume`` and the ``policy:FILE``
controller (:mod:`.train`, CLI :mod:`.cli`). Not yet: a learned policy that rolls, and Table
6.1's learned columns (see ``docs/notes/issue-6-progress.md``).
"""

from superball.learning.mdgps.dynamics import GMMPrior, fit_dynamics
from superball.learning.mdgps.lqr import (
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
