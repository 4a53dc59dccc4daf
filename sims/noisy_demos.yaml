# Demonstrations with noise injection (DART): the default scenario, with a Gauss-Markov
# disturbance of 0.02 rad std and 0.3 s correlation added to the demonstrator's command on its way
# to the hand; the recorded q_commanded is the undisturbed command (README, "Noise injection").
#   hybrid-ctrl collect --objects train --trials 10 --scenario sims/noisy_demos.yaml --controller scripted --out noisy.h5 --workers 2
station:
  skin_layout: paper-384
  object: potato_chip_cylinder
  contact_model: hydroelastic_with_fallback
  time_step: 0.005
  hand_height: 0.13
  object_position: [0.10, 0.0]
  skin: {rate: 100.0}
randomization: {enabled: true, position_range: 0.01, cylinder_yaw_range: 10.0, yaw_range: 30.0, seed: 0}
controller: scripted
control_period: 0.01
duration: 8.0
meshcat: false
recording: true
output_dir: runs/latest
scripted: {command_noise: 0.02, command_noise_time: 0.3}
