# Class families: how objects of each label class are drawn (`hybrid-ctrl draw-objects`).
# An object of class weight-softness-slipperiness (light-soft-slippery, ...) takes its mass
# from its weight label's range, its stiffness from its softness label's and its friction from
# its slipperiness label's (each uniform in [low, high]), and a shape
# from `shapes` (chosen with the given weights, each dimension uniform in its range). The
# ranges are those of the paper's objects (Table II): light about 40 g, heavy about 100 g,
# slippery friction about 0.3, non-slippery 0.8-1.0; soft objects compliant, hard ones rigid.
# Boxes are at least 5 cm along the hand and ellipsoids lower than they are long, so that
# they rest stably and the scripted demonstrator can pinch them.
# Copy this file, edit it and pass it with --families FILE.
light: {mass: [0.025, 0.05]}
heavy: {mass: [0.08, 0.12]}
hard: {hydroelastic_modulus: [5.0e6, 2.0e7], point_stiffness: [3.0e4, 8.0e4]}
soft: {hydroelastic_modulus: [3.0e4, 3.0e5], point_stiffness: [300, 800]}
non_slippery: {friction: [0.75, 1.0]}
slippery: {friction: [0.25, 0.4]}
shapes:
  cylinder: {weight: 0.5, radius: [0.018, 0.036], length: [0.09, 0.16]}
  box: {weight: 0.3, size: {low: [0.05, 0.08, 0.03], high: [0.07, 0.14, 0.065]}}
  ellipsoid: {weight: 0.2, semi_axes: {low: [0.03, 0.04, 0.024], high: [0.038, 0.055, 0.031]}}
