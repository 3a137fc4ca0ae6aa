"""Tests of the ROS 2 nodes in this process, each with a private rclpy context and executor."""
