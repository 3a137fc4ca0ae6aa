# The paper's Section 6 scenario (Park, "Discrete-Time Sliding Mode Control for Robot
# Manipulators"): two-link arm of eq. (29) under the model-free DSMC of eq. (28).
# A ROS 2 params file: `ros2 run dsmc_ros plant_node --ros-args --params-file config/paper.yaml`;
# dsmc_sim and dsmc_bringup read the same file.
dsmc_plant:
  ros__parameters:
    joints: [joint1, joint2]
    m1: 1.0                      # kg
    m2: 1.0                      # kg
    l1: 1.0                      # m
    l2: 1.0                      # m
    g: 9.81                      # m/s^2
    sample_time: 0.0001          # s (Ts = 0.1 ms)
    substeps: 1
    initial_position: [1.0, 0.8]                  # rad: the reference at t = 0
    initial_velocity: [0.6283185307179586, 0.0]   # rad/s: 0.2 pi, 0 (the reference's)
    duration: 12.0               # s
    mode: lockstep
    command_timeout: 0.5         # s (wall)
    mass_change_time: 6.0        # s
    mass_change_m1: 1.5          # kg
    mass_change_m2: 1.25         # kg
    torque_limit: 200.0          # N m
dsmc_controller:
  ros__parameters:
    joints: [joint1, joint2]
    law: model_free_dsmc         # eq. (28)
    eta_eq: 27.5                 # N m; eta_eq + eta_sm = 55 as in the paper
    eta_sm: 27.5                 # N m
    epsilon: 0.03                # rad
    lambda: [-0.4, -0.4]          # 120 s Lambda sweep at Ts = 0.1 ms (docs/paper-decisions.md)
    sample_time: 0.0001          # s
    reference_offset: [1.0, 1.0]                  # rad
    reference_amplitude: [0.2, 0.2]               # rad
    reference_frequency: [0.5, 0.5]               # Hz (omega = pi rad/s)
    reference_phase: [0.0, -1.5707963267948966]   # rad: qd2 = 1 - 0.2 cos(pi t)
    nominal_m1: 1.0              # kg
    nominal_m2: 1.0              # kg
    nominal_l1: 1.0              # m
    nominal_l2: 1.0              # m
    nominal_g: 9.81              # m/s^2
    torque_limit: 150.0          # N m
    state_timeout: 1.0           # s (wall)
