# Physical plausibility bounds, read by plant.plausibility.load_plausibility.
#
# A value outside these bounds is not a measurement of this hand: on the hardware ports it is a
# fault of its stream (held, as for NaN); in a demonstrations file it is refused, naming the
# trial, the array and the index; training refuses normalisation statistics outside them.
# They are wide on purpose: they catch a wrong unit, a corrupt frame or a sensor gone wild,
# never a hard squeeze.
#
# Joint angles: each joint's limits (plant/allegro_figures.py, the public figures) widened by
# joint_margin on both sides (encoder offsets, contact pushing a finger past its stop, synthetic
# test trajectories). Wide enough for any real posture, narrow enough to catch a wrong unit
# (degrees) or a corrupt frame.
joint_margin: 1.0           # rad
# Joint speeds: the hand's velocity limit is 7 rad/s (allegro_figures.VELOCITY_LIMIT); impacts
# in simulation reach a few times that for a tick.
joint_speed_max: 100.0      # rad/s, |v| per joint
# Taxel forces: the uSkin range is about 3 N normal per taxel; a simulated impact spikes higher.
taxel_force_max: 500.0      # N, |s1|, |s2|, |f_n| per taxel
# Total normal force on one finger or the palm (finger_force in a demonstrations file).
finger_force_max: 5000.0    # N
# Object pose: quaternion entries lie in [-1, 1] (1e-3 of rounding allowed); the position is
# bounded loosely, since an object dropped off the desk falls freely for the rest of an episode.
position_max: 10000.0       # m, |x|, |y|, |z| of the object in the world
# What each label means physically. A catalog or families entry whose label contradicts its
# physics (a 'light' object of 5 kg) is loaded with a LabelContradictionWarning. The ranges are
# wider than the paper's objects (light about 40 g, heavy about 100 g; plant/data/objects.yaml).
labels:
  light: {mass: [0.0, 0.3]}                                        # kg
  heavy: {mass: [0.05, 5.0]}
  hard: {hydroelastic_modulus: [1.0e6, 1.0e12], point_stiffness: [5.0e3, 1.0e9]}   # Pa, N/m
  soft: {hydroelastic_modulus: [0.0, 1.0e6], point_stiffness: [0.0, 5.0e3]}
  non_slippery: {friction: [0.5, 3.0]}
  slippery: {friction: [0.0, 0.6]}
