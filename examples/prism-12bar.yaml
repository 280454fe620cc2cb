# A 12-bar tensegrity prism at its prestressable twist (90 + 180/12 deg), pretensions its self-stress.
# Written by superball robots --yaml. Units are SI. Schema: docs/robot-schema.md
schema: 1
name: prism-12bar
description: 12-bar prism, 0.35 m radius, 0.6 m high, passive (exact self-stress)
nodes:
  b0: [0.35, 0.0, 0.0]
  b1: [0.30310889132455354, 0.17499999999999996, 0.0]
  b2: [0.17500000000000002, 0.3031088913245535, 0.0]
  b3: [2.143131898507868e-17, 0.35, 0.0]
  b4: [-0.1749999999999999, 0.30310889132455354, 0.0]
  b5: [-0.30310889132455354, 0.17499999999999996, 0.0]
  b6: [-0.35, 4.286263797015736e-17, 0.0]
  b7: [-0.30310889132455354, -0.1749999999999999, 0.0]
  b8: [-0.17500000000000016, -0.30310889132455343, 0.0]
  b9: [-6.429395695523604e-17, -0.35, 0.0]
  b10: [0.17500000000000002, -0.3031088913245535, 0.0]
  b11: [0.30310889132455343, -0.17500000000000016, 0.0]
  t0: [-0.09058666578588229, -0.3380740392011739, 0.6]
  t1: [0.09058666578588218, -0.3380740392011739, 0.6]
  t2: [0.24748737341529156, -0.24748737341529167, 0.6]
  t3: [0.33807403920117385, -0.09058666578588231, 0.6]
  t4: [0.3380740392011739, 0.09058666578588216, 0.6]
  t5: [0.24748737341529164, 0.2474873734152916, 0.6]
  t6: [0.09058666578588233, 0.33807403920117385, 0.6]
  t7: [-0.09058666578588213, 0.3380740392011739, 0.6]
  t8: [-0.24748737341529148, 0.24748737341529176, 0.6]
  t9: [-0.33807403920117385, 0.09058666578588236, 0.6]
  t10: [-0.3380740392011739, -0.09058666578588227, 0.6]
  t11: [-0.24748737341529176, -0.24748737341529148, 0.6]
rods:
- name: r0
  nodes: [b0, t0]
  mass: 0.5
  end_mass_fraction: 0.5
  radius: 0.01
  cap_radius: 0.02
  sensor_offset: 0.05
- name: r1
  nodes: [b1, t1]
  mass: 0.5
  end_mass_fraction: 0.5
  radius: 0.01
  cap_radius: 0.02
  sensor_offset: 0.05
- name: r2
  nodes: [b2, t2]
  mass: 0.5
  end_mass_fraction: 0.5
  radius: 0.01
  cap_radius: 0.02
  sensor_offset: 0.05
- name: r3
  nodes: [b3, t3]
  mass: 0.5
  end_mass_fraction: 0.5
  radius: 0.01
  cap_radius: 0.02
  sensor_offset: 0.05
- name: r4
  nodes: [b4, t4]
  mass: 0.5
  end_mass_fraction: 0.5
  radius: 0.01
  cap_radius: 0.02
  sensor_offset: 0.05
- name: r5
  nodes: [b5, t5]
  mass: 0.5
  end_mass_fraction: 0.5
  radius: 0.01
  cap_radius: 0.02
  sensor_offset: 0.05
- name: r6
  nodes: [b6, t6]
  mass: 0.5
  end_mass_fraction: 0.5
  radius: 0.01
  cap_radius: 0.02
  sensor_offset: 0.05
- name: r7
  nodes: [b7, t7]
  mass: 0.5
  end_mass_fraction: 0.5
  radius: 0.01
  cap_radius: 0.02
  sensor_offset: 0.05
- name: r8
  nodes: [b8, t8]
  mass: 0.5
  end_mass_fraction: 0.5
  radius: 0.01
  cap_radius: 0.02
  sensor_offset: 0.05
- name: r9
  nodes: [b9, t9]
  mass: 0.5
  end_mass_fraction: 0.5
  radius: 0.01
  cap_radius: 0.02
  sensor_offset: 0.05
