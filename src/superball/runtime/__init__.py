"""The robot runtime (thesis ch. 4, App. A.3): end-cap nodes, a plant, a controller and a recorder, each its own
process, over a Zenoh bus carrying ROS 2 messages, with link faults, watchdogs and the e-stop.

:mod:`.messages` (types, keys, attachment), :mod:`.bus` (sessions, publishers, link-modelled subscriptions),
:mod:`.plant` (the :class:`~superball.runtime.plant.Plant` Protocol a hardware driver implements; the simulated
plant), :mod:`.nodes` (the processes), :mod:`.supervisor` (start, run, stop). Needs ``superball[runtime]``.
"""
