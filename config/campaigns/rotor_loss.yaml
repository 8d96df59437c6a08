# The paper's controller scenario with one rotor losing 0 to 60 % of its lift in place of the
# attitude-channel fault: each of the four rotors, from 5, 7 or 10 s. 4 x 13 x 3 = 156 points,
# 468 runs. docs/campaigns.md.
name: rotor_loss
description: Section 5.2 with a single-rotor loss of 0 to 0.6 in place of the channel fault
scenario: ../scenarios/paper_controller.yaml
overrides:
  faults:
    - {channel: rotor_1, profile: step, schedule: [[7.0, 0.3]]}
axes:
  rotor:
    path: faults[0].channel
    values: [rotor_1, rotor_2, rotor_3, rotor_4]
  loss:                         # the rotor's loss of effectiveness
    path: faults[0].schedule[0][1]
    values: [0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6]
  onset:                        # s
    path: faults[0].schedule[0][0]
    values: [5.0, 7.0, 10.0]
report:
  envelope: [loss, onset]
