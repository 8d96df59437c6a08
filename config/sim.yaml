# ROS parameters of the simulation nodes (ros2 run aerial_ftc <node> --ros-args --params-file
# config/sim.yaml). `scenario` is a scenario file (docs/scenarios.md) or a shipped scenario's name;
# every node reads the vehicle, gains and profiles it needs from it.
plant_simulator:
  ros__parameters:
    scenario: paper_controller
    mode: lockstep                 # lockstep | realtime
    participants: [controller, observer, fault_injector]
    step_timeout_s: 5.0            # s, wall clock
    recorders: 0                   # recorder processes to wait for (1 with `ros2 run aerial_ftc recorder`)

anftsm_controller:
  ros__parameters:
    scenario: paper_controller
    controller: anftsm             # anftsm | smc | pid
    use_fault_estimate: true       # divide u4..u6 by 1 - rho_hat (eq. 23)
    reference_source: scenario     # scenario | topic (the latest PoseStamped on `reference`)
    state_timeout_s: 0.0           # s; 0 in lockstep (the plant times out); e.g. 0.2 in real time
    failsafe_thrust_ratio: 0.95    # the failsafe's thrust stays within 0.95-1.05 m g
    failsafe_descent_m_s: 0.5      # m/s, the failsafe descent's speed

fault_observer:
  ros__parameters:
    scenario: paper_controller
    observer: adaptive             # adaptive (eq. 7-10) | baseline ([40])

fault_injector:
  ros__parameters:
    scenario: paper_controller
    autostart: true                # the scenario's fault schedule from t = 0
    rho: [0.0, 0.0, 0.0]           # constant fault for ~/inject when the scenario has no schedule

recorder:
  ros__parameters:
    bag: bags/sim                  # must not exist (or force: true)
    storage: mcap                  # mcap | sqlite3
    stamps: header                 # header (sim time) | receive
    flush_period_s: 1.0
