# The shipped default scenario (what `hybrid-ctrl demo` runs): the hybrid controller, the shipped
# learned prior (learned_prior/data/gcn-compact.pt) behind the OSQP safety filter. Every key is
# optional; missing keys take the defaults documented in hybrid_ctrl/scenario.py.
station:
  skin_layout: paper-384
  object: potato_chip_cylinder
  contact_model: hydroelastic_with_fallback
  time_step: 0.005
  hand_height: 0.13
  object_position: [0.10, 0.0]
  skin: {rate: 100.0}
randomization: {enabled: true, position_range: 0.01, cylinder_yaw_range: 10.0, yaw_range: 30.0, seed: 0}
controller: policy
safety: {enabled: true}
control_period: 0.01
duration: 8.0
meshcat: false
recording: true
output_dir: runs/latest