- name: r10
  nodes: [b10, t10]
  mass: 0.5
  end_mass_fraction: 0.5
  radius: 0.01
  cap_radius: 0.02
  sensor_offset: 0.05
- name: r11
  nodes: [b11, t11]
  mass: 0.5
  end_mass_fraction: 0.5
  radius: 0.01
  cap_radius: 0.02
  sensor_offset: 0.05
cables:
- name: b0b1
  ends: [b0, b1]
  stiffness: 2000.0
  damping: 5.0
  pretension: 29.999999999999996
- name: b1b2
  ends: [b1, b2]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.00000000000007
- name: b2b3
  ends: [b2, b3]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.00000000000005
- name: b3b4
  ends: [b3, b4]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.00000000000006
- name: b4b5
  ends: [b4, b5]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.00000000000008
- name: b5b6
  ends: [b5, b6]
  stiffness: 2000.0
  damping: 5.0
  pretension: 29.999999999999922
- name: b6b7
  ends: [b6, b7]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.00000000000004
- name: b7b8
  ends: [b7, b8]
  stiffness: 2000.0
  damping: 5.0
  pretension: 29.99999999999995
- name: b8b9
  ends: [b8, b9]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.00000000000008
- name: b9b10
  ends: [b9, b10]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.00000000000008
- name: b10b11
  ends: [b10, b11]
  stiffness: 2000.0
  damping: 5.0
  pretension: 29.999999999999993
- name: b11b0
  ends: [b11, b0]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.000000000000018
- name: t0t1
  ends: [t0, t1]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.00000000000006
- name: t1t2
  ends: [t1, t2]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.00000000000007
- name: t2t3
  ends: [t2, t3]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.00000000000004
- name: t3t4
  ends: [t3, t4]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.00000000000005
- name: t4t5
  ends: [t4, t5]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.00000000000004
- name: t5t6
  ends: [t5, t6]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.000000000000007
- name: t6t7
  ends: [t6, t7]
  stiffness: 2000.0
  damping: 5.0
  pretension: 29.999999999999996
- name: t7t8
  ends: [t7, t8]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.00000000000003
- name: t8t9
  ends: [t8, t9]
  stiffness: 2000.0
  damping: 5.0
  pretension: 29.999999999999996
- name: t9t10
  ends: [t9, t10]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.000000000000057
- name: t10t11
  ends: [t10, t11]
  stiffness: 2000.0
  damping: 5.0
  pretension: 29.99999999999997
- name: t11t0
  ends: [t11, t0]
  stiffness: 2000.0
  damping: 5.0
  pretension: 30.000000000000018
- name: b0t1
  ends: [b0, t1]
  stiffness: 2000.0
  damping: 5.0
  pretension: 63.07950283570038
- name: b1t2
  ends: [b1, t2]
  stiffness: 2000.0
  damping: 5.0
  pretension: 63.07950283570041
- name: b2t3
  ends: [b2, t3]
  stiffness: 2000.0
  damping: 5.0
  pretension: 63.07950283570043
- name: b3t4
  ends: [b3, t4]
  stiffness: 2000.0
  damping: 5.0
  pretension: 63.07950283570045
- name: b4t5
  ends: [b4, t5]
  stiffness: 2000.0
  damping: 5.0
  pretension: 63.07950283570045
- name: b5t6
  ends: [b5, t6]
  stiffness: 2000.0
  damping: 5.0
  pretension: 63.079502835700474
- name: b6t7
  ends: [b6, t7]
  stiffness: 2000.0
  damping: 5.0
  pretension: 63.07950283570045
- name: b7t8
  ends: [b7, t8]
  stiffness: 2000.0
  damping: 5.0
  pretension: 63.0795028357004
- name: b8t9
  ends: [b8, t9]
  stiffness: 2000.0
  damping: 5.0
  pretension: 63.079502835700424
- name: b9t10
  ends: [b9, t10]
  stiffness: 2000.0
  damping: 5.0
  pretension: 63.07950283570037
- name: b10t11
  ends: [b10, t11]
  stiffness: 2000.0
  damping: 5.0
  pretension: 63.07950283570036
- name: b11t0
  ends: [b11, t0]
  stiffness: 2000.0
  damping: 5.0
  pretension: 63.0795028357004
