# The paper's scenario at Ts = 1 ms in realtime mode (a wall-clock 1 kHz loop, as a ros2_control
# hardware loop runs), with its own Lambda from a 120 s sweep at Ts = 1 ms with a one-sample
# command delay (docs/paper-decisions.md#choosing-lambda).
dsmc_plant:
  ros__parameters:
    joints: [joint1, joint2]
    m1: 1.0                      # kg
    m2: 1.0                      # kg
    l1: 1.0                      # m
    l2: 1.0                      # m
    g: 9.81                      # m/s^2
    sample_time: 0.001           # s (Ts = 1 ms, a typical ros2_control rate)
    substeps: 1
    initial_position: [1.0, 0.8]                  # rad: the reference at t = 0
    initial_velocity: [0.6283185307179586, 0.0]   # rad/s: 0.2 pi, 0 (the reference's)
    duration: 12.0               # s
    mode: realtime
    realtime_priority: 50        # SCHED_FIFO, as ros2_control's controller manager asks for
    lock_memory: true            # mlockall: no page faults in the loop
    publish_history: 10          # samples kept to resend: a paused subscriber costs at most 10
    shared_memory: false         # UDP: a frozen subscriber holds no lock the loop needs
    command_timeout: 0.5         # s (wall)
    command_delay: 1             # samples: the controller has two periods to answer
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
    epsilon: 0.01                # rad; 120 s sweep at Ts = 1 ms, delay 1 (docs/paper-decisions.md)
    lambda: [-0.7, -0.7]          # the same sweep: bounded with command_delay 0 and 1
    sample_time: 0.001           # s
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
    realtime_priority: 50        # SCHED_FIFO
    lock_memory: true
    publish_history: 10          # samples
    shared_memory: false
