# SUPERball with other parameters: the parametric icosahedron form.
# Any field of superball.model.robots.IcosahedronParams may be set (SI units);
# actuation: v1 (12 motors, the §6.1.1 pattern) or all (24 motors).
name: superball-2m
description: SUPERball v1 layout with 2 m struts and 150 N pretension
icosahedron:
  rod_length: 2.0
  rod_mass: 4.0
  pretension: 150.0
  actuation: v1
