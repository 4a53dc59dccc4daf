# Contact-force limits per object-property class, read by safety_qp.limits.load_limits.
#
# A class key names one of each label pair in the paper's order:
#   (light | heavy) - (hard | soft) - (non_slippery | slippery)
# "default" applies when the labels are unknown (all zero, or a pair with neither set); it is the
# strictest row, with the stiffest contact so the force model predicts the largest force change.
#
# Fields (newtons, N/m):
#   finger_max         most normal force one finger may press with (sum over its taxels)
#   total_max          most normal force of the whole hand (sum over all taxels, palm included)
#   min_grip           soft minimum of the total normal force once the object is grasped
#                      (meaningful for heavy objects, 0 = none): 100 g needs sum(f) >= m g / mu,
#                      i.e. ~3.3 N at mu = 0.3 (slippery) and ~1.2 N at mu = 0.8, with margin
#   contact_stiffness  stiffness of the contact (skin in series with the object) along the
#                      normal, for the force model (write plain numbers: YAML reads 1.5e4 as a
#                      string). Matched to the simulator by commanded steps on held objects
#                      (benchmarks/safety_closed_loop.py, "force_model"): in the default
#                      hydroelastic sim the soft objects (1e5-3e5 Pa) press back far stiffer than
#                      their 300-800 N/m point stiffness: ~1100 N/m for the light ones (tube,
#                      sponge), ~1500-1700 N/m for the heavy ones, which the demonstrator squeezes
#                      deeper (mayonnaise, kitchen paper); the rows use 1200 and 1700, so the model
#                      over-predicts a force change (the safe side) rather than under;
#                      hard objects measure ~3500 N/m (the object gives way between the fingers),
#                      their 15000 over-predicts by 10-20 %, on the safe side
#   free_finger_speed, free_finger_ramp, contact_memory (optional): the safety filter's approach
#                      rules for this class (safety_qp/filter.py, steps 3c and 5b), replacing the
#                      scenario's safety keys of the same names. The soft rows: a finger the skin
#                      does not read slows from the joint rate at 0.35 of total_max to 0.05 rad/s
#                      at 0.5 of it, and a finger that stops reading is remembered for 0.2 s
#                      (sponge, 10 trials: largest total over its limit 2.03 -> 1.35, 10/10). The
#                      hard rows keep the scenario's: the same rules lost purse trials (5/10).
# heavy-hard-slippery is at 1.25 x its first 6 / 12 N, the scale `hybrid-ctrl tune-limits
#   --objects saran_wrap --trials 10 --scales 1.0,1.25,1.5,1.75,2.0,2.5` kept (success 0.5 at
#   1.0, 0.7 from 1.25 up; the target is not reached at any scale, docs/safety.md).
# taxel_max: the uSkin manual's absolute limit, never more than 3 N normal on one taxel.
# objects: per-object overrides of any field, keyed by the object's catalog name; they apply on
# top of the row that the object's labels select.

taxel_max: 3.0

default:
  {finger_max: 2.0, total_max: 4.0, min_grip: 0.0, contact_stiffness: 15000}

classes:
  light-hard-non_slippery:  {finger_max: 5.0, total_max: 10.0, min_grip: 0.0, contact_stiffness: 15000}
  light-hard-slippery:      {finger_max: 6.0, total_max: 12.0, min_grip: 0.0, contact_stiffness: 15000}
  light-soft-non_slippery:  {finger_max: 2.0, total_max: 4.0,  min_grip: 0.0, contact_stiffness: 1200,
                            free_finger_speed: 0.05, free_finger_ramp: 0.35, contact_memory: 0.2}
  light-soft-slippery:      {finger_max: 2.5, total_max: 5.0,  min_grip: 0.0, contact_stiffness: 1200,
                            free_finger_speed: 0.05, free_finger_ramp: 0.35, contact_memory: 0.2}
  heavy-hard-non_slippery:  {finger_max: 5.0, total_max: 10.0, min_grip: 1.8, contact_stiffness: 15000}
  heavy-hard-slippery:      {finger_max: 7.5, total_max: 15.0, min_grip: 4.0, contact_stiffness: 15000}
  heavy-soft-non_slippery:  {finger_max: 2.5, total_max: 5.0,  min_grip: 1.8, contact_stiffness: 1700,
                            free_finger_speed: 0.05, free_finger_ramp: 0.35, contact_memory: 0.2}
  heavy-soft-slippery:      {finger_max: 3.0, total_max: 6.0,  min_grip: 4.0, contact_stiffness: 1700,
                            free_finger_speed: 0.05, free_finger_ramp: 0.35, contact_memory: 0.2}

objects:
  sponge:       {total_max: 3.0, finger_max: 1.5}
  sponge_large: {total_max: 3.0, finger_max: 1.5}
  plastic_tube: {total_max: 4.5}
