# The state-feedback expert alone (hybrid_ctrl.expert.StateExpert), without the safety filter:
# what collect and DAgger label with, and the upper bound the learned prior is measured against.
#   (with sims/default.yaml and --controller expert: the same behind the filter)
#   hybrid-ctrl evaluate --scenario sims/expert.yaml --objects train --trials 10 --seed 5150 --workers 2
station:
  skin_layout: paper-384
  object: potato_chip_cylinder
  contact_model: hydroelastic_with_fallback
  time_step: 0.005
  hand_height: 0.13
  object_position: [0.10, 0.0]
  skin: {rate: 100.0}
randomization: {enabled: true, position_range: 0.01, cylinder_yaw_range: 10.0, yaw_range: 30.0, seed: 0}
controller: expert
safety: {enabled: false}
control_period: 0.01
duration: 8.0
meshcat: false
recording: true
output_dir: runs/latest
