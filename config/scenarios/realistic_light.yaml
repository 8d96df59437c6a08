# Model error: the vehicle is lighter than the controller and the observer believe, by 15 % in
# mass and 25 % in inertia (they keep Table 1's values, the nominal model), with 20 ms motor lag
# and drag. docs/model.md, "On a real vehicle"; the measurements are in docs/method.md.
description: Section 5.2, vehicle lighter than modelled (mass -15 %, inertia -25 %), 20 ms motor lag
name: realistic_light
duration: 30.0          # s
dt: 0.001               # s, integration and control step (1 kHz)
seed: 1
plant:
  model: quadrotor
  mass: 0.95285                 # kg, the truth: Table 1 -15 %
  inertia: [0.0075, 0.006, 0.01125]   # kg m^2, Table 1 -25 %
  motor_tau: 0.02
  drag: [0.1, 0.1, 0.1]
nominal:                          # what the controller and observer believe: Table 1
  mass: 1.121
  inertia: [0.010, 0.008, 0.015]
  motor_tau: 0.02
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
