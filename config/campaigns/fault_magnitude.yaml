# The paper's controller scenario (Section 5.2) across actuator-fault magnitudes and onset times:
# the loss of effectiveness of roll, pitch and yaw together (the paper's 15 %), 0 to 0.8, from
# 2 to 15 s (the arm still moves at 17-21 s), three noise seeds, for the paper's method and two
# baselines. 17 x 14 x 3 = 714 points, 2,142 runs. docs/campaigns.md.
name: fault_magnitude
description: Section 5.2 with the attitude-channel fault from 0 to 0.8, its onset from 2 to 15 s
scenario: ../scenarios/paper_controller.yaml
methods:
  - {controller: anftsm, observer: adaptive}    # the paper's method
  - {controller: smc, observer: adaptive}       # SMC-FTC of [41] with the same observer
  - {controller: pid, observer: none}           # cascaded PID
axes:
  magnitude:                    # rho of roll, pitch and yaw, set together
    paths: ["faults[0].schedule[0][1]", "faults[1].schedule[0][1]", "faults[2].schedule[0][1]"]
    values: [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6, 0.65, 0.7,
             0.75, 0.8]
  onset:                        # s
    paths: ["faults[0].schedule[0][0]", "faults[1].schedule[0][0]", "faults[2].schedule[0][0]"]
    values: [2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0]
  seed:                         # the measurement noise's
    path: seed
    values: [1, 2, 3]
report:
  envelope: [magnitude, onset]
