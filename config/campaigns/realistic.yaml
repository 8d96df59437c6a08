# The realistic-actuator family of the real-vehicle work (docs/model.md, "On a real vehicle"):
# the paper's controller scenario with every rotor's lift lagging its command by 0 to 40 ms
# (the controller and the observer told of it), linear drag 0 to 0.2 N s/m, and the mass the
# controller believes 20 % off either way; three seeds. 5 x 3 x 3 x 3 = 135 points, 405 runs.
# docs/campaigns.md.
name: realistic
description: Section 5.2 with motor lag 0-40 ms, drag 0-0.2 N s/m and a mass error of +-20 %
scenario: ../scenarios/paper_controller.yaml
axes:
  motor_tau:                    # s, the true lag and the controller's model of it
    paths: [plant.motor_tau, nominal.motor_tau]
    values: [0.0, 0.005, 0.01, 0.02, 0.04]
  drag:                         # N s/m on each body axis
    path: plant.drag
    values: [[0.0, 0.0, 0.0], [0.1, 0.1, 0.1], [0.2, 0.2, 0.2]]
  believed_mass:                # kg, the nominal model's (the truth is Table 1's 1.121)
    path: nominal.mass
    values: [0.897, 1.121, 1.345]
  seed:
    path: seed
    values: [1, 2, 3]
report:
  envelope: [motor_tau, believed_mass]
