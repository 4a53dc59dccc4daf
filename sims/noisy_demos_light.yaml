# As sims/noisy_demos.yaml with half the disturbance (0.01 rad) and pose seed 1: more trials of the
# objects whose grip the larger disturbance breaks (the plastic tube).
#   hybrid-ctrl collect --objects train --trials 10 --scenario sims/noisy_demos_light.yaml --seed 1 --controller scripted --out noisy_light.h5 --workers 2
station:
  skin_layout: paper-384
  object: potato_chip_cylinder
  contact_model: hydroelastic_with_fallback
  time_step: 0.005
  hand_height: 0.13
  object_position: [0.10, 0.0]
  skin: {rate: 100.0}
randomization: {enabled: true, position_range: 0.01, cylinder_yaw_range: 10.0, yaw_range: 30.0, seed: 1}
controller: scripted
control_period: 0.01
duration: 8.0
meshcat: false
recording: true
output_dir: runs/latest
scripted: {command_noise: 0.01, command_noise_time: 0.3}
