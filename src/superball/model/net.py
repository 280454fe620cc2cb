"""The net arrays of a tensegrity, built once from the :class:`~superball.model.Tensegrity` for every backend.

MuJoCo (:mod:`superball.physics.mujoco_sim`), the spring-net statics (:mod:`superball.physics.springnet`)
and the spring-mass process model (:mod:`superball.physics.springmass`) read the same arrays, so they
cannot disagree on which nodes a cable joins, its stiffness or its rest length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from superball.model.structure import Tensegrity


@dataclass(frozen=True)
class Net:
    """Cables and bars as arrays (cables in ``Tensegrity.cables`` order, bars in ``rods`` order).

    Attributes:
        ends: (n_cables, 2) indices of each cable's ends into the points: the nodes, then the payloads.
        stiffness: (n_cables,) [N/m]; damping: (n_cables,) [N s/m]; rest: (n_cables,) nominal rest lengths [m].
        motor_index: (n_motors,) indices of the actuated cables (``Tensegrity.motors`` order).
        bars: (n_rods, 2) node indices of each rod; bar_length: (n_rods,) [m].
        node_mass: (n_nodes,) each rod's mass split over its two end caps [kg]; cap_radius: (n_nodes,) [m].
    """

    ends: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray
    rest: np.ndarray
    motor_index: np.ndarray
    bars: np.ndarray
    bar_length: np.ndarray
    node_mass: np.ndarray
    cap_radius: np.ndarray

    @classmethod
    def of(cls, robot: Tensegrity) -> Net:
        """The arrays of ``robot``."""
        points = {n: i for i, n in enumerate([*robot.node_names, *(p.name for p in robot.payloads)])}
        bars = robot.rod_node_index.copy()
        mass, cap = np.zeros(robot.n_nodes), np.zeros(robot.n_nodes)
        for rod, (a, b) in zip(robot.rods, bars):
            mass[[a, b]] = rod.mass / 2
            cap[[a, b]] = rod.cap_radius
        return cls(
            ends=np.array([[points[e] for e in c.ends] for c in robot.cables]),
            stiffness=np.array([c.stiffness for c in robot.cables], float),
            damping=np.array([c.damping for c in robot.cables], float),
            rest=np.array([robot.cable_rest_length(c) for c in robot.cables], float),
            motor_index=np.array([k for k, c in enumerate(robot.cables) if c.actuated], dtype=int),
            bars=bars,
            bar_length=np.array([robot.rod_length(r) for r in robot.rods], float),
            node_mass=mass,
            cap_radius=cap,
        )
