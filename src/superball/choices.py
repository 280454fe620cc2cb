"""Named choices that the library accepts and the command line offers, kept where importing them is cheap.

The command line imports this module (not the heavy modules that use the names) to build its parser,
so ``--help`` stays fast and the lists cannot drift apart.
"""

from __future__ import annotations

#: filter settings of §5.3 (``superball estimate --setting``)
TRACKER_SETTINGS = ("full", "no_imu", "constant_offsets", "four_anchors")
#: recording scenarios (``superball record --scenario``)
RECORD_SCENARIOS = ("global", "local", "calibration")
#: controllers of the reality-gap check (``superball mdgps reality-gap --controllers``)
GAP_CONTROLLERS = ("policy", "open_loop", "stepwise", "policy_nominal")
