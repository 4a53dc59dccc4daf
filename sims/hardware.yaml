# Hardware mode: the scripted demonstrator (through the safety filter) drives the real hand over
# LCM, paced to the wall clock.
#
#   hybrid-ctrl simulate --scenario sims/hardware.yaml           # the controller
#   hybrid-ctrl emulate-hardware --scenario sims/hardware.yaml   # no hand: the sim station
#                                                                # behind the same channels
#
# lcm_url: memq:// (the default of HardwareConfig) only reaches systems in the same process, so
# two processes (controller and emulator, or controller and the hand's driver) need udpm://.
# On the real hand use the driver's multicast URL; the one below is LCM's default group with
# ttl=0 (this machine only). The emulator reads `station:` (the object and its pose),
# `hardware:` and `emulator:`; the controller reads `station:` for the object it plans for
# (no pose randomisation in hardware mode: the object is where station.object_position says).
station_type: hardware
station:
  skin_layout: paper-384
  object: sponge
  hand_height: 0.13
  object_position: [0.095, 0.0]
  object_yaw: 0.0
controller: scripted
control_period: 0.01
duration: 8.0
meshcat: false
recording: false
output_dir: runs/hardware
safety:
  enabled: true
  horizon: 1
hardware:
  lcm_url: udpm://239.255.76.67:7667?ttl=0
  status_channel: ALLEGRO_STATUS
  command_channel: ALLEGRO_COMMAND
  tactile_channel: SKIN_FRAME
  driver_joint_order: drake_example
  status_period: 0.003
  tactile_period: 0.01
  control_period: 0.01
  publish_period: 0.01
  publish_offset: 0.001
  hand_height: 0.13
  realtime_rate: 1.0
emulator:
  tactile_latency: 0.001
  faults: []
