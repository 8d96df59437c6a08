# Section 5.2 of the paper: the controller simulation (Figures 7-12).
# Table 1 vehicle; start [0.4 0 0.6 -0.1 -0.2 0.1], target [-0.1 0.5 0.3 0 0 0];
# a 15 % actuator fault on the attitude channels at 7 s; the arm moves between 17 and 21 s;
# bounded white noise |n| < 0.015 on the measured states from the start.
name: paper_controller
description: Section 5.2 of the paper - fault at 7 s, arm motion 17-21 s, noise |n| < 0.015
duration: 30.0          # s
dt: 0.001               # s, integration and control step (1 kHz)
seed: 1
plant:
  model: quadrotor      # Table 1 values are the defaults; see docs/model.md
initial_state:
  position: [0.4, 0.0, 0.6]       # m
  attitude: [-0.1, -0.2, 0.1]     # rad, roll pitch yaw
  velocity: [0.0, 0.0, 0.0]       # m/s
  attitude_rate: [0.0, 0.0, 0.0]  # rad/s
reference:
  position: [-0.1, 0.5, 0.3]      # m
  yaw: 0.0                        # rad
faults:                           # "15 % of the actuator failure ... into the attitude control channel"
  - {channel: roll, profile: step, schedule: [[7.0, 0.15]]}
  - {channel: pitch, profile: step, schedule: [[7.0, 0.15]]}
  - {channel: yaw, profile: step, schedule: [[7.0, 0.15]]}
arm:                              # "the robotic arm rotates between 17 and 21 s"; docs/profiles.md
  model: swinging_link
  start: 17.0
  stop: 21.0
noise:
  type: uniform
  bound: 0.015                    # on all twelve measured states
controller:
  type: anftsm                    # ANFTSM-FTC, eq. (17)-(26); gains: docs/method.md
observer:
  type: adaptive                  # the fault observer, eq. (7)-(10)
