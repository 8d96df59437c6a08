# ROS parameters for flying a real vehicle (docs/hardware.md): `aerial-ftc fly --config config/fly.yaml`
# runs the four nodes in one process; or each on its own:
#   ros2 run aerial_ftc mocap_bridge --ros-args --params-file config/fly.yaml -r mocap/pose:=/vrpn_mocap/qdrone/pose
#   ros2 run aerial_ftc fault_observer --ros-args --params-file config/fly.yaml
#   ros2 run aerial_ftc anftsm_controller --ros-args --params-file config/fly.yaml
#   ros2 run aerial_ftc motor_commands --ros-args --params-file config/fly.yaml
# `scenario` gives the vehicle (mass, inertia, arm length, c, lift limit) and the gains: edit a copy
# of paper_controller.yaml for your vehicle first. Rates: control_period_s = 1 / the mocap rate.
mocap_bridge:
  ros__parameters:
    frame: z_up                    # z_up (ENU stream) | y_up (Motive's default Y-up export)
    use_imu: true                  # body rates from imu/data (the gyro); false: from the poses
    latency_s: 0.005               # s, mocap capture to arrival; the state is predicted over it
    timeout_s: 0.1                 # s without a pose -> stale: no state, the controller fails safe
    position_noise_m: 0.001        # the mocap's noise (one sigma), for the filter and covariance
    angle_noise_deg: 0.5
    gyro_noise_rad_s: 0.01
    accel_psd: 0.05                # velocity filter (docs/hardware.md: ~30 ms delay at 120 Hz)
    jump_m: 0.15                   # a pose this far from the prediction is a jump (tracking swap)
    jump_rad: 0.5
    recover_samples: 10

fault_observer:
  ros__parameters:
    scenario: paper_controller
    observer: adaptive
    control_period_s: 0.008333333  # 1 / 120 Hz
    single_source_hold: true       # a second publisher on state or rotor_lifts: estimates held
    # s: how old a state is against the command that reaches the motors with it: the gyro's mean
    # age (half its period: 1 ms at 500 Hz) plus the command link's latency. Measure yours (a
    # late state read as current is a false loss of effectiveness, docs/method.md item 14)
    measurement_delay_s: 0.001

anftsm_controller:
  ros__parameters:
    scenario: paper_controller
    controller: anftsm
    control_period_s: 0.008333333  # 1 / 120 Hz
    time_origin: first_state       # the scenario's times count from the first state
    reference_source: topic        # fly to the latest PoseStamped on `reference` (the scenario's until then)
    reference_min: [-2.0, -2.0, 0.2]   # m, world: the room's box a `reference` must lie in (z: the floor)
    reference_max: [2.0, 2.0, 2.0]
    reference_max_step_m: 1.0      # m: one `reference` moves the target at most this far
    single_source_failsafe: true   # a second publisher on state, fault_estimate or reference: failsafe
    state_timeout_s: 0.1           # s; no state for this long -> failsafe descent
    failsafe_thrust_ratio: 0.95
    publish_scenario: true         # latched on `scenario`: a bag of the flight is self-contained
    # 1/s: the bias estimate on x and y too (the scenario has it on z only), so a steady draft or
    # a centre of mass off the axis leaves no offset (docs/hardware.md: 0.5 m/s^2 of steady wind
    # left 2.8 cm without it, 0.07 cm with it); anftsm and smc only
    position.bias_gain: [6.0, 6.0, 6.0]

# rotor_lifts -> motor_commands (std_msgs/Float64MultiArray, rotor 1..4 in [idle, 1]) for the flight
# controller's direct-actuator input; `fly` runs this stage when this section is here
motor_commands:
  ros__parameters:
    thrust_curve:
      lift_max: 7.0                # N of one rotor at command 1 (from a thrust stand)
      factor: 0.8                  # L = lift_max (f u^2 + (1 - f) u), as PX4's THR_MDL_FAC
      idle: 0.05                   # the least command of an armed rotor
