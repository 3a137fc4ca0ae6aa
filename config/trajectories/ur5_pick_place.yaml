# Waypoints of config/ur5_pick_place.yaml: a UR5 picks a 2 kg part and places it (issue 17).
# The fields of trajectory_msgs/JointTrajectory (docs/trajectories.md#trajectory-files): what
# `ros2 topic pub /dsmc_controller/joint_trajectory trajectory_msgs/msg/JointTrajectory` takes.
# A zero stamp: it starts at the controller's first state, from the pose it holds there (the
# plant's initial_position). Every waypoint is at rest (velocities 0): cubic segments that stop
# at each waypoint, as joint_trajectory_controller interpolates them.
header:
  stamp: {sec: 0, nanosec: 0}
joint_names: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint,
              wrist_2_joint, wrist_3_joint]
points:
# approach: above the part
- positions: [0.3, -1.3, 1.3, -1.6, -1.57, 0.3]
  velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_from_start: {sec: 2, nanosec: 0}
# pick: down to the part
- positions: [0.3, -1.0, 1.5, -2.07, -1.57, 0.3]
  velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_from_start: {sec: 3, nanosec: 500000000}
# grip: stay while the part is taken (the plant adds 2 kg at tool0 at t = 4.5 s)
- positions: [0.3, -1.0, 1.5, -2.07, -1.57, 0.3]
  velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_from_start: {sec: 5, nanosec: 0}
# lift
- positions: [0.3, -1.3, 1.3, -1.6, -1.57, 0.3]
  velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_from_start: {sec: 6, nanosec: 0}
# carry: swing the base across with the part
- positions: [-0.9, -1.3, 1.3, -1.6, -1.57, -0.6]
  velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_from_start: {sec: 8, nanosec: 500000000}
# place
- positions: [-0.9, -1.05, 1.5, -2.02, -1.57, -0.6]
  velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_from_start: {sec: 10, nanosec: 0}
# home: the start pose
- positions: [-0.4, -1.5, 0.9, -1.8, -1.87, -0.5]
  velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_from_start: {sec: 12, nanosec: 500000000}
