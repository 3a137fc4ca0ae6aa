# The paper's model-free DSMC (eq. (28)) on a 6-DOF Universal Robots UR5 (config/robots/ur5.urdf,
# docs/robot-models.md): every joint on a sinusoid around a bent pose, gains per joint, a 2 kg
# part picked up at the tool (tool0) at t = 6 s, as the paper's payload change.
#   dsmc_sim --params config/ur5.yaml --output out/ur5
#   dsmc_bringup --params config/ur5.yaml --output runs/ur5
# Law (28) needs no model and holds every joint within 0.01 rad through the payload change;
# law (16) (`ros2 param set /dsmc_controller law dsmc`) takes the nominal model from the
# plant's robot_description (the UR5 without the part). docs/robot-models.md has the figures.
dsmc_plant:
  ros__parameters:
    robot_description_file: package://dsmc_ros/config/robots/ur5.urdf
    # joints, torque_limit: the URDF's (its six joints; 150 N m base to elbow, 28 N m wrists)
    g: 9.81                      # m/s^2, along -z
    sample_time: 0.001           # s (Ts = 1 ms: a ros2_control rate; the UR5 is 1e-4 kg m^2
                                 # at its last wrist, which Ts = 1 ms still resolves)
    substeps: 1
    # The reference at t = 0 (offset - amplitude, at rest): no start-up transient.
    initial_position: [-0.4, -1.5, 0.9, -1.8, -1.87, -0.5]   # rad
    initial_velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]         # rad/s
    duration: 12.0               # s
    mode: lockstep
    command_timeout: 0.5         # s (wall)
    mass_change_time: 6.0        # s
    payload_frame: tool0         # the flange's tool frame
    payload_mass: 2.0            # kg, a point mass at tool0
    payload_offset: [0.0, 0.0, 0.0]   # m
dsmc_controller:
  ros__parameters:
    nominal_model: robot_description   # the plant's URDF (laws (13), (16)); law (28) needs none
    law: model_free_dsmc         # eq. (28)
    sample_time: 0.001           # s
    # eta_eq + eta_sm per joint [N m]: in the boundary layer joint i is a stiffness
    # phi (eta_eq + eta_sm)_i / epsilon; each holds its gravity load (43 N m at the shoulder
    # with the part) within a few mrad and keeps sqrt(stiffness / inertia) Ts well below 1
    # (the last wrist has 1e-4 kg m^2), so no joint chatters.
    eta_eq: [100.0, 200.0, 100.0, 8.0, 1.5, 0.04]
    eta_sm: [100.0, 200.0, 100.0, 8.0, 1.5, 0.04]
    epsilon: 0.01                # rad
    lambda: -0.7                 # every joint: -0.4 chatters 5 times more, -0.9 tracks 3 times worse
    reference_offset: [0.0, -1.2, 1.2, -1.5, -1.57, 0.0]           # rad
    reference_amplitude: [0.4, 0.3, 0.3, 0.3, 0.3, 0.5]            # rad
    reference_frequency: [0.25, 0.3, 0.35, 0.4, 0.45, 0.5]         # Hz
    reference_phase: [-1.5707963267948966, -1.5707963267948966, -1.5707963267948966,
                      -1.5707963267948966, -1.5707963267948966, -1.5707963267948966]  # rad
    # torque_limit: the URDF's effort limits (150, 150, 150, 28, 28, 28 N m)
    state_timeout: 1.0           # s (wall)
