# The paper's controller scenario from starts far from the target: each of 200 starts draws its
# position up to 2 m from the target on x and y (z from 0.05 to 2.3 m: never below the ground)
# and roll, pitch, yaw up to 0.5 rad. 200 points, 600 runs. docs/campaigns.md.
name: offsets
description: Section 5.2 from starts up to 2 m and 0.5 rad from the target
scenario: ../scenarios/paper_controller.yaml
axes:
  start:                        # m; the target is (-0.1, 0.5, 0.3)
    path: initial_state.position
    uniform: [[-2.1, -1.5, 0.05], [1.9, 2.5, 2.3]]
  attitude:                     # rad, roll pitch yaw
    path: initial_state.attitude
    uniform: [[-0.5, -0.5, -0.5], [0.5, 0.5, 0.5]]
samples: 200
sample_seed: 1
report:
  envelope: [start, attitude]
