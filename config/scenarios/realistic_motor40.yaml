# The paper's controller scenario (Section 5.2) on a vehicle closer to a real one: every rotor's
# lift lags its command with a 40 ms time constant (brushless motors of this size: 20-50 ms) and
# the body feels linear drag; the controller and the observer are told of the lag (nominal).
# docs/model.md, "On a real vehicle"; the measurements are in docs/method.md.
description: Section 5.2 with 40 ms motor lag and drag - fault at 7 s, arm motion 17-21 s
name: realistic_motor40
duration: 30.0          # s
dt: 0.001               # s, integration and control step (1 kHz)
seed: 1
plant:
  model: quadrotor
  motor_tau: 0.04                 # s, first-order lag of each rotor's lift
  drag: [0.1, 0.1, 0.1]           # N s/m, on the body-frame velocity
nominal:                          # what the controller and observer believe
  motor_tau: 0.04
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
