"""The ROS 2 nodes (plant, controller, recorder) and the rclpy glue they share."""
