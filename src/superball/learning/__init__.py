"""Learning and studies of ch. 6: the episode executor, open-loop policy classes, crater escape
(two-stage Monte Carlo and CMA-ES) and cooperative co-evolution."""

from superball.control.gaits import SineClusters, StepSignals, load_policy, save_policy
from superball.learning.executor import EpisodeJob, Outcome, evaluate

__all__ = ["EpisodeJob", "Outcome", "SineClusters", "StepSignals", "evaluate", "load_policy", "save_policy"]
