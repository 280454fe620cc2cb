"""Controllers: ``reset(seed)``, then ``(t, state) -> motor rest-length targets [m]`` (:mod:`.base`).

:mod:`.registry` builds one from a spec such as ``roll`` or ``stepwise:move_time=2``;
:mod:`.episode` runs one closed loop on a simulator.
"""

from superball.control.base import Controller, open_loop_targets
from superball.control.flop import FlopSequence, Hold, SineWaves, SingleFlop
from superball.control.registry import make_controller

__all__ = ["Controller", "FlopSequence", "Hold", "SingleFlop", "SineWaves", "make_controller", "open_loop_targets"]
