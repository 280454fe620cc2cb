# A 3-bar tensegrity prism (twist 150 deg, the prestressable angle).
# Units are SI: metres, kilograms, newtons, seconds. Schema: docs/robot-schema.md
name: prism-3bar
description: 3-bar prism, 0.3 m radius, 0.5 m high, one motor
defaults:
  rod: {mass: 0.5, end_mass_fraction: 0.5, radius: 0.01, cap_radius: 0.02, sensor_offset: 0.05}
  cable: {stiffness: 2000.0, damping: 5.0}
nodes:
  b0: [0.300000000, 0.000000000, 0.000000000]
  b1: [-0.150000000, 0.259807621, 0.000000000]
  b2: [-0.150000000, -0.259807621, 0.000000000]
  t0: [-0.259807621, 0.150000000, 0.500000000]
  t1: [-0.000000000, -0.300000000, 0.500000000]
  t2: [0.259807621, 0.150000000, 0.500000000]
rods:
  - {name: r0, nodes: [b0, t0]}
  - {name: r1, nodes: [b1, t1]}
  - {name: r2, nodes: [b2, t2]}
cables:  # pretensions are the prism's self-stress: 30 N in the triangles, 52.356 N verticals
  - {name: b0b1, ends: [b0, b1], pretension: 30.0}
  - {name: b1b2, ends: [b1, b2], pretension: 30.0}
  - {name: b2b0, ends: [b2, b0], pretension: 30.0}
  - {name: t0t1, ends: [t0, t1], pretension: 30.0}
  - {name: t1t2, ends: [t1, t2], pretension: 30.0}
  - {name: t2t0, ends: [t2, t0], pretension: 30.0}
  - {name: b0t2, ends: [b0, t2], pretension: 52.356, motor: {max_speed: 0.1, stroke: 0.15, max_tension: 200.0, node: b0}}
  - {name: b1t0, ends: [b1, t0], pretension: 52.356}
  - {name: b2t1, ends: [b2, t1], pretension: 52.356}
