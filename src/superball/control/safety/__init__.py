"""Safety layer (§6.3.3): only motor commands whose static cable tensions stay below a limit reach the motors.

* :class:`SafetyModel` — the exact check: the spring-net equilibrium without gravity or ground
  for a vector of motor positions (:mod:`superball.physics.springnet`), max tension < 250 N by
  default (v1's safe limit).
* :func:`build_database` — safe motor-position vectors, built in parallel with the study executor
  (:func:`superball.parallel.run_tasks`, checkpointed, resumable), stored as ``.npy`` chunks plus
  a ``database.json`` manifest. Uniform samples of the motor box are almost all unsafe for v1
  (0.85 % of 2000 were safe), so each sample ``x`` defines a ray from the nominal posture: a
  batched bisection finds the largest safe scale ``t* x`` and the database keeps that boundary
  point and one uniform point ``u t* x`` inside, both checked exactly.
* :class:`SafeActionIndex` — the nearest safe action by L1 distance: faiss inverted-file index
  with the L1 metric (exact flat scan for small databases), with measured recall against exact
  search (``faiss.IndexFlat`` with ``METRIC_L1``).
* :class:`SafeController` (:class:`SafetyMode`) — wraps any controller: a command that passes the exact check goes
  through, otherwise the nearest safe database action is sent.
* :class:`DynamicFilter` — wraps any closed-loop controller: each command is simulated ahead from the state through
  ``mujoco.rollout`` with a few candidates, and the closest one predicted under the limit in every substep is sent.

The package holds one concern per module: :mod:`.check` (the exact check), :mod:`.database`, :mod:`.index`,
:mod:`.modes` (the modes and the ``[MODE:]DIR`` spec), :mod:`.layer` (the wrapper) and :mod:`.dynamic` (the filter).
"""

from superball.control.safety.check import WARM_RADIUS, SafetyModel, boundary_samples
from superball.control.safety.database import build_database, load_database, manifest_file
from superball.control.safety.dynamic import DynamicFilter
from superball.control.safety.index import INDEX_SETTINGS, SafeActionIndex, index_settings, index_tag
from superball.control.safety.layer import REACH_PERIOD, STOP_BISECTIONS, SafeController, safe_wrapper
from superball.control.safety.modes import SAFETY_MODES, SafetyMode, parse_safety

__all__ = [
    "INDEX_SETTINGS", "REACH_PERIOD", "SAFETY_MODES", "STOP_BISECTIONS", "WARM_RADIUS", "DynamicFilter", "SafeActionIndex",
    "SafeController", "SafetyMode", "SafetyModel", "boundary_samples", "build_database", "index_settings",
    "index_tag", "load_database", "manifest_file", "parse_safety", "safe_wrapper",
]  # fmt: skip
