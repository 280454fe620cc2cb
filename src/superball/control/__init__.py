"""Controllers: functions of (time, state) returning motor rest-length targets [m]."""

from superball.control.flop import FlopSequence, Hold, SineWaves, SingleFlop, make_controller

__all__ = ["FlopSequence", "Hold", "SingleFlop", "SineWaves", "make_controller"]
