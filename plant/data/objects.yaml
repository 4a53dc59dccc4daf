# Object catalog: the paper's 8 training objects (Fig. 3) and its 16 untrained ones (Table II),
# as primitive shapes of realistic size. Labels in the paper's order are derived from the
# names: one of light/heavy, hard/soft, non_slippery/slippery.
#   light ~ 40 g, heavy ~ 100 g (Table II); slippery: friction 0.3, non-slippery: 0.8-1.0;
#   soft: hydroelastic modulus 5e4-3e5 Pa and point stiffness 300-800 N/m; hard: 1e7 Pa, 5e4 N/m.
# Cylinders lie across the hand (axis along world y); box size and ellipsoid semi-axes are
# [along the hand (x), across (y), up (z)] as placed on the desk.
# Copy this file, edit it and pass it with --catalog FILE.
objects:
  # ---------------------------------------------------------------- training objects
  plastic_tube:
    set: train
    labels: [light, soft, slippery]
    shape: {type: cylinder, radius: 0.020, length: 0.13}
    mass: 0.035
    friction: 0.3
    hydroelastic_modulus: 1.5e5
    point_stiffness: 600
    colour: [0.85, 0.85, 0.95, 1.0]
    description: squeezable plastic tube
  sponge:
    set: train
    labels: [light, soft, non_slippery]
    shape: {type: box, size: [0.060, 0.095, 0.035]}
    mass: 0.030
    friction: 1.0
    hydroelastic_modulus: 5.0e4
    point_stiffness: 300
    colour: [0.95, 0.85, 0.2, 1.0]
    description: kitchen sponge
  mayonnaise:
    set: train
    labels: [heavy, soft, slippery]
    shape: {type: cylinder, radius: 0.027, length: 0.13}
    mass: 0.100
    friction: 0.3
    hydroelastic_modulus: 2.0e5
    point_stiffness: 800
    colour: [0.95, 0.95, 0.8, 1.0]
    description: squeeze bottle of mayonnaise
  kitchen_paper:
    set: train
    labels: [heavy, soft, non_slippery]
    shape: {type: cylinder, radius: 0.030, length: 0.11}
    mass: 0.100
    friction: 0.9
    hydroelastic_modulus: 1.0e5
    point_stiffness: 500
    colour: [1.0, 1.0, 1.0, 1.0]
    description: small roll of kitchen paper
  potato_chip_cylinder:
    set: train
    labels: [light, hard, slippery]
    shape: {type: cylinder, radius: 0.030, length: 0.12}
    mass: 0.040
    friction: 0.3
    hydroelastic_modulus: 1.0e7
    point_stiffness: 5.0e4
    colour: [0.8, 0.1, 0.1, 1.0]
    description: potato chip cylinder (the paper's test object for the model comparison)
  mango_replica:
    set: train
    labels: [light, hard, non_slippery]
    shape: {type: ellipsoid, semi_axes: [0.032, 0.045, 0.030]}
    mass: 0.040
    friction: 0.8
    hydroelastic_modulus: 1.0e7
    point_stiffness: 5.0e4
    colour: [0.95, 0.7, 0.1, 1.0]
    description: plastic replica of a mango
  saran_wrap:
    set: train
    labels: [heavy, hard, slippery]
    shape: {type: box, size: [0.045, 0.15, 0.045]}
    mass: 0.100
    friction: 0.3
    hydroelastic_modulus: 1.0e7
    point_stiffness: 5.0e4
    colour: [0.3, 0.5, 0.9, 1.0]
    description: boxed roll of saran wrap
  purse:
    set: train
    labels: [heavy, hard, non_slippery]
    shape: {type: box, size: [0.060, 0.100, 0.030]}
    mass: 0.100
    friction: 0.8
    hydroelastic_modulus: 1.0e7
    point_stiffness: 5.0e4
    colour: [0.45, 0.25, 0.15, 1.0]
    description: stiff coin purse
  # ---------------------------------------------------------------- untrained (Table II)
  plastic_beaker:
    set: untrained
    labels: [light, soft, slippery]
    shape: {type: cylinder, radius: 0.030, length: 0.09}
    mass: 0.035
    friction: 0.3
    hydroelastic_modulus: 3.0e5
    point_stiffness: 800
    colour: [0.8, 0.9, 1.0, 1.0]
  pet_bottle_soft:
    set: untrained
    labels: [light, soft, slippery]
    shape: {type: cylinder, radius: 0.032, length: 0.15}
    mass: 0.040
    friction: 0.3
    hydroelastic_modulus: 2.0e5
    point_stiffness: 700
    colour: [0.7, 0.9, 0.9, 1.0]
    description: thin-walled PET bottle
  paper_scroll:
    set: untrained
    labels: [light, soft, non_slippery]
    shape: {type: cylinder, radius: 0.020, length: 0.15}
    mass: 0.040
    friction: 0.9
    hydroelastic_modulus: 1.5e5
    point_stiffness: 600
    colour: [0.95, 0.9, 0.75, 1.0]
  sponge_large:
    set: untrained
    labels: [light, soft, non_slippery]
    shape: {type: box, size: [0.070, 0.110, 0.045]}
    mass: 0.025
    friction: 1.0
    hydroelastic_modulus: 4.0e4
    point_stiffness: 300
    colour: [0.3, 0.8, 0.3, 1.0]
    description: the untrained sponge of Table II
  water_bottle:
    set: untrained
    labels: [heavy, soft, slippery]
    shape: {type: cylinder, radius: 0.030, length: 0.14}
    mass: 0.100
    friction: 0.3
    hydroelastic_modulus: 3.0e5
    point_stiffness: 800
    colour: [0.5, 0.7, 1.0, 1.0]
  stuffed_dice_toy:
    set: untrained
    labels: [heavy, soft, slippery]
    shape: {type: box, size: [0.065, 0.065, 0.065]}
    mass: 0.100
    friction: 0.35
    hydroelastic_modulus: 3.0e4
    point_stiffness: 300
    colour: [0.9, 0.3, 0.6, 1.0]
  stuffed_football_toy:
    set: untrained
    labels: [heavy, soft, non_slippery]
    shape: {type: ellipsoid, semi_axes: [0.035, 0.050, 0.035]}
    mass: 0.100
    friction: 0.9
    hydroelastic_modulus: 3.0e4
    point_stiffness: 300
    colour: [0.6, 0.35, 0.15, 1.0]
  stuffed_hamster_toy:
    set: untrained
    labels: [heavy, soft, non_slippery]
    shape: {type: ellipsoid, semi_axes: [0.030, 0.045, 0.030]}
    mass: 0.100
    friction: 0.9
    hydroelastic_modulus: 3.0e4
    point_stiffness: 300
    colour: [0.9, 0.75, 0.5, 1.0]
  canned_drink:
    set: untrained
    labels: [light, hard, slippery]
    shape: {type: cylinder, radius: 0.033, length: 0.12}
    mass: 0.040
    friction: 0.3
    hydroelastic_modulus: 1.0e7
    point_stiffness: 5.0e4
    colour: [0.7, 0.7, 0.75, 1.0]
    description: empty aluminium can
  pet_bottle_hard:
    set: untrained
    labels: [light, hard, slippery]
    shape: {type: cylinder, radius: 0.030, length: 0.15}
    mass: 0.040
    friction: 0.3
    hydroelastic_modulus: 1.0e7
    point_stiffness: 5.0e4
    colour: [0.6, 0.85, 0.8, 1.0]
    description: thick-walled PET bottle
  cup_noodle:
    set: untrained
    labels: [light, hard, non_slippery]
    shape: {type: cylinder, radius: 0.038, length: 0.09}
    mass: 0.040
    friction: 0.8
    hydroelastic_modulus: 1.0e7
    point_stiffness: 5.0e4
    colour: [0.95, 0.95, 0.95, 1.0]
  polystyrene_case:
    set: untrained
    labels: [light, hard, non_slippery]
    shape: {type: box, size: [0.060, 0.100, 0.035]}
    mass: 0.030
    friction: 0.8
    hydroelastic_modulus: 1.0e7
    point_stiffness: 5.0e4
    colour: [0.9, 0.9, 0.85, 1.0]
  snack_package:
    set: untrained
    labels: [heavy, hard, slippery]
    shape: {type: box, size: [0.050, 0.120, 0.040]}
    mass: 0.100
    friction: 0.3
    hydroelastic_modulus: 1.0e7
    point_stiffness: 5.0e4
    colour: [0.95, 0.4, 0.1, 1.0]
  cleaning_brush_case:
    set: untrained
    labels: [heavy, hard, slippery]
    shape: {type: cylinder, radius: 0.022, length: 0.16}
    mass: 0.100
    friction: 0.3
    hydroelastic_modulus: 1.0e7
    point_stiffness: 5.0e4
    colour: [0.2, 0.6, 0.4, 1.0]
  cork_block:
    set: untrained
    labels: [heavy, hard, non_slippery]
    shape: {type: box, size: [0.050, 0.090, 0.040]}
    mass: 0.100
    friction: 0.9
    hydroelastic_modulus: 1.0e7
    point_stiffness: 5.0e4
    colour: [0.75, 0.55, 0.35, 1.0]
  bottle_case:
    set: untrained
    labels: [heavy, hard, non_slippery]
    shape: {type: cylinder, radius: 0.028, length: 0.12}
    mass: 0.100
    friction: 0.8
    hydroelastic_modulus: 1.0e7
    point_stiffness: 5.0e4
    colour: [0.3, 0.3, 0.35, 1.0]
