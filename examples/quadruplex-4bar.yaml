# A 4-bar tensegrity prism (quadruplex): squares of radius 0.35 m, 0.6 m apart, twisted by
# -135 deg (90 + 180/4, the prestressable angle). Units are SI. Schema: docs/robot-schema.md
name: quadruplex-4bar
description: 4-bar prism, 0.35 m radius, 0.6 m high, two motors
defaults:
  rod: {mass: 0.6, end_mass_fraction: 0.5, radius: 0.01, cap_radius: 0.02, sensor_offset: 0.05}
  cable: {stiffness: 2000.0, damping: 5.0}
nodes:
  b0: [0.35, 0.0, 0.0]
  b1: [0.0, 0.35, 0.0]
  b2: [-0.35, 0.0, 0.0]
  b3: [0.0, -0.35, 0.0]
  t0: [-0.247487373, -0.247487373, 0.6]
  t1: [0.247487373, -0.247487373, 0.6]
  t2: [0.247487373, 0.247487373, 0.6]
  t3: [-0.247487373, 0.247487373, 0.6]
rods:
  - {name: r0, nodes: [b0, t0]}
  - {name: r1, nodes: [b1, t1]}
  - {name: r2, nodes: [b2, t2]}
  - {name: r3, nodes: [b3, t3]}
cables:  # pretensions are the self-stress: 30 N in the squares, 56.32 N in the verticals
  - {name: b0b1, ends: [b0, b1], pretension: 30.0}
  - {name: b1b2, ends: [b1, b2], pretension: 30.0}
  - {name: b2b3, ends: [b2, b3], pretension: 30.0}
  - {name: b3b0, ends: [b3, b0], pretension: 30.0}
  - {name: t0t1, ends: [t0, t1], pretension: 30.0}
  - {name: t1t2, ends: [t1, t2], pretension: 30.0}
  - {name: t2t3, ends: [t2, t3], pretension: 30.0}
  - {name: t3t0, ends: [t3, t0], pretension: 30.0}
  - {name: b0t1, ends: [b0, t1], pretension: 56.32, motor: {max_speed: 0.1, stroke: 0.2, max_tension: 200.0, safe_tension: 150.0}}
  - {name: b1t2, ends: [b1, t2], pretension: 56.32}
  - {name: b2t3, ends: [b2, t3], pretension: 56.32, motor: {max_speed: 0.1, stroke: 0.2, max_tension: 200.0, safe_tension: 150.0}}
  - {name: b3t0, ends: [b3, t0], pretension: 56.32}
