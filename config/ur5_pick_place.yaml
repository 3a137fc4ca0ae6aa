# A UR5 (config/robots/ur5.urdf) picks up a 2 kg part and places it, following the waypoints of
# config/trajectories/ur5_pick_place.yaml (trajectory_msgs/JointTrajectory fields) with the
# paper's model-free DSMC (eq. (28)) and joint_trajectory_controller's semantics
# (docs/trajectories.md). The part is added at tool0 at t = 4.5 s, while the arm waits at the
# pick pose. Run from the repository root (the trajectory file is found there, or in the
# installed package's share directory):
#   dsmc_sim --params config/ur5_pick_place.yaml --output out/ur5_pick_place
#   dsmc_bringup --params config/ur5_pick_place.yaml --output runs/ur5_pick_place
# The gains are config/ur5.yaml's.
dsmc_plant:
  ros__parameters:
    robot_description_file: package://dsmc_ros/config/robots/ur5.urdf
    # joints, torque_limit: the URDF's (its six joints; 150 N m base to elbow, 28 N m wrists)
    g: 9.81                      # m/s^2, along -z
    sample_time: 0.001           # s (Ts = 1 ms: a ros2_control rate; the UR5 is 1e-4 kg m^2
                                 # at its last wrist, which Ts = 1 ms still resolves)
    substeps: 1
    # The home pose, at rest: the controller holds it until the trajectory's first segment.
    initial_position: [-0.4, -1.5, 0.9, -1.8, -1.87, -0.5]   # rad
    initial_velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]         # rad/s
    duration: 13.5               # s: the last waypoint at 12.5 s, then 1 s of hold
    mode: lockstep
    command_timeout: 0.5         # s (wall)
    mass_change_time: 4.5        # s: at the pick pose (waypoints 2 and 3)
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
    reference_type: joint_trajectory
    trajectory_file: package://dsmc_ros/config/trajectories/ur5_pick_place.yaml
    constraints:
      goal: 0.01                 # rad, every joint: the outcome succeeds within it
    # torque_limit: the URDF's effort limits (150, 150, 150, 28, 28, 28 N m)
    state_timeout: 1.0           # s (wall)
