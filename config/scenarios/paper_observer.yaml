# Section 5.1 of the paper: the observer simulation (Figures 5-6).
# rho_4 (roll) follows eq. (32), rho_6 (yaw) eq. (33); pitch stays healthy.
# A loss of effectiveness only shows while its channel is driven (at hover u_i ~ 0 and rho_i
# cannot be observed), so the vehicle flies a small excitation on top of a hover setpoint:
# lateral y oscillation (drives roll) and yaw oscillation (drives yaw). docs/scenarios.md.
name: paper_observer
description: Section 5.1 of the paper - eq. (32) on roll, eq. (33) on yaw, with attitude excitation
duration: 25.0          # s
dt: 0.001               # s
seed: 1
plant:
  model: quadrotor
initial_state:
  position: [0.0, 0.0, 0.5]
reference:
  position: [0.0, 0.0, 0.5]
  yaw: 0.0
  oscillation:                       # excitation added to the setpoint
    amplitude: [0.0, 0.15, 0.0, 0.3]       # x y z (m), yaw (rad)
    frequency_hz: [0.0, 0.7, 0.0, 0.5]
faults:
  - {channel: roll, profile: step, schedule: [[0.0, 0.0], [5.0, 0.5], [10.0, 0.2], [15.0, 0.5]]}  # eq. (32)
  - {channel: yaw, profile: offset_cosine, start: 5.0, offset: 0.4, amplitude: 0.15, frequency_hz: 0.15}  # eq. (33)
noise:
  type: uniform
  bound: 0.015
controller:
  type: anftsm                    # ANFTSM-FTC, eq. (17)-(26); gains: docs/method.md
observer:
  type: adaptive                  # the fault observer, eq. (7)-(10)
