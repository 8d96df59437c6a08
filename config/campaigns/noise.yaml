# The paper's controller scenario with the bound of the measurement noise from 0 to 3 times the
# paper's 0.015, five seeds each. 10 x 5 = 50 points, 150 runs. docs/campaigns.md.
name: noise
description: Section 5.2 with noise bounds from 0 to 0.045 (3 x the paper's)
scenario: ../scenarios/paper_controller.yaml
axes:
  noise_bound:
    path: noise.bound
    values: [0.0, 0.005, 0.01, 0.015, 0.02, 0.025, 0.03, 0.035, 0.04, 0.045]
  seed:
    path: seed
    values: [1, 2, 3, 4, 5]
report:
  envelope: [noise_bound, seed]
